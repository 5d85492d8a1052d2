"""The compiled stepper on its kernels' Python functions (``PYTHON_CALLS``, what the node serves
with while numba loads): the same samples, reports and states as on the compiled kernels, bit
for bit, driven as an ECU drives it, whether it stays on Python or is switched to the compiled
kernels at any instant (mid-pulse too), over drivers and element variants, from a later start
and stuck open."""

import importlib.util
from pathlib import Path

import pytest

from injector_sim.model.automaton.compiled_stepper import (
    COMPILED_CALLS,
    PYTHON_CALLS,
    CompiledStepper,
)
from injector_sim.model.automaton.extended_stepper import ExtendedModel
from injector_sim.model.automaton.factory import stepper_for


def _sibling(name: str):
    """A test module next to this one (the tests are not a package)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_STEPPER_TESTS = _sibling('test_compiled_stepper')
drive, COMBINATIONS, PRESET = (_STEPPER_TESTS.drive, _STEPPER_TESTS.COMBINATIONS,
                               _STEPPER_TESTS.PRESET)
T_END_S = 0.06


class SwitchedAt:
    """A stepper on :data:`PYTHON_CALLS` put on :data:`COMPILED_CALLS` at its first call at or
    after ``at_s`` (never: ``inf``); every other attribute is the stepper's."""

    def __init__(self, stepper: CompiledStepper, at_s: float) -> None:
        self.stepper, self.at_s = stepper, at_s

    def __getattr__(self, name):
        return getattr(self.stepper, name)

    def _switch(self, t_s: float) -> None:
        if t_s >= self.at_s:
            self.stepper.calls = COMPILED_CALLS

    def advance_to(self, t_s: float):
        self._switch(t_s)
        return self.stepper.advance_to(t_s)

    def command_pulse(self, start_s: float, width_s: float) -> None:
        self._switch(start_s)
        self.stepper.command_pulse(start_s, width_s)


def python_first(params, at_s: float = float('inf'), **how) -> SwitchedAt:
    return SwitchedAt(CompiledStepper(ExtendedModel(params), calls=PYTHON_CALLS,
                                              **how), at_s)


@pytest.mark.parametrize('name', ['preset', 'flyback', 'peak_hold', 'paper switch-off',
                                  'paper seat force'])
def test_python_calls_serve_the_compiled_results(requires_numba, name):
    params = PRESET.replace(**COMBINATIONS[name])
    how = dict(seed=7, t_end_s=T_END_S, sample_rate_hz=1000.0)
    compiled = drive(CompiledStepper(ExtendedModel(params)), **how)
    assert compiled[1], 'no pulse reported'
    on_python = python_first(params)
    assert drive(on_python, **how) == compiled
    assert on_python.stepper.calls is PYTHON_CALLS
    for at_s in (0.0102, 0.0305, 0.05):  # mid-pulse, between pulses, late
        switched = python_first(params, at_s)
        assert drive(switched, **how) == compiled, at_s
        assert switched.stepper.calls is COMPILED_CALLS


def later_start(stepper, switched: bool) -> tuple:
    """From 0.25 s (a restarted injector), a supply change and a pulse, sampled at 10 kHz."""
    stepper.set_supply_voltage(0.25, 9.0)
    stepper.command_pulse(0.251, 3e-3)
    mode = stepper.mode
    samples = stepper.sample([0.25 + 1e-4 * k for k in range(1, 60)])
    if switched:
        stepper.calls = COMPILED_CALLS
    samples += stepper.sample([0.256 + 1e-4 * k for k in range(1, 60)])
    return mode, samples, stepper.injected_mass_kg(0.2625), stepper.finish()


def test_from_a_later_start_and_stuck_open(requires_numba):
    for start_open in (False, True):
        start = dict(t0_s=0.25, start_open=start_open)
        compiled = later_start(CompiledStepper(ExtendedModel(PRESET), **start), False)
        assert compiled[3]
        for switched in (False, True):
            on_python = CompiledStepper(ExtendedModel(PRESET), calls=PYTHON_CALLS,
                                                **start)
            assert later_start(on_python, switched) == compiled, (start_open, switched)


def sampled_arrays(stepper, switch: bool) -> tuple:
    """Two pulses sampled in one call each (``sample_array``), switched in between if asked."""
    stepper.command_pulse(0.002, 4e-3)
    first = stepper.sample_array([1e-4 * k for k in range(1, 150)])
    if switch:
        stepper.calls = COMPILED_CALLS
    stepper.command_pulse(0.016, 2e-3)
    second = stepper.sample_array([0.015 + 1e-4 * k for k in range(1, 150)])
    return first.tolist(), second.tolist(), stepper.finish()


def test_sample_array_on_python_calls(requires_numba):
    compiled = sampled_arrays(CompiledStepper(ExtendedModel(PRESET)), False)
    assert len(compiled[2]) == 2
    for switch in (False, True):
        on_python = CompiledStepper(ExtendedModel(PRESET), calls=PYTHON_CALLS)
        assert sampled_arrays(on_python, switch) == compiled, switch


def test_the_factory_starts_on_python_calls_when_asked(requires_numba):
    assert all(call is kernel.py_func for call, kernel in zip(PYTHON_CALLS, COMPILED_CALLS,
                                                               strict=True))
    assert stepper_for(PRESET, python_first=True).calls is PYTHON_CALLS
    assert stepper_for(PRESET).calls is COMPILED_CALLS
    assert stepper_for(None, python_first=True).calls is PYTHON_CALLS  # the paper's preset too
