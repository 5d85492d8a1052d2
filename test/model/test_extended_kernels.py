"""The compiled extended model against its element classes and its own uncompiled source:
the RHS bit for bit on random states for every combination of extension switches (and the
magnetic and driver variants), a short pulse train event for event with the compiled loop
and with the same loop run in Python (in process, and in a process with INJECTOR_SIM_JIT=0),
the supply voltage read from the config at run time, the table search, and a flight to its
velocity reversal without a rejected step."""

import bisect
import dataclasses
import itertools
import json
import math
import os
import random
import subprocess
import sys

import pytest

from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import DrainClampCircuit
from injector_sim.model.elements.flow import (
    SeriesFlow,
    SeriesFlowCurve,
    _piece,
    tabulated_face_pressure_and_flow,
    tabulated_face_pressure_pa,
    tabulated_mass_flow_kg_per_s,
)
from injector_sim.model.elements.seat_force import SeatForce
from injector_sim.model.extensions import EXTENSION_NAMES
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import extended_kernels

EXTENDED = InjectorParams(model='extended')
SUBSETS = [frozenset(c) for r in range(len(EXTENSION_NAMES) + 1)
           for c in itertools.combinations(EXTENSION_NAMES, r)]
VARIANTS = {
    'roschke_eddy': {},
    'roschke_static': {'eddy_current_model': 'none'},
    'linear_eddy': {'iron_characteristic': 'linear'},
    'linear_static': {'iron_characteristic': 'linear', 'eddy_current_model': 'none'},
}
DRIVERS = ('collapse', 'flyback', 'peak_hold', 'freewheel')


def _element_derivative(model: ExtendedModel, y, mode, level, open_coil):
    """dy/dt from the element objects' methods (the model's Python interface), the oracle."""
    el, drive, p = model.el, model.drive, model.params
    n = model.size
    q, x, v = y[:n], y[n], y[n + 1]
    current = el.current(q, x)
    if open_coil:
        u = 0.0
    elif drive.blocks_at_zero(level):
        u = drive.coil_voltage_v(level, 1.0)
    else:
        u = drive.coil_voltage_v(level, current)
    moving = mode == Mode.MOVING
    dq = el.derivative(q, u, x, v if moving else 0.0, open_coil)
    if moving:
        f_p = model.pressure_force_n(x)
        driving = el.force(q, x) - physics.spring_force_n(x, p) - f_p
        resisting = (physics.coulomb_friction_n(v, driving, p)
                     + physics.viscous_friction_n(v, p) + physics.aerodynamic_drag_n(v, p))
        accel = (driving - resisting) / p.plunger_mass_kg
        friction_power, pressure_power, dx = resisting * v, f_p * v, v
    else:
        accel = friction_power = pressure_power = dx = 0.0
    clamp = drive.clamp_voltage_v * current if isinstance(
        drive, DrainClampCircuit) and level == 0 and not open_coil else 0.0
    return [*dq, dx, accel, model.mass_flow_kg_per_s(x), u * current + clamp,
            el.resistance_ohm * current * current, el.eddy_power(dq), friction_power,
            pressure_power, clamp]


def _random_state(model: ExtendedModel, rng: random.Random):
    n = model.size
    stroke = model.params.stroke_m
    current = rng.uniform(-0.2, 3.0)
    flux = rng.uniform(-1e-6, 4e-5)
    q = {'paper': [current], 'static': [flux], 'eddy': [current, flux]}[model.el.kind]
    x = rng.choice([0.0, stroke, rng.uniform(-1e-5, stroke + 1e-5)])
    v = rng.choice([0.0, rng.uniform(-3.0, 3.0)])
    return [*q, x, v, *(rng.uniform(0.0, 1e-3) for _ in range(7))][:n + 9]


def _models(subset):
    drivers = DRIVERS if 'switch_off' in subset or 'magnetics' in subset else DRIVERS[:2]
    variants = VARIANTS if 'magnetics' in subset else {'roschke_eddy': {}}
    for driver in drivers:
        for changes in variants.values():
            yield ExtendedModel(dataclasses.replace(EXTENDED, driver=driver, **changes),
                                enable=subset)


@pytest.mark.parametrize('subset', SUBSETS, ids=lambda s: '+'.join(sorted(s)) or 'none')
def test_compiled_rhs_equals_the_elements_bit_for_bit(subset):
    rng = random.Random(hash(tuple(sorted(subset))) & 0xFFFF)
    for model in _models(subset):
        for mode, level, open_coil in itertools.product(Mode, (0, 1, 2), (False, True)):
            for _ in range(4):
                y = _random_state(model, rng)
                assert model.derivative(y, mode, level, open_coil) == \
                    _element_derivative(model, y, mode, level, open_coil), \
                    (model.params.driver, model.el.kind, mode, level, open_coil, y)


def _train(model: ExtendedModel, pulses: int = 3):
    stepper = ExtendedStepper(model, record_transitions=True)
    for k in range(pulses):
        stepper.command_pulse(0.02 * k, 0.005)
    samples = [stepper.advance_to(0.02 * pulses * j / 23) for j in range(1, 24)]
    return {'transitions': [[t.t_s, int(t.from_mode), int(t.to_mode), t.reason]
                            for t in stepper.transitions],
            'impacts': [list(i) for i in stepper.impacts],
            'energy': stepper.energy_j(),
            'samples': [list(s) for s in samples]}


@pytest.mark.parametrize('changes', [{}, {'iron_characteristic': 'linear',
                                          'eddy_current_model': 'none', 'driver': 'peak_hold'}])
