"""A small sequential gas-injection ECU, ROS-free (the ecu_demo node wraps it).

- Fuel demand: engine speed and load give the air mass per cylinder and cycle, and the
  stoichiometric air-fuel ratio of the gas gives the target gas mass.
- Pulse width from the injector characteristic, width = dead time + mass / flow, learned from
  the injectors' own per-pulse reports (recursive least squares with forgetting), so a change
  of supply voltage (dead time) or rail pressure (flow) is compensated.
- Sequential timing: a four-stroke cycle is 720 degrees = 120 / rpm seconds; cylinders fire in
  the firing order at equal spacing, one command per cylinder per cycle.
- Diagnostics: faults recognised from the reports (current, opening, lift).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

STOICHIOMETRIC_AFR = {'lpg': 15.5, 'propane': 15.7, 'butane': 15.4, 'methane': 17.2}
"""Mass air-fuel ratios (common engineering values)."""


@dataclass(frozen=True)
class EngineConfig:
    cylinders: int = 4
    firing_order: tuple[int, ...] = (1, 3, 4, 2)
    cylinder_volume_m3: float = 0.4e-3
    volumetric_efficiency: float = 0.85
    air_density_kg_per_m3: float = 1.2
    gas: str = 'lpg'

    def __post_init__(self) -> None:
        if sorted(self.firing_order) != list(range(1, self.cylinders + 1)):
            raise ValueError(f'firing_order {list(self.firing_order)} is not a permutation of '
                             f'cylinders 1..{self.cylinders}')
        if self.gas not in STOICHIOMETRIC_AFR:
            raise ValueError(f'gas {self.gas!r}: expected one of {", ".join(STOICHIOMETRIC_AFR)}')


STANDARD_FIRING_ORDERS = {1: (1,), 2: (1, 2), 3: (1, 3, 2), 4: (1, 3, 4, 2), 5: (1, 2, 4, 5, 3),
                          6: (1, 5, 3, 6, 2, 4), 8: (1, 8, 4, 3, 6, 5, 7, 2)}
"""Common firing orders of inline (and the usual V8) four-stroke engines."""


def firing_order_for(cylinders: int, configured: tuple[int, ...]) -> tuple[int, ...]:
    """``configured`` if it is a permutation of 1..cylinders, else the standard order for that
    many cylinders (1..cylinders where there is none): the ECU adapts its order when it runs as
    many cylinders as it found injectors."""
    if sorted(configured) == list(range(1, cylinders + 1)):
        return tuple(configured)
    return STANDARD_FIRING_ORDERS.get(cylinders, tuple(range(1, cylinders + 1)))


def cycle_period_s(rpm: float) -> float:
    """One four-stroke cycle (two revolutions)."""
    if not (math.isfinite(rpm) and rpm > 0.0):
        raise ValueError(f'engine speed {rpm!r} rpm: expected > 0')
    return 120.0 / rpm


def target_gas_mass_kg(config: EngineConfig, load: float) -> float:
    """Gas mass per cylinder and cycle for ``load`` (0-1, fraction of full-load air charge)."""
    if not (math.isfinite(load) and 0.0 <= load <= 1.0):
        raise ValueError(f'load {load!r}: expected 0..1')
    air_kg = (load * config.volumetric_efficiency * config.air_density_kg_per_m3
              * config.cylinder_volume_m3)
    return air_kg / STOICHIOMETRIC_AFR[config.gas]


@dataclass
class InjectorCharacteristic:
    """width = dead_time + mass / flow, tracked by a Kalman filter on (width, mass) pairs.

    The regression mass = flow * width - flow * dead_time is linear in theta = (flow,
    -flow * dead_time); theta follows a random walk (process noise), so the filter keeps
    tracking a changing dead time without the wind-up of a forgetting factor, and at a single
    operating point (no excitation of the slope) it moves the intercept, which is what a change
    of supply voltage changes. Units inside: ms and mg, so both components are of order one.
    Only pulses of the linear region (opened fully, stayed open, closed) are used.
    """

    dead_time_s: float = 1.0e-3
    flow_kg_per_s: float = 1.5e-3
    measurement_noise_mg: float = 0.02
    updates: int = 0
    _theta: list[float] = field(default_factory=list)
    _p: list[list[float]] = field(default_factory=list)

    PROCESS_NOISE = (1e-4, 1e-2)
    """Random-walk variances per update of flow [mg/ms]^2 and intercept [mg]^2."""

    def __post_init__(self) -> None:
        flow = self.flow_kg_per_s * 1e3  # mg/ms
        self._theta = [flow, -flow * self.dead_time_s * 1e3]
        self._p = [[1.0, 0.0], [0.0, 4.0]]

    def width_for(self, mass_kg: float, max_width_s: float) -> float:
        if mass_kg <= 0.0:
            return 0.0
        return min(self.dead_time_s + mass_kg / self.flow_kg_per_s, max_width_s)

    def update(self, width_s: float, mass_kg: float) -> None:
        """One observation: a commanded width and the mass the injector reported."""
        x = (width_s * 1e3, 1.0)
        theta = self._theta
        p = [[self._p[0][0] + self.PROCESS_NOISE[0], self._p[0][1]],
             [self._p[1][0], self._p[1][1] + self.PROCESS_NOISE[1]]]
        px = (p[0][0] * x[0] + p[0][1] * x[1], p[1][0] * x[0] + p[1][1] * x[1])
        innovation_var = x[0] * px[0] + x[1] * px[1] + self.measurement_noise_mg ** 2
        gain = (px[0] / innovation_var, px[1] / innovation_var)
        error = mass_kg * 1e6 - (theta[0] * x[0] + theta[1] * x[1])
        theta[0] += gain[0] * error
        theta[1] += gain[1] * error
        self._p = [[p[i][j] - gain[i] * px[j] for j in range(2)] for i in range(2)]
        if theta[0] > 1e-6:
            self.flow_kg_per_s = theta[0] * 1e-3
            self.dead_time_s = -theta[1] / theta[0] * 1e-3
        self.updates += 1


FAULT_MESSAGES = {
    'open_coil': 'open coil circuit: no current',
    'shorted_coil': 'shorted coil: overcurrent, no opening',
    'stuck_closed': 'injector stuck closed: current but no opening',
    'stuck_open': 'injector stuck open: never closes',
    'reduced_stroke': 'reduced stroke: lift below nominal',
}


@dataclass
class FaultDetector:
    """Classify pulse reports; a fault is declared after ``confirm`` consecutive reports."""

    nominal_current_a: float = 4.0
    nominal_stroke_m: float = 0.4e-3
    confirm: int = 3
    suspect: str | None = None
    count: int = 0
    fault: str | None = None

    def classify(self, report: dict) -> str | None:
        peak = report.get('peak_current_a') or 0.0
        lift = report.get('max_lift_m') or 0.0
        warnings = report.get('warnings') or ''
        width = report.get('width_s') or 0.0
        if peak < 0.05 * self.nominal_current_a:
            return 'open_coil'
        if peak > 2.0 * self.nominal_current_a and lift == 0.0:
            return 'shorted_coil'
        if 'off the seat' in warnings and report.get('full_close_s') is None \
                and lift >= 0.99 * self.nominal_stroke_m:
            return 'stuck_open'
        if lift == 0.0 and width >= 4e-3:
            return 'stuck_closed'
        if report.get('full_open_s') is not None and 0.0 < lift < 0.9 * self.nominal_stroke_m:
            return 'reduced_stroke'
        return None

    def observe(self, report: dict) -> str | None:
        """Feed one report; returns a newly confirmed fault (or None)."""
        kind = self.classify(report)
        if kind is None:
            self.suspect, self.count = None, 0
            if self.fault is not None:
                self.fault = None
            return None
        if kind == self.suspect:
            self.count += 1
        else:
            self.suspect, self.count = kind, 1
        if self.count >= self.confirm and self.fault != kind:
            self.fault = kind
            return kind
        return None


def is_linear_region(report: dict) -> bool:
    """A pulse whose mass is on the characteristic's straight line: it opened fully, stayed
    open at least 0.5 ms, and closed from the stop."""
    full_open = report.get('full_open_s')
    width = report.get('width_s')
    return (full_open is not None and width is not None and width >= full_open + 0.5e-3
            and report.get('full_close_s') is not None
            and (report.get('injected_mass_kg') or 0.0) > 0.0)
