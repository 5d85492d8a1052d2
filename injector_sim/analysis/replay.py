"""Replay a recorded run: its inputs offline through the serving core and model, compared
pulse by pulse with the pulse reports the node published (``simulate --replay BAG``).

A bag of the recorder holds the node's inputs (``~/command``, ``~/gate`` per injector,
``~/schedule``, ``~/supply_voltage``, and ``/clock`` under sim time) and its pulse reports on
``/diagnostics``. Each input is given to an :class:`~injector_sim.serving.InjectorServer` (the
node's own core, with the node's clock origin, recovered from the reports) at the instant the
node received it: on sim time the ``/clock`` value sent last before it (exact where the clock
steps between inputs, as a test harness does), else its send time, which the recorder stores
as MCAP publish time (within the DDS delivery time of the node's receipt). A scheduled
injection starts at its
intended instant either way. With the recorded run's parameters the reports are the same
(every value as published, 9 significant digits), but for the pulses the node started late (at
receipt, an instant the bag does not hold) and the injector's next pulse after each (it began
from the state the late one left): counted, not compared. With other parameters the
differences per pulse are what a calibration engineer looks at: timings and mass.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from injector_sim.interface import (
    CLOCK_TOPIC,
    CLOCK_TYPE,
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    GATE_TOPIC,
    JOINT_STATE_TOPIC,
    SCHEDULE_TOPIC,
    SUPPLY_VOLTAGE_TOPIC,
    injector_prefix,
    split_input_topic,
    split_output_topic,
)
from injector_sim.model.params import InjectorParams
from injector_sim.serving import InjectorServer, RateLimitedLog
from injector_sim.serving.injector import params_id
from injector_sim.stamps import NS_PER_S, stamp_ns
from injector_sim.storage.bag import read_sent_messages
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    parse_stamp,
    report_values,
    value_text,
)

COMPARED_FIELDS = ('width_s', 'opening_delay_s', 'opening_time_s', 'full_open_s',
                   'full_close_s', 'max_lift_m', 'peak_current_a', 'injected_mass_kg',
                   'lateness_s', 'supply_voltage_v')
"""The report values a replay compares (every number of a report but its start, the pulse's
key, and the counters, which count since the node started, not since the recording)."""
TAIL_S = 0.1
"""How far past the last message of the bag the replay runs, so its last pulses finish."""


@dataclass
class RecordedInput:
    t_ns: int
    """When the node received it (sim time: by the recorded /clock; else the recorder's
    reception time)."""
    injector: str
    """The injector's name ('' for a node input or a single unnamed injector)."""
    kind: str
    message: object


@dataclass
class RecordedRun:
    """One node's inputs and pulse reports in a bag."""

    node: str
    injectors: list[str]
    inputs: list[RecordedInput] = field(default_factory=list)
    reports: dict[str, list[dict[str, str]]] = field(default_factory=dict)
    """Per injector label, the pulse reports' key/value texts as published."""
    period_ns: int = 1_000_000
    end_ns: int = 0
    sim_time: bool = False

    def origin_ns(self) -> int | None:
        """The node's clock origin (model time 0), from a report's start stamp and model start
        time (the origin is on the sample grid)."""
        for reports in self.reports.values():
            for values in reports:
                stamp, start_s = parse_stamp(values.get('start_stamp')), values.get('start_s')
                if stamp is not None and start_s not in (None, 'n/a'):
                    period_ns = self.period_ns
                    return round((stamp - float(start_s) * NS_PER_S) / period_ns) * period_ns
        return None


def _grid_period_ns(stamps: list[int]) -> int | None:
    """The sample period: the commonest step between stamps (input samples fall between)."""
    steps = Counter(b - a for a, b in zip(stamps, stamps[1:], strict=False) if b > a)
    return steps.most_common(1)[0][0] if steps else None


def _node_of(namespaces: Iterable[str], joints: dict[str, str]) -> dict[str, tuple[str, str]]:
    """Injector namespace -> (node namespace, injector name), from the joint names (``plunger``
    for a node's single unnamed injector, ``<name>_plunger`` for a named one)."""
    found = {}
    for namespace in namespaces:
        joint = joints.get(namespace, '')
        parent, _, name = namespace.rpartition('/')
        if joint.endswith('_plunger') and joint == f'{name}_plunger':
            found[namespace] = (parent or '/', name)
        else:
            found[namespace] = (namespace, '')
    return found


