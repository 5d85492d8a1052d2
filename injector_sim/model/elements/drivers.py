"""Drive circuits: what voltage the coil sees for a given switch level, and the pulse schedule.

The ECU commands injections (pulse widths) or drives a gate level; :class:`DriveSchedule` turns
those into switch levels over time, and :class:`DriveCircuit` turns a level into coil voltage.

Kinds (``InjectorParams.driver``):

- ``collapse``: the paper's rectangle (Sec. 4, Fig. 6 phase D): supply voltage while on; at
  switch-off the coil current collapses at once (an ideal open circuit), so F_e vanishes in a
  step.
- ``freewheel``: an ideal voltage source; after the pulse the coil is shorted (U = 0) and the
  current decays with L/R.
- ``flyback``: a low-side switch with a clamp: after switch-off the coil sees -U_clamp until its
  current reaches zero, then the diode blocks.
- ``peak_hold``: full voltage for ``peak_duration_s``, then PWM at ``pwm_frequency_hz`` and
  ``pwm_hold_duty`` with freewheeling in the off phases; the flyback clamp at the pulse end.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from enum import IntEnum

from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable

EDGE_RESOLUTION_S = 1e-12
"""PWM edges are computed by arithmetic on the pulse start; instants this close to an edge count
as past it, so that the level at an edge's own (rounded) time is the level after the edge."""


class SwitchLevel(IntEnum):
    """Driver output: OFF (no pulse), ON (supply applied), FREEWHEEL (PWM off inside a pulse)."""

    OFF = 0
    ON = 1
    FREEWHEEL = 2


_OFF, _ON = int(SwitchLevel.OFF), int(SwitchLevel.ON)


@jitable
def coil_voltage_v(level: int, current_a: float, supply_voltage_v: float,
                   clamp_voltage_v: float, clamps_off: bool) -> float:
    """:meth:`DriveCircuit.coil_voltage_v` on plain numbers (also compiled into the kernels)."""
    if level == _ON:
        return supply_voltage_v
    if level == _OFF and clamps_off and current_a > 0.0:
        return -clamp_voltage_v
    return 0.0


@jitable
def blocks_at_zero(level: int, clamps_off: bool) -> bool:
    """:meth:`DriveCircuit.blocks_at_zero` on plain values (also compiled into the kernels)."""
    return level == _OFF and clamps_off


@dataclass(frozen=True)
class DriveCircuit:
    """Coil voltage and current jumps of one drive circuit kind."""

    kind: str
    supply_voltage_v: float
    clamp_voltage_v: float

    @classmethod
    def from_params(cls, p: InjectorParams) -> DriveCircuit:
        return cls(p.driver, p.supply_voltage_v, p.flyback_clamp_voltage_v)

    def coil_voltage_v(self, level: int, current_a: float) -> float:
        """Voltage across the coil terminals at ``level`` with ``current_a`` flowing."""
        return coil_voltage_v(level, current_a, self.supply_voltage_v, self.clamp_voltage_v,
                              self.clamps_off)

    @property
    def clamps_off(self) -> bool:
        """After the pulse the clamp drives the current to zero, where the diode blocks."""
        return self.kind in ('flyback', 'peak_hold')

    def current_after_edge_a(self, level: int, current_a: float) -> float:
        """The coil current just after the switch goes to ``level``: collapse cuts it to zero."""
        if level == SwitchLevel.OFF and self.kind == 'collapse':
            return 0.0
        return current_a

    def blocks_at_zero(self, level: int) -> bool:
        """Whether current reaching zero at ``level`` stays at zero (diode blocking)."""
        return blocks_at_zero(level, self.clamps_off)

    def check_supply_voltage_v(self, volts: float) -> None:
        """Any supply the parameters allow: nothing to check (:class:`DrainClampCircuit`'s
        clamp has to exceed it)."""


@dataclass(frozen=True)
class PwmHold:
    """Peak-and-hold timing; ``None`` in :class:`DriveSchedule` for single-rectangle drivers."""

    peak_duration_s: float
    period_s: float
    on_time_s: float

    @classmethod
    def from_params(cls, p: InjectorParams) -> PwmHold | None:
        if p.driver != 'peak_hold':
            return None
        period_s = 1.0 / p.pwm_frequency_hz
        return cls(p.peak_duration_s, period_s, p.pwm_hold_duty * period_s)


