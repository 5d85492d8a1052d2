"""``record``: write what the injector node(s) publish and are sent to a rosbag2 bag (MCAP).

    ros2 run injector_sim record [-o DIR] [--duration S]
    python -m injector_sim record [-o DIR] [--duration S]

Polls the ROS graph for injector topics (``injector_sim.storage.bag.is_recorded``: the outputs
of ``injector_sim.interface.OUTPUT_TOPICS`` under each injector's namespace, the inputs
``command``, ``gate``, ``schedule``, ``supply_voltage``, ``/clock`` and ``/diagnostics``), and
subscribes to each with its publishers' reliability and durability and a deep history.
Messages are taken as raw CDR (no deserialization) straight from a wait set, a whole burst per
wake-up, and handed to a writer thread (``injector_sim.storage.bag_writer``) that stores them
as they are, with the DDS reception time as log time and the send time as publish time, hands
them to the OS every 0.2 s and syncs every 0.5 s (a killed recorder leaves a bag ``reindex``
finishes); a writer starved of CPU drops, and counts, what waited in its queue more than 0.5 s
rather than queue without bound (a kill would lose the queue). SIGINT or SIGTERM
(or ``--duration``) finishes the bag: summary and metadata.yaml written. At the end a table
compares, per topic, the messages recorded with those the publishers sent meanwhile (from the
DDS publication sequence numbers, per publisher stream, so across node restarts, and up to the
first message sent after the stop).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from injector_sim.storage.bag import is_recorded, make_qos
from injector_sim.storage.bag_writer import (
    FLUSH_PERIOD_S,
    HAND_OVER_PERIOD_S,
    INFINITE_NS,
    MAX_LAG_S,
    BagError,
    ThreadedBagWriter,
)

DEFAULT_DEPTH = 1000
"""History depth of the recorder's subscriptions (1 s of samples at 1 kHz)."""
ORDER_MARGIN_NS = 50_000_000
"""Messages received in the last 50 ms before a take are held back to be sorted with the next."""
STREAM_IDLE_S = 1.0
"""A publisher's stream silent this long is over (the publisher died): a lower sequence number
then begins a new one instead of meaning two publishers at once."""
TAIL_GRACE_S = 0.5
"""After a stop, how long the recorder waits for a message sent after it on each topic (the
end of the tail it counts losses in)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('-o', '--output', metavar='DIR',
                        help='bag directory to create (default: rosbag2_YYYY_MM_DD-HH_MM_SS)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='stop after S seconds (default: run until SIGINT or SIGTERM)')
    parser.add_argument('--poll-period', type=float, default=0.5, metavar='S',
                        help='how often to look for new topics [s] (default: 0.5)')
    parser.add_argument('--depth', type=int, default=DEFAULT_DEPTH, metavar='N',
                        help=f'history depth of the subscriptions (default: {DEFAULT_DEPTH})')
    parser.add_argument('--quiet', action='store_true',
                        help='print only the summary at the end')
    parser.add_argument('--take', choices=sorted(TAKE), default='wait_set',
                        help='how messages are taken: a wait set (default) or, for comparison, '
                             "rclpy's executor (public API, slower; docs/recording.md)")


def default_output() -> str:
    return time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


@dataclass
class _Stream:
    """The messages of one publisher incarnation on a topic: DDS publication sequence
    numbers ``first`` to ``last`` received (a restarted publisher counts from 1 again)."""

    first: int
    last: int
    gaps: int = 0
    seen_s: float = 0.0
    """When it last received (monotonic)."""


@dataclass
class _Topic:
    name: str
    msgtype: str
    cls: type
    subscription: object
    key: int
    publishers: int
    """Publishers of the topic when it was subscribed."""
    count: int = 0
    streams: list[_Stream] = field(default_factory=list)
    concurrent: bool = False
    """Two publishers sent at once (their numbers interleave): sent and missing unknown."""
    tail_seq: int | None = None
    """The first sequence number of the newest stream sent after the recording stopped (not
    recorded): the numbers missing before it are the tail losses."""

    def account(self, seqs: list[int | None], now_s: float | None = None) -> None:
        """Count messages taken (at ``now_s``, monotonic) with these DDS publication sequence
        numbers (None: unknown).

        A number continues the stream with the greatest last number below it among the newest
        and those that received within ``STREAM_IDLE_S`` (an older one: publishers sending at
        once, counts unknown); without one it begins a new stream (the publisher restarted
        and counts from 1 again)."""
        now_s = time.monotonic() if now_s is None else now_s
        streams = self.streams
        for seq in seqs:
            if seq is None:
                continue
            newest = streams[-1] if streams else None
            stream = newest if newest is not None and seq > newest.last else None
            for candidate in streams[:-1]:
                if stream is not None and candidate.last <= stream.last:
                    continue
                if candidate.last < seq and now_s - candidate.seen_s < STREAM_IDLE_S:
                    stream = candidate
            if stream is None:
                streams.append(_Stream(seq, seq, seen_s=now_s))
                continue
            if stream is not newest:
                self.concurrent = True
            stream.gaps += seq - stream.last - 1
            stream.last = seq
            stream.seen_s = now_s
        self.count += len(seqs)

    @property
    def restarts(self) -> int | None:
        """How often a new publisher took over the topic while it was recorded (None with
        publishers sending at once)."""
        return None if self.concurrent else max(0, len(self.streams) - 1)

    @property
    def seq_gaps(self) -> int:
        return sum(s.gaps for s in self.streams)

    def sent(self) -> int | None:
        """Messages the publisher(s) sent while recorded, if known: each stream from its first
        to its last number (to ``tail_seq`` for the newest, the tail), and for a publisher
        that (re)appeared while the topic was recorded, its messages before the first
        received (sent before it matched the recorder)."""
        if not self.streams:
            return 0
        if self.concurrent:
            return None
        total = sum(s.last - s.first + 1 for s in self.streams)
        total += sum(s.first - 1 for s in self.streams[1:])
        if self.tail_seq is not None and self.tail_seq > self.streams[-1].last:
            total += self.tail_seq - self.streams[-1].last - 1
        return total


def _message_class(msgtype: str) -> type:
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _duration_ns(duration) -> int:
    return min(int(duration.nanoseconds), INFINITE_NS)


def offered_qos(info):
    """A rosbags Qos from an rclpy TopicEndpointInfo's (offered) profile."""
    q = info.qos_profile
    return make_qos(history=int(q.history), depth=int(q.depth),
                    reliability=int(q.reliability), durability=int(q.durability),
                    deadline_ns=_duration_ns(q.deadline), lifespan_ns=_duration_ns(q.lifespan),
                    liveliness=int(q.liveliness),
                    liveliness_lease_duration_ns=_duration_ns(q.liveliness_lease_duration),
                    avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def subscription_qos(infos, depth: int):
    """Compatible with every publisher: reliable/transient-local only if all of them are."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder:
    """Subscriptions of one node to the recorded topics, drained into a ThreadedBagWriter."""

    def __init__(self, node, writer: ThreadedBagWriter, *, depth: int = DEFAULT_DEPTH,
                 log=print):
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._rclpy = rclpy_implementation
        self.node = node
        self.writer = writer
        self.depth = depth
        self.log = log
        self.topics: list[_Topic] = []
        self._skipped: set[str] = set()
        self._wait_set = None
        self.stop_ns: int | None = None
        """Wall-clock instant the recording stopped (:meth:`finish`); later messages are not
        recorded."""

    def _callback(self, topic: _Topic):
        """The subscription's callback: none runs, take() drains the subscriptions itself."""
        return _unused

    def discover(self) -> int:
        """Subscribe to recorded topics that appeared (with a publisher); returns how many."""
        known = {t.name for t in self.topics} | self._skipped
        added = 0
        for name, types in self.node.get_topic_names_and_types():
            if name in known:
                continue
            msgtype = next((t for t in types if is_recorded(name, t)), None)
            if msgtype is None:
                continue
            infos = [i for i in self.node.get_publishers_info_by_topic(name)
                     if i.topic_type == msgtype]
            if not infos:
                continue  # only subscribers so far: the publisher's QoS is unknown
            try:
                cls = _message_class(msgtype)
            except (ImportError, AttributeError, ValueError) as error:
                self.log(f'record: {name}: cannot import {msgtype} ({error}), not recorded')
                self._skipped.add(name)
                continue
            type_hash = str(infos[0].topic_type_hash)
            if not type_hash.startswith('RIHS01_'):
                type_hash = None  # let the typestore provide it
            key = self.writer.add_topic(name, msgtype, type_hash=type_hash,
                                        qos=[offered_qos(i) for i in infos])
            qos = subscription_qos(infos, self.depth)
            topic = _Topic(name, msgtype, cls, None, key, len(infos))
            topic.subscription = self.node.create_subscription(
                cls, name, self._callback(topic), qos, raw=True)
            self.topics.append(topic)
            self._wait_set = None
            added += 1
            self.log(f'record: subscribed to {name} [{msgtype}], {qos.reliability.name.lower()} '
                     f'{qos.durability.name.lower()}, {len(infos)} publisher(s)')
        return added

    def spin_once(self, timeout_s: float) -> int:
        """Wait up to timeout_s for messages, take everything available; returns how many."""
        if not self.topics:
            time.sleep(timeout_s)
            return 0
        return self._wait_and_take(timeout_s)

    def _wait_and_take(self, timeout_s: float) -> int:
        if self._wait_set is None:
            self._wait_set = self._rclpy.WaitSet(len(self.topics), 0, 0, 0, 0, 0,
                                                 self.node.context.handle)
        wait_set = self._wait_set
        wait_set.clear_entities()
        for topic in self.topics:
            wait_set.add_subscription(topic.subscription.handle)
        wait_set.wait(int(timeout_s * 1e9))
        if not wait_set.get_ready_entities('subscription'):
            return 0
        return self.take()

    def take(self) -> int:
        """Take every pending message of every subscription and queue them for writing.

        Everything received before this call is taken now (all subscriptions are drained), so
        the writer can put the batch in log-time order up to the instant the call began (less
        ORDER_MARGIN_NS, for a message stamped on reception but not yet in the reader's history).
        """
        now_ns = time.time_ns()
        horizon_ns = now_ns - ORDER_MARGIN_NS
        stop_ns = self.stop_ns
        batch: list[tuple[int, int, bytes, int | None]] = []
        append = batch.append
        for topic in self.topics:
            take = topic.subscription.handle.take_message
            cls, key = topic.cls, topic.key
            seqs: list[int | None] = []
            while True:
                taken = take(cls, True)
                if taken is None:
                    break
                data, info = taken
                if stop_ns is not None and info['source_timestamp'] > stop_ns:
                    self._note_tail(topic, info['publication_sequence_number'])
                    continue
                seqs.append(info['publication_sequence_number'])
                append((key, info['received_timestamp'] or now_ns, data,
                        info['source_timestamp'] or None))
            topic.account(seqs)
        self.writer.submit(batch, horizon_ns)
        return len(batch)

    def _note_tail(self, topic: _Topic, seq: int | None) -> None:
        """A message sent after the stop: not recorded, its number closes the tail."""
        if topic.tail_seq is None and seq is not None and topic.streams \
                and seq > topic.streams[-1].last:
            topic.tail_seq = seq

    def finish(self, grace_s: float = TAIL_GRACE_S) -> None:
        """Stop recording now: take what was sent before, and for up to ``grace_s`` wait
        for each topic's first message sent after the stop, so that messages sent before it
        and never received count as missing (the tail losses)."""
        self.stop_ns = time.time_ns()
        deadline = time.monotonic() + grace_s
        while True:
            self.take()
            waiting = [t for t in self.topics if t.tail_seq is None and t.streams]
            left_s = deadline - time.monotonic()
            if not waiting or left_s <= 0.0:
                return
            self.spin_once(min(0.05, left_s))

    def close(self) -> None:
        for topic in self.topics:
            self.node.destroy_subscription(topic.subscription)
        self._wait_set = None

    def summary(self, elapsed_s: float) -> str:
        """The table: per topic, messages recorded (in the bag), sent and missing (the
        writer's drops included)."""
        rows = [('topic', 'type', 'recorded', 'sent', 'missing', 'restarts')]
        total = 0
        dropped = self.writer.dropped
        for topic in sorted(self.topics, key=lambda t: t.name):
            sent = topic.sent()
            recorded = topic.count - dropped[topic.key]
            total += recorded
            rows.append((topic.name, topic.msgtype, str(recorded),
                         '?' if sent is None else str(sent),
                         '?' if sent is None else str(sent - recorded),
                         '?' if topic.restarts is None else str(topic.restarts)))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = [f'record: {total} messages on {len(self.topics)} topics in {elapsed_s:.1f} s '
                 f'({total / max(elapsed_s, 1e-9):.0f} msg/s) to {self.writer.path}, '
                 f'max writer backlog {self.writer.max_backlog} messages, '
                 f'{dropped.total()} dropped by the writer (queued > {MAX_LAG_S:g} s)']
        lines += ['  '.join(c.ljust(w) if i < 2 else c.rjust(w)
                            for i, (c, w) in enumerate(zip(r, widths, strict=True)))
                  for r in rows]
        return '\n'.join(lines)


def parse_summary(text: str) -> dict[str, dict]:
    """The table of :meth:`Recorder.summary` in ``text`` (a recorder's output): topic ->
    {type, recorded, sent and restarts (None where unknown; restarts 0 in tables before the
    column)}."""
    rows = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) in (5, 6) and parts[0].startswith('/') and parts[2].isdigit():
            rows[parts[0]] = {'type': parts[1], 'recorded': int(parts[2]),
                              'sent': None if parts[3] == '?' else int(parts[3]),
                              'restarts': (int(parts[5]) if parts[5] != '?' else None)
                              if len(parts) == 6 else 0}
    return rows


