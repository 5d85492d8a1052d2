"""Stored MOVING trajectories: knot lookup, peaks, mass over a step, and the LRU cache."""

import random

import pytest

from injector_sim.model.automaton.stepper import InjectorModel
from injector_sim.model.elements.flow import FlowCurve
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.integrator import hermite_integral
from injector_sim.model.solver.trajectory import (
    Knot,
    Trajectory,
    TrajectoryCache,
    TrajectoryExit,
    knot_index,
    step_mass_kg,
)


def _knots(taus, currents=None, lifts=None):
    currents = currents or [0.0] * len(taus)
    lifts = lifts or [0.0] * len(taus)
    return [Knot(t, i, x, 0.0, 0.0, 0.0, 1e-6)
            for t, i, x in zip(taus, currents, lifts, strict=True)]


def test_knot_fields_are_named_in_si_units():
    assert Knot._fields == ('tau_s', 'current_a', 'lift_m', 'velocity_m_per_s',
                            'current_rate_a_per_s', 'acceleration_m_per_s2', 'next_step_s')


@pytest.mark.parametrize(('tau_s', 'index'), [
    (-1.0, 0), (0.0, 0), (0.5, 0), (1.0, 1), (2.999, 2), (3.0, 3), (10.0, 3)])
def test_knot_index_is_the_last_knot_at_or_before(tau_s, index):
    assert knot_index(_knots([0.0, 1.0, 2.0, 3.0]), tau_s) == index


def test_knot_index_agrees_with_a_linear_scan():
    rng = random.Random(3)
    for _ in range(200):
        taus = [0.0]
        for _ in range(rng.randint(0, 40)):
            taus.append(taus[-1] + rng.choice([1e-7, 2.5e-6, 1e-5]))
        knots = _knots(taus)
        for tau_s in [rng.uniform(-1e-6, taus[-1] + 1e-6) for _ in range(20)] + taus:
            expected = max([k for k, knot in enumerate(knots) if knot.tau_s <= tau_s],
                           default=0)
            assert knot_index(knots, tau_s) == expected


def test_a_new_trajectory_holds_its_entry_knot():
    traj = Trajectory(1, (0.5, 1e-5, 0.2), 1e-6, (300.0, -40.0))
    assert traj.knots == [Knot(0.0, 0.5, 1e-5, 0.2, 300.0, -40.0, 1e-6)]
    assert traj.mass_kg == [0.0]
    assert traj.exit is None


def test_peaks_until_takes_knots_up_to_the_instant_and_memoises_the_exit():
    traj = Trajectory(1, (0.1, 0.0, 0.0), 1e-6, (0.0, 0.0))
    traj.knots = _knots([0.0, 1.0, 2.0, 3.0], [0.1, 0.4, 0.3, 0.9], [0.0, 2e-4, 3e-4, 1e-4])
    assert traj.peaks_until(0.0) == (0.1, 0.0)
    assert traj.peaks_until(2.5) == (0.4, 3e-4)
    assert traj.peaks is None, 'only the exit is memoised'
    traj.exit = TrajectoryExit(2.5, 'seat', 0.3, 0.0, 0.0)
    assert traj.peaks_until(2.5) == (0.4, 3e-4)
    assert traj.peaks == (0.4, 3e-4)
    traj.knots[1] = traj.knots[1]._replace(current_a=5.0)
    assert traj.peaks_until(2.5) == (0.4, 3e-4), 'read from the memo'


def test_step_mass_is_the_lift_integral_below_the_cap():
    curve = FlowCurve(per_lift_kg_per_s_m=20.0, max_kg_per_s=1.0)
    x0, v0, x1, v1, h = 0.0, 0.3, 2e-4, 0.1, 1e-3
    for s in (0.25, 1.0):
        assert step_mass_kg(curve, x0, v0, x1, v1, h, s) == pytest.approx(
            20.0 * hermite_integral(x0, v0, x1, v1, h, s), rel=1e-15)
    assert step_mass_kg(curve, x0, v0, x1, v1, h, 0.0) == 0.0


def test_step_mass_at_the_cap_is_the_cap_times_the_time():
    curve = FlowCurve(per_lift_kg_per_s_m=20.0, max_kg_per_s=1e-3)
    assert step_mass_kg(curve, 4e-4, 0.0, 4e-4, 0.0, 1e-3, 0.5) == pytest.approx(5e-7, rel=1e-12)


def test_cache_is_least_recently_used_and_counts():
    cache = TrajectoryCache(2)
    a, b, c = (Trajectory(0, (float(k), 0.0, 0.0), 1e-6, (0.0, 0.0)) for k in range(3))
    for traj in (a, b):
        assert cache.get((0, traj.knots[0].current_a, 0.0, 0.0)) is None
        cache.put((0, traj.knots[0].current_a, 0.0, 0.0), traj)
    assert cache.get((0, 0.0, 0.0, 0.0)) is a  # a is now the most recent
    cache.put((0, 2.0, 0.0, 0.0), c)  # evicts b
    assert len(cache) == 2
    assert cache.get((0, 1.0, 0.0, 0.0)) is None
    assert cache.get((0, 2.0, 0.0, 0.0)) is c
    assert (cache.hits, cache.misses) == (2, 3)


def test_cache_of_size_zero_stores_nothing():
    cache = TrajectoryCache(0)
    cache.put((0, 0.0, 0.0, 0.0), Trajectory(0, (0.0, 0.0, 0.0), 1e-6, (0.0, 0.0)))
    assert len(cache) == 0


def test_model_mass_along_a_trajectory_is_continuous_at_the_knots():
    model = InjectorModel(InjectorParams())
    traj = model.trajectory(1, (model.breakaway_current_a, 0.0, 0.0))
    model.extend(traj, 1e-3)
    assert len(traj.knots) > 3
    for k in range(1, len(traj.knots) - 1):
        tau_s = traj.knots[k].tau_s
        assert model.mass_to_kg(traj, tau_s) == traj.mass_kg[k]
        assert model.mass_to_kg(traj, tau_s * (1 - 1e-12)) == pytest.approx(traj.mass_kg[k],
                                                                            rel=1e-9)
    assert model.trajectory(1, (model.breakaway_current_a, 0.0, 0.0)) is traj
    assert (model.cache_hits, model.cache_misses) == (1, 1)
