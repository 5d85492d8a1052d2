<?xml version="1.0" encoding="UTF-8" ?>
<!--
  injector_sim's Fast DDS settings (ROS 2 Jazzy's default RMW), loaded by the project's
  executables and scripts/ros_env.sh through FASTRTPS_DEFAULT_PROFILES_FILE unless you name a
  profile of your own (then copy these lines into it). docs/multi_machine.md measures them.

  Socket buffers of the built-in UDP transport: 4 MiB instead of the kernel default
  (net.core.rmem_default, 208 KiB). A node serving 4 injectors sends about 9000 datagrams a
  second; with 208 KiB the receiving kernel dropped 3.4 % of them on another host (repaired by
  retransmission, or lost to the recorder once the writer's history moved on). The kernel caps
  a request at net.core.rmem_max / wmem_max: raise those on both machines
  (sysctl -w net.core.rmem_max=4194304 net.core.wmem_max=4194304).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="injector_sim" is_default_profile="true">
      <rtps>
        <sendSocketBufferSize>4194304</sendSocketBufferSize>
        <listenSocketBufferSize>4194304</listenSocketBufferSize>
        <!--
          A participant announces itself every 250 ms instead of Fast DDS's 3 s. A participant
          that starts learns of one already running only from that one's next announcement
          (its own initial announcements are heard, not answered), so a subscriber started
          before the node matched it up to 3 s later (measured: its first sample at 3.6 s
          instead of 1 s; docs/performance.md, Start-up). The lease stays Fast DDS's 20 s.
        -->
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <!--
      Reliable writers announce what they sent every 100 ms instead of Fast DDS's 3 s: a
      reader learns of a lost datagram (and asks for it again) within 0.1 s, while the
      writer's history still holds it, and a reliable reader, which delivers in order, holds
      back what came after it that long instead of seconds. Only writers with
      unacknowledged data send them.
    -->
    <data_writer profile_name="injector_sim_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
