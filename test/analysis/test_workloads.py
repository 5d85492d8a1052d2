"""The bench's stepper workloads: they drive the model as documented (structure and model
outcomes only; their speed is measured by ``bench``, never asserted)."""

from __future__ import annotations

import math

import pytest

from injector_sim.analysis import workloads


def test_closed_loop_changes_widths_follows_the_battery_and_reopens_unseated():
    result = workloads.ecu_closed_loop(workloads.model_params('paper'), 0.3, cache=True)
    script = result.script
    widths = [w for _, w in script.pulses]
    assert len(widths) == result.pulses > 40
    assert len(set(widths)) > 0.9 * len(widths), 'the width changes from cycle to cycle'
    assert all(0.0 < w <= workloads.ECU_MAX_WIDTH_S for w in widths)
    assert [v for _, v in script.voltage_steps] == [
        round(workloads.battery_voltage_v(t), 3) for t, _ in script.voltage_steps]
    assert min(v for _, v in script.voltage_steps) < 9.0, 'the cranking dip is in the run'
    assert result.reopened_unseated > 0, 'some gaps are shorter than the closing'


def test_closed_loop_is_the_same_with_and_without_the_trajectory_cache():
    params = workloads.model_params('paper')
    cached = workloads.ecu_closed_loop(params, 0.2, cache=True)
    fresh = workloads.ecu_closed_loop(params, 0.2, cache=False)
    assert cached.script.pulses == fresh.script.pulses
    assert fresh.cache_hits == 0


def test_battery_profile_has_rest_dip_cranking_and_charging_levels():
    assert workloads.battery_voltage_v(0.05) == 12.6
    assert workloads.battery_voltage_v(0.12) == pytest.approx(8.5, abs=0.5)
    assert 13.9 < workloads.battery_voltage_v(1.5) < 14.5


@pytest.mark.parametrize('model', workloads.MODELS)
def test_every_workload_row_runs_on_each_model(model):
    rows = workloads.run_workloads(0.06, 0.04, models=(model,))
    runs = {(row['workload'], row['run']) for row in rows}
    assert ('ecu_closed_loop', 'scipy LSODA') in runs
    assert ('characterize_sweep', 'events only, no cache') in runs
    assert (('paper_train', 'events only') in runs) == (model == 'paper'), \
        'the cache rows only where the model has a trajectory cache'
    for row in rows:
        assert math.isfinite(row['real_time_factor']) and row['real_time_factor'] > 0.0
        assert row['pulses'] > 0
    assert len(workloads.format_rows(rows)) == len(rows) + 1
