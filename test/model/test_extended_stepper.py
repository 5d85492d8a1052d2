"""The extended model's stepper against its scipy reference, and its physics properties:
events within 1 us over the operating envelope, the paper bit for bit with every extension
off, opening-time conditioning, bounces, the drain clamp's closing time, energy balance."""

import dataclasses

import pytest

from injector_sim.analysis.extended_reference import pulse_events, solve_extended
from injector_sim.model.automaton.compiled_stepper import CompiledStepper
from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.stepper import InjectorStepper, Mode
from injector_sim.model.elements.seat_force import SeatForce
from injector_sim.model.extensions import EXTENSION_SWITCHES
from injector_sim.model.params import InjectorParams

P = InjectorParams()
EXTENDED = InjectorParams(model='extended')
ATMOSPHERE_PA = 101325.0
TAIL_S = 0.012


def _stepper_run(p, width_s, enable=True, seat_force=None):
    stepper = ExtendedStepper(ExtendedModel(p, enable=enable, seat_force=seat_force),
                              record_transitions=True)
    stepper.command_pulse(0.0, width_s)
    stepper.advance_to(width_s + TAIL_S)
    return stepper


def _stepper_events(stepper, width_s):
    """The stepper's run in :func:`pulse_events`' terms."""
    class _Run:
        transitions = [(t.t_s, t.from_mode.name, t.to_mode.name, t.reason)
                       for t in stepper.transitions]
        impacts = stepper.impacts
    return pulse_events(_Run, 0.0, width_s)


GRID = [(w, u, g) for w in (0.5e-3, 20e-3) for u in (9.0, 16.0) for g in (0.0, 4.5e5)] \
    + [(5e-3, 12.0, 3.0e5)]
"""Corners of 0.5-20 ms x 9-16 V x 0-4.5 bar gauge, and the centre (near the paper's case)."""


@pytest.mark.parametrize(('width_s', 'supply_v', 'gauge_pa'), GRID)
def test_events_agree_with_the_reference_within_a_microsecond(width_s, supply_v, gauge_pa):
    p = dataclasses.replace(P, supply_voltage_v=supply_v,
                            inlet_pressure_pa=P.manifold_pressure_pa + gauge_pa)
    stepper = _stepper_run(p, width_s)
    reference = solve_extended(p, [(0.0, width_s)], width_s + TAIL_S, enable=True)
    assert [(f, t, r) for _, f, t, r in reference.transitions] == \
        [(t.from_mode.name, t.to_mode.name, t.reason) for t in stepper.transitions]
    for (t_ref, *_), t in zip(reference.transitions, stepper.transitions, strict=True):
        assert t.t_s == pytest.approx(t_ref, abs=1e-6)
    ours, theirs = _stepper_events(stepper, width_s), pulse_events(reference, 0.0, width_s)
    for key, value in theirs.items():
        if value is None or isinstance(value, int):
            assert ours[key] == value, key
        elif key.endswith('_m_per_s'):
            assert ours[key] == pytest.approx(value, rel=1e-4), key
        else:
            assert ours[key] == pytest.approx(value, abs=1e-6), key
    assert stepper.injected_mass_kg(stepper.t_s) == pytest.approx(reference.mass_kg, rel=1e-4)
    assert abs(stepper.energy_residual()) < 1e-5


def test_every_extension_off_is_the_paper_stepper_bit_for_bit():
    all_paper = EXTENDED.replace(**dict.fromkeys(EXTENSION_SWITCHES.values(), 'paper'))
    runs = []
    for p in (P, all_paper):
        stepper = stepper_for(p)
        stepper.command_pulse(1e-3, 5e-3)
        runs.append((stepper.sample([k * 1e-5 for k in range(2000)]), stepper.finish()))
    assert runs[0] == runs[1]


def test_served_extended_model_reports_bounces_and_first_contacts():
    stepper = stepper_for(EXTENDED)
    assert isinstance(stepper, ExtendedStepper | CompiledStepper)
    stepper.command_pulse(1e-3, 5e-3)
    samples = stepper.sample([k * 1e-5 for k in range(2000)])
    [report] = stepper.finish()
    assert report.stop_bounces > 0 and report.seat_bounces > 0
    assert report.full_open_s == pytest.approx(3.945e-3, abs=2e-6)  # first stop contact
    assert report.full_close_s == pytest.approx(2.518e-3, abs=2e-6)  # first seat contact
    assert report.max_lift_m == pytest.approx(P.stroke_m)
    assert max(s.lift_m for s in samples) <= P.stroke_m
    assert report.injected_mass_kg > 0.0


