"""The drive-edge instants fitted with the parameters in the joint MAP: a capture whose drive
switched late in its sample intervals (every edge found early from the voltage) gets its
pulse starts back from the current's rise."""

from __future__ import annotations

import numpy as np
import pytest

from injector_sim.analysis.joint_study import (
    MEASURED,
    ROUND_TRIPS,
    SECOND_PRESSURE,
    capture,
)
from injector_sim.analysis.trace_csv import read_trace_csv
from injector_sim.analysis.trace_fit import EDGE_BOUND_SAMPLES, TraceProblem
from injector_sim.model.params import InjectorParams

SHIPPED = InjectorParams()


def test_shifted_edges_move_the_segments_within_their_bound(tmp_path):
    truth = SHIPPED.replace(**ROUND_TRIPS['coil_seat_spring_mass_moved'])
    problem = TraceProblem([read_trace_csv(capture(truth, tmp_path / 'trace.csv', 1))], SHIPPED)
    (detected,) = problem.detected
    dt = detected.trace.sample_interval_s
    problem.shift_edges([1e-6, 10 * dt])
    (seg,) = problem.segments
    assert seg.start_s == pytest.approx(detected.start_s + 1e-6, abs=1e-12)
    assert seg.start_s + seg.width_s == pytest.approx(
        detected.start_s + detected.width_s + EDGE_BOUND_SAMPLES * dt, abs=1e-12)
    assert list(problem.edge_prior_sigma_s()) == [dt, dt]


@pytest.mark.slow
def test_the_joint_map_finds_the_pulse_starts_the_voltage_misses(second_pressure_round_trip):
    """The study's capture at 2 and 3 bar: its drive switches 0.74 and 0.82 of a sample into
    its intervals, so the starts are found 1.2 and 1.6 us early; fitted, each within 0.5 us of
    the truth."""
    _, outcome = second_pressure_round_trip
    (trace,) = outcome.problem.parts[:1]
    assert isinstance(trace, TraceProblem)
    for pulse, detected, fitted in zip((MEASURED, SECOND_PRESSURE), trace.detected,
                                       trace.segments, strict=True):
        found_error = detected.t0_s + detected.start_s - pulse.start_s
        fitted_error = fitted.t0_s + fitted.start_s - pulse.start_s
        assert found_error < -1e-6
        assert abs(fitted_error) < 0.5e-6, (found_error, fitted_error)
    assert np.all(np.abs(trace.edge_shifts_s) <= EDGE_BOUND_SAMPLES * 5e-6 + 1e-12)
