"""Drive edges from the voltage channel: placed without bias wherever in its sample interval
the drive switches, for pulses at different supply voltages in one trace."""

from __future__ import annotations

import numpy as np
import pytest

from injector_sim.analysis.detection import pulse_edges
from injector_sim.analysis.examples import BenchPulse, synthesize_trace
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import example_path

RATE_HZ = 200e3
PHASES = 4
"""Start instants spread evenly over one sample interval."""


def _presets() -> dict[str, InjectorParams]:
    return {'paper': InjectorParams(),
            'extended': load_params_file(example_path('valtek_type30_extended.yaml'))}


@pytest.mark.parametrize('preset', ['paper', 'extended'])
def test_edges_are_unbiased_over_the_switching_phase(preset):
    """A 14 V and a 10 V pulse (12-bit voltage ADC over 0-20 V, 20 mV noise), the drive
    switching at PHASES instants across a sample interval: each edge within half a sample
    plus noise, and its error averages out over the phases. Half the trace's level (7 V) put
    the 10 V pulse's start 0.2 sample late and its end 0.2 early on average."""
    dt = 1.0 / RATE_HZ
    params = _presets()[preset]
    errors: dict[tuple[int, str], list[float]] = {}
    for j in range(PHASES):
        phase_s = (j + 0.5) / PHASES * dt
        pulses = [BenchPulse(1e-3 + phase_s, 2e-3, {'supply_voltage_v': 14.0}),
                  BenchPulse(9e-3 + phase_s, 2e-3, {'supply_voltage_v': 10.0})]
        trace = synthesize_trace(params, pulses, sample_rate_hz=RATE_HZ, t_end_s=13e-3,
                                 seed=j)
        found = pulse_edges(trace['t_s'], trace['voltage_v'])
        assert len(found) == 2
        for k, ((start, end), pulse) in enumerate(zip(found, pulses, strict=True)):
            errors.setdefault((k, 'start'), []).append(start - pulse.start_s)
            errors.setdefault((k, 'end'), []).append(end - pulse.start_s - pulse.width_s)
    for key, values in errors.items():
        assert max(abs(v) for v in values) <= 0.55 * dt, (key, values)
        assert abs(float(np.mean(values))) <= 0.05 * dt, (key, values)
