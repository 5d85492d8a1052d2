"""What :class:`~injector_sim.ros.testing.handle.VirtualInjectors` reads of the node: pulse
reports, statuses and counters, /diagnostics, recordings of its topics and ``~/schedule``, and
the ROS graph (who publishes on the injectors' inputs). A mixin of the handle, which owns the
probe node, the records and the waiting.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from injector_sim.interface import (
    COMMAND_TOPIC,
    GATE_TOPIC,
    INPUT_TOPICS,
    JOINT_STATE,
    JOINT_STATE_TOPIC,
    LEGACY_JOINT_STATE_TOPIC,
    NODE_INPUT_TOPICS,
    OUTPUTS_BY_NAME,
    SCHEDULE_TOPIC,
    SIGNALS_TOPIC,
)
from injector_sim.ros.schedule import ScheduleRecording, schedule_qos
from injector_sim.ros.testing.received import (
    RECORDABLE_TOPICS,
    Diagnostic,
    ReceivedReport,
    Recording,
)

SCHEDULE_RECORDING_DEPTH = 20000
"""Messages the schedule recording queues (best effort: what a full history drops is lost
without a word): ~100 s of an ECU at 6000 rpm. The test process decodes every report and
schedule message in Python: starved on a loaded machine, with the node's 1000 (5 s at
6000 rpm) it lost half an ECU sweep's injections."""


