"""The installed node (lib/injector_sim/node) as its own process, talked to over DDS."""

from __future__ import annotations

import signal
import subprocess

import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

pytestmark = pytest.mark.integration

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
STROKE_M = 0.4e-3


class Probe:
    """Command publisher and current/lift subscriptions for one injector's topic prefix."""

    def __init__(self, node, prefix: str):
        self.node = node
        self.current: list[float] = []
        self.lift: list[float] = []
        self.command = node.create_publisher(Float64, prefix + 'command', QOS)
        node.create_subscription(Float64, prefix + 'current',
                                 lambda m: self.current.append(m.data), QOS)
        node.create_subscription(Float64, prefix + 'lift', lambda m: self.lift.append(m.data), QOS)

    def connected(self) -> bool:
        return (self.command.get_subscription_count() > 0
                and self.node.count_publishers(self.command.topic_name.rsplit('/', 1)[0]
                                               + '/lift') > 0
                and len(self.lift) > 0)

    def pulse_seen(self, wait_for, timeout_s=30.0) -> bool:
        """Send 5 ms commands until the plunger is seen at the stop and the current high."""
        for _ in range(5):
            self.command.publish(Float64(data=0.005))
            if wait_for(lambda: max(self.lift, default=0.0) >= STROKE_M * 0.999
                        and max(self.current, default=0.0) > 2.0,
                        timeout_s / 5, spin=self.node):
                return True
        return False


def log(process) -> str:
    """The process's output so far (also after stop(), which closes the harness's handle)."""
    return process.log_path.read_text(errors='replace')


def assert_clean(process) -> None:
    out = log(process)
    assert 'Traceback' not in out, out
    assert 'Exception' not in out, out


def test_command_over_dds_and_sigint(ros_process, rclpy_node, wait_for):
    process = ros_process('node')
    probe = Probe(rclpy_node, '/injector/')
    assert wait_for(probe.connected, 60.0, spin=rclpy_node), process.output()
    assert probe.pulse_seen(wait_for), process.output()
    # After the pulse the plunger closes again.
    assert wait_for(lambda: probe.lift[-1] == 0.0 and probe.current[-1] == 0.0, 10.0,
                    spin=rclpy_node)
    process.stop(expected_rc=0)
    assert_clean(process)
    assert 'SIGINT: shutting down' in log(process)


def test_sigterm_exits_cleanly(ros_process, rclpy_node, wait_for):
    process = ros_process('node')
    probe = Probe(rclpy_node, '/injector/')
    assert wait_for(probe.connected, 60.0, spin=rclpy_node), process.output()
    process.proc.send_signal(signal.SIGTERM)
    try:
        rc = process.proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        raise AssertionError('node ignored SIGTERM:\n' + process.output()) from None
    assert rc == 0, process.output()
    assert_clean(process)
    assert 'SIGTERM: shutting down' in log(process)


def test_namespaced_and_renamed_instances(ros_process, rclpy_node, wait_for):
    first = ros_process('node', '--ros-args', '-r', '__ns:=/cyl1')
    second = ros_process('node', '--ros-args', '-r', '__ns:=/cyl2', '-r', '__node:=inj2')
    probe1 = Probe(rclpy_node, '/cyl1/injector/')
    probe2 = Probe(rclpy_node, '/cyl2/inj2/')
    assert wait_for(lambda: probe1.connected() and probe2.connected(), 60.0, spin=rclpy_node), \
        first.output() + second.output()
    assert probe2.pulse_seen(wait_for)
    assert max(probe1.lift) == 0.0, 'the other instance stays closed'
    assert probe1.pulse_seen(wait_for)
    first.stop(expected_rc=0)
    second.stop(expected_rc=0)
    assert_clean(first)
    assert_clean(second)


def test_several_injectors_in_one_process(ros_process, rclpy_node, wait_for):
    process = ros_process('node', '--ros-args', '-p', 'injector_names:=[inj1,inj2]')
    probes = [Probe(rclpy_node, f'/injector/{n}/') for n in ('inj1', 'inj2')]
    assert wait_for(lambda: all(p.connected() for p in probes), 60.0, spin=rclpy_node), \
        process.output()
    assert probes[1].pulse_seen(wait_for)
    assert max(probes[0].lift) == 0.0
    process.stop(expected_rc=0)
    assert_clean(process)


def test_invalid_parameters_exit_1_without_traceback(ros_process, wait_for):
    process = ros_process('node', '--ros-args', '-p', 'stroke_m:=0.0')
    assert wait_for(lambda: not process.alive(), 60.0)
    assert process.proc.returncode == 1
    out = log(process)
    assert 'stroke_m=0.0 is not allowed' in out and 'Traceback' not in out, out
