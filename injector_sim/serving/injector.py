"""One served injector: its stepper, fault, parameters (in force and pending), the index of its
last sample on the grid, its counters and the pulse reports it has issued. ROS-free.

The clock (origin, grid, backlog) is the server's (:mod:`injector_sim.serving.server`); an
injector only knows the node-clock instant of its model time 0, to stamp its reports.
"""

from __future__ import annotations

import enum
import hashlib
import heapq
import math
from dataclasses import astuple, dataclass
from functools import lru_cache
from typing import NamedTuple

from injector_sim.model.automaton.factory import Model, Stepper, model_for, stepper_for
from injector_sim.model.automaton.reports import PulseReport
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.elements.drivers import SwitchLevel
from injector_sim.model.elements.faults import FAULTS, apply_fault, check_fault
from injector_sim.model.params import InjectorParams
from injector_sim.stamps import NS_PER_S
from injector_sim.storage.report_codec import REPORT_COUNTERS

SUPPLY_HISTORY = 256
"""Supply voltage changes an injector remembers, to give each report its pulse-start value."""

SETTLED_CURRENT_A = 1e-6
"""A pending parameter change is applied once the coil current is below this (and seated)."""

COUNTERS = ('commands', 'merged_commands', 'rejected_commands', 'scheduled_commands',
            'late_commands', 'beyond_horizon_commands', 'schedule_overflows',
            'dropped_scheduled', 'duplicate_scheduled', 'revised_scheduled', 'late_revisions',
            'supply_voltage_changes', 'rejected_supply_voltages', 'failed_supply_models',
            'gate_edges', 'samples',
            'input_samples', 'coalesced_input_samples', 'overruns', 'skipped_samples',
            'fast_forwards', 'skipped_pulses', 'pulses', 'warned_pulses', 'parameter_changes',
            'clock_resets',
            'fault_changes')
"""Every counter of an injector, in the order of its status."""

PROBLEM_COUNTERS = ('rejected_commands', 'merged_commands', 'late_commands',
                    'beyond_horizon_commands', 'schedule_overflows', 'dropped_scheduled',
                    'late_revisions',
                    'rejected_supply_voltages', 'failed_supply_models',
                    'overruns', 'clock_resets', 'fast_forwards', 'skipped_pulses')
"""Counters whose rise since the last summary makes the status a warning."""

STARTED_MEMORY = 4096
"""Intended starts of scheduled injections an injector remembers after handing them to the
stepper (about 20 s at 200 injections a second), so that a repeated copy arriving after the
start never injects twice."""


class Repeat(enum.Enum):
    """What a scheduled injection whose intended start the injector already knows is."""

    DUPLICATE = 'duplicate'
    """Same width: ignored (``duplicate_scheduled``)."""
    REVISED = 'revised'
    """Another width, still waiting: the new width replaces the old (``revised_scheduled``)."""
    TOO_LATE = 'too_late'
    """Another width, already started: ignored (``late_revisions``, a problem)."""


@lru_cache(maxsize=64)
def params_id(params: InjectorParams) -> str:
    """A short identifier of a parameter set (8 hex digits of a hash of its values): reports
    made with the same parameters carry the same one."""
    return hashlib.sha256(repr(astuple(params)).encode()).hexdigest()[:8]


class ServedReport(NamedTuple):
    """A finished pulse report as issued: with the node-clock instant of its model time 0 and
    the injector's :data:`REPORT_COUNTERS` at that moment."""

    report: PulseReport
    origin_ns: int
    counters: dict[str, int]
    lateness_s: float | None = None
    """For a scheduled injection: how late it started after its intended instant (0 for one
    that started on time); None for a ``~/command`` (no intended instant)."""
    supply_voltage_v: float | None = None
    """The supply voltage at the pulse start (the ``~/supply_voltage`` input, else the
    parameter)."""
    params_id: str | None = None
    """:func:`params_id` of the parameters in force (without the fault) during the pulse:
    the parameter ``supply_voltage_v`` (the default) counts, the voltage input does not."""

    @property
    def served_values(self) -> dict[str, object]:
        """What the serving adds to the model's report, by wire name (None: not set)."""
        return {'lateness_s': self.lateness_s, 'supply_voltage_v': self.supply_voltage_v,
                'params_id': self.params_id}

    @property
    def start_ns(self) -> int:
        """The pulse start on the node clock."""
        return self.origin_ns + round(self.report.start_s * NS_PER_S)


