"""Serving injectors in real time on a clock: what to publish, when, and what an input does.

ROS-free: the host (the node) gives the clock and a log sink, and publishes the batches. Timing:

- The first clock reading > 0 fixes the origin, rounded down to a multiple of the sample
  period. Grid instant k is ``origin + k * period`` in integer nanoseconds, model time
  ``k * period / 1e9`` s: nothing accumulates, a long run does not drift.
- :meth:`InjectorServer.catch_up` samples every grid instant that came due, each exactly once.
  When more than ``max_backlog_s`` worth is due, the oldest are skipped (the model still
  advances exactly through them) and counted; a skipped stretch longer than ``max_catch_up_s``
  is fast-forwarded (:meth:`ServedInjector.fast_forward`) to bound the work.
- An input (:meth:`InjectorServer.command`, :meth:`InjectorServer.gate`) first samples the grid
  instants up to its receipt instant, takes effect there and (``publish_command_sample``)
  samples the state there, at most once per grid period.
- A scheduled injection (:meth:`InjectorServer.schedule`) carries its intended start on the
  node clock: one within ``max_schedule_horizon_s`` waits (at most ``max_scheduled`` per
  injector) and is handed to the stepper before the model advances past its start, so it starts
  exactly there, between grid instants too; one whose start has passed starts at once, counted
  with its lateness; the others are rejected, counted. All ahead: no grid sampling at receipt.
- A clock reading before the model time restarts every injector seated at a new origin (and
  drops the scheduled injections, counted).
- Accepted parameters wait until each injector is seated and idle; faults apply at once.
- The supply voltage (:meth:`InjectorServer.supply_voltage`) is an input, not a parameter: every
  injector follows it at once from its receipt instant, mid-pulse too; the parameter
  ``supply_voltage_v`` is the value before the first input (and again once it is set).
"""

from __future__ import annotations

import enum
import math
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from injector_sim.interface import SINGLE_INJECTOR_JOINT
from injector_sim.model.automaton.stepper import Sample
from injector_sim.model.elements.faults import FAULTS, check_fault
from injector_sim.model.params import (
    PARAMETER_FIELDS,
    InjectorParams,
    ParameterError,
    params_from_mapping,
)
from injector_sim.serving.injector import (
    InjectorSummary,
    ModelCache,
    Repeat,
    ServedInjector,
    ServedReport,
    SupplyInput,
)
from injector_sim.serving.log import RateLimitedLog
from injector_sim.serving.settings import (
    SERVING_SETTINGS,
    injector_names,
    parse_faults,
    resolve_settings,
)
from injector_sim.stamps import NS_PER_S, seconds_to_ns


@dataclass(slots=True)
class Batch:
    """What one injector has to publish, in this order per topic: samples with their
    node-clock stamps, and finished pulse reports."""

    injector: ServedInjector
    samples: list[Sample] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)
    reports: list[ServedReport] = field(default_factory=list)


class InputStatus(enum.Enum):
    ACCEPTED = 'accepted'
    MERGED = 'merged'
    """A command during an active pulse or gate-on: the switch stays on until both are done."""
    REJECTED = 'rejected'
    """A pulse width that is not finite, <= 0 or > max_pulse_width_s."""
    UNCHANGED = 'unchanged'
    """A gate level equal to the current one."""
    NO_CLOCK = 'no_clock'
    """The clock has not started (sim time without /clock yet): ignored."""
    FAILED = 'failed'
    """A valid input that could not be taken: building the model at that supply voltage
    failed (a bug: logged with its traceback, counted as ``failed_supply_models``)."""


@dataclass(slots=True)
class InputOutcome:
    status: InputStatus
    t_ns: int | None
    """The node-clock instant it took effect; None if it did not."""
    batches: list[Batch]
    """What to publish now: the grid samples before the input, the input sample, reports."""


