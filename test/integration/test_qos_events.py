"""A peer whose QoS can never match the node's is reported by the node, not silently ignored:
a best-effort publisher of ``~/command`` (``ros2 topic pub --qos-reliability best_effort``)
and a transient-local subscription of an output, each from another process over DDS."""

from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

pytestmark = pytest.mark.integration


def test_incompatible_qos_is_reported_both_ways(ros_process, rclpy_node, wait_for):
    process = ros_process('node')
    assert wait_for(lambda: 'serving' in process.output(), 60.0), process.output()
    publisher = rclpy_node.create_publisher(
        Float64, '/injector/command', QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.BEST_EFFORT))
    rclpy_node.create_subscription(
        Float64, '/injector/current', lambda m: None,
        QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    expected = ('/injector/command: a publisher with incompatible QoS (RELIABILITY)',
                '/injector/current: a subscription with incompatible QoS (DURABILITY)')
    assert wait_for(lambda: all(e in process.output() for e in expected), 60.0,
                    spin=rclpy_node), process.output()
    assert publisher.get_subscription_count() == 0
    process.stop(expected_rc=0)