class ExecutorRecorder(Recorder):
    """The same recorder on rclpy's public API only, for comparison (``record --take
    executor``; measured in docs/recording.md): raw subscriptions whose callbacks, with their
    MessageInfo (sequence number, reception time), a SingleThreadedExecutor runs, one message
    per callback."""

    def __init__(self, node, writer: ThreadedBagWriter, **kwargs):
        from rclpy.executors import SingleThreadedExecutor

        super().__init__(node, writer, **kwargs)
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(node)
        self._batch: list[tuple] = []

    def _callback(self, topic: _Topic):
        key, append = topic.key, self._batch.append

        def receive(data: bytes, info) -> None:
            if self.stop_ns is not None and info['source_timestamp'] > self.stop_ns:
                self._note_tail(topic, info['publication_sequence_number'])
                return
            topic.account([info['publication_sequence_number']])
            append((key, info['received_timestamp'] or time.time_ns(), data,
                    info['source_timestamp'] or None))

        return receive

    def _wait_and_take(self, timeout_s: float) -> int:
        began_ns = time.time_ns()
        self._executor.spin_once(timeout_sec=timeout_s)
        return self._drain(began_ns) if self._batch else 0

    def take(self) -> int:
        return self._drain(time.time_ns())

    def _drain(self, began_ns: int) -> int:
        """Run callbacks until two waits in a row find nothing: everything received before
        ``began_ns`` is in the batch then (the horizon, as Recorder.take)."""
        idle = 0
        while idle < 2:
            before = len(self._batch)
            self._executor.spin_once(timeout_sec=0)
            idle = idle + 1 if len(self._batch) == before else 0
        batch = self._batch[:]
        self._batch.clear()
        self.writer.submit(batch, began_ns - ORDER_MARGIN_NS)
        return len(batch)

    def close(self) -> None:
        super().close()
        self._executor.shutdown(timeout_sec=1.0)


