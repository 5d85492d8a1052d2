"""The extended model's compiled real-time stepper against the Python ExtendedStepper (the
reference implementation): the same samples and reports, bit for bit, when driven as an ECU
drives it (commands issued as their instant comes, the battery through the supply input every
millisecond, widths and gaps that re-open before seating, merged commands, a gate held on)
over every element combination, events only and sampled; the same inputs refused; and the
factory's choice between them."""

import importlib.util
import random
from pathlib import Path

import pytest

from injector_sim.model.automaton.compiled_stepper import CompiledStepper
from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.elements.drivers import SwitchLevel


def _sibling(name: str):
    """A test module next to this one (the tests are not a package)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_COMPILED_EXTENDED = _sibling('test_compiled_extended')
COMBINATIONS, PRESET = _COMPILED_EXTENDED.COMBINATIONS, _COMPILED_EXTENDED.PRESET
"""The element combinations and the preset the events-only kernel is held to the stepper on."""

MERGED = 'command merged with the active pulse'
HELD = 'plunger did not open: held on the seat beyond the full coil force'


def drive(stepper, *, seed: int, t_end_s: float, sample_rate_hz: float,
          volts=(8.5, 14.5)) -> tuple[list, list, list]:
    """Inputs issued as the node issues them (each at its instant, after advancing there): a
    pulse every 3-7 ms of 0.2-5.5 ms, now and then a second command into it (merged), the
    supply a new value every millisecond within ``volts``, a gate held on for a while; sampled
    at ``sample_rate_hz`` (0: events only). Returns (samples, reports, the state seen at each
    input: mode, level, supply, injected mass)."""
    rng = random.Random(seed)
    inputs = [(1e-3 * k, 'supply', round(rng.uniform(*volts), 3))
              for k in range(1, int(t_end_s / 1e-3))]
    t = 1e-4
    while t < t_end_s:
        width = rng.uniform(0.2e-3, 5.5e-3)
        inputs.append((t, 'pulse', width))
        if rng.random() < 0.15:
            inputs.append((t + 0.4 * width, 'pulse', rng.uniform(0.5e-3, 2e-3)))
        t += rng.uniform(3e-3, 7e-3)
    inputs += [(0.6 * t_end_s, 'gate', True), (0.6 * t_end_s + 4e-3, 'gate', False)]
    inputs = sorted(i for i in inputs if i[0] < t_end_s)
    period = 1.0 / sample_rate_hz if sample_rate_hz else float('inf')
    samples, reports, seen = [], [], []
    k = 1
    for t_s, kind, value in inputs:
        while k * period < t_s:
            samples.append(stepper.advance_to(k * period))
            k += 1
        samples.append(stepper.advance_to(t_s))
        if kind == 'supply':
            stepper.set_supply_voltage(t_s, value)
        elif kind == 'gate':
            stepper.set_gate(t_s, value)
        else:
            stepper.command_pulse(t_s, value)
        reports += stepper.pop_reports()
        seen.append((stepper.mode, stepper.level, stepper.supply_voltage_v,
                     stepper.injected_mass_kg(t_s)))
    samples.append(stepper.advance_to(t_end_s))
    return samples, reports + stepper.finish(), seen


def assert_same(params, **how):
    python = drive(ExtendedStepper(ExtendedModel(params)), **how)
    compiled = drive(CompiledStepper(ExtendedModel(params)), **how)
    assert compiled[0] == python[0]
    assert compiled[1] == python[1]
    assert compiled[2] == python[2]
    return python


@pytest.mark.parametrize('name', COMBINATIONS)
@pytest.mark.parametrize('sample_rate_hz', [0.0, 1000.0])
def test_closed_loop_drive_over_element_combinations(requires_numba, name, sample_rate_hz):
    samples, reports, _ = assert_same(PRESET.replace(**COMBINATIONS[name]), seed=len(name),
                                      t_end_s=0.06, sample_rate_hz=sample_rate_hz)
    assert len(reports) >= 8 and len(samples) > 60


def test_merged_commands_and_reopenings_are_reported_alike(requires_numba):
    _, reports, _ = assert_same(PRESET, seed=3, t_end_s=0.15, sample_rate_hz=0.0)
    assert any(MERGED in r.warnings for r in reports)
    assert any('pulse started with the plunger off the seat' in r.warnings for r in reports)


def test_a_supply_too_low_to_lift_is_held_not_too_short(requires_numba):
    _, reports, _ = assert_same(PRESET, seed=5, t_end_s=0.05, sample_rate_hz=0.0,
                                volts=(1.0, 2.0))
    assert any(HELD in r.warnings for r in reports)


def test_from_a_later_start_and_stuck_open(requires_numba):
    for start_open in (False, True):
        python = ExtendedStepper(ExtendedModel(PRESET), t0_s=0.25, start_open=start_open)
        compiled = CompiledStepper(ExtendedModel(PRESET), t0_s=0.25,
                                           start_open=start_open)
        for stepper in (python, compiled):
            stepper.set_supply_voltage(0.25, 9.0)
            stepper.command_pulse(0.251, 3e-3)
        times = [0.25 + 1e-4 * k for k in range(1, 120)]
        assert compiled.mode == python.mode
        assert compiled.sample(times) == python.sample(times)
        assert compiled.finish() == python.finish()


def test_the_same_inputs_are_refused(requires_numba):
    python = ExtendedStepper(ExtendedModel(PRESET))
    compiled = CompiledStepper(ExtendedModel(PRESET))
    for stepper in (python, compiled):
        stepper.advance_to(0.01)
        for bad in ((0.005, 12.0), (0.02, 0.0), (0.02, float('nan')), (0.02, 1e3),
                    (0.02, PRESET.drain_clamp_voltage_v)):
            with pytest.raises(ValueError):
                stepper.set_supply_voltage(*bad)
        with pytest.raises(ValueError):
            stepper.advance_to(0.005)
        with pytest.raises(ValueError):
            stepper.command_pulse(0.005, 1e-3)
    assert compiled.supply_voltage_v == python.supply_voltage_v == PRESET.supply_voltage_v
    assert compiled.level == python.level == SwitchLevel.OFF


def test_the_factory_compiles_unless_the_python_stepper_is_needed(requires_numba):
    assert isinstance(stepper_for(PRESET), CompiledStepper)
    assert type(stepper_for(PRESET, record_transitions=True)) is ExtendedStepper
    overridden = ExtendedModel(PRESET, seat_force=lambda x_m: 1.0)
    assert type(stepper_for(overridden)) is ExtendedStepper


def _pulses_and_instants(stepper, chunks: list[list[float]], sample) -> list:
    """Pulses that re-open before seating, a merged command and a supply step, set up front
    and between chunks of instants (some on a drive edge, some repeated), each chunk sampled
    by ``sample``; then the reports of the run."""
    stepper.command_pulse(1e-3, 5e-3)
    stepper.command_pulse(2e-3, 1e-3)
    stepper.command_pulse(6.6e-3, 2e-3)
    stepper.set_supply_voltage(5e-3, 10.5)
    rows = []
    for k, chunk in enumerate(chunks):
        if k:
            stepper.command_pulse(chunk[0] + 2e-4, 1.5e-3)
        rows.append(sample(stepper, chunk))
    stepper.advance_to(chunks[-1][-1] + 0.02)
    return rows + [stepper.finish(), stepper.mode, stepper.level, stepper.supply_voltage_v]


def _one_at_a_time(stepper, times: list[float]) -> list[tuple]:
    return [(s[0], float(int(s[1])), *s[2:]) for s in (stepper.advance_to(t) for t in times)]


def _at_once(stepper, times: list[float]) -> list[tuple]:
    return [tuple(row) for row in stepper.sample_array(times).tolist()]


@pytest.mark.parametrize('name', COMBINATIONS)
def test_sample_array_is_advance_to_one_instant_at_a_time(requires_numba, name):
    params = PRESET.replace(**COMBINATIONS[name])
    edges = [1e-3, 2e-3, 5e-3, 6e-3, 6.6e-3, 8.6e-3]
    chunks = [sorted([1e-5 * k for k in range(1, 900)] + edges) + [9e-3, 9e-3, 9.2e-3],
              [9.3e-3 + 2.5e-5 * k for k in range(600)], [0.03]]
    expected = _pulses_and_instants(CompiledStepper(ExtendedModel(params)), chunks,
                                    _one_at_a_time)
    got = _pulses_and_instants(CompiledStepper(ExtendedModel(params)), chunks,
                               _at_once)
    assert got == expected
    reports, modes = expected[-4], {row[1] for chunk in expected[:-4] for row in chunk}
    assert len(reports) == 4 and modes == {0.0, 1.0, 2.0}
    assert {row[0] for row in expected[0]} >= set(edges)


def test_every_stepper_samples_an_array_like_its_samples(requires_numba):
    times = [1e-5 * k for k in range(1, 700)]
    for stepper in (ExtendedStepper(ExtendedModel(PRESET)), stepper_for(None)):
        twin = type(stepper)(stepper.model)
        for each in (stepper, twin):
            each.command_pulse(1e-3, 4e-3)
        assert _at_once(twin, times) == _one_at_a_time(stepper, times)
        assert twin.sample_array([]).shape == (0, 13)


@pytest.mark.parametrize('compiled', [True, False])
def test_sample_array_gives_the_columns_asked_for(requires_numba, compiled):
    steppers = [CompiledStepper(ExtendedModel(PRESET)) if compiled
                else stepper_for(None) for _ in range(2)]
    for stepper in steppers:
        stepper.command_pulse(1e-3, 4e-3)
    times = [1e-5 * k for k in range(1, 700)]
    every = steppers[0].sample_array(times)
    chosen = steppers[1].sample_array(times, ('lift_m', 'mode', 'current_a'))
    assert chosen.tolist() == every[:, [4, 1, 3]].tolist()
    assert chosen.shape == (699, 3) and 0.0 < chosen[:, 0].max()
    with pytest.raises(ValueError, match='current'):
        steppers[1].sample_array([0.01], ('current',))


def test_sample_array_refuses_instants_out_of_order(requires_numba):
    stepper = CompiledStepper(ExtendedModel(PRESET))
    stepper.advance_to(0.01)
    for bad in ([0.005, 0.02], [0.02, 0.015]):
        with pytest.raises(ValueError):
            stepper.sample_array(bad)
    assert stepper.t_s == 0.01
