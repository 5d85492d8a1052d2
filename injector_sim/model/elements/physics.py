"""The paper's equations as pure functions of state and parameters (SI units throughout).

Szpica & Kusznier (2020), Eq. 1-9. Lift ``x_m`` is measured from the seat (0) towards the stop
(``stroke_m``); positive forces act in the opening direction unless a name says otherwise.
Every solver and every test uses these functions, so the model is defined in one place.
"""

from __future__ import annotations

import math

from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable


@jitable
def inductance_gradient_h_per_m(x_m: float, p: InjectorParams) -> float:
    """dL/dx of Eq. 9: -21e6 x^2 + 10355.6 x + 0.990 [H/m], x in metres."""
    return (p.inductance_gradient_curvature_h_per_m3 * x_m
            + p.inductance_gradient_slope_h_per_m2) * x_m + p.inductance_gradient_h_per_m


@jitable
def inductance_h(x_m: float, p: InjectorParams) -> float:
    """L(x) = L(0) + integral of Eq. 9 from 0 to x; L(0) is identified (docs/model.md)."""
    return p.inductance_at_seat_h + x_m * (
        p.inductance_gradient_h_per_m
        + x_m * (p.inductance_gradient_slope_h_per_m2 / 2
                 + x_m * p.inductance_gradient_curvature_h_per_m3 / 3))


@jitable
def electromagnetic_force_n(current_a: float, x_m: float, p: InjectorParams) -> float:
    """Eq. 6: F_e = 1/2 I^2 dL/dx (opening)."""
    return 0.5 * current_a * current_a * inductance_gradient_h_per_m(x_m, p)


@jitable
def current_derivative_a_per_s(voltage_v: float, current_a: float, x_m: float,
                               velocity_m_per_s: float, p: InjectorParams) -> float:
    """Eq. 7: dI/dt = (U - R I - dL/dx v I) / L(x)."""
    return (voltage_v - p.coil_resistance_ohm * current_a
            - inductance_gradient_h_per_m(x_m, p) * velocity_m_per_s * current_a
            ) / inductance_h(x_m, p)


@jitable
def spring_force_n(x_m: float, p: InjectorParams) -> float:
    """Eq. 4: F_s = k (x0 + x), acting towards the seat (closing)."""
    return p.spring_stiffness_n_per_m * (p.spring_preload_m + x_m)


def seat_pressure_force_n(p: InjectorParams) -> float:
    """Eq. 5 while seated, as identified: seat area times (p1 - p2), closing. Zero once lifted."""
    return p.seat_pressure_force_n


@jitable
def viscous_friction_n(velocity_m_per_s: float, p: InjectorParams) -> float:
    """Eq. 3: F_v = mu_v v, opposing the motion (returned with the sign of v)."""
    return p.viscous_friction_n_s_per_m * velocity_m_per_s


@jitable
def aerodynamic_drag_n(velocity_m_per_s: float, p: InjectorParams) -> float:
    """Eq. 3: F_df = 1/2 A c_d rho v^2, opposing the motion (returned with the sign of v)."""
    return (0.5 * p.frontal_area_m2 * p.drag_coefficient * p.air_density_kg_per_m3
            * velocity_m_per_s * abs(velocity_m_per_s))


@jitable
def coulomb_friction_n(velocity_m_per_s: float, driving_force_n: float,
                       p: InjectorParams) -> float:
    """Kinetic friction of Eq. 3 (mu_k F_N), returned with the sign of the motion it opposes.

    At zero velocity away from the stops it opposes the driving force, and never by more than
    that force, so a plunger at rest mid-stroke is not pushed backwards by friction.
    """
    if velocity_m_per_s > 0.0:
        return p.kinetic_friction_n
    if velocity_m_per_s < 0.0:
        return -p.kinetic_friction_n
    return max(-p.kinetic_friction_n, min(p.kinetic_friction_n, driving_force_n))


@jitable
def moving_driving_force_n(current_a: float, x_m: float, p: InjectorParams) -> float:
    """Net force on a lifted plunger before motion resistance: F_e - F_s (F_p = 0 off the seat)."""
    return electromagnetic_force_n(current_a, x_m, p) - spring_force_n(x_m, p)


@jitable
def moving_acceleration_m_per_s2(current_a: float, x_m: float, velocity_m_per_s: float,
                                 p: InjectorParams) -> float:
    """Eq. 8 off the seat: (F_e - F_s - F_fk - F_v - F_df) / m."""
    driving_n = moving_driving_force_n(current_a, x_m, p)
    resisting_n = (coulomb_friction_n(velocity_m_per_s, driving_n, p)
                   + viscous_friction_n(velocity_m_per_s, p)
                   + aerodynamic_drag_n(velocity_m_per_s, p))
    return (driving_n - resisting_n) / p.plunger_mass_kg


def breakaway_current_a(p: InjectorParams) -> float:
    """Current at which F_e on the seat exceeds F_p + F_s(0) + F_fs: the opening condition."""
    load_n = seat_pressure_force_n(p) + spring_force_n(0.0, p) + p.static_friction_n
    gradient = inductance_gradient_h_per_m(0.0, p)
    return math.sqrt(2.0 * load_n / gradient) if gradient > 0.0 else math.inf


def release_current_a(p: InjectorParams) -> float:
    """Current below which the spring pulls the plunger off the stop against static friction.

    Zero when the spring at the stop is weaker than static friction: the plunger then stays up.
    """
    pull_n = spring_force_n(p.stroke_m, p) - p.static_friction_n
    gradient = inductance_gradient_h_per_m(p.stroke_m, p)
    if pull_n <= 0.0:
        return 0.0
    return math.sqrt(2.0 * pull_n / gradient) if gradient > 0.0 else math.inf


def magnetic_energy_j(current_a: float, x_m: float, p: InjectorParams) -> float:
    """1/2 L(x) I^2, for energy-balance checks."""
    return 0.5 * inductance_h(x_m, p) * current_a * current_a
