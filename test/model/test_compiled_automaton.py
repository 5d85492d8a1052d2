"""The compiled events-only automaton against the Python stepper (the reference implementation
of the automaton): same transitions, instants and report quantities over every driver, trains
that re-open before seating, pulses too short to open, widths varied every pulse, several
voltages and pressures; with and without its trajectory memo; and against scipy."""

import itertools
import json
import math
import random

import pytest

from injector_sim.analysis.bench import worst_event_error_s
from injector_sim.analysis.characterize import sweep
from injector_sim.analysis.reference import solve_reference
from injector_sim.analysis.simulate import pulse_train, simulate
from injector_sim.model.automaton import compiled_extended
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.reports import REPORT_NUMBER_FIELDS as REPORT_FIELDS
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.extensions import EXTENSION_SWITCHES
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import kernels

DRIVERS = ('collapse', 'freewheel', 'flyback', 'peak_hold')
INSTANT_TOLERANCE_S = 1e-12
REPORT_RELATIVE_TOLERANCE = 1e-12
PAPER_REFERENCE_TOLERANCE_S = 1e-9
REFERENCE_TOLERANCE_S = 1e-6  # test_reference_agreement's
MANIFOLD_PA = 1e5


def stepper_run(params, pulses, targets):
    """The Python stepper given every command first, advanced to each target, finished."""
    model = InjectorModel(params, cache_size=0)
    stepper = InjectorStepper(model, record_transitions=True)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    for t in targets:
        stepper.advance_to(t)
    return stepper.transitions, stepper.finish(), model.rhs_evaluations


def assert_same(params, pulses, targets):
    """Compiled with and without the memo (twice: the second run replays) against the stepper;
    returns the uncached compiled run."""
    transitions, reports, rhs = stepper_run(params, pulses, targets)
    cold = CompiledAutomaton(params, cache_size=0).run(pulses, targets)
    cached = CompiledAutomaton(params)
    runs = [cold, cached.run(pulses, targets), cached.run(pulses, targets)]
    assert cold.rhs_evaluations == rhs  # the same integration, step for step
    for run in runs:
        ours = run.transitions
        assert [(t.from_mode, t.to_mode, t.reason) for t in ours] == \
            [(t.from_mode, t.to_mode, t.reason) for t in transitions]
        for a, b in zip(ours, transitions, strict=True):
            assert abs(a.t_s - b.t_s) <= INSTANT_TOLERANCE_S, (a, b)
        assert len(run.reports) == len(reports)
        for a, b in zip(run.reports, reports, strict=True):
            assert a.warnings == b.warnings
            for name in REPORT_FIELDS:
                x, y = getattr(a, name), getattr(b, name)
                assert (x is None) == (y is None), name
                if x is not None:
                    assert x == pytest.approx(y, rel=REPORT_RELATIVE_TOLERANCE, abs=0.0), name
    # The memo changes nothing: the replayed runs are the cold run, bit for bit.
    assert runs[1].transition_rows.tobytes() == cold.transition_rows.tobytes()
    assert runs[2].report_rows.tobytes() == cold.report_rows.tobytes()
    return cold, runs[2]


def targets_for(t_end_s, count=7):
    """``advance_to`` instants like ``simulate``'s events-only run: evenly up to the end."""
    return [t_end_s * k / count for k in range(1, count + 1)]


@pytest.mark.parametrize('driver', DRIVERS)
@pytest.mark.parametrize(('width_ms', 'period_ms'), [(5.0, 6.0), (2.5, 3.5), (3.6, 4.0),
                                                     (10.0, 20.0)])
def test_trains_reopening_before_seated(driver, width_ms, period_ms):
    params = InjectorParams(driver=driver)
    pulses = [(1e-3 + k * period_ms * 1e-3, width_ms * 1e-3) for k in range(5)]
    t_end = pulses[-1][0] + width_ms * 1e-3 + 20e-3
    assert_same(params, pulses, targets_for(t_end))


@pytest.mark.parametrize('driver', DRIVERS)
@pytest.mark.parametrize('seed', [1, 2])
def test_widths_and_gaps_varied_every_pulse(driver, seed):
    rng = random.Random(seed)
    pulses, t = [], 1e-3
    for _ in range(12):
        width = rng.uniform(0.3e-3, 8e-3)
        pulses.append((t, width))
        t += width + rng.uniform(0.2e-3, 12e-3)
    assert_same(InjectorParams(driver=driver, supply_voltage_v=rng.choice((9.0, 12.0, 14.0))),
                pulses, targets_for(t + 20e-3, 13))


