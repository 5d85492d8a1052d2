"""Schedule messages on the wire: a horizon split into datagram-sized messages, and a
``~/schedule`` backlog taken in one go (``ros.schedule.take_pending``, what the node's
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


def test_a_backlog_is_taken_once_in_order_and_bounded(rclpy_node):
    node = rclpy_node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)  # none lost here
    sub = node.create_subscription(JointTrajectory, TOPIC, lambda _m: None, qos)
    pub = node.create_publisher(JointTrajectory, TOPIC, qos)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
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


def test_a_long_horizon_is_split_into_messages_of_one_datagram():
    """At 6000 rpm a 0.2 s horizon holds 40 injections: in messages of at most 16, each within
    one UDP datagram on a 1500-byte MTU, carrying every injection once, in order."""
    from rclpy.serialization import serialize_message

    from injector_sim.ecu.link import MAX_INJECTIONS_PER_MESSAGE
    from injector_sim.ros.schedule import horizon_messages, message_injections

    joints = ['inj1', 'inj2', 'inj3', 'inj4']
    injections = [Injection(joints[k % 4], 10**18 + k * 5_000_000, 0.003 + k * 1e-6)
                  for k in range(40)]
    messages = horizon_messages(joints, injections)
    assert [len(m.points) for m in messages] == [16, 16, 8]
    assert max(len(m.points) for m in messages) <= MAX_INJECTIONS_PER_MESSAGE
    assert [i for m in messages for i in message_injections(m)] == injections
    assert max(len(serialize_message(m)) for m in messages) < 1500 - 28 - 200  # IP, UDP, RTPS