def test_opening_time_well_conditioned_in_the_seat_force_transition_scale():
    """F_p(x) falls from A_seat (p1 - p2) to its open value over the recovery lift; a tenfold
    wider transition moves the opening time by < 1 % (a narrower one converges to the
    paper's step, docs/physics_extensions.md Sec. 1)."""
    face = SeatForce.from_params(P, True)
    times = []
    for k in (1.0, 10.0):
        stepper = _stepper_run(P, 5e-3, {'seat_force'}, lambda x, k=k: face.force_n(x / k))
        events = _stepper_events(stepper, 5e-3)
        times.append(events['full_open_s'] - events['opening_delay_s'])  # t_o
    assert times[1] == pytest.approx(times[0], rel=0.01)
    assert times[1] != times[0]  # the scale does act


@pytest.mark.parametrize('restitution', [0.0, 0.3])
def test_bounces_for_restitution_above_zero_none_at_zero(restitution):
    p = dataclasses.replace(P, seat_restitution_coefficient=restitution,
                            stop_restitution_coefficient=restitution)
    stepper = _stepper_run(p, 5e-3, {'contacts'})
    events = _stepper_events(stepper, 5e-3)
    bounces = events['stop_bounces'] + events['seat_bounces']
    assert (bounces > 0) == (restitution > 0.0)
    assert abs(stepper.energy_residual()) < 1e-5


def test_closing_time_rises_with_supply_and_falls_with_clamp_voltage():
    def closing(supply, clamp):
        p = dataclasses.replace(P, supply_voltage_v=supply, drain_clamp_voltage_v=clamp)
        return _stepper_events(_stepper_run(p, 8e-3, {'switch_off'}), 8e-3)['full_close_s']

    assert closing(9.0, 45.0) < closing(12.0, 45.0) < closing(16.0, 45.0)
    assert closing(12.0, 60.0) < closing(12.0, 45.0) < closing(12.0, 30.0)


def test_energy_balance_with_every_extension_and_every_loss():
    stepper = _stepper_run(P, 5e-3)
    e = stepper.energy_j()
    assert e['eddy'] > 0.0 and e['clamp'] > 0.0 and e['impacts'] > 0.0 and e['friction'] > 0.0
    assert abs(stepper.energy_residual()) < 1e-5
    # The paper's collapse through the extended automaton: the cut term closes the balance.
    paper = _stepper_run(P, 5e-3, {'contacts'})
    assert paper.energy_j()['cut'] > 0.0
    assert abs(paper.energy_residual()) < 1e-5


@pytest.mark.parametrize('driver', ['collapse', 'freewheel', 'flyback', 'peak_hold'])
def test_extended_automaton_with_every_extension_off_agrees_with_the_paper_stepper(driver):
    """The generic automaton (every mode integrated) against the paper's closed-form holds."""
    p = dataclasses.replace(P, driver=driver)
    ours = ExtendedStepper(ExtendedModel(p, enable=False), record_transitions=True)
    paper = InjectorStepper(p, record_transitions=True)
    for stepper in (ours, paper):
        stepper.command_pulse(1e-3, 5e-3)
        stepper.advance_to(0.02)
    assert [(t.from_mode, t.to_mode, t.reason) for t in ours.transitions] == \
        [(t.from_mode, t.to_mode, t.reason) for t in paper.transitions]
    for a, b in zip(ours.transitions, paper.transitions, strict=True):
        assert a.t_s == pytest.approx(b.t_s, abs=1e-6)
    [mine], [theirs] = ours.finish(), paper.finish()
    # The mass rides along outside the error norm, through the flow curve's kinks (choking,
    # curtain = nozzle area); the paper's stepper integrates the curtain exactly.
    assert mine.injected_mass_kg == pytest.approx(theirs.injected_mass_kg, rel=1e-4)
    assert mine.peak_current_a == pytest.approx(theirs.peak_current_a, rel=1e-5)


