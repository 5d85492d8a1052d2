"""Identification of what the paper leaves open: L(0) and the seat pressure force.

The paper gives dL/dx (Eq. 9) but not L itself (Fig. 3 is not in the text), and read literally
its Eq. 5 seat force (A1 p1 + A2 p2 = 7.77 N) plus the spring preload exceeds the largest
electromagnetic force on the seat (1/2 (U/R)^2 dL/dx(0) = 7.92 N at 12 V, 3 ohm): the injector
would never open. Both are fitted to the paper's reported opening delay (2.17 ms) and opening
time (1.30 ms), with the seat force written as ``seat_area_m2 * (p1 - p2)``.

The opening delay has a closed form in L(0) for a given seat force (RL current rise to the
breakaway current), so the fit is a one-dimensional root search over the seat area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq

from injector_sim.model import physics
from injector_sim.model.params import InjectorParams
from injector_sim.model.stepper import InjectorStepper

PAPER_OPENING_DELAY_S = 2.17e-3
"""Sec. 5, t_ro."""
PAPER_OPENING_TIME_S = 1.30e-3
"""Sec. 5, t_o."""
PAPER_FULL_OPEN_S = 3.47e-3
"""Sec. 5 and Table 3, t_fo."""
PAPER_FULL_CLOSE_S = 2.15e-3
"""Sec. 5 and Table 3, t_fc (from the end of the 5 ms pulse)."""
MANUFACTURER_OPENING_S = 3.4e-3
"""Table 1 and Table 3."""
MANUFACTURER_CLOSING_S = 2.2e-3
"""Table 1 and Table 3."""
PAPER_PULSE_WIDTH_S = 5e-3
"""Table 2, t_inj."""


@dataclass(frozen=True)
class Identification:
    inductance_at_seat_h: float
    seat_area_m2: float
    seat_pressure_force_n: float
    opening_delay_s: float
    opening_time_s: float
    full_close_s: float


def inductance_for_delay(p: InjectorParams, delay_s: float) -> float:
    """L(0) that makes the seated RL current reach the breakaway current after ``delay_s``."""
    final_a = p.supply_voltage_v / p.coil_resistance_ohm
    breakaway_a = physics.breakaway_current_a(p)
    if breakaway_a >= final_a:
        raise ValueError(f'breakaway current {breakaway_a:.3f} A >= U/R = {final_a:.3f} A: '
                         'the injector cannot open')
    return p.coil_resistance_ohm * delay_s / math.log(final_a / (final_a - breakaway_a))


def pulse_times(p: InjectorParams, width_s: float = PAPER_PULSE_WIDTH_S):
    stepper = InjectorStepper(p)
    stepper.command_pulse(0.0, width_s)
    stepper.advance_to(width_s + 0.02)
    return stepper.finish()[0]


def identify(base: InjectorParams | None = None, delay_s: float = PAPER_OPENING_DELAY_S,
             opening_s: float = PAPER_OPENING_TIME_S) -> Identification:
    """Fit seat area and L(0) so that the 5 ms pulse opens after ``delay_s`` in ``opening_s``."""
    base = base or InjectorParams()
    dp = base.inlet_pressure_pa - base.manifold_pressure_pa

    def with_area(area_m2: float) -> InjectorParams:
        p = base.replace(seat_area_m2=area_m2)
        return p.replace(inductance_at_seat_h=inductance_for_delay(p, delay_s))

    def residual(area_m2: float) -> float:
        return pulse_times(with_area(area_m2)).opening_time_s - opening_s

    area = brentq(residual, 0.0, 3.0 / dp, xtol=1e-13)
    p = with_area(area)
    report = pulse_times(p)
    return Identification(p.inductance_at_seat_h, area, p.seat_pressure_force_n,
                          report.opening_delay_s, report.opening_time_s, report.full_close_s)