class InjectorSummary(NamedTuple):
    """An injector's periodic status: its state and counters, and which problem counters rose
    (by how much) since the previous summary."""

    name: str
    label: str
    values: dict[str, object]
    rises: dict[str, int]


class ModelCache:
    """Models by parameters, shared by injectors and restarts (a model holds the trajectory
    cache that makes a pulse train cheap). Built without loading their kernels: the node loads
    them after its first sample (:mod:`injector_sim.serving.kernels`), else the first call does."""

    def __init__(self, size: int = 8, *, python_first: bool = False) -> None:
        self.size = size
        self.python_first = python_first
        """Steppers built while True run the compiled automaton's Python functions, bit for
        bit the same (``stepper_for(python_first=True)``): the node, until its kernels are
        loaded (:meth:`InjectorServer.use_compiled_kernels`)."""
        self._models: dict[InjectorParams, Model] = {}

    def get(self, params: InjectorParams) -> Model:
        model = self._models.get(params)
        if model is None:
            if len(self._models) > self.size:
                self._models.clear()
            model = self._models[params] = model_for(params, warm_up=False)
        return model


@dataclass
class SupplyInput:
    """The node's ``~/supply_voltage`` input, one object for all its injectors (they share
    the battery): its one owner. Every stepper of every injector follows it, restarts too."""

    volts: float | None = None
    """The latest accepted input [V]; None: none since the parameter was set."""


