"""What both steppers of the model share: the modes, the sample and transition records, the
supply voltage schedule and its model variants, and :class:`SteppedAutomaton`, the inputs
(pulses, gate, supply voltage) and the ``advance_to`` loop over segment exits and input
instants. :mod:`~injector_sim.model.automaton.stepper` (the paper's automaton) and
:mod:`~injector_sim.model.automaton.extended_stepper` (the extended model's) each supply the
segments.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

from injector_sim.model.elements.drivers import SwitchLevel
from injector_sim.model.extensions import Extensions
from injector_sim.model.params import InjectorParams

if TYPE_CHECKING:
    import numpy as np

    from injector_sim.model.automaton.reports import PulseReport


class Mode(IntEnum):
    SEATED = 0
    MOVING = 1
    OPEN = 2


MODES = tuple(Mode)
"""The modes by code (a plain tuple index: cheaper than ``Mode(code)``)."""

LEGAL_TRANSITIONS = frozenset({
    (Mode.SEATED, Mode.MOVING), (Mode.MOVING, Mode.SEATED), (Mode.MOVING, Mode.OPEN),
    (Mode.OPEN, Mode.MOVING), (Mode.MOVING, Mode.MOVING)})
"""MOVING -> MOVING is a velocity reversal or the diode blocking: a restart of integration."""


class Sample(NamedTuple):
    """Model state at one instant; forces in N, positive opening unless named otherwise.

    A named tuple: built on every published sample, so it must be cheap to make."""

    t_s: float
    mode: Mode
    voltage_v: float
    current_a: float
    lift_m: float
    velocity_m_per_s: float
    electromagnetic_force_n: float
    spring_force_n: float
    pressure_force_n: float
    friction_force_n: float
    viscous_force_n: float
    drag_force_n: float
    mass_flow_kg_per_s: float

    @property
    def net_force_n(self) -> float:
        """F_e minus every resisting force (Eq. 8 numerator; excludes the stops' reaction)."""
        return (self.electromagnetic_force_n - self.spring_force_n - self.pressure_force_n
                - self.friction_force_n - self.viscous_force_n - self.drag_force_n)


def sample_columns(fields: Sequence[str]) -> list[int]:
    """The positions of the :class:`Sample` fields named ``fields``."""
    unknown = [name for name in fields if name not in Sample._fields]
    if unknown:
        raise ValueError(f'not fields of a Sample: {", ".join(unknown)}')
    return [Sample._fields.index(name) for name in fields]


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    from_mode: Mode
    to_mode: Mode
    reason: str


EXIT_SEAT, EXIT_STOP, EXIT_REVERSE, EXIT_CURRENT_ZERO = 'seat', 'stop', 'reverse', 'current_zero'


def serves_extended(params: object) -> bool:
    """Whether ``params`` needs the extended automaton (model: extended with any extension
    on); with every ``*_model`` at ``paper`` the paper's stepper serves it bit for bit."""
    return isinstance(params, InjectorParams) and params.model == 'extended' and bool(
        Extensions.from_params(params).enabled)


def paper_only(params: InjectorParams) -> InjectorParams:
    """``params``, or ValueError when they select an extension: the paper's model and
    stepper run the paper's preset only, never an extended configuration silently."""
    if serves_extended(params):
        raise ValueError(
            'these parameters select the extended model (model: extended with '
            f'{", ".join(sorted(Extensions.from_params(params).enabled))} on): the paper\'s '
            'InjectorModel/InjectorStepper do not run it; use '
            'injector_sim.model.automaton.factory.model_for / stepper_for')
    return params


SUPPLY_MODELS = 8
"""Models at other supply voltages kept per base model (least recently used dropped)."""


def supply_variant(base, volts: float, build):
    """``base`` at supply ``volts``: ``base`` itself at its parameters' own voltage, else the
    variant from ``base``'s LRU of :data:`SUPPLY_MODELS`, made by ``build(volts)`` (from the
    base) when missing. Both models' ``at_supply_voltage``."""
    if volts == base.params.supply_voltage_v:
        return base
    variants = base._at_supply
    model = variants.get(volts)
    if model is not None:
        variants.move_to_end(volts)
        return model
    model = build(volts)
    model.base = base
    variants[volts] = model
    if len(variants) > SUPPLY_MODELS:
        variants.popitem(last=False)
    return model


def check_supply_voltage(stepper_t_s: float, t_s: float, volts: float) -> None:
    """ValueError unless ``t_s`` is finite and not before the stepper's time and ``volts`` is
    finite and > 0 (both steppers' ``set_supply_voltage``)."""
    if not math.isfinite(t_s) or t_s < stepper_t_s:
        raise ValueError(f'supply voltage time {t_s!r} s is before the model time '
                         f'{stepper_t_s!r} s')
    if not (math.isfinite(volts) and volts > 0.0):
        raise ValueError(f'supply voltage {volts!r} V: expected a finite value > 0')


class SupplySchedule:
    """Supply voltage changes not yet reached, as ascending (t_s, volts): piecewise constant,
    a later change at the same instant replaces the earlier one."""

    __slots__ = ('changes',)

    def __init__(self) -> None:
        self.changes: list[tuple[float, float]] = []

    def add(self, t_s: float, volts: float) -> None:
        changes = self.changes
        k = len(changes)
        while k and changes[k - 1][0] > t_s:
            k -= 1
        if k and changes[k - 1][0] == t_s:
            changes[k - 1] = (t_s, volts)
        else:
            changes.insert(k, (t_s, volts))

    @property
    def next_s(self) -> float:
        """The instant of the next change (inf when none)."""
        return self.changes[0][0] if self.changes else math.inf

    def at(self, t_s: float, volts_now: float) -> float:
        """The supply at ``t_s`` given ``volts_now`` before the first pending change."""
        for t_change, volts in self.changes:
            if t_change > t_s:
                break
            volts_now = volts
        return volts_now

    def pop_until(self, t_s: float) -> float | None:
        """Remove the changes at or before ``t_s``; the last one's voltage (None if none)."""
        volts = None
        changes = self.changes
        while changes and changes[0][0] <= t_s:
            volts = changes.pop(0)[1]
        return volts


class SteppedAutomaton:
    """What every stepper of the model offers on top of its own ``advance_to(t_s)``,
    ``injected_mass_kg(t_s)`` and ``set_supply_voltage``: the paper's :class:`InjectorStepper`
    and the extended model's stepper alike. Each keeps ``t_s``, ``model``, ``schedule`` (a
    :class:`DriveSchedule`), ``_level``, ``_supply`` (a :class:`SupplySchedule`),
    ``_next_edge_s`` (its next input instant) and ``_reports`` (a :class:`ReportTracker`)."""

    @property
    def params(self) -> InjectorParams:
        """The parameters in effect: the model's, so after a supply voltage change they carry
        the new supply (the model is the one owner; nothing copies them)."""
        return self.model.params

    # Inputs: the drive schedule and the supply, the same for both automata.
    def command_pulse(self, start_s: float, width_s: float) -> bool:
        """Schedule one injection; returns True if it merged with an active or scheduled one."""
        if not (math.isfinite(start_s) and math.isfinite(width_s)) or width_s <= 0.0:
            raise ValueError(f'pulse start {start_s!r} s, width {width_s!r} s: expected finite '
                             'values and a width > 0')
        if start_s < self.t_s:
            raise ValueError(f'pulse start {start_s!r} s is before the model time {self.t_s!r} s')
        merged = self.schedule.add_interval(start_s, start_s + width_s)
        if merged:
            self._reports.merged_command()
        self._schedule_changed()
        return merged

    def set_gate(self, t_s: float, on: bool) -> None:
        """Gate input (the ECU pin level) from ``t_s`` on: the name the serving and ROS layers
        use for it."""
        if not math.isfinite(t_s) or t_s < self.t_s:
            raise ValueError(f'gate time {t_s!r} s is before the model time {self.t_s!r} s')
        self.schedule.gate(t_s, on)
        self._schedule_changed()

    def set_switch(self, t_s: float, on: bool) -> None:
        """Deprecated name of :meth:`set_gate`."""
        warnings.warn('set_switch is deprecated: use set_gate', DeprecationWarning,
                      stacklevel=2)
        self.set_gate(t_s, on)

    def _schedule_changed(self) -> None:
        self._next_edge_s = min(self.schedule.next_edge_after(self.t_s), self._supply.next_s) \
            if self.schedule.level_at(self.t_s) == self._level else self.t_s

    def set_supply_voltage(self, t_s: float, volts: float) -> None:
        """Supply voltage input: the coil sees ``volts`` from ``t_s`` (>= the model time) on,
        until a later change; a later call for the same instant replaces it.

        Taken like a drive edge: the state at ``t_s`` is exact and the segment is re-entered
        with the new supply (on the model at that voltage, :meth:`at_supply_voltage`).
        ValueError for a past instant or a non-finite, non-positive or out-of-range value."""
        check_supply_voltage(self.t_s, t_s, volts)
        self.model.at_supply_voltage(float(volts))  # validates the range; built once
        self._supply.add(t_s, float(volts))
        self._next_edge_s = min(self._next_edge_s, t_s)

    @property
    def level(self) -> SwitchLevel:
        return self._level

    def _take_inputs(self, t_edge: float, mass_kg: float, mode: Mode
                     ) -> tuple[SwitchLevel, SwitchLevel]:
        """At input instant ``t_edge`` (the state there tracked, ``mass_kg`` the run's total,
        ``mode`` the segment's): the new drive level, the model at the supply from then on,
        the next input instant, and a report started or ended at a drive edge. Returns the
        (old, new) level; the automaton then re-enters its segment."""
        old_level = self._level
        new_level = self.schedule.level_at(t_edge)
        self._level = new_level
        supply = self._supply
        if supply.changes and supply.changes[0][0] <= t_edge:
            self.model = self.model.at_supply_voltage(supply.pop_until(t_edge))
            self._reports.model = self.model
        self._next_edge_s = min(self.schedule.next_edge_after(t_edge), supply.next_s)
        if old_level == SwitchLevel.OFF and new_level != SwitchLevel.OFF:
            self._reports.start(t_edge, mass_kg, lifted=mode != Mode.SEATED)
        elif new_level == SwitchLevel.OFF and old_level != SwitchLevel.OFF:
            self._reports.end(t_edge, mass_kg, seated=mode == Mode.SEATED)
            self.schedule.forget_before(t_edge)
        return old_level, new_level

    @property
    def supply_voltage_v(self) -> float:
        """The supply voltage at the model time (the latest change at or before it)."""
        return self._supply.at(self.t_s, self.model.params.supply_voltage_v)

    # Evaluation.
    def advance_to(self, t_s: float) -> Sample:
        """Advance the model to ``t_s`` (>= the current time) and return the state there: segment
        exits and input instants (``_segment_exit_s``, ``_next_edge_s``) taken in time order."""
        if t_s < self.t_s:
            raise ValueError(f'cannot go back in time: {t_s!r} s < {self.t_s!r} s')
        while True:
            t_exit = self._segment_exit_s(t_s)
            t_edge = self._next_edge_s
            if t_exit <= t_s and t_exit <= t_edge:
                self._take_exit()
            elif t_edge <= t_s:
                self._take_edge(t_edge)
            else:
                break
        self.t_s = t_s
        return self._sample_at(t_s)

    def sample(self, times_s: Iterable[float]) -> list[Sample]:
        """States at ascending instants ``times_s`` (each >= the current time)."""
        return [self.advance_to(t) for t in times_s]

    def sample_array(self, times_s: Iterable[float], fields: Sequence[str] = Sample._fields
                     ) -> np.ndarray:
        """:meth:`sample` as one array: a row per instant, a column per name of ``fields``
        (:class:`Sample`'s, all by default; the mode as its number). The compiled stepper
        fills it in one kernel call."""
        import numpy as np

        samples = self.sample(times_s)
        out = np.empty((len(samples), len(fields)))
        for j, k in enumerate(sample_columns(fields)):
            out[:, j] = [s[k] for s in samples]
        return out

    def pop_reports(self) -> list[PulseReport]:
        """Pulse reports completed since the last call."""
        return self._reports.pop_completed()

    def finish(self) -> list[PulseReport]:
        """Close the report in progress as it stands (end of a run) and return all pending."""
        if self._reports.report is not None:
            self._reports.finalize(self.injected_mass_kg(self.t_s))
        return self.pop_reports()