def test_compiled_loop_equals_the_same_loop_in_python(changes, requires_numba):
    """The override path runs :func:`extended_kernels.extend_with` as Python; with the
    tabulated seat force as the override it computes what the compiled loop does."""
    p = dataclasses.replace(EXTENDED, **changes)
    tabulated = SeatForce.from_params(p, True, tabulated=True)
    compiled = _train(ExtendedModel(p))
    python = _train(ExtendedModel(p, seat_force=tabulated.moving_force_n))
    assert len(compiled['transitions']) > 10
    assert compiled == python


def test_compiled_run_equals_the_pure_python_process(requires_numba):
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    script = ('import json, sys; from test_extended_kernels import _train, EXTENDED; '
              'from injector_sim.model.automaton.extended_stepper import ExtendedModel; '
              'json.dump(_train(ExtendedModel(EXTENDED), 2), sys.stdout)')
    env = {**os.environ, 'INJECTOR_SIM_JIT': '0',
           'PYTHONPATH': os.pathsep.join([root, here, os.environ.get('PYTHONPATH', '')])}
    out = subprocess.run([sys.executable, '-c', script], env=env, capture_output=True,
                         text=True, check=True).stdout
    compiled = json.loads(json.dumps(_train(ExtendedModel(EXTENDED), 2)))
    assert compiled['transitions']
    assert json.loads(out) == compiled


def test_the_supply_voltage_is_read_at_run_time():
    model = ExtendedModel(EXTENDED)
    y = [1.0, 1e-5, 0.0, 0.0, *([0.0] * 7)]
    before = model.derivative(y, Mode.SEATED, 1, False)
    model.config[extended_kernels.SUPPLY_VOLTAGE] = 2.0 * EXTENDED.supply_voltage_v
    after = model.derivative(y, Mode.SEATED, 1, False)
    assert after[0] > before[0]
    stronger = ExtendedModel(dataclasses.replace(
        EXTENDED, supply_voltage_v=2.0 * EXTENDED.supply_voltage_v,
        drain_clamp_voltage_v=2.0 * EXTENDED.drain_clamp_voltage_v))
    assert after[0] == stronger.derivative(y, Mode.SEATED, 1, False)[0]


def test_table_piece_is_bisect_right():
    curve = SeriesFlowCurve.build(SeriesFlow.from_params(EXTENDED), EXTENDED.stroke_m)
    lifts, n = curve.lifts_m, len(curve.lifts_m)
    assert n > 129  # the uniform grid and the inserted choking lifts
    rng = random.Random(5)
    lifts_around = [math.nextafter(x, d) for x in lifts for d in (-math.inf, math.inf)]
    for x in [*lifts, *lifts_around, *(rng.uniform(-1e-4, 1.1 * lifts[-1]) for _ in range(2000)),
              -math.inf, math.inf, math.nan]:
        assert _piece(curve.table, 0, n, x)[0] == min(max(bisect.bisect_right(lifts, x) - 1, 0),
                                                     n - 2), x


def test_one_lookup_gives_the_face_pressure_and_the_flow_of_their_own_lookups():
    curve = SeriesFlowCurve.build(SeriesFlow.from_params(EXTENDED), EXTENDED.stroke_m)
    table, n = curve.table, len(curve.lifts_m)
    rng = random.Random(7)
    for x in [*curve.lifts_m, *(rng.uniform(-1e-4, 1.1 * curve.lifts_m[-1]) for _ in range(2000)),
              0.0, -math.inf, math.inf]:
        assert tabulated_face_pressure_and_flow(table, 0, n, x) == (
            tabulated_face_pressure_pa(table, 0, n, x),
            tabulated_mass_flow_kg_per_s(table, 0, n, x)), x


def test_a_settled_idle_hold_is_exact_and_integrates_nothing():
    """Once the open coil's flux is gone on the seat, nothing changes until the next input:
    advancing a second costs no RHS evaluation and leaves the state as it was."""
    model = ExtendedModel(EXTENDED)
    stepper = ExtendedStepper(model)
    stepper.command_pulse(0.0, 0.005)
    stepper.advance_to(0.015)
    assert stepper.mode == Mode.SEATED
    settled = stepper.state_at(0.015)
    assert settled[:model.size] == [0.0] * model.size
    before = model.rhs_evaluations
    stepper.advance_to(1.015)
    assert model.rhs_evaluations == before
    assert stepper.state_at(1.015) == settled


@pytest.mark.parametrize('rebound_m_per_s', [0.01, 0.03, 0.1])
def test_a_flight_to_its_velocity_reversal_has_no_rejected_step(rebound_m_per_s):
    """A rebound off the seat with the coil open decelerates to a reversal: the segment ends
    there, and inside its steps the kinetic friction keeps the flight's sign (no 2 mu_k m g
    jump at v = 0 for the error test to reject the step that crosses the root), so every
    attempted step is accepted: 6 RHS evaluations per knot."""
    model = ExtendedModel(EXTENDED)
    n = model.size
    y = [0.0] * (n + 9)
    y[n + 1] = rebound_m_per_s
    dy = model.derivative(y, Mode.MOVING, 0, True)
    out = extended_kernels.knot_buffer(len(y))
    before = model.rhs_evaluations
    rows, kind = model.extend(0.0, y, dy, 1e-6, math.inf, 1.0, Mode.MOVING, 0, True, out)
    assert kind == 'reverse'
    assert out[rows, 2 + n + 1] == pytest.approx(0.0, abs=1e-9)
    assert model.rhs_evaluations - before == 6 * rows