class ReceivedOutputs:
    """The reading half of :class:`~injector_sim.ros.testing.handle.VirtualInjectors`."""

    def reports(self, name: str | None = None, since: float | None = None, *,
                since_stamp_ns: int | None = None) -> list[ReceivedReport]:
        """Pulse reports received (of ``name``, or all, in receipt order).

        ``since``: only those *received* after it, a ``time.monotonic()`` of the test process
        (take it before the action whose pulses you want; receipt lags the pulse by the
        pulse's length and the transport). ``since_stamp_ns``: only pulses that *started*
        after it on the node's clock (``start_stamp_ns``, ROS time in ns; :meth:`now_ns` is
        that clock now, unless the node runs on /clock): independent of when the test
        process got round to receiving them."""
        with self._lock:
            found = [r for n in ([name] if name is not None else self._keys())
                     for r in self._reports[n]]
        if name is None:
            found.sort(key=lambda r: r.t)
        return [r for r in found if (since is None or r.t > since) and (
            since_stamp_ns is None
            or (r.start_stamp_ns is not None and r.start_stamp_ns > since_stamp_ns))]

    def wait_reports(self, count: int, name: str | None = None, timeout_s: float = 30.0,
                     since: float | None = None, *,
                     since_stamp_ns: int | None = None) -> list[ReceivedReport]:
        """Wait until ``count`` reports (of ``name``; ``since``, ``since_stamp_ns`` as in
        :meth:`reports`) arrived; returns them (asserts)."""
        ok = self.wait_for(lambda: len(self.reports(name, since, since_stamp_ns=since_stamp_ns))
                           >= count or not self.node_process.alive(), timeout_s)
        found = self.reports(name, since, since_stamp_ns=since_stamp_ns)
        assert ok and len(found) >= count, (
            f'{len(found)} of {count} pulse reports of {name or "all injectors"} within '
            f'{timeout_s} s{self._node_state()}')
        return found

    def now_ns(self) -> int:
        """ROS time now (ns) on the probe's clock: the node's clock too (both system time),
        unless the node has use_sim_time; for ``since_stamp_ns=``."""
        return self.node.get_clock().now().nanoseconds

    def _node_state(self) -> str:
        """'' while the node runs, else how it ended and its log (for failure messages)."""
        if self.node_process.alive():
            return ''
        return f'; the node has ended: {self.node_process.describe()}'

    def statuses(self, name: str | None = None) -> list[Diagnostic]:
        """The node's periodic statuses (mode, fault, counters) of injector ``name`` (None:
        of every injector, in receipt order; '' is a single unnamed injector's name)."""
        with self._lock:
            if name is not None:
                return list(self._statuses[self._key(name)])
            found = [d for n in self._keys() for d in self._statuses[n]]
        return sorted(found, key=lambda d: d.t)

    def counters(self, name: str | None = None, fresh_after: float | None = None,
                 timeout_s: float = 30.0) -> dict[str, int]:
        """The node's counters of injector ``name`` from its latest status (None: summed over
        every injector's latest, a single injector's own; one received after ``fresh_after``
        (time.monotonic()) if given: waits for it)."""
        keys = [self._key(name)] if name is not None else self._keys()
        if fresh_after is not None:
            assert self.wait_for(lambda: all(any(s.t > fresh_after for s in self.statuses(n))
                                             for n in keys), timeout_s), (
                f'no status of {keys} within {timeout_s} s')
        total: dict[str, int] = {}
        for n in keys:
            for counter, value in _int_values(self.statuses(n)[-1].values).items():
                total[counter] = total.get(counter, 0) + value
        return total

    def wait_commands(self, count: int, name: str | None = None,
                      timeout_s: float = 30.0) -> dict[str, dict[str, int]]:
        """Wait until injector ``name`` (None: every one) has *received* at least ``count``
        commands, by the node's own counter (``commands`` in its status, 1 Hz, or in a pulse
        report): what your ECU sent and the node got, whoever else listens. Returns the
        latest counters per injector (asserts)."""
        keys = [name] if name is not None else self._keys()

        def latest(n: str) -> dict[str, int]:  # counters only grow: the most commands
            with self._lock:
                found = [_int_values(d.values) for d in self._statuses[n]]
                found += [r.counters for r in self._reports[n]]
            return max(found, key=lambda c: c.get('commands', -1), default={})

        ok = self.wait_for(lambda: all(latest(n).get('commands', 0) >= count for n in keys)
                           or not self.node_process.alive(), timeout_s)
        result = {n: latest(n) for n in keys}
        assert ok and all(result[n].get('commands', 0) >= count for n in keys), (
            f'commands received by the node, wanted {count}: '
            f'{ {n or "(unnamed)": c.get("commands", 0) for n, c in result.items()} } within '
            f'{timeout_s} s{self._node_state()}')
        return result

    def command_publishers(self, name: str = '') -> list[str]:
        """Nodes (``/namespace/name``) the probe sees publishing on injector ``name``'s
        command topic, from the ROS graph (the probe itself left out)."""
        return sorted({_fqn(i) for i in self.node.get_publishers_info_by_topic(
            f'{self.prefix(name)}/{COMMAND_TOPIC}')} - {self.node.get_fully_qualified_name()})

    def wait_connected(self, node: str, timeout_s: float = 30.0,
                       topics: Sequence[str] = (COMMAND_TOPIC,)) -> None:
        """Wait until your ECU node ``node`` ('/my_ecu' or 'my_ecu') publishes on ``topics``
        (default: the command topic) of every injector (the node's own inputs, ``schedule``
        and ``supply_voltage``: the node's one topic) and the injector node subscribes to
        each, by the ROS graph as the probe sees it (both endpoints discovered; discovery on
        one host reaches every participant at about the same time, but this is not the
        injector node's own word: it does not report its matched publishers). The pattern
        that does not race: start your ECU disabled, wait for this, then enable it. Asserts,
        naming the topics still missing and who publishes on them; fails at once when a
        process of the test exited."""
        target = node if node.startswith('/') else '/' + node
        probe = self.node.get_fully_qualified_name()
        fulls = [f'{self.node_fqn}/{topic}' for topic in topics if topic in NODE_INPUT_TOPICS]
        fulls += [f'{self.prefix(n)}/{topic}' for n in self._keys() for topic in topics
                  if topic not in NODE_INPUT_TOPICS]

        def missing() -> list[str]:
            gone = []
            for full in fulls:
                pubs = {_fqn(i) for i in self.node.get_publishers_info_by_topic(full)}
                pubs.discard(probe)
                subs = {_fqn(i) for i in self.node.get_subscriptions_info_by_topic(full)}
                if target not in pubs or self.node_fqn not in subs:
                    gone.append(f'{full} (publishers: {sorted(pubs) or "none"}; injector '
                                f'node subscribed: {self.node_fqn in subs})')
            return gone

        ok = self.wait_for(lambda: not missing() or self._exited(), timeout_s)
        gone = missing()
        if ok and not gone:
            return
        exited = [p.describe() for p in self.processes if not p.alive()]
        raise AssertionError(
            f'{target} not connected to every injector within {timeout_s} s; missing: '
            + '; '.join(gone) + (''.join(f'\n{d}' for d in exited)))

    def _exited(self) -> bool:
        """A process of the test has exited (before close())."""
        return any(not p.alive() for p in self.processes)

    def diagnostics(self, predicate: Callable[[Diagnostic], bool] | None = None,
                    since: float | None = None) -> list[Diagnostic]:
        """Every DiagnosticStatus seen on /diagnostics (any node: your ECU's too)."""
        with self._lock:
            found = list(self._diagnostics)
        return [d for d in found if (since is None or d.t > since)
                and (predicate is None or predicate(d))]

    def wait_diagnostic(self, predicate: Callable[[Diagnostic], bool], timeout_s: float = 30.0,
                        since: float | None = None) -> Diagnostic:
        """The first status (after ``since``) matching ``predicate``; asserts it came."""
        assert self.wait_for(lambda: bool(self.diagnostics(predicate, since)), timeout_s), \
            f'no matching /diagnostics status within {timeout_s} s'
        return self.diagnostics(predicate, since)[0]

    def record(self, name: str, topic: str, timeout_s: float = 30.0) -> Recording:
        """Start receiving ``~/<name>/<topic>`` (:data:`RECORDABLE_TOPICS`: current, lift,
        voltage, force, mass_flow, joint_states (the lift), signals (every signal, in
        :attr:`Recording.signals`); the inputs command, gate); returns its
        Recording once the first sample is in (inputs: at once; ``publishers()`` tells when
        your ECU's publisher is matched *with this recording*, not with the node: use
        :meth:`wait_connected`). An unknown injector or topic is a ValueError at once. Each
        recorded 1 kHz topic costs the node a DDS write per sample."""
        if topic == LEGACY_JOINT_STATE_TOPIC:
            topic = JOINT_STATE_TOPIC  # the former name
        key = (name, topic)
        if key in self._recordings:
            return self._recordings[key]
        full = f'{self.prefix(name)}/{topic}'
        if name not in self._keys() or topic not in RECORDABLE_TOPICS:
            under = sorted(t for t, _ in self.node.get_topic_names_and_types()
                           if t.startswith(self.node_fqn + '/'))
            raise ValueError(
                f'{full} is not a topic of this node: injectors {self._keys()}, topics '
                f'{list(RECORDABLE_TOPICS)}; in the graph now under {self.node_fqn}: {under}')
        recording = self._recordings[key] = Recording()
        if OUTPUTS_BY_NAME.get(topic) is not None and OUTPUTS_BY_NAME[topic].msg_type == \
                JOINT_STATE:
            from sensor_msgs.msg import JointState

            add = recording._add_signals if topic == SIGNALS_TOPIC else (
                lambda m: recording._add(m.position[0], m.header.stamp))
            recording.subscription = self.node.create_subscription(JointState, full, add,
                                                                   self._qos)
        else:
            kind = self._bool if topic == GATE_TOPIC else self._float64
            recording.subscription = self.node.create_subscription(
                kind, full, lambda m: recording._add(m.data), self._qos)
            if topic in INPUT_TOPICS:
                return recording
        ok = self.wait_for(lambda: bool(recording.values) or not self.node_process.alive(),
                           timeout_s)
        assert ok and recording.values, (
            f'no sample on {full} within {timeout_s} s (publishers matched: '
            f'{recording.publishers()}){self._node_state()}')
        return recording

    def record_schedule(self) -> ScheduleRecording:
        """Start receiving the node's ``~/schedule`` (what your ECU schedules: intended starts
        and widths per injector); returns its ScheduleRecording at once (``publishers()`` tells
        when your ECU's publisher is matched with it: start your ECU disabled, wait, enable)."""
        if self._schedule_recording is None:
            from trajectory_msgs.msg import JointTrajectory

            recording = ScheduleRecording()
            recording.subscription = self.node.create_subscription(
                JointTrajectory, f'{self.node_fqn}/{SCHEDULE_TOPIC}', recording.add,
                schedule_qos(SCHEDULE_RECORDING_DEPTH))
            self._schedule_recording = recording
        return self._schedule_recording


def _int_values(values: Mapping[str, str]) -> dict[str, int]:
    """The integer values (the counters) of a status's key/values."""
    return {k: int(v) for k, v in values.items() if v.lstrip('-').isdigit()}


def _fqn(info) -> str:
    """'/namespace/name' of a graph endpoint's node."""
    return f'{info.node_namespace.rstrip("/")}/{info.node_name}'
