"""The paper's equations: values, consistency between L and dL/dx, force balance thresholds."""

import math

import pytest

from injector_sim.model.elements import physics
from injector_sim.model.params import InjectorParams

P = InjectorParams()


def test_eq9_gradient_values():
    assert physics.inductance_gradient_h_per_m(0.0, P) == pytest.approx(0.990)
    x = 0.4e-3
    assert physics.inductance_gradient_h_per_m(x, P) == pytest.approx(
        -21e6 * x * x + 10355.6 * x + 0.990)


@pytest.mark.parametrize('x_m', [0.0, 0.1e-3, 0.25e-3, 0.4e-3])
def test_inductance_is_the_integral_of_eq9(x_m):
    h = 1e-8
    numeric = (physics.inductance_h(x_m + h, P) - physics.inductance_h(x_m - h, P)) / (2 * h)
    assert numeric == pytest.approx(physics.inductance_gradient_h_per_m(x_m, P), rel=1e-6)
    assert physics.inductance_h(0.0, P) == P.inductance_at_seat_h


def test_eq6_force_at_four_amps_on_the_seat():
    # 1/2 (4 A)^2 0.990 H/m = 7.92 N.
    assert physics.electromagnetic_force_n(4.0, 0.0, P) == pytest.approx(7.92)


def test_eq4_spring_force():
    assert physics.spring_force_n(0.0, P) == pytest.approx(832.83 * 0.75e-3)
    assert physics.spring_force_n(0.4e-3, P) == pytest.approx(832.83 * 1.15e-3)


def test_eq7_current_derivative_includes_back_emf():
    plain = physics.current_derivative_a_per_s(12.0, 2.0, 0.2e-3, 0.0, P)
    assert plain == pytest.approx((12.0 - 6.0) / physics.inductance_h(0.2e-3, P))
    moving = physics.current_derivative_a_per_s(12.0, 2.0, 0.2e-3, 0.3, P)
    back_emf = physics.inductance_gradient_h_per_m(0.2e-3, P) * 0.3 * 2.0
    assert moving == pytest.approx((6.0 - back_emf) / physics.inductance_h(0.2e-3, P))


def test_eq3_friction_opposes_motion_and_never_reverses_it():
    fk = P.kinetic_friction_n
    assert physics.coulomb_friction_n(0.1, 0.0, P) == fk
    assert physics.coulomb_friction_n(-0.1, 0.0, P) == -fk
    assert physics.coulomb_friction_n(0.0, 0.5 * fk, P) == 0.5 * fk
    assert physics.coulomb_friction_n(0.0, -5.0, P) == -fk
    assert physics.viscous_friction_n(-0.2, P) == pytest.approx(-0.009 * 0.2)
    assert physics.aerodynamic_drag_n(-2.0, P) == pytest.approx(-0.5 * 32.56e-6 * 1.2 * 4.0)


def test_static_friction_is_mu_s_m_g():
    assert P.static_friction_n == pytest.approx(0.61 * 5e-3 * 9.81)


def test_breakaway_current_balances_the_seat_forces():
    current = physics.breakaway_current_a(P)
    load = P.seat_pressure_force_n + physics.spring_force_n(0.0, P) + P.static_friction_n
    assert physics.electromagnetic_force_n(current, 0.0, P) == pytest.approx(load)


def test_release_current_balances_the_stop_forces():
    current = physics.release_current_a(P)
    pull = physics.spring_force_n(P.stroke_m, P) - P.static_friction_n
    assert physics.electromagnetic_force_n(current, P.stroke_m, P) == pytest.approx(pull)


def test_the_literal_eq5_seat_force_cannot_be_overcome():
    """Regression for the paper's own numbers: A1 p1 + A2 p2 with Table 2 never opens."""
    literal_n = 32.56e-6 * 2e5 + 12.56e-6 * 1e5
    assert literal_n == pytest.approx(7.768)
    max_force_n = physics.electromagnetic_force_n(12.0 / 3.0, 0.0, P)
    assert max_force_n < literal_n + physics.spring_force_n(0.0, P)


def test_acceleration_is_zero_while_friction_holds_mid_stroke():
    # Choose the current where F_e balances the spring exactly: friction then holds at v = 0.
    x = 0.2e-3
    current = math.sqrt(2 * physics.spring_force_n(x, P)
                        / physics.inductance_gradient_h_per_m(x, P))
    assert physics.moving_acceleration_m_per_s2(current, x, 0.0, P) == 0.0