TAKE = {'wait_set': Recorder, 'executor': ExecutorRecorder}
"""How messages are taken (``record --take``): a wait set (default; rests on rclpy internals,
see Recorder.take) or rclpy's executor (public API, several times the CPU per message)."""


def _unused(_msg) -> None:  # the subscriptions are drained by Recorder.take, not an executor
    pass


def record(args: argparse.Namespace, ros_args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM or ``args.duration``; returns the exit code."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from injector_sim.ros.main import apply_network_switch

    if args.duration is not None and not args.duration > 0.0:
        raise ValueError(f'--duration {args.duration!r}: expected > 0 s')
    if not args.poll_period > 0.0:
        raise ValueError(f'--poll-period {args.poll_period!r}: expected > 0 s')
    if args.depth < 1:
        raise ValueError(f'--depth {args.depth!r}: expected >= 1')
    output = Path(args.output or default_output())
    if output.exists():
        raise BagError(f'{output} exists already; choose another --output')

    stop: list[int] = []

    def request_stop(signum, _frame) -> None:
        stop.append(signum)

    if not apply_network_switch('record'):
        return 1
    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('injector_sim_recorder', context=context,
                             start_parameter_services=False)
    log = (lambda _text: None) if args.quiet else (lambda text: print(text, flush=True))
    writer = ThreadedBagWriter(output, flush_period_s=FLUSH_PERIOD_S,
                               hand_over_period_s=HAND_OVER_PERIOD_S, max_lag_s=MAX_LAG_S)
    recorder = TAKE[args.take](node, writer, depth=args.depth, log=log)
    started = time.monotonic()
    deadline = None if args.duration is None else started + args.duration
    log(f'record: recording to {output} (SIGINT or SIGTERM to stop)')
    try:
        next_poll = 0.0
        while not stop and writer.error is None:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if now >= next_poll:
                recorder.discover()
                next_poll = now + args.poll_period
            recorder.spin_once(0.05)
        recorder.finish()  # what is still queued in the subscriptions, and the tail
        if stop:
            log(f'record: {signal.Signals(stop[0]).name}: finishing the bag')
    finally:
        elapsed = time.monotonic() - started
        try:
            recorder.close()
            writer.close()
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    print(recorder.summary(elapsed), flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='record', description=__doc__.strip().splitlines()[0])
    add_arguments(parser)
    return parser


def main(args: list[str] | None = None) -> int:
    """Console script ``record`` (``ros2 run injector_sim record``); ROS args are accepted."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else ['record', *args]
    parsed = build_parser().parse_args(remove_ros_args(args=argv)[1:])
    try:
        return record(parsed, ros_args=argv)
    except (BagError, ValueError) as error:
        print(f'record: error: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
