"""A tiny ECU: one pulse of ``width_s`` on every injector each ``period_s``, while enabled,
each scheduled ``lead_s`` ahead so the injector node starts it exactly at its instant.

Parameters: ``injector_node`` (the injector node, e.g. ``/injector``: it publishes
``trajectory_msgs/JointTrajectory`` on ``<injector_node>/schedule``), ``injector_names`` (the
node's injectors, e.g. ``['inj1']``; ``['']`` for a node's single unnamed one), ``width_s``,
``period_s``, ``lead_s``, ``enabled``.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


class Ecu(Node):
    def __init__(self):
        super().__init__('ecu')
        node = self.declare_parameter('injector_node', '/injector').value
        self.injector_node = '/' + node.strip('/')
        self.names = self.declare_parameter('injector_names', ['inj1']).value
        self.width_s = self.declare_parameter('width_s', 0.004).value
        self.period_ns = round(self.declare_parameter('period_s', 0.05).value * 1e9)
        self.lead_ns = round(self.declare_parameter('lead_s', 0.05).value * 1e9)
        self.declare_parameter('enabled', True)
        self.pub = self.create_publisher(JointTrajectory, node.rstrip('/') + '/schedule', 10)
        self.next_ns = None  # the next injection's intended instant on the node's clock
        self.create_timer(min(self.period_ns, self.lead_ns) / 2e9, self.tick)

    def matched(self):
        """Whether the graph shows the injector node's subscription and the publisher has
        matched every subscriber the graph shows: an injection sent before is lost to it."""
        infos = self.get_subscriptions_info_by_topic(self.pub.topic_name)
        listening = any(f"{i.node_namespace.rstrip('/')}/{i.node_name}" == self.injector_node
                        for i in infos)
        return listening and self.pub.get_subscription_count() >= len(infos)

    def tick(self):
        """Schedule the next injection once it is less than lead_s away: a steady timeline,
        whatever this timer's jitter."""
        now_ns = self.get_clock().now().nanoseconds
        if not self.get_parameter('enabled').value or not self.matched():
            self.next_ns = None
            return
        if self.next_ns is None or self.next_ns < now_ns:  # (re)start the timeline
            self.next_ns = now_ns + self.lead_ns
        if self.next_ns - now_ns > self.lead_ns:
            return
        msg = JointTrajectory(joint_names=list(self.names))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.next_ns, 10**9)
        msg.points.append(JointTrajectoryPoint(positions=[self.width_s] * len(self.names)))
        self.pub.publish(msg)
        self.next_ns += self.period_ns


def main(args=None):
    rclpy.init(args=args)
    node = Ecu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