def test_live_commands_give_the_planned_run():
    """A command that arrives after the integration ran past its start cuts the step back:
    the run does not depend on when inputs arrive, only on when they take effect."""
    times = [k * 2e-5 for k in range(1000)]
    planned = stepper_for(EXTENDED)
    planned.command_pulse(3e-3, 4e-3)
    planned.command_pulse(12e-3, 2e-3)
    expected = planned.sample(times)
    live = stepper_for(EXTENDED)
    got = []
    for t in times:
        if t == 3e-3 - 1e-4 or abs(t - (3e-3 - 1e-4)) < 1e-12:
            live.command_pulse(3e-3, 4e-3)
        if abs(t - 11.9e-3) < 1e-12:
            live.command_pulse(12e-3, 2e-3)
        got.append(live.advance_to(t))
    for a, b in zip(expected, got, strict=True):
        assert a.lift_m == pytest.approx(b.lift_m, abs=1e-12)
        assert a.current_a == pytest.approx(b.current_a, abs=1e-9)
    assert [r.injected_mass_kg for r in planned.finish()] == pytest.approx(
        [r.injected_mass_kg for r in live.finish()], rel=1e-9)


def test_no_mid_stroke_hover_under_pwm_hold():
    """At 16 % hold duty the paper's plunger sags off the stop (down to 0.32 mm: its force
    at the stop is Eq. 9's); the network's holds it there (dL/dx at the stop 3.81 H/m)."""
    def hold_lifts(model):
        p = InjectorParams(model=model, driver='peak_hold', pwm_hold_duty=0.16)
        stepper = stepper_for(p)
        stepper.command_pulse(1e-3, 12e-3)
        samples = stepper.sample([k * 5e-6 for k in range(2600)])
        return [s.lift_m for s in samples if 6e-3 < s.t_s < 13e-3]

    assert min(hold_lifts('paper')) < 0.9 * P.stroke_m
    assert min(hold_lifts('extended')) == pytest.approx(P.stroke_m, rel=1e-9)


def _phase_instants(stepper, width_s):
    """The middle of the dead time, of the opening flight and of the time at the stop of a
    run from 0 (the first stop contact ends the flight)."""
    lift_off = next(t.t_s for t in stepper.transitions if t.reason == 'breakaway')
    at_stop = next(t for t, where, *_ in stepper.impacts if where == 'stop')
    return {Mode.SEATED: 0.5 * lift_off, Mode.MOVING: 0.5 * (lift_off + at_stop),
            Mode.OPEN: 0.5 * (at_stop + width_s)}


@pytest.mark.parametrize('driver', ['collapse', 'freewheel', 'flyback', 'peak_hold'])
@pytest.mark.parametrize('phase', [Mode.SEATED, Mode.MOVING, Mode.OPEN])
def test_supply_step_within_each_phase_agrees_with_the_reference(driver, phase):
    """A dip to 9 V in each phase (the drain clamp's switch-off with the collapse driver sees
    the supply too): every event within 1 us of the reference restarted at the step."""
    width_s = 5e-3
    p = dataclasses.replace(P, driver=driver)
    t_step = _phase_instants(_stepper_run(p, width_s), width_s)[phase]
    stepper = ExtendedStepper(ExtendedModel(p, enable=True), record_transitions=True)
    stepper.command_pulse(0.0, width_s)
    stepper.advance_to(t_step)
    assert stepper.mode == phase
    stepper.set_supply_voltage(t_step, 9.0)
    assert stepper.supply_voltage_v == 9.0
    stepper.advance_to(width_s + TAIL_S)
    reference = solve_extended(p, [(0.0, width_s)], width_s + TAIL_S, enable=True,
                               supply_voltages=[(t_step, 9.0)])
    assert [(f, t, r) for _, f, t, r in reference.transitions] == \
        [(t.from_mode.name, t.to_mode.name, t.reason) for t in stepper.transitions]
    for (t_ref, *_), t in zip(reference.transitions, stepper.transitions, strict=True):
        assert t.t_s == pytest.approx(t_ref, abs=1e-6)
    assert stepper.injected_mass_kg(stepper.t_s) == pytest.approx(reference.mass_kg, rel=1e-4)
    assert abs(stepper.energy_residual()) < 1e-5