def read_run(path: str | Path) -> list[RecordedRun]:
    """The recorded runs of a bag, one per node."""
    inputs: list[tuple[int, str, str, object]] = []
    reports: dict[str, list[dict[str, str]]] = {}
    stamps: dict[str, list[int]] = {}
    joints: dict[str, str] = {}
    clock: list[tuple[int, int]] = []
    end_ns = 0
    for topic, msgtype, log_ns, t_ns, msg in read_sent_messages(path):
        end_ns = max(end_ns, log_ns)
        if topic == CLOCK_TOPIC and msgtype == CLOCK_TYPE:
            clock.append((t_ns, stamp_ns(msg.clock)))
        elif topic == DIAGNOSTICS_TOPIC:
            for status in msg.status:
                if status.name.endswith(PULSE_STATUS_SUFFIX):
                    reports.setdefault(status.hardware_id, []).append(
                        {kv.key: kv.value for kv in status.values})
        elif (found := split_input_topic(topic, msgtype)) is not None:
            inputs.append((t_ns, found[0], found[1], msg))
        elif (found := split_output_topic(topic, msgtype)) is not None:
            namespace, base = found
            if base == JOINT_STATE_TOPIC:
                joints.setdefault(namespace, msg.name[0] if len(msg.name) == 1 else '')
                series = stamps.setdefault(namespace, [])
                if len(series) < 4000:
                    series.append(stamp_ns(msg.header.stamp))
    injector_namespaces = set(stamps) | {ns for _, ns, kind, _ in inputs
                                         if kind in (COMMAND_TOPIC, GATE_TOPIC)}
    owners = _node_of(sorted(injector_namespaces), joints)
    runs: dict[str, RecordedRun] = {}
    for namespace, (node, name) in sorted(owners.items()):
        run = runs.setdefault(node, RecordedRun(node, []))
        run.injectors.append(name)
        period = _grid_period_ns(stamps.get(namespace, []))
        if period:
            run.period_ns = period
        run.reports[namespace] = reports.get(namespace, [])
    clock.sort()
    clock_index = 0
    for t_ns, namespace, kind, msg in sorted(inputs, key=lambda item: item[0]):
        if kind in (SCHEDULE_TOPIC, SUPPLY_VOLTAGE_TOPIC):
            run, name = runs.get(namespace), ''
        else:
            node, name = owners.get(namespace, (namespace, ''))
            run = runs.get(node)
        if run is None:
            continue
        if clock:
            while clock_index + 1 < len(clock) and clock[clock_index + 1][0] <= t_ns:
                clock_index += 1
            t_ns = clock[clock_index][1] if clock[clock_index][0] <= t_ns else 0
        run.inputs.append(RecordedInput(t_ns, name, kind, msg))
    for run in runs.values():
        run.sim_time = bool(clock)
        run.end_ns = (clock[-1][1] if clock else end_ns) + round(TAIL_S * NS_PER_S)
    return list(runs.values())


@dataclass
class PulseComparison:
    injector: str
    start_ns: int
    recorded: dict[str, str] | None
    replayed: dict[str, str] | None
    late_in_run: bool = False
    """The node started it (or one it merged with) late, when it received it: an instant a
    wall-clock bag does not hold, so the replay cannot start it there."""
    input_missing: bool = False
    """A scheduled injection whose schedule message is not in the bag (the recorder missed
    it, counted in its table as missing)."""
    after_late_in_run: bool = False
    """The injector's next pulse after one the node started late: it began from the state
    that late pulse left (plunger off the seat, coil current not settled), which a replay
    starting the late one at its intended instant does not have."""

    @property
    def compared(self) -> bool:
        return not (self.late_in_run or self.input_missing or self.after_late_in_run)

    @property
    def identical(self) -> bool:
        return (self.recorded is not None and self.replayed is not None
                and all(self.recorded.get(f) == self.replayed.get(f) for f in COMPARED_FIELDS)
                and self.recorded.get('warnings', '') == self.replayed.get('warnings', ''))

    def difference(self, name: str) -> float | None:
        """Replayed minus recorded value of field ``name`` (None where either is n/a)."""
        try:
            return float(self.replayed[name]) - float(self.recorded[name])
        except (TypeError, ValueError, KeyError):
            return None


@dataclass
class ReplayResult:
    node: str
    params_id: str
    recorded_params_ids: set[str]
    sim_time: bool
    inputs: int
    pulses: list[PulseComparison]

    @property
    def identical(self) -> int:
        return sum(p.identical for p in self.pulses)