class DriveSchedule:
    """Commanded pulses and gate levels as merged on-intervals; levels and edges derived.

    A pulse commanded while another is active merges with it: the switch stays on until both
    are complete (their union), so no commanded on-time is lost.
    """

    def __init__(self, pwm: PwmHold | None = None) -> None:
        self._starts: list[float] = []
        self._ends: list[float] = []
        self._pwm = pwm

    @property
    def intervals(self) -> list[tuple[float, float]]:
        return list(zip(self._starts, self._ends, strict=True))

    def add_interval(self, start_s: float, end_s: float) -> bool:
        """Add an on-interval; return True when it merged with an existing one."""
        i = bisect.bisect_left(self._ends, start_s)
        j = bisect.bisect_right(self._starts, end_s)
        merged = j > i
        if merged:
            start_s = min(start_s, self._starts[i])
            end_s = max(end_s, self._ends[j - 1])
        self._starts[i:j] = [start_s]
        self._ends[i:j] = [end_s]
        return merged

    def gate(self, t_s: float, on: bool) -> None:
        """Gate input: on starts an open-ended interval at t; off ends the one containing t."""
        i = self._index_at(t_s)
        if on:
            if i is None:
                self.add_interval(t_s, math.inf)
            return
        if i is not None:
            if self._starts[i] >= t_s:
                del self._starts[i], self._ends[i]
            else:
                self._ends[i] = t_s

    def forget_before(self, t_s: float) -> None:
        """Drop intervals that ended before ``t_s`` (bounded memory on long runs)."""
        k = bisect.bisect_left(self._ends, t_s)
        if k:
            del self._starts[:k], self._ends[:k]

    def _index_at(self, t_s: float) -> int | None:
        i = bisect.bisect_right(self._starts, t_s) - 1
        if i >= 0 and t_s < self._ends[i]:
            return i
        return None

    def pulse_at(self, t_s: float) -> tuple[float, float] | None:
        """The on-interval containing ``t_s`` (start inclusive, end exclusive), if any."""
        i = self._index_at(t_s)
        return None if i is None else (self._starts[i], self._ends[i])

    def level_at(self, t_s: float) -> SwitchLevel:
        i = self._index_at(t_s)
        if i is None:
            return SwitchLevel.OFF
        pwm = self._pwm
        if pwm is None:
            return SwitchLevel.ON
        into_s = t_s - self._starts[i] - pwm.peak_duration_s + EDGE_RESOLUTION_S
        if into_s < 0.0:
            return SwitchLevel.ON
        phase_s = into_s - math.floor(into_s / pwm.period_s) * pwm.period_s
        return SwitchLevel.ON if phase_s < pwm.on_time_s else SwitchLevel.FREEWHEEL

    def next_edge_after(self, t_s: float) -> float:
        """The first instant > ``t_s`` at which the level may change (inf when none)."""
        i = self._index_at(t_s)
        if i is None:
            k = bisect.bisect_right(self._starts, t_s)
            return self._starts[k] if k < len(self._starts) else math.inf
        end_s = self._ends[i]
        pwm = self._pwm
        if pwm is None:
            return end_s
        hold_start_s = self._starts[i] + pwm.peak_duration_s
        after_s = t_s + EDGE_RESOLUTION_S
        if after_s < hold_start_s:
            return min(hold_start_s, end_s)
        cycles = math.floor((after_s - hold_start_s) / pwm.period_s)
        for candidate_s in (hold_start_s + cycles * pwm.period_s + pwm.on_time_s,
                            hold_start_s + (cycles + 1) * pwm.period_s,
                            hold_start_s + (cycles + 1) * pwm.period_s + pwm.on_time_s):
            if candidate_s > after_s:
                return min(candidate_s, end_s)
        return end_s


@dataclass(frozen=True)
class DrainClampCircuit:
    """The paper's transistor key with its real switch-off (extension, docs/physics_extensions.md
    Sec. 5): a low-side switch whose drain is clamped at ``clamp_voltage_v`` to ground.

    While on, the coil sees the supply; after switch-off the current keeps flowing from the
    supply through the coil into the clamp, so the coil sees U_supply - U_clamp (negative)
    until its current reaches zero, where the switch blocks. The decay is therefore faster for
    a higher clamp and slower for a higher supply voltage; the ``collapse`` driver is the limit
    U_clamp -> infinity. Same interface as :class:`DriveCircuit`.
    """

    supply_voltage_v: float
    clamp_voltage_v: float
    kind: str = 'drain_clamp'

    def __post_init__(self) -> None:
        self.check_supply_voltage_v(self.supply_voltage_v)

    def check_supply_voltage_v(self, volts: float) -> None:
        """ValueError unless the clamp exceeds a supply of ``volts``."""
        if not self.clamp_voltage_v > volts:
            raise ValueError(f'drain clamp {self.clamp_voltage_v!r} V must exceed the supply '
                             f'{volts!r} V, or the switch could not block')

    @classmethod
    def from_params(cls, p: InjectorParams) -> DrainClampCircuit:
        return cls(p.supply_voltage_v, p.drain_clamp_voltage_v)

    def coil_voltage_v(self, level: int, current_a: float) -> float:
        if level == SwitchLevel.ON:
            return self.supply_voltage_v
        if level == SwitchLevel.OFF and current_a > 0.0:
            return self.supply_voltage_v - self.clamp_voltage_v
        return 0.0

    @property
    def clamps_off(self) -> bool:
        return True

    def current_after_edge_a(self, level: int, current_a: float) -> float:
        """The current is continuous at every edge (no collapse)."""
        return current_a

    def blocks_at_zero(self, level: int) -> bool:
        return level == SwitchLevel.OFF

    def supply_power_w(self, level: int, current_a: float) -> float:
        """Power drawn from the supply: U I while on and while clamping (the clamp current
        flows through the supply too), zero in freewheel or when blocked."""
        if level == SwitchLevel.ON or (level == SwitchLevel.OFF and current_a > 0.0):
            return self.supply_voltage_v * current_a
        return 0.0

    def clamp_power_w(self, level: int, current_a: float) -> float:
        """Power dissipated in the clamp: U_clamp I while clamping."""
        if level == SwitchLevel.OFF and current_a > 0.0:
            return self.clamp_voltage_v * current_a
        return 0.0


def drive_circuit_for(p: InjectorParams, switch_off_enabled: bool | None = None
                      ) -> DriveCircuit | DrainClampCircuit:
    """The drive circuit of a parameter set: the paper's kinds, except that the ``collapse``
    driver turns off through its drain clamp when the switch-off extension is enabled."""
    if switch_off_enabled is None:
        switch_off_enabled = p.model == 'extended' and p.switch_off_model != 'paper'
    if switch_off_enabled and p.driver == 'collapse':
        return DrainClampCircuit.from_params(p)
    return DriveCircuit.from_params(p)
