"""The extended stepper's dense output, its weights computed once per step, is the
integrator's ``hermite`` of each component bit for bit, and a sample's shorter state its prefix."""

import random

from injector_sim.model.automaton.extended_stepper import _hermite_state, _Segment
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.params import load_params_file
from injector_sim.model.solver.integrator import hermite
from injector_sim.resources import example_path


def test_hermite_state_is_hermite_of_every_component_bit_for_bit():
    rng = random.Random(7)
    for _ in range(2000):
        size = rng.randint(1, 14)
        seg = _Segment(Mode.MOVING, 1, False, rng.uniform(0.0, 1.0),
                       [rng.uniform(-1e3, 1e3) for _ in range(size)],
                       [rng.uniform(-1e6, 1e6) for _ in range(size)], 1e-6)
        seg.times.append(seg.times[0] + 10.0 ** rng.uniform(-9, -3))
        seg.states.append([rng.uniform(-1e3, 1e3) for _ in range(size)])
        seg.slopes.append([rng.uniform(-1e6, 1e6) for _ in range(size)])
        s = rng.random()
        h = seg.times[1] - seg.times[0]
        expected = [hermite(a, fa, b, fb, h, s) for a, fa, b, fb in
                    zip(seg.states[0], seg.slopes[0], seg.states[1], seg.slopes[1], strict=True)]
        assert [v.hex() for v in _hermite_state(seg, 0, s)] == [v.hex() for v in expected]
        head = rng.randint(1, size)
        assert _hermite_state(seg, 0, s, head) == expected[:head]


def test_a_sample_reads_the_state_a_full_state_read_gives():
    params = load_params_file(example_path('valtek_type30_extended.yaml'))
    stepper = stepper_for(params)
    stepper.command_pulse(1e-3, 5e-3)
    n = stepper.model.size
    for k in range(1, 400):
        t_s = 2e-5 * k
        sample = stepper.advance_to(t_s)
        full = stepper.state_at(t_s)
        assert stepper.state_at(t_s, n + 2) == full[:n + 2]
        assert sample.lift_m == min(max(full[n], 0.0), params.stroke_m)
        assert sample.velocity_m_per_s == full[n + 1]
