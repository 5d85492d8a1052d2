"""The paper preset's real-time stepper over the one compiled automaton loop against the Python
InjectorStepper (the reference implementation): the same samples, reports and states at each
input, bit for bit, when driven as an ECU drives it (test_compiled_stepper.py's drive: commands
as their instant comes, the battery every millisecond, re-openings before seating, merged
commands, a gate held on), with every driver, events only and sampled at 1 kHz, with and
without the trajectory memo; and the factory's choice between them."""

import importlib.util
from pathlib import Path

import pytest

from injector_sim.model.automaton.compiled_stepper import CompiledStepper
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.params import InjectorParams


def _sibling(name: str):
    """A test module next to this one (the tests are not a package)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_COMPILED_STEPPER = _sibling('test_compiled_stepper')
drive, MERGED, HELD = _COMPILED_STEPPER.drive, _COMPILED_STEPPER.MERGED, \
    _COMPILED_STEPPER.HELD

DRIVERS = ('collapse', 'freewheel', 'flyback', 'peak_hold')


def assert_same(params, cache_size=64, **how):
    python = drive(InjectorStepper(InjectorModel(params, cache_size=cache_size)), **how)
    compiled = drive(CompiledStepper(InjectorModel(params, cache_size=cache_size)), **how)
    assert compiled[0] == python[0]
    assert compiled[1] == python[1]
    assert compiled[2] == python[2]
    return python


@pytest.mark.parametrize('driver', DRIVERS)
@pytest.mark.parametrize('sample_rate_hz', [0.0, 1000.0])
def test_closed_loop_drive_with_every_driver(driver, sample_rate_hz):
    samples, reports, _ = assert_same(InjectorParams(driver=driver), seed=len(driver),
                                      t_end_s=0.08, sample_rate_hz=sample_rate_hz)
    assert len(reports) >= 10 and len(samples) > 80
    assert {s.mode.name for s in samples} >= {'SEATED', 'MOVING'}


def test_the_memo_changes_nothing_but_the_work():
    params = InjectorParams()
    how = {'seed': 11, 't_end_s': 0.12, 'sample_rate_hz': 1000.0, 'volts': (12.0, 12.0)}
    with_memo = CompiledStepper(InjectorModel(params))
    without = CompiledStepper(InjectorModel(params, cache_size=0))
    assert drive(with_memo, **how) == drive(without, **how)
    assert without.cache_hits == 0 < with_memo.cache_hits
    assert with_memo.rhs_evaluations < without.rhs_evaluations
    assert_same(params, cache_size=0, **how)


def test_merged_commands_reopenings_and_a_supply_too_low_to_lift():
    _, reports, _ = assert_same(InjectorParams(), seed=3, t_end_s=0.15, sample_rate_hz=0.0)
    assert any(MERGED in r.warnings for r in reports)
    assert any('pulse started with the plunger off the seat' in r.warnings for r in reports)
    _, reports, _ = assert_same(InjectorParams(), seed=5, t_end_s=0.05, sample_rate_hz=0.0,
                                volts=(1.0, 2.0))
    assert any(HELD in r.warnings for r in reports)


def test_from_a_later_start_and_stuck_open():
    params = InjectorParams()
    for start_open in (False, True):
        python = InjectorStepper(InjectorModel(params), t0_s=0.25, start_open=start_open)
        compiled = CompiledStepper(InjectorModel(params), t0_s=0.25, start_open=start_open)
        for stepper in (python, compiled):
            stepper.set_supply_voltage(0.25, 9.0)
            stepper.command_pulse(0.251, 3e-3)
        times = [0.25 + 1e-4 * k for k in range(1, 120)]
        assert compiled.mode == python.mode
        assert compiled.sample(times) == python.sample(times)
        assert compiled.finish() == python.finish()


def test_the_factory_compiles_the_paper_preset_unless_transitions_are_recorded(
        requires_numba):
    assert isinstance(stepper_for(InjectorParams()), CompiledStepper)
    assert type(stepper_for(InjectorParams(), record_transitions=True)) is InjectorStepper


def test_sample_array_is_the_python_steppers_samples():
    """``sample_array`` (one kernel call for many instants) gives the Python stepper's
    samples, inputs taken as their instants come."""
    params = InjectorParams(driver='freewheel')
    compiled = CompiledStepper(InjectorModel(params))
    python = InjectorStepper(InjectorModel(params))
    for stepper in (compiled, python):
        stepper.command_pulse(1e-3, 4e-3)
        stepper.command_pulse(8e-3, 1.5e-3)
        stepper.set_supply_voltage(3e-3, 11.0)
    times = [1e-4 * k for k in range(1, 300)]
    assert compiled.sample_array(times).tolist() == python.sample_array(times).tolist()
    assert compiled.finish() == python.finish()
