"""The recorder's two ways of taking messages, in this process (one rclpy context, a publisher
node and the recorder's node), and the rclpy internals the default way rests on.

The default (``Recorder``: a wait set, ``take_message`` straight from the subscription handle)
uses rclpy's private C extension API, because rclpy's public executor costs several times the
CPU per message (docs/recording.md, "Why a wait set"). Only the exact rclpy pin in
requirements.txt protects it: when an rclpy upgrade changes those internals, the first test
below fails and names what changed.
"""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip('rclpy')

from std_msgs.msg import Float64  # noqa: E402

from injector_sim.ros.recorder import TAKE, Recorder  # noqa: E402
from injector_sim.ros.waiting import wait_for  # noqa: E402
from injector_sim.storage import bag  # noqa: E402
from injector_sim.storage.bag_writer import ThreadedBagWriter  # noqa: E402

TOPIC = '/injector/inj1/current'
COUNT = 200


@pytest.fixture
def context(rclpy_context):
    return rclpy_context


def test_the_rclpy_internals_of_the_default_recorder_are_there(context):
    """rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet(subscriptions, guard
    conditions, timers, clients, services, events, context handle) with clear_entities,
    add_subscription, wait(ns), get_ready_entities('subscription'); and
    Subscription.handle.take_message(msg_type, raw) -> (bytes, MessageInfo dict with
    'publication_sequence_number' and 'received_timestamp') or None. If this fails, rclpy
    changed them: adapt Recorder.spin_once and Recorder.take (or switch the default to
    ExecutorRecorder, measuring first: docs/recording.md)."""
    from rclpy.impl import implementation_singleton

    implementation = getattr(implementation_singleton, 'rclpy_implementation', None)
    assert implementation is not None, \
        'rclpy.impl.implementation_singleton.rclpy_implementation is gone'
    assert hasattr(implementation, 'WaitSet'), 'rclpy_implementation.WaitSet is gone'
    node = rclpy.create_node('internals_probe', context=context)
    try:
        sub = node.create_subscription(Float64, TOPIC, lambda _m: None, 10, raw=True)
        pub = node.create_publisher(Float64, TOPIC, 10)
        assert hasattr(sub, 'handle') and hasattr(sub.handle, 'take_message'), \
            'Subscription.handle.take_message is gone'
        wait_set = implementation.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
        for name in ('clear_entities', 'add_subscription', 'wait', 'get_ready_entities'):
            assert hasattr(wait_set, name), f'rclpy_implementation.WaitSet.{name} is gone'
        assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
        pub.publish(Float64(data=1.5))

        def ready() -> bool:
            wait_set.clear_entities()
            wait_set.add_subscription(sub.handle)
            wait_set.wait(100_000_000)
            return bool(wait_set.get_ready_entities('subscription'))

        assert wait_for(ready, 10.0, step_s=0.0), 'WaitSet.wait never reported the message'
        taken = sub.handle.take_message(Float64, True)
        assert taken is not None, 'take_message returned nothing for a ready subscription'
        data, info = taken
        assert isinstance(data, bytes), f'take_message(raw=True) gave {type(data)}, not bytes'
        for key in ('publication_sequence_number', 'received_timestamp'):
            assert key in info, f'the MessageInfo of take_message has no {key!r}'
        assert sub.handle.take_message(Float64, True) is None
    finally:
        node.destroy_node()


@pytest.mark.parametrize('take', sorted(TAKE))
def test_both_ways_record_every_message_in_order(context, tmp_path, take):
    publisher = rclpy.create_node('publisher', context=context)
    node = rclpy.create_node('recorder', context=context)
    writer = ThreadedBagWriter(tmp_path / 'bag')
    recorder = TAKE[take](node, writer, log=lambda _text: None)
    assert isinstance(recorder, Recorder)
    pub = publisher.create_publisher(Float64, TOPIC, COUNT)  # keeps all until acknowledged
    try:
        assert wait_for(lambda: recorder.discover() or recorder.topics, 60.0)
        assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
        for k in range(COUNT):
            pub.publish(Float64(data=float(k)))
        (topic,) = recorder.topics
        assert wait_for(lambda: recorder.spin_once(0.05) >= 0 and topic.count >= COUNT, 60.0)
        recorder.take()
        assert (topic.count, topic.sent(), topic.seq_gaps) == (COUNT, COUNT, 0)
    finally:
        recorder.close()
        writer.close()
        node.destroy_node()
        publisher.destroy_node()
    values = [m.data for _, _, _, m in bag.read_messages(tmp_path / 'bag', [TOPIC])]
    assert values == [float(k) for k in range(COUNT)]