class ServedInjector:
    """One injector of a server. All methods expect the caller to serialise access."""

    def __init__(self, name: str, label: str, params: InjectorParams,
                 models: ModelCache, supply: SupplyInput | None = None) -> None:
        self.name = name
        """'' for a node's single unnamed injector."""
        self.label = label
        """Name in logs and diagnostics, e.g. ``/injector/inj1``."""
        self.models = models
        self.params = params
        """The parameters in force (without the fault)."""
        self.pending_params: InjectorParams | None = None
        """Accepted parameters waiting for the injector to be seated and idle."""
        self.fault = 'none'
        self.gate = False
        self.origin_ns = 0
        """Node-clock instant of model time 0 (set by the server when its clock starts)."""
        self.last_k = -1
        """Index of the last grid instant sampled."""
        self.input_sample_k = -2
        """``last_k`` when the last input sample was taken (one per grid period at most)."""
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._counters_at_summary = dict(self.counters)
        self._issued: list[ServedReport] = []
        self.scheduled: list[int] = []
        """Intended starts (node clock [ns]) of the scheduled injections not yet handed to the
        stepper, a heap; each start once (a repeated copy is recognised by it)."""
        self.scheduled_widths: dict[int, float] = {}
        """Width [s] of each waiting scheduled injection, by its intended start."""
        self.started_widths: dict[int, float] = {}
        """Width [s] of the last :data:`STARTED_MEMORY` scheduled injections handed to the
        stepper, by intended start, oldest first."""
        self.lateness_by_start: dict[int, float] = {}
        """Lateness [s] of the scheduled injections handed to the stepper, by their start on
        the node clock [ns], until their report is issued."""
        self.last_lateness_s = 0.0
        self.max_lateness_s = 0.0
        self.min_schedule_margin_s: float | None = None
        """Since the previous summary, the least time a new scheduled injection arrived
        before its intended start [s] (negative: late by that much); None: none arrived.
        How much of the sender's lead the link and a busy node left."""
        self.injected_mass_total_kg = 0.0
        """Sum of the injected mass of every pulse reported so far."""
        self.supply = supply if supply is not None else SupplyInput()
        """The supply voltage input, shared with the server and its other injectors."""
        self._supply_history: list[tuple[float, float]] = []
        """(model time [s], volts) of the supply changes, ascending, the latest kept."""
        self.stepper = self._stepper(params, 0.0)

    @property
    def latest_params(self) -> InjectorParams:
        """The newest accepted parameters: pending, else in force."""
        return self.pending_params or self.params

    # Reports.
    def issue(self, reports: list[PulseReport]) -> None:
        """Count finished reports and keep them, with the counters as of now, for the next
        :meth:`take_reports`."""
        counters = self.counters
        identifier = params_id(self.params)
        for report in reports:
            counters['pulses'] += 1
            self.injected_mass_total_kg += report.injected_mass_kg or 0.0
            if report.warnings:
                counters['warned_pulses'] += 1
            lateness_s = self.lateness_by_start.pop(
                self.origin_ns + round(report.start_s * NS_PER_S), None)
            self._issued.append(ServedReport(
                report, self.origin_ns, {k: counters[k] for k in REPORT_COUNTERS}, lateness_s,
                self.supply_voltage_at(report.start_s), identifier))

    # Supply voltage.
    def set_supply_voltage(self, t_s: float, volts: float) -> None:
        """The supply from model time ``t_s`` (>= the model time) on: the stepper follows it
        at once, whatever it is doing; every later stepper (restarts, resets) starts with the
        :attr:`supply` input, which the server sets."""
        self.stepper.set_supply_voltage(t_s, volts)
        self._note_supply(t_s, volts)

    def supply_voltage_at(self, t_s: float) -> float:
        """The supply at model time ``t_s`` (the oldest remembered before the first change)."""
        history = self._supply_history
        volts = history[0][1] if history else self.stepper.supply_voltage_v
        for t_change, v in history:
            if t_change > t_s:
                break
            volts = v
        return volts

    def _note_supply(self, t_s: float, volts: float) -> None:
        history = self._supply_history
        while history and history[-1][0] >= t_s:
            history.pop()
        if not history or history[-1][1] != volts:
            history.append((t_s, volts))
        if len(history) > SUPPLY_HISTORY:
            del history[:len(history) - SUPPLY_HISTORY]

    def take_reports(self) -> list[ServedReport]:
        """The reports issued since the last call."""
        issued, self._issued = self._issued, []
        return issued

    def cut_reports(self, warning: str) -> None:
        """Issue the finished reports and the one in progress as it stands, with ``warning``."""
        self.issue(self.stepper.pop_reports())
        cut = self.stepper.finish()
        for report in cut:
            report.warnings.append(warning)
        self.issue(cut)

    # Schedule.
    def push_scheduled(self, start_ns: int, width_s: float) -> None:
        """Keep a new injection for its start (handed to the stepper by
        :meth:`feed_scheduled`)."""
        heapq.heappush(self.scheduled, start_ns)
        self.scheduled_widths[start_ns] = width_s

    def repeat_of(self, start_ns: int, width_s: float) -> Repeat | None:
        """What an injection at an intended start already known (waiting, or among the last
        :data:`STARTED_MEMORY` started) is, counted; None for a new one. A rolling horizon
        sends each injection several times: only the first copy injects."""
        if self.is_duplicate(start_ns, width_s):
            return Repeat.DUPLICATE
        counters = self.counters
        waiting_s = self.scheduled_widths.get(start_ns)
        if waiting_s is None and start_ns not in self.started_widths:
            return None
        if waiting_s is not None:
            self.scheduled_widths[start_ns] = width_s
            counters['revised_scheduled'] += 1
            return Repeat.REVISED
        counters['late_revisions'] += 1
        return Repeat.TOO_LATE

    def is_duplicate(self, start_ns: int, width_s: float) -> bool:
        """Whether an injection with this intended start and width is known (waiting or
        started), counted as ``duplicate_scheduled``: the same, whatever happened since."""
        known_s = self.scheduled_widths.get(start_ns, self.started_widths.get(start_ns))
        if known_s is None or known_s != width_s:
            return False
        self.counters['duplicate_scheduled'] += 1
        return True

    def start_scheduled(self, start_ns: int, at_ns: int, width_s: float) -> None:
        """Hand the scheduled injection intended at ``start_ns`` to the stepper, starting at
        ``at_ns`` (>= the model time; later than ``start_ns`` when late), and remember it."""
        started = self.started_widths
        started[start_ns] = width_s
        if len(started) > STARTED_MEMORY:
            del started[next(iter(started))]
        self.start_pulse(at_ns, width_s, max(0, at_ns - start_ns) / NS_PER_S)

    def start_pulse(self, start_ns: int, width_s: float, lateness_s: float | None) -> bool:
        """Hand one injection starting at ``start_ns`` (node clock, >= the model time) to the
        stepper; returns whether it merged with an active or scheduled one."""
        merged = self.stepper.command_pulse((start_ns - self.origin_ns) / NS_PER_S, width_s)
        if lateness_s is not None:
            if len(self.lateness_by_start) >= 4096:  # reports cut or merged: never looked up
                self.lateness_by_start.clear()
            self.lateness_by_start[start_ns] = lateness_s
        if merged:
            self.counters['merged_commands'] += 1
        return merged

    def input_instant_ns(self, now_ns: int) -> int:
        """The instant an input received at ``now_ns`` takes effect: then, or at the model
        time if the model is ahead."""
        return max(now_ns, self.origin_ns + round(self.stepper.t_s * NS_PER_S))

    def feed_scheduled(self, up_to_ns: int) -> None:
        """Hand the scheduled injections starting at or before ``up_to_ns`` to the stepper,
        before it advances past them: each starts exactly at its instant."""
        heap = self.scheduled
        model_ns = self.origin_ns + round(self.stepper.t_s * NS_PER_S)
        while heap and heap[0] <= up_to_ns:
            start_ns = heapq.heappop(heap)
            self.start_scheduled(start_ns, max(start_ns, model_ns),
                                 self.scheduled_widths.pop(start_ns))

    def drop_scheduled(self) -> None:
        """Forget the scheduled injections, waiting and started (the clock jumped back: the
        instants mean another time now), counted."""
        self.counters['dropped_scheduled'] += len(self.scheduled)
        self.scheduled.clear()
        self.scheduled_widths.clear()
        self.started_widths.clear()
        self.lateness_by_start.clear()

    # Steppers.
    def _stepper(self, params: InjectorParams, t0_s: float) -> Stepper:
        """A fresh stepper for ``params`` with this injector's fault, from ``t0_s`` (seated, or
        at the stop when stuck open), without inputs but the supply voltage input, if any
        (valid whatever the parameters: no other parameter's validity depends on the supply,
        :meth:`InjectorParams.with_supply_voltage`)."""
        stepper = stepper_for(self.models.get(apply_fault(params, self.fault)), t0_s=t0_s,
                              start_open=FAULTS[self.fault].starts_open,
                              python_first=self.models.python_first)
        if self.supply.volts is not None:
            stepper.set_supply_voltage(t0_s, self.supply.volts)
        self._note_supply(t0_s, stepper.supply_voltage_v)
        return stepper

    def _adopt_latest(self) -> InjectorParams:
        """Put the newest accepted parameters in force (counted if they were pending)."""
        if self.pending_params is not None:
            self.params = self.pending_params
            self.pending_params = None
            self.counters['parameter_changes'] += 1
        return self.params

    def _restart(self, t0_s: float) -> None:
        """Continue from ``t0_s`` with a fresh stepper on the newest parameters, keeping the
        gate level."""
        self.stepper = self._stepper(self._adopt_latest(), t0_s)
        if self.gate:
            self.stepper.set_gate(t0_s, True)

    def reset(self) -> None:
        """Start over at model time 0 (new clock origin), seated."""
        self._supply_history.clear()
        self._restart(0.0)
        self.last_k = -1
        self.input_sample_k = -2

    def clear(self) -> None:
        """Seated from now on, nothing scheduled, gate off, counters and totals cleared; the
        report in progress is cut (issued first, with the counters as they were). The started
        injections stay remembered: a late copy of one still never injects twice."""
        self.cut_reports('report cut by a reset')
        self.scheduled.clear()
        self.scheduled_widths.clear()
        self.lateness_by_start.clear()
        self.gate = False
        self._restart(self.stepper.t_s)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._counters_at_summary = dict(self.counters)
        self.last_lateness_s = self.max_lateness_s = 0.0
        self.min_schedule_margin_s = None
        self.injected_mass_total_kg = 0.0

    def note_schedule_margin(self, margin_s: float) -> None:
        """A new scheduled injection arrived ``margin_s`` before its intended start."""
        if self.min_schedule_margin_s is None or margin_s < self.min_schedule_margin_s:
            self.min_schedule_margin_s = margin_s

    def fast_forward(self, t_s: float) -> None:
        """Continue from about ``t_s`` with a fresh stepper that has the same inputs (the
        on-intervals still running at ``t_s``, the gate), instead of integrating up to it.

        For long forward jumps of the clock: the model forgets its state within a few time
        constants (milliseconds), so after the restart and the exact integration up to the end
        of the jump it is back on the same trajectory. The restart instant is moved back by
        less than one PWM period so that the hold PWM keeps its phase. A pulse wholly inside
        the stretch not integrated has no report: counted (``skipped_pulses``)."""
        old = self.stepper
        self.cut_reports('report cut by a forward clock jump (fast-forwarded)')
        running = [(a, b) for a, b in old.schedule.intervals if b > t_s]
        self.counters['skipped_pulses'] += sum(1 for a, b in old.schedule.intervals
                                               if a >= old.t_s and b <= t_s)
        pwm = old.model.pwm
        t0_s = t_s
        for a, _ in running:
            if a < t_s and pwm is not None:
                t0_s = max(old.t_s, a + math.floor((t_s - a) / pwm.period_s) * pwm.period_s)
        stepper = self._stepper(self._adopt_latest(), t0_s)
        for a, b in running:
            start = max(a, t0_s)
            if b == math.inf:
                stepper.set_gate(start, True)
            elif b > start:
                stepper.command_pulse(start, b - start)
        self.stepper = stepper
        self.counters['fast_forwards'] += 1

    def set_fault(self, fault: str) -> bool:
        """Inject (or clear) ``fault`` now: the physics changes from the current instant (the
        report in progress is closed). Returns whether it changed."""
        if fault == self.fault:
            return False
        check_fault(fault, self.label)
        self.issue(self.stepper.finish())
        self.fault = fault
        self._restart(self.stepper.t_s)
        self.counters['fault_changes'] += 1
        return True

    def try_apply_params(self) -> None:
        """Swap in pending parameters when seated, undriven, nothing scheduled, no current."""
        if self.pending_params is None:
            return
        stepper = self.stepper
        if stepper.mode != Mode.SEATED or stepper.level != SwitchLevel.OFF:
            return
        if stepper.schedule.next_edge_after(stepper.t_s) != math.inf:
            return
        if abs(stepper.advance_to(stepper.t_s).current_a) > SETTLED_CURRENT_A:
            return
        self.issue(stepper.pop_reports())
        self._restart(stepper.t_s)

    # Status.
    def summary(self) -> InjectorSummary:
        """State and counters; the problem counters' rises since the previous summary."""
        c = self.counters
        before = self._counters_at_summary
        rises = {k: c[k] - before[k] for k in PROBLEM_COUNTERS if c[k] > before[k]}
        self._counters_at_summary = dict(c)
        margin_s, self.min_schedule_margin_s = self.min_schedule_margin_s, None
        stepper = self.stepper
        values = {'mode': Mode(stepper.mode).name.lower(), 'fault': self.fault,
                  'model_time_s': stepper.t_s, 'gate': self.gate,
                  'pending_parameters': self.pending_params is not None,
                  'pending_scheduled': len(self.scheduled),
                  'last_lateness_s': self.last_lateness_s, 'max_lateness_s': self.max_lateness_s,
                  'min_schedule_margin_s': margin_s,
                  'injected_mass_total_kg': self.injected_mass_total_kg,
                  'supply_voltage_v': stepper.supply_voltage_v,
                  'params_id': params_id(self.params),
                  **c}
        return InjectorSummary(self.name, self.label, values, rises)