@dataclass(slots=True)
class ScheduleOutcome:
    """What a schedule message did, entry by entry (counted on the injectors too)."""

    status: InputStatus
    """ACCEPTED (whatever happened to the entries), or NO_CLOCK (all ignored)."""
    accepted: int = 0
    """Waiting for their start, or started at once when late."""
    late: int = 0
    lateness_s: list[float] = field(default_factory=list)
    """Of the late ones, in order."""
    rejected: int = 0
    """Bad widths (not finite, < 0 or > max_pulse_width_s) and unknown joints."""
    beyond_horizon: int = 0
    overflowed: int = 0
    duplicates: int = 0
    """Copies of an injection already known by its intended start: ignored."""
    revised: int = 0
    """Known and still waiting, with another width: the new width replaced the old."""
    revised_too_late: int = 0
    """Known and already started, with another width: ignored."""
    batches: list[Batch] = field(default_factory=list)


class InjectorServer:
    """Several injectors with the same parameters on one clock's sample grid.

    ``clock()`` returns the node clock in integer nanoseconds (<= 0 while it has not started).
    The caller serialises the calls (the node holds one lock)."""

    def __init__(self, params: InjectorParams | None = None,
                 settings: Mapping[str, Any] | None = None, *, clock: Callable[[], int],
                 label: str = '/injector', log: RateLimitedLog | None = None,
                 python_first: bool = False) -> None:
        self.settings = resolve_settings(settings or {})
        self.params = params if params is not None else InjectorParams()
        self.clock = clock
        self.log = log or RateLimitedLog()
        self.period_ns = max(1, round(NS_PER_S / float(self.settings['publish_rate_hz'])))
        self.models = ModelCache(python_first=python_first)
        self.supply = SupplyInput()
        """The ``~/supply_voltage`` input, shared by every injector (its one owner)."""
        names = injector_names(self.settings['injector_names'])
        self.injectors = [ServedInjector(n, label + (f'/{n}' if n else ''), self.params,
                                         self.models, self.supply) for n in (names or [''])]
        self._by_name = {injector.name: injector for injector in self.injectors}
        self._by_joint = dict(self._by_name)
        if names == []:
            self._by_joint[SINGLE_INJECTOR_JOINT] = self.injectors[0]
        self.origin_ns: int | None = None
        """Node-clock instant of model time 0; None until the clock has started."""
        self._now_ns = 0
        """The last clock reading."""
        self.set_faults(parse_faults(self.settings['faults'], names))

    def injector(self, name: str = '') -> ServedInjector:
        return self._by_name[name]

    # Clock.
    def _started(self) -> bool:
        """Read the clock: fix the origin on the first reading > 0, restart every injector at
        a new origin when it jumped back before the model time. False before it started."""
        now_ns = self.clock()
        if now_ns <= 0:
            return False
        self._now_ns = now_ns
        origin = self.origin_ns
        if origin is None or now_ns < origin + max(
                round(i.stepper.t_s * NS_PER_S) for i in self.injectors):
            if origin is not None:
                self.log('warning', f'clock jumped back to {now_ns / NS_PER_S:.9f} s: '
                         'restarting the model seated')
                for injector in self.injectors:
                    injector.cut_reports('report cut by the clock jumping back')
                    injector.counters['clock_resets'] += 1
                    injector.drop_scheduled()
            self.origin_ns = now_ns - now_ns % self.period_ns
            for injector in self.injectors:
                injector.origin_ns = self.origin_ns
                injector.reset()
        return True

    def model_time_s(self, t_ns: int) -> float:
        return (t_ns - self.origin_ns) / NS_PER_S

    # Grid.
    def catch_up(self) -> list[Batch]:
        """Every grid instant due by now, for every injector, and the finished reports; then
        pending parameters are applied where the injector is idle."""
        if not self._started():
            return []
        k_due = (self._now_ns - self.origin_ns) // self.period_ns
        batches = []
        for injector in self.injectors:
            batch = Batch(injector)
            if self._sample_grid(injector, k_due, batch):
                injector.issue(injector.stepper.pop_reports())
            injector.try_apply_params()
            batch.reports = injector.take_reports()
            if batch.samples or batch.reports:
                batches.append(batch)
        return batches

    def _sample_grid(self, injector: ServedInjector, k_last: int, batch: Batch) -> bool:
        """Sample grid instants up to index ``k_last`` into ``batch``, bounded by the backlog;
        False if none was due."""
        k0 = injector.last_k + 1
        if k_last < k0:
            return False
        if injector.scheduled:
            injector.feed_scheduled(self.origin_ns + k_last * self.period_ns)
        stepper = injector.stepper
        period_ns = self.period_ns
        max_samples = max(1, int(self.settings['max_backlog_s'] * NS_PER_S // period_ns))
        if k_last - k0 + 1 > max_samples:
            skip_to = k_last - max_samples
            counters = injector.counters
            counters['overruns'] += 1
            counters['skipped_samples'] += skip_to - k0 + 1
            self.log.throttled(injector.label + ':overrun', lambda: (
                f'{injector.label}: fell behind by {(k_last - k0 + 1) * period_ns / 1e6:.1f} ms: '
                f'skipping {skip_to - k0 + 1} samples ({counters["overruns"]} overruns so far)'))
            t_skip_s = skip_to * period_ns / NS_PER_S
            max_catch_up_s = self.settings['max_catch_up_s']
            if t_skip_s - stepper.t_s > max_catch_up_s:
                self.log.throttled(injector.label + ':fast_forward', lambda: (
                    f'{injector.label}: clock jumped {t_skip_s - stepper.t_s:.3f} s ahead: '
                    f'fast-forwarding the model (exact over the last {max_catch_up_s:g} s)'))
                injector.fast_forward(t_skip_s - max_catch_up_s)
                stepper = injector.stepper
            stepper.advance_to(t_skip_s)
            k0 = skip_to + 1
        ks = range(k0, k_last + 1)
        samples = stepper.sample([k * period_ns / NS_PER_S for k in ks])
        origin_ns = self.origin_ns
        batch.samples += samples
        batch.stamps_ns += [origin_ns + k * period_ns for k in ks]
        injector.counters['samples'] += len(samples)
        injector.last_k = k_last
        return True

    # Inputs.
    def command(self, name: str, width_s: float) -> InputOutcome:
        """One injection of ``width_s`` from now (the receipt instant)."""
        injector = self._by_name[name]
        counters = injector.counters
        max_width_s = self.settings['max_pulse_width_s']
        if not math.isfinite(width_s) or width_s <= 0.0 or width_s > max_width_s:
            counters['rejected_commands'] += 1
            self.log.throttled(injector.label + ':rejected', lambda: (
                f'{injector.label}: rejected command {width_s!r} s: expected a finite pulse width '
                f'> 0 and <= max_pulse_width_s={max_width_s:g} s '
                f'({counters["rejected_commands"]} rejected so far)'))
            return InputOutcome(InputStatus.REJECTED, None, [])
        batch = Batch(injector)
        t_ns = self._input_instant_ns(injector, batch)
        if t_ns is None:
            return InputOutcome(InputStatus.NO_CLOCK, None, [])
        counters['commands'] += 1
        t_s = self.model_time_s(t_ns)
        stepper = injector.stepper
        level_before = stepper.schedule.level_at(t_s)
        merged = stepper.command_pulse(t_s, width_s)
        if merged:
            counters['merged_commands'] += 1
            self.log.throttled(injector.label + ':merged', lambda: (
                f'{injector.label}: command of {width_s:g} s arrived during an active pulse and '
                f'was merged: the switch stays on until both are done '
                f'({counters["merged_commands"]} merged so far)'))
        self._input_sample(injector, t_ns, level_before, batch)
        batch.reports = injector.take_reports()
        return InputOutcome(InputStatus.MERGED if merged else InputStatus.ACCEPTED, t_ns,
                            [batch])

    def joint_injector(self, joint: str) -> ServedInjector | None:
        """The injector a schedule's joint name means: an injector name, or for a node's
        single unnamed injector '' or :data:`SINGLE_INJECTOR_JOINT`; None if none."""
        return self._by_joint.get(joint)

    def schedule(self, reference_ns: int, joints: Sequence[str],
                 points: Sequence[tuple[int, Sequence[float]]]) -> ScheduleOutcome:
        """Injections at intended instants on the node clock: ``points`` of (start offset
        from ``reference_ns`` [ns], width [s] per joint of ``joints``); a width of 0 or NaN is
        no injection. ``reference_ns`` <= 0 means the receipt instant.

        Per injection: a start more than ``max_schedule_horizon_s`` ahead of now is rejected
        (``beyond_horizon_commands``); one beyond ``max_scheduled`` waiting is rejected
        (``schedule_overflows``); a start already passed starts at once (``late_commands``,
        with its lateness); the others start exactly at their instant. An intended start the
        injector already knows (waiting or started) is a repeated copy: the same width is a
        duplicate, ignored; another width replaces a waiting one's and is ignored for one that
        started (:meth:`ServedInjector.repeat_of`)."""
        outcome = ScheduleOutcome(InputStatus.ACCEPTED)
        for index, joint in enumerate(joints):
            entries = [(offset_ns, widths[index]) for offset_ns, widths in points
                       if index < len(widths) and widths[index] != 0.0
                       and not math.isnan(widths[index])]
            injector = self.joint_injector(joint)
            if injector is None:
                outcome.rejected += len(entries)
                self.log.throttled('schedule:joint', lambda joint=joint: (
                    f'schedule: no injector named {joint!r} (joint names: '
                    f'{sorted(self._by_joint)}): its injections are ignored'))
                continue
            if reference_ns > 0 and self.origin_ns is not None:  # copies cost no input work
                fresh = [(offset_ns, width_s) for offset_ns, width_s in entries
                         if not injector.is_duplicate(reference_ns + offset_ns, width_s)]
                outcome.duplicates += len(entries) - len(fresh)
                entries = fresh
            if not entries:
                continue
            batch = Batch(injector)
            early = reference_ns > 0 and self._started()  # all ahead: nothing changes now
            t_ns = injector.input_instant_ns(self._now_ns) if early else None
            if t_ns is None or reference_ns + min(entries)[0] <= t_ns:
                t_ns = self._input_instant_ns(injector, batch)
            if t_ns is None:
                return ScheduleOutcome(InputStatus.NO_CLOCK)
            base_ns = reference_ns if reference_ns > 0 else t_ns
            level_before = injector.stepper.schedule.level_at(self.model_time_s(t_ns))
            for offset_ns, width_s in sorted(entries):
                self._schedule_one(injector, base_ns + offset_ns, width_s, t_ns, outcome)
            self._input_sample(injector, t_ns, level_before, batch)
            batch.reports = injector.take_reports()
            outcome.batches.append(batch)
        return outcome

    def _schedule_one(self, injector: ServedInjector, start_ns: int, width_s: float,
                      t_ns: int, outcome: ScheduleOutcome) -> None:
        counters = injector.counters
        label = injector.label
        settings = self.settings
        max_width_s = settings['max_pulse_width_s']
        if not math.isfinite(width_s) or width_s <= 0.0 or width_s > max_width_s:
            counters['rejected_commands'] += 1
            outcome.rejected += 1
            self.log.throttled(label + ':rejected', lambda: (
                f'{label}: rejected scheduled injection {width_s!r} s: expected a finite pulse '
                f'width > 0 and <= max_pulse_width_s={max_width_s:g} s '
                f'({counters["rejected_commands"]} rejected so far)'))
            return
        repeat = injector.repeat_of(start_ns, width_s)
        if repeat is not None:
            self._count_repeat(injector, repeat, start_ns, width_s, outcome)
            return
        horizon_s = settings['max_schedule_horizon_s']
        if start_ns - t_ns > seconds_to_ns(horizon_s):
            counters['beyond_horizon_commands'] += 1
            outcome.beyond_horizon += 1
            self.log.throttled(label + ':horizon', lambda: (
                f'{label}: rejected an injection {(start_ns - t_ns) / NS_PER_S:.6f} s ahead: '
                f'beyond max_schedule_horizon_s={horizon_s:g} s '
                f'({counters["beyond_horizon_commands"]} so far)'))
            return
        max_scheduled = settings['max_scheduled']
        if start_ns > t_ns and len(injector.scheduled) >= max_scheduled:
            counters['schedule_overflows'] += 1
            outcome.overflowed += 1
            self.log.throttled(label + ':overflow', lambda: (
                f'{label}: rejected a scheduled injection: max_scheduled={max_scheduled} '
                f'already waiting ({counters["schedule_overflows"]} so far)'))
            return
        counters['commands'] += 1
        counters['scheduled_commands'] += 1
        outcome.accepted += 1
        injector.note_schedule_margin((start_ns - t_ns) / NS_PER_S)
        if start_ns > t_ns:
            injector.push_scheduled(start_ns, width_s)
            return
        lateness_s = (t_ns - start_ns) / NS_PER_S
        if lateness_s > 0.0:
            counters['late_commands'] += 1
            outcome.late += 1
            outcome.lateness_s.append(lateness_s)
            injector.last_lateness_s = lateness_s
            injector.max_lateness_s = max(injector.max_lateness_s, lateness_s)
            self.log.throttled(label + ':late', lambda: (
                f'{label}: a scheduled injection arrived {lateness_s * 1e3:.3f} ms after its '
                f'start: started at once ({counters["late_commands"]} late so far)'))
        injector.start_scheduled(start_ns, t_ns, width_s)

    def _count_repeat(self, injector: ServedInjector, repeat: Repeat, start_ns: int,
                      width_s: float, outcome: ScheduleOutcome) -> None:
        if repeat is Repeat.DUPLICATE:
            outcome.duplicates += 1
        elif repeat is Repeat.REVISED:
            outcome.revised += 1
        else:
            outcome.revised_too_late += 1
            counters = injector.counters
            self.log.throttled(injector.label + ':late_revision', lambda: (
                f'{injector.label}: an injection intended at {start_ns / NS_PER_S:.9f} s came '
                f'again with another width ({width_s:g} s) after it had started: ignored '
                f'({counters["late_revisions"]} so far)'))

    def gate(self, name: str, on: bool) -> InputOutcome:
        """The switch level from now on (an ECU's output pin); a repeated level is ignored."""
        injector = self._by_name[name]
        on = bool(on)
        if on == injector.gate:
            return InputOutcome(InputStatus.UNCHANGED, None, [])
        batch = Batch(injector)
        t_ns = self._input_instant_ns(injector, batch)
        if t_ns is None:
            return InputOutcome(InputStatus.NO_CLOCK, None, [])
        injector.gate = on
        injector.counters['gate_edges'] += 1
        t_s = self.model_time_s(t_ns)
        level_before = injector.stepper.schedule.level_at(t_s)
        injector.stepper.set_gate(t_s, on)
        self._input_sample(injector, t_ns, level_before, batch)
        batch.reports = injector.take_reports()
        return InputOutcome(InputStatus.ACCEPTED, t_ns, [batch])

    def _input_instant_ns(self, injector: ServedInjector, batch: Batch) -> int | None:
        """Receipt instant of an input, after sampling the grid instants up to and including
        it into ``batch`` (so a grid sample at that very instant shows the state before the
        input, whoever got there first); None if the clock has not started. Finished reports
        wait for :meth:`catch_up`."""
        if not self._started():
            self.log.throttled(injector.label + ':no_clock', lambda: (
                f'{injector.label}: input ignored: the clock has not started (use_sim_time '
                'without /clock?)'))
            return None
        now_ns = self._now_ns
        self._sample_grid(injector, (now_ns - self.origin_ns) // self.period_ns, batch)
        t_ns = injector.input_instant_ns(now_ns)
        if injector.scheduled:
            injector.feed_scheduled(t_ns)
        injector.try_apply_params()
        return t_ns

    def _input_sample(self, injector: ServedInjector, t_ns: int, level_before: int,
                      batch: Batch) -> None:
        """The state just after the input, at its instant (an extra sample; on a grid instant
        it follows that instant's grid sample with the same stamp).

        Only when the input changed the switch level there (a merged command changes nothing
        at that instant), and at most one per grid period, so a command storm cannot multiply
        the output rate; the others are counted as ``coalesced_input_samples``."""
        if not self.settings['publish_command_sample']:
            return
        t_s = self.model_time_s(t_ns)
        stepper = injector.stepper
        if stepper.schedule.level_at(t_s) == level_before:
            return
        counters = injector.counters
        if injector.input_sample_k == injector.last_k:
            counters['coalesced_input_samples'] += 1
            return
        injector.input_sample_k = injector.last_k
        batch.samples.append(stepper.advance_to(t_s))
        batch.stamps_ns.append(t_ns)
        counters['input_samples'] += 1
        counters['samples'] += 1

    @property
    def supply_input_v(self) -> float | None:
        """The latest accepted ``~/supply_voltage`` (None: none since the parameter was set)."""
        return self.supply.volts

    @property
    def supply_voltage_v(self) -> float:
        """The supply in force: the latest input, else the parameter."""
        volts = self.supply.volts
        return volts if volts is not None else self.params.supply_voltage_v

    def supply_voltage(self, volts: float) -> InputOutcome:
        """The supply voltage (the battery) from now on, for every injector at once.

        An input, like a command: the grid is sampled up to the receipt instant, then every
        stepper sees the new supply from that instant on, whatever it is doing (a pulse in
        its dead time lifts off later after a dip); nothing waits. The parameter
        ``supply_voltage_v`` does not change. A value the parameter could not take (outside
        its range, not above the drain clamp) is rejected (counted); one within
        ``supply_voltage_deadband_v`` of the supply in force is UNCHANGED. A failure to build
        the models at a valid value is a bug, not the value's: FAILED, logged with its
        traceback and counted as ``failed_supply_models``."""
        volts = float(volts)
        try:
            params_from_mapping({'supply_voltage_v': volts}, base=self.params)
        except ParameterError as error:
            reason = str(error)
            for injector in self.injectors:
                injector.counters['rejected_supply_voltages'] += 1
            self.log.throttled('supply_voltage:rejected', lambda: (
                f'supply_voltage {volts!r} V rejected: {reason}'))
            return InputOutcome(InputStatus.REJECTED, None, [])
        if abs(volts - self.supply_voltage_v) <= self.settings['supply_voltage_deadband_v']:
            return InputOutcome(InputStatus.UNCHANGED, None, [])
        try:
            for injector in self.injectors:  # the models at that voltage (built once)
                injector.stepper.model.at_supply_voltage(volts)
        except Exception:  # a bug, not the value: logged with its traceback and counted
            for injector in self.injectors:
                injector.counters['failed_supply_models'] += 1
            self.log('error', f'supply_voltage {volts!r} V not taken: building the model at '
                     f'that supply failed:\n{traceback.format_exc()}')
            return InputOutcome(InputStatus.FAILED, None, [])
        if not self._started():
            return InputOutcome(InputStatus.NO_CLOCK, None, [])
        self.supply.volts = volts
        batches = []
        t_ns = self._now_ns
        for injector in self.injectors:
            batch = Batch(injector)
            t_ns = self._input_instant_ns(injector, batch)
            injector.set_supply_voltage(self.model_time_s(t_ns), volts)
            injector.counters['supply_voltage_changes'] += 1
            batch.reports = injector.take_reports()
            if batch.samples or batch.reports:
                batches.append(batch)
        return InputOutcome(InputStatus.ACCEPTED, t_ns, batches)

    def reset(self) -> list[Batch]:
        """Every injector seated from now on (the grid continues), its schedule, gate level,
        counters and totals cleared; the reports in progress are cut and returned with the
        grid samples up to now. Parameters and faults stay."""
        if not self._started():
            for injector in self.injectors:
                injector.clear()
            return []
        batches = []
        for injector in self.injectors:
            batch = Batch(injector)
            self._sample_grid(injector, (self._now_ns - self.origin_ns) // self.period_ns,
                              batch)
            injector.issue(injector.stepper.pop_reports())
            injector.clear()
            batch.reports = injector.take_reports()
            if batch.samples or batch.reports:
                batches.append(batch)
        return batches

    def restart(self) -> None:
        """A fresh run from now: every injector cleared as by :meth:`reset` and seated at
        model time 0 on a new origin (the grid instant at or before now), so nothing of the
        time before is sampled or counted as lag (a managed node's activation)."""
        for injector in self.injectors:
            injector.clear()
        self.origin_ns = None
        self._started()

    # Parameters and faults.
    def reconfigure(self, changes: Mapping[str, Any]) -> list[Batch]:
        """Apply a set of model parameter and setting changes, all or nothing: validated
        together first (:class:`ParameterError` with the reason, nothing changed), then the
        limits at once, the faults at once, the parameters when each injector is idle. Other
        names (rclpy's own parameters) are ignored."""
        model_changes = {k: v for k, v in changes.items() if k in PARAMETER_FIELDS}
        setting_changes = {k: v for k, v in changes.items() if k in SERVING_SETTINGS}
        settings = resolve_settings(setting_changes, base=self.settings)
        params = params_from_mapping(model_changes, base=self.params) if model_changes \
            else self.params
        supply_from_parameter = 'supply_voltage_v' in model_changes \
            and self.supply.volts is not None
        self.settings = settings
        if 'faults' in setting_changes:
            self.set_faults(parse_faults(settings['faults'],
                                         injector_names(settings['injector_names'])))
        if supply_from_parameter:  # set again: the parameter is the supply once applied
            self.supply.volts = None
        if params != self.params or supply_from_parameter:
            self.set_params(params)
        return self._issued_batches()

    def set_params(self, params: InjectorParams) -> None:
        """New parameters for every injector, each from the first instant it is seated,
        undriven, with nothing scheduled and the coil current settled (at once if idle)."""
        self.params = params
        for injector in self.injectors:
            injector.pending_params = params
            injector.try_apply_params()

    def set_faults(self, faults: Mapping[str, str]) -> None:
        """Fault per injector name (missing: none), applied at once."""
        unknown = sorted(set(faults) - set(self._by_name))
        if unknown:
            raise ParameterError(f'faults: no injector named {unknown[0]!r}')
        for name, fault in faults.items():
            check_fault(fault, f'faults: {name!r}')
        for injector in self.injectors:
            fault = faults.get(injector.name, 'none')
            if injector.set_fault(fault):
                self.log('warning', f'{injector.label}: fault {fault}: '
                         f'{FAULTS[fault].description}')

    def _issued_batches(self) -> list[Batch]:
        batches = []
        for injector in self.injectors:
            reports = injector.take_reports()
            if reports:
                batches.append(Batch(injector, reports=reports))
        return batches

    # Status.
    def summary(self) -> list[InjectorSummary]:
        """Every injector's status (none before the clock started); the rises of its problem
        counters are since the previous call."""
        if self.origin_ns is None:
            return []
        return [injector.summary() for injector in self.injectors]
