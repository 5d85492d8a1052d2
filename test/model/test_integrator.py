"""Dormand-Prince step and Hermite dense output on their own, against closed forms."""

import math

import pytest

from injector_sim.model.solver.integrator import hermite, hermite_integral, hermite_root, try_step

TAU_S = 2e-3
OMEGA_RAD_PER_S = 2 * math.pi * 300.0
ATOL = (1e-8, 1e-11, 1e-8)


class DecayAndOscillator:
    """dI/dt = -I/tau, dv/dt = -omega^2 x: I = I0 e^(-t/tau), x = X cos(omega t); counts calls."""

    def __init__(self) -> None:
        self.calls = 0
        self.levels: set[int] = set()

    def __call__(self, level, current_a, lift_m, velocity_m_per_s):
        self.calls += 1
        self.levels.add(level)
        return -current_a / TAU_S, -OMEGA_RAD_PER_S ** 2 * lift_m


def _start(f, current_a=2.0, lift_m=1e-4, velocity_m_per_s=0.0):
    di0, a0 = f(7, current_a, lift_m, velocity_m_per_s)
    f.calls = 0
    return current_a, lift_m, velocity_m_per_s, di0, a0


def _exact(t_s, current_a=2.0, lift_m=1e-4):
    w = OMEGA_RAD_PER_S
    return (current_a * math.exp(-t_s / TAU_S), lift_m * math.cos(w * t_s),
            -lift_m * w * math.sin(w * t_s))


def test_one_step_costs_six_rhs_evaluations_and_matches_the_analytic_solution():
    f = DecayAndOscillator()
    h = 2e-5
    step = try_step(f, 7, *_start(f), h, 1e-8, ATOL, 1e-4)
    assert step is not None
    assert f.calls == 6, 'k2..k7: the caller gives k1'
    assert f.levels == {7}, 'the level is passed through unchanged'
    i1, x1, v1, di1, a1, h_next = step
    current, lift, velocity = _exact(h)
    assert i1 == pytest.approx(current, rel=1e-11)
    assert x1 == pytest.approx(lift, rel=1e-11)
    assert v1 == pytest.approx(velocity, rel=1e-9)
    assert (di1, a1) == f(7, i1, x1, v1), 'the end derivative is the RHS at the end point'
    assert h < h_next <= 5 * h


def test_integrating_over_many_steps_stays_within_the_tolerance():
    f = DecayAndOscillator()
    state = _start(f)
    t_s, h, steps, rejected = 0.0, 1e-6, 0, 0
    while t_s < 5e-3:
        step = try_step(f, 0, *state, h, 1e-8, ATOL, 1e-4)
        if step is None:
            rejected += 1
            h *= 0.25
            continue
        t_s += h
        steps += 1
        *state, h = step
    assert f.calls == 6 * (steps + rejected)
    current, lift, velocity = _exact(t_s)
    assert state[0] == pytest.approx(current, rel=1e-6)
    assert state[1] == pytest.approx(lift, abs=1e-6 * 1e-4)
    assert state[2] == pytest.approx(velocity, abs=1e-6 * 1e-4 * OMEGA_RAD_PER_S)


def test_local_error_is_fifth_order():
    f = DecayAndOscillator()
    errors = []
    for h in (2e-4, 1e-4):
        step = try_step(f, 0, *_start(f), h, 1.0, (1.0, 1.0, 1.0), 1.0)
        errors.append(abs(step[1] - _exact(h)[1]))
    assert errors[0] / errors[1] > 2 ** 5


def test_rejects_a_step_too_long_and_a_non_finite_one():
    f = DecayAndOscillator()
    assert try_step(f, 0, *_start(f), 1e-3, 1e-8, ATOL, 1e-4) is None
    assert try_step(lambda *_: (math.nan, 0.0), 0, 1.0, 0.0, 0.0, 0.0, 0.0, 1e-6, 1e-8, ATOL,
                    1e-4) is None


def test_next_step_is_capped_by_the_maximum():
    f = DecayAndOscillator()
    step = try_step(f, 0, *_start(f), 1e-7, 1e-8, ATOL, 2e-7)
    assert step[-1] == 2e-7


CUBIC = (1.5, -0.25, -2.0, 0.5)
"""y(t) = 1.5 t^3 - 0.25 t^2 - 2 t + 0.5: the Hermite interpolant of a cubic is the cubic."""


def _cubic(t):
    a, b, c, d = CUBIC
    return a * t ** 3 + b * t ** 2 + c * t + d


def _cubic_rate(t):
    a, b, c, _ = CUBIC
    return 3 * a * t ** 2 + 2 * b * t + c


def _cubic_integral(t):
    a, b, c, d = CUBIC
    return a * t ** 4 / 4 + b * t ** 3 / 3 + c * t ** 2 / 2 + d * t


T0, H = 0.2, 1.3


def _ends():
    return _cubic(T0), _cubic_rate(T0), _cubic(T0 + H), _cubic_rate(T0 + H), H


@pytest.mark.parametrize('s', [0.0, 0.1, 0.5, 0.77, 1.0])
def test_hermite_reproduces_a_cubic(s):
    assert hermite(*_ends(), s) == pytest.approx(_cubic(T0 + s * H), abs=1e-12)


@pytest.mark.parametrize('s', [0.0, 0.3, 1.0])
def test_hermite_integral_is_exact_for_a_cubic(s):
    expected = _cubic_integral(T0 + s * H) - _cubic_integral(T0)
    assert hermite_integral(*_ends(), s) == pytest.approx(expected, abs=1e-12)


def test_hermite_root_finds_the_crossing_of_a_known_cubic():
    # y(t) = (t - 0.9)(t^2 + 1) = t^3 - 0.9 t^2 + t - 0.9 has its only real root at 0.9.
    def y(t):
        return t ** 3 - 0.9 * t ** 2 + t - 0.9

    def rate(t):
        return 3 * t ** 2 - 1.8 * t + 1

    h = 1.5
    s = hermite_root(y(0.0), rate(0.0), y(h), rate(h), h, 0.0)
    assert s * h == pytest.approx(0.9, abs=1e-12)


def test_hermite_root_of_a_target_level_on_a_short_step():
    h = 1e-5
    y0, f0, y1, f1 = 0.0, 30.0, 4e-4, 50.0
    s = hermite_root(y0, f0, y1, f1, h, 2e-4)
    assert 0.0 < s < 1.0
    assert hermite(y0, f0, y1, f1, h, s) == pytest.approx(2e-4, rel=1e-9)


def test_hermite_root_at_the_end_of_the_step_is_one():
    assert hermite_root(1.0, -1.0, 0.0, -1.0, 1e-4, 0.0) == 1.0