@pytest.mark.parametrize(('voltage', 'difference_pa'),
                         list(itertools.product((9.0, 12.0, 16.0), (0.0, 2.5e5, 4.5e5))))
@pytest.mark.parametrize('width_ms', [0.3, 0.8, 2.0, 5.0, 20.0])
def test_single_pulses_over_voltage_and_pressure(voltage, difference_pa, width_ms):
    params = InjectorParams(supply_voltage_v=voltage,
                            inlet_pressure_pa=MANIFOLD_PA + difference_pa)
    assert_same(params, [(1e-3, width_ms * 1e-3)], targets_for(width_ms * 1e-3 + 15e-3))


def test_pulses_too_short_to_open():
    cold, _ = assert_same(InjectorParams(supply_voltage_v=9.0),
                          [(1e-3 + k * 5e-3, 0.2e-3 * (k + 1)) for k in range(4)], [0.03])
    assert cold.reports[0].warnings == ['pulse too short to open']
    assert not cold.transitions


@pytest.mark.parametrize('driver', DRIVERS)
def test_pulse_at_time_zero_and_one_target(driver):
    """``characterize``'s run: a pulse at t = 0, one ``advance_to``, ``finish``."""
    assert_same(InjectorParams(driver=driver), [(0.0, 3e-3)], [0.033])


def test_run_ending_inside_a_pulse_closes_its_report():
    cold, _ = assert_same(InjectorParams(), [(1e-3, 5e-3), (21e-3, 5e-3)], [0.01, 0.0235])
    assert cold.reports[-1].width_s is None


def test_the_memo_replays_the_bench_train():
    params = InjectorParams()
    pulses = [(k * 0.02 + 1e-4, 5e-3) for k in range(10)]
    cold, warm = assert_same(params, pulses, [0.2])
    assert cold.cache_hits == 0 and cold.rhs_evaluations > 0
    assert warm.cache_hits > 0 and warm.rhs_evaluations == 0


@pytest.mark.parametrize(('driver', 'pulses', 'bound_s'), [
    ('collapse', [(1e-3, 5e-3)], PAPER_REFERENCE_TOLERANCE_S),
    ('collapse', [(k * 0.02 + 1e-4, 5e-3) for k in range(3)], PAPER_REFERENCE_TOLERANCE_S),
    ('flyback', [(1e-3 + k * 4e-3, 3.6e-3) for k in range(3)], REFERENCE_TOLERANCE_S),
    ('freewheel', [(1e-3, 2.5e-3), (4.5e-3, 2.5e-3)], REFERENCE_TOLERANCE_S),
])
def test_event_error_against_the_scipy_reference(driver, pulses, bound_s):
    """Measured as bench measures the stepper's (LSODA at rtol 1e-10): the compiled run's
    worst event error is the stepper's, within 1e-9 s on the paper's pulse train and within
    test_reference_agreement's bound on re-opening trains of the other drivers."""
    params = InjectorParams(driver=driver)
    t_end = pulses[-1][0] + pulses[-1][1] + 15e-3
    ours = CompiledAutomaton(params, cache_size=0).run(pulses, [t_end]).transitions
    reference = solve_reference(params, pulses, t_end, method='LSODA', rtol=1e-10)
    error = worst_event_error_s(ours, reference.transitions)
    stepper_error = worst_event_error_s(stepper_run(params, pulses, [t_end])[0],
                                        reference.transitions)
    assert error <= bound_s
    assert error == pytest.approx(stepper_error, abs=INSTANT_TOLERANCE_S)


EXTENDED_ON = InjectorParams(model='extended', contact_model='restitution')


def test_every_extension_off_runs_the_papers_kernel():
    """``model: extended`` with every extension off is the paper's model (its kernel, its
    memo); any extension on runs the extended kernel (test_compiled_extended.py)."""
    every_off = InjectorParams(model='extended', **dict.fromkeys(EXTENSION_SWITCHES.values(),
                                                                 'paper'))
    assert not CompiledAutomaton(every_off).extended
    assert not CompiledAutomaton(InjectorParams()).extended
    assert CompiledAutomaton(every_off.replace(contact_model='restitution')).extended