def replay_run(run: RecordedRun, params: InjectorParams) -> ReplayResult:
    """Give ``run``'s inputs to a fresh server on the node's clock origin; compare the
    reports by pulse start."""
    now = [0]
    server = InjectorServer(params, {'injector_names': [n for n in run.injectors if n],
                                     'publish_rate_hz': NS_PER_S / run.period_ns},
                            clock=lambda: now[0], label=run.node.rstrip('/') or '/',
                            log=RateLimitedLog(lambda _level, _text: None))
    origin = run.origin_ns()
    first = next((i.t_ns for i in run.inputs if i.t_ns > 0), run.end_ns)
    now[0] = origin if origin is not None and 0 < origin <= first else first
    replayed: dict[str, list[dict[str, str]]] = {}

    def collect(batches) -> None:
        for batch in batches:
            for served in batch.reports:
                values = report_values(served.report, served.origin_ns, served.served_values)
                replayed.setdefault(batch.injector.label, []).append(
                    {k: value_text(v) for k, v in values.items()})

    collect(server.catch_up())
    for item in run.inputs:
        if item.t_ns <= 0:
            continue
        now[0] = max(now[0], item.t_ns)
        collect(server.catch_up())
        msg = item.message
        if item.kind == COMMAND_TOPIC:
            collect(server.command(item.injector, msg.data).batches)
        elif item.kind == GATE_TOPIC:
            collect(server.gate(item.injector, msg.data).batches)
        elif item.kind == SUPPLY_VOLTAGE_TOPIC:
            collect(server.supply_voltage(msg.data).batches)
        elif item.kind == SCHEDULE_TOPIC:
            points = [(stamp_ns(p.time_from_start), list(p.positions)) for p in msg.points]
            collect(server.schedule(stamp_ns(msg.header.stamp), list(msg.joint_names),
                                    points).batches)
    now[0] = max(now[0], run.end_ns)
    collect(server.catch_up())
    intended: dict[str, set[int]] = {}  # per injector, the intended starts the bag asked for
    for item in run.inputs:
        if item.kind == SCHEDULE_TOPIC and stamp_ns(item.message.header.stamp) > 0:
            reference = stamp_ns(item.message.header.stamp)
            for index, joint in enumerate(item.message.joint_names):
                injector = server.joint_injector(joint)
                if injector is not None:
                    intended.setdefault(injector.label, set()).update(
                        reference + stamp_ns(p.time_from_start) for p in item.message.points
                        if index < len(p.positions) and p.positions[index] > 0.0)
    pulses = []
    for name in run.injectors:
        label = injector_prefix(run.node, name).rstrip('/')
        recorded = {_start(v): v for v in run.reports.get(label, [])}
        replay = {_start(v): v for v in replayed.get(label, [])}
        if not recorded or not replay:
            continue
        # compared where both ran: from the first input replayed to the bag's last report
        since, until = max(min(replay), min(recorded)), max(recorded)
        late, after_late = _late_windows(recorded)
        asked = intended.get(label, set())
        for start in sorted(set(recorded) | set(replay)):
            if since <= start <= until:
                values = recorded.get(start)
                in_late = any(a < start <= b for a, b in late)
                pulses.append(PulseComparison(
                    label, start, values, replay.get(start), late_in_run=in_late,
                    after_late_in_run=not in_late and any(a <= start <= b for a, b in after_late),
                    input_missing=values is not None and start not in replay
                    and _intended_ns(values) is not None and _intended_ns(values) not in asked))
    ids = {v.get('params_id') for r in run.reports.values() for v in r} - {None}
    return ReplayResult(run.node, params_id(params), ids, run.sim_time,
                        sum(i.t_ns > 0 for i in run.inputs), pulses)


def _number(values: dict[str, str], name: str) -> float:
    try:
        return float(values.get(name, 'n/a'))
    except ValueError:
        return 0.0


