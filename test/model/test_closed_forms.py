"""The stepper against analytic solutions: RL current while seated, spring-only return."""

import math

import pytest

from injector_sim.model.automaton.stepper import InjectorStepper, Mode
from injector_sim.model.params import InjectorParams


def test_rl_current_while_seated_matches_the_closed_form():
    # High rail pressure at low voltage: the plunger never lifts, the coil is a plain RL circuit.
    p = InjectorParams(supply_voltage_v=9.0, inlet_pressure_pa=5.5e5)
    stepper = InjectorStepper(p)
    stepper.command_pulse(0.0, 0.02)
    tau = p.inductance_at_seat_h / p.coil_resistance_ohm
    for t in (1e-4, 1e-3, 5e-3, 19e-3):
        s = stepper.advance_to(t)
        assert s.current_a == pytest.approx(9.0 / 3.0 * (1 - math.exp(-t / tau)), rel=1e-12)
        assert s.lift_m == 0.0 and s.velocity_m_per_s == 0.0 and s.mode == Mode.SEATED


def test_spring_only_return_matches_the_harmonic_solution():
    """No friction, no drag, current cut at the stop: x(t) = -x0 + (x0 + stroke) cos(w t)."""
    p = InjectorParams(static_friction_coefficient=0.0, kinetic_friction_coefficient=0.0,
                       viscous_friction_n_s_per_m=0.0, drag_coefficient=0.0)
    stepper = InjectorStepper(p, record_transitions=True)
    stepper.command_pulse(0.0, 0.005)
    stepper.advance_to(0.0049)
    assert stepper.mode == Mode.OPEN
    omega = math.sqrt(p.spring_stiffness_n_per_m / p.plunger_mass_kg)
    x0, amplitude = p.spring_preload_m, p.spring_preload_m + p.stroke_m
    for dt in (1e-4, 5e-4, 1e-3, 1.5e-3, 2e-3):
        s = stepper.advance_to(0.005 + dt)
        assert s.lift_m == pytest.approx(-x0 + amplitude * math.cos(omega * dt), abs=1e-10)
        assert s.velocity_m_per_s == pytest.approx(-amplitude * omega * math.sin(omega * dt),
                                                   rel=1e-7)
    stepper.advance_to(0.02)
    landing = [tr for tr in stepper.transitions if tr.to_mode == Mode.SEATED][-1]
    expected = math.acos(x0 / amplitude) / omega
    assert landing.t_s - 0.005 == pytest.approx(expected, abs=1e-9)


def test_breakaway_instant_is_the_closed_form_rl_crossing():
    p = InjectorParams()
    stepper = InjectorStepper(p, record_transitions=True)
    stepper.command_pulse(0.0, 0.005)
    stepper.advance_to(0.01)
    breakaway = stepper.transitions[0]
    assert breakaway.reason == 'breakaway'
    from injector_sim.model.elements import physics

    final = p.supply_voltage_v / p.coil_resistance_ohm
    tau = p.inductance_at_seat_h / p.coil_resistance_ohm
    expected = tau * math.log(final / (final - physics.breakaway_current_a(p)))
    assert breakaway.t_s == pytest.approx(expected, abs=1e-15)