@pytest.mark.parametrize('params', [InjectorParams(), EXTENDED_ON], ids=['paper', 'extended'])
def test_every_configuration_runs_the_one_loop(params, monkeypatch):
    """The paper preset and the extended model run the same compiled loop
    (``compiled_extended.run_schedule``), once per run; nothing else of the module runs."""
    calls = []
    loop = compiled_extended.run_schedule

    def counted(*args):
        calls.append(args[1][compiled_extended.A_PAPER])
        return loop(*args)

    monkeypatch.setattr(compiled_extended, 'run_schedule', counted)
    run = CompiledAutomaton(params).run([(1e-3, 3e-3)], [0.02])
    assert calls == [0.0 if CompiledAutomaton(params).extended else 1.0]
    assert [t.reason for t in run.transitions][:1] == ['breakaway']

SCRIPT = r"""
import json
from injector_sim.model.solver import jit
from injector_sim.model.solver import kernels
from injector_sim.model.automaton import stepper as stepper_module
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.extensions import EXTENSION_SWITCHES
from injector_sim.model.params import InjectorParams
out = {'jit': jit.ENABLED, 'runs': []}
for driver in ('flyback', 'collapse'):
    automaton = CompiledAutomaton(InjectorParams(driver=driver))
    pulses = [(1e-4 + k * 4e-3, (1.5e-3, 3.6e-3, 9e-3)[k]) for k in range(3)]
    for _ in range(2):
        run = automaton.run(pulses, [0.01, 0.03])
        out['runs'].append([[float(v).hex() for v in row]
                            for row in (*run.transition_rows, *run.report_rows)])
print(json.dumps(out))
"""


def test_compiled_and_python_runs_agree_bit_for_bit(compiled_and_python):
    """``INJECTOR_SIM_JIT=0`` runs the same source as Python: the same numbers."""
    compiled, python = compiled_and_python(SCRIPT)
    assert compiled['runs'] == python['runs']
    assert all(math.isfinite(float.fromhex(v)) or v == 'nan'
               for run in compiled['runs'] for row in run for v in row)


@pytest.mark.parametrize('driver', DRIVERS)
def test_events_only_simulate_is_the_steppers_bit_for_bit(driver):
    """``simulate`` events only runs the compiled automaton (the paper's model, no progress
    callback); asking for progress keeps the stepper: the same summary, every bit."""
    params = InjectorParams(driver=driver)
    pulses = pulse_train(4.5e-3, 6, 6.5e-3)
    compiled = simulate(params, pulses, sample_period_s=None).summary()
    stepper = simulate(params, pulses, sample_period_s=None, progress=lambda _: None).summary()
    assert json.dumps(compiled) == json.dumps(stepper)


def test_the_hold_formulas_are_the_steppers():
    """The stepper's hold current is the kernels' formula (which the compiled run uses),
    every sample along a hold."""
    stepper = InjectorStepper(InjectorParams(driver='freewheel'))
    stepper.command_pulse(1e-3, 0.2e-3)
    for t in (1e-3, 1.1e-3, 1.2e-3, 2e-3, 5e-3):
        sample = stepper.advance_to(t)
        assert sample.current_a == kernels.hold_current_a(
            stepper._i_inf, stepper._entry[0], t - stepper._t0, stepper._tau_s)


@pytest.mark.parametrize('driver', ['collapse', 'flyback'])
def test_characterize_rows_are_the_steppers(driver):
    """``characterize`` runs the compiled automaton (one memo per operating point, shared by
    its widths): each row is what the stepper reports for that pulse, every bit."""
    base = InjectorParams(driver=driver)
    widths = (0.3e-3, 1e-3, 2.5e-3, 8e-3)
    rows = sweep(base, widths_s=widths, voltages_v=(10.0, 14.0), inlet_pressures_pa=(3e5,),
                 jobs=1)
    assert len(rows) == 2 * len(widths)
    for row in rows:
        params = base.replace(supply_voltage_v=row.supply_voltage_v,
                              inlet_pressure_pa=row.inlet_pressure_pa)
        _, (report,), _ = stepper_run(params, [(0.0, row.pulse_width_s)],
                                      [row.pulse_width_s + 0.03])
        assert (row.injected_mass_kg, row.opening_delay_s, row.full_open_s, row.full_close_s) \
            == (report.injected_mass_kg, report.opening_delay_s, report.full_open_s,
                report.full_close_s)
