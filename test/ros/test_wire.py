"""The node's wire form of its outputs (``ros/node.py``: a message serialised once, per sample
only the stamp and values rewritten) reads back as the same message, and through DDS it is
received as a publish of that message is: same length, same contents, readable by the bags'
strict CDR reader. Bytes are not compared: CDR padding bytes are left unset by rclpy's
serialiser (they differ between two serialisations of one message)."""

from __future__ import annotations

import math
import random

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from injector_sim.interface import SIGNAL_NAMES, joint_name  # noqa: E402
from injector_sim.ros.wire import Wire  # noqa: E402

VALUES = [0.0, -0.0, 1.0, -2.5e-300, 5e-324, 1.7976931348623157e308, math.inf, -math.inf]
STAMPS_NS = [0, 1, 999_999_999, 1_000_000_000, 1_765_000_000_123_456_789, 2**31 * 10**9 - 1]


def _values(n: int, rng: random.Random) -> list[float]:
    return [rng.choice(VALUES) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3)
            for _ in range(n)]


def test_float64_wire_is_rclpys_serialisation():
    wire = Wire(Float64(), ('data',))
    rng = random.Random(1)
    for value in VALUES + _values(50, rng):
        data = wire.serialised(0, [value])
        assert data == serialize_message(Float64(data=value))  # no padding in a Float64
        assert deserialize_message(data, Float64) == Float64(data=value)


@pytest.mark.parametrize('names, fields', [
    (list(SIGNAL_NAMES), ('position',)),
    ([joint_name('inj1')], ('position', 'velocity', 'effort')),
    ([joint_name('')], ('position', 'velocity', 'effort')),
])
def test_joint_state_wire_is_rclpys_serialisation(names, fields):
    template = JointState(name=list(names), **{f: [0.0] * (len(names)) for f in fields})
    wire = Wire(template, fields)
    rng = random.Random(2)
    for t_ns in STAMPS_NS + [rng.randrange(0, 2**31 * 10**9) for _ in range(50)]:
        values = _values(len(names) * len(fields), rng)
        data = wire.serialised(t_ns, values)
        expected = JointState(name=list(names))
        expected.header.stamp.sec, expected.header.stamp.nanosec = divmod(t_ns, 10**9)
        for k, field in enumerate(fields):
            setattr(expected, field, values[k * len(names):(k + 1) * len(names)])
        back = deserialize_message(data, JointState)
        assert back == expected
        assert back.header.stamp.sec * 10**9 + back.header.stamp.nanosec == t_ns


def test_wire_is_what_a_publish_of_the_message_sends():
    """Through DDS: a reader receives the node's wire form of a message and the message
    published by rclpy with the same length and contents, and the strict CDR reader of the bags
    (rosbags, the recorder's) reads both."""
    from injector_sim.ros.qos import reliable_qos
    from injector_sim.ros.waiting import wait_for
    from injector_sim.storage.bag import typestore

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('test_wire', context=context)
        qos = reliable_qos(10)
        received: list[bytes] = []
        node.create_subscription(JointState, '/test_wire', received.append, qos, raw=True)
        publisher = node.create_publisher(JointState, '/test_wire', qos)
        assert wait_for(lambda: publisher.get_subscription_count() > 0, 10.0, spin=node)
        for names, fields in ((list(SIGNAL_NAMES), ('position',)),
                              ([joint_name('inj1')], ('position', 'velocity', 'effort'))):
            values = _values(len(names) * len(fields), random.Random(3))
            wire = Wire(JointState(name=list(names), **{f: [0.0] * len(names) for f in fields}),
                         fields)
            message = JointState(name=list(names))
            message.header.stamp.sec, message.header.stamp.nanosec = 17, 250_000_000
            for k, field in enumerate(fields):
                setattr(message, field, values[k * len(names):(k + 1) * len(names)])
            received.clear()
            publisher.publish(message)
            publisher.publish(wire.serialised(17_250_000_000, values))
            assert wait_for(lambda: len(received) == 2, 10.0, spin=node)
            sent_as_message, sent_as_wire = received
            assert len(sent_as_wire) == len(sent_as_message)
            assert deserialize_message(sent_as_wire, JointState) == message
            for data in received:
                back = typestore().deserialize_cdr(data, 'sensor_msgs/msg/JointState')
                assert list(back.name) == names and list(back.position) == values[:len(names)]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