def _late_windows(recorded: dict[int, dict[str, str]]
                  ) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Per late recorded pulse of one injector (by start): the stretch of the injections the
    node received late and started (or merged) there, from past the previous recorded pulse's
    start (a merged one's own intended start is not in the report) to its end; and the stretch
    of the pulse after it, from its end to the next pulse's end."""
    starts = sorted(recorded)
    late, after = [], []
    for index, start in enumerate(starts):
        values = recorded[start]
        if not _number(values, 'lateness_s'):
            continue
        end = _end_ns(start, values)
        previous = starts[index - 1] if index else _intended_ns(values) - 1
        late.append((min(previous, _intended_ns(values) - 1), end))
        if index + 1 < len(starts):
            following = starts[index + 1]
            after.append((end, _end_ns(following, recorded[following])))
    return late, after


def _end_ns(start: int, values: dict[str, str]) -> int:
    return start + round(_number(values, 'width_s') * NS_PER_S)


def _intended_ns(values: dict[str, str]) -> int | None:
    """A scheduled pulse's intended start (its start less its lateness); None for a command."""
    if values.get('lateness_s') in (None, 'n/a'):
        return None
    return _start(values) - round(_number(values, 'lateness_s') * NS_PER_S)


def _start(values: dict[str, str]) -> int:
    return parse_stamp(values.get('start_stamp')) or 0


def replay_bag(path: str | Path, params: InjectorParams) -> list[ReplayResult]:
    """Replay every node's run in the bag at ``path`` with ``params``."""
    return [replay_run(run, params) for run in read_run(path) if run.inputs]


TIMING_FIELDS = ('opening_delay_s', 'opening_time_s', 'full_open_s', 'full_close_s')


def summary_dict(result: ReplayResult) -> dict:
    """A replay's result as JSON-ready values: per pulse the recorded and replayed values."""
    return {'node': result.node, 'params_id': result.params_id,
            'recorded_params_ids': sorted(result.recorded_params_ids),
            'sim_time': result.sim_time, 'inputs': result.inputs,
            'pulses': len(result.pulses), 'identical': result.identical,
            'late_in_run': sum(p.late_in_run for p in result.pulses),
            'input_missing': sum(p.input_missing for p in result.pulses),
            'after_late_in_run': sum(p.after_late_in_run for p in result.pulses),
            'comparisons': [{'injector': p.injector, 'start_stamp_ns': p.start_ns,
                             'identical': p.identical, 'compared': p.compared,
                             'late_in_run': p.late_in_run, 'input_missing': p.input_missing,
                             'after_late_in_run': p.after_late_in_run,
                             'recorded': p.recorded, 'replayed': p.replayed}
                            for p in result.pulses]}


def _stat(values: list[float]) -> str:
    if not values:
        return 'n/a'
    mean = sum(values) / len(values)
    return f'{mean:+.3f} (max |{max(abs(v) for v in values):.3f}|)'


def describe(result: ReplayResult) -> str:
    """The comparison as text: a verdict, then per injector the mean (and largest) difference
    replayed - recorded of the timings [us] and the injected mass [%]; the pulses that differ
    one per line (at most 20)."""
    late = sum(p.late_in_run for p in result.pulses)
    after_late = sum(p.after_late_in_run for p in result.pulses)
    missing = sum(p.input_missing and not (p.late_in_run or p.after_late_in_run)
                  for p in result.pulses)
    pulses = [p for p in result.pulses if p.compared]
    both = [p for p in pulses if p.recorded is not None and p.replayed is not None]
    lines = [f'replay {result.node}: {result.inputs} inputs, {len(pulses)} pulses, '
             f'{result.identical} identical to the recorded reports, '
             f'{sum(p.replayed is None for p in pulses)} only recorded, '
             f'{sum(p.recorded is None for p in pulses)} only replayed '
             f'({"sim time: /clock" if result.sim_time else "wall clock: send times"})']
    if late:
        lines.append(f'  {late} more pulses the node started late (it received them after '
                     'their start, an instant the bag does not hold): not compared')
    if after_late:
        lines.append(f'  {after_late} more pulses right after one the node started late '
                     '(they began from the state it left): not compared')
    if missing:
        lines.append(f'  {missing} more pulses whose schedule message the bag lacks (missing '
                     "in the recorder's table): not compared")
    if result.recorded_params_ids and result.params_id not in result.recorded_params_ids:
        lines.append(f'  parameters {result.params_id}; the recorded run had '
                     f'{", ".join(sorted(result.recorded_params_ids))}')
    if not both:
        return '\n'.join(lines)
    header = ['injector', 'pulses', *(f'{f[:-2]} [us]' for f in TIMING_FIELDS), 'mass [%]']
    rows = [header]
    for injector in sorted({p.injector for p in both}):
        mine = [p for p in both if p.injector == injector]
        cells = [injector, str(len(mine))]
        for name in TIMING_FIELDS:
            cells.append(_stat([d * 1e6 for p in mine
                                if (d := p.difference(name)) is not None]))
        cells.append(_stat([100.0 * d / float(p.recorded['injected_mass_kg']) for p in mine
                            if (d := p.difference('injected_mass_kg')) is not None
                            and float(p.recorded['injected_mass_kg']) > 0.0]))
        rows.append(cells)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines += ['  ' + '  '.join(c.ljust(w) for c, w in zip(r, widths, strict=True))
              for r in rows]
    differing = [p for p in both if not p.identical][:20]
    origin = min(p.start_ns for p in pulses)
    for p in differing:
        fields = [f'{name} {p.recorded.get(name)} -> {p.replayed.get(name)}'
                  for name in COMPARED_FIELDS if p.recorded.get(name) != p.replayed.get(name)]
        lines.append(f'  {p.injector} at +{(p.start_ns - origin) / NS_PER_S:.6f} s: '
                     + ', '.join(fields))
    return '\n'.join(lines)
