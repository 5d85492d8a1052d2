"""Seat pressure force: the paper's step (disabled), the continuous face-pressure force."""

import dataclasses

import pytest

from injector_sim.model.elements.seat_force import SeatForce, paper_seat_pressure_force_n
from injector_sim.model.params import InjectorParams

P = InjectorParams()
OFF = SeatForce.from_params(P)
ON = SeatForce.from_params(P, True)
LIFTS = [P.stroke_m * k / 400 for k in range(401)]


def test_disabled_is_the_paper_step_bit_for_bit():
    assert not OFF.enabled
    assert OFF.seated_force_n == P.seat_pressure_force_n
    for x in (-1e-9, 0.0, 5e-13, 1e-6, P.stroke_m):
        assert OFF.force_n(x) == paper_seat_pressure_force_n(x, P.seat_pressure_force_n)
    assert OFF.force_n(0.0) == P.seat_pressure_force_n and OFF.force_n(1e-15) == 0.0


def test_seated_value_is_the_paper_one_exactly():
    assert ON.force_n(0.0) == P.seat_pressure_force_n
    assert ON.force_n(-1e-6) == P.seat_pressure_force_n


def test_continuous_at_lift_off_and_falling_over_the_stroke():
    forces = [ON.force_n(x) for x in LIFTS]
    assert ON.force_n(1e-9) == pytest.approx(P.seat_pressure_force_n, rel=1e-9)
    assert all(b <= a for a, b in zip(forces, forces[1:], strict=False))
    assert 0.0 < forces[-1] < 0.5 * forces[0]  # still closing at the stop: p_m < p1
    # No step anywhere: bounded slope, zero at lift-off (p_m - p2 grows as x^2, so the first
    # two 1 um steps are in the ratio 1 : 3).
    steps = [abs(b - a) for a, b in zip(forces, forces[1:], strict=False)]
    assert max(steps) < 0.01 * forces[0]
    assert steps[1] == pytest.approx(3 * steps[0], rel=0.01)


def test_recovery_scale_is_where_the_curtain_matches_the_nozzle():
    assert ON.recovery_lift_m == pytest.approx(0.43e-3, rel=0.02)


def test_no_pressure_difference_no_force():
    p = dataclasses.replace(P, inlet_pressure_pa=1e5)
    s = SeatForce.from_params(p, True)
    assert s.force_n(0.0) == 0.0 and s.force_n(0.2e-3) == 0.0


def test_force_grows_with_the_rail_pressure():
    low = SeatForce.from_params(dataclasses.replace(P, inlet_pressure_pa=1.5e5), True)
    high = SeatForce.from_params(dataclasses.replace(P, inlet_pressure_pa=5.5e5), True)
    for x in (0.0, 0.1e-3, 0.4e-3):
        assert high.force_n(x) > low.force_n(x)


def test_moving_force_is_zero_in_the_paper_and_continuous_in_the_extension():
    """The stepper's MOVING mode has no F_p (the step is at lift-off, x = 0 included)."""
    assert OFF.moving_force_n(0.0) == 0.0 and OFF.moving_force_n(0.1e-3) == 0.0
    for x in (0.0, 1e-9, 0.2e-3):
        assert ON.moving_force_n(x) == ON.force_n(x)


def test_tabulated_force_matches_the_exact_one():
    table = SeatForce.from_params(P, True, tabulated=True)
    assert table.curve is not None and SeatForce.from_params(P, tabulated=True).curve is None
    for x in LIFTS:
        assert table.force_n(x) == pytest.approx(ON.force_n(x), abs=1e-8 * ON.seated_force_n)
