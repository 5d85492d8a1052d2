"""A ``~/schedule`` backlog taken in one go (``ros.schedule.take_pending``, what the node's
schedule callback does after falling behind), in this process over DDS: every waiting message
once, oldest first, at most ``limit`` at a time."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from injector_sim.ros.schedule import Injection, horizon_message, take_pending  # noqa: E402
from injector_sim.ros.waiting import wait_for  # noqa: E402

TOPIC = '/injector/schedule'
COUNT = 6


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('backlog_probe', context=context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


def test_a_backlog_is_taken_once_in_order_and_bounded(node):
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)  # none lost here
    sub = node.create_subscription(JointTrajectory, TOPIC, lambda _m: None, qos)
    pub = node.create_publisher(JointTrajectory, TOPIC, qos)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
    starts = [10**18 + k * 15_000_000 for k in range(COUNT)]
    for start_ns in starts:
        pub.publish(horizon_message(['inj1'], [Injection('inj1', start_ns, 0.004)]))
    taken: list = []
    assert wait_for(lambda: taken.extend(take_pending(sub, limit=2)) or len(taken) >= COUNT,
                    20.0, step_s=0.05), taken
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in taken] == starts
    assert take_pending(sub) == []
    for start_ns in starts[:3]:
        pub.publish(horizon_message(['inj1'], [Injection('inj1', start_ns, 0.004)]))
    batches: list[int] = []
    assert wait_for(lambda: batches.append(len(take_pending(sub, limit=2))) or sum(batches) >= 3,
                    20.0, step_s=0.05)
    assert max(batches) <= 2 and sum(batches) == 3
