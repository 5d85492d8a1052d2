"""What the serving adds to a pulse report: supply voltage, parameter-set id, the mass total."""

from __future__ import annotations

import math

import pytest

from injector_sim.model.params import InjectorParams
from injector_sim.serving.injector import params_id
from injector_sim.storage.report_codec import decode_report_values, report_values, value_text

MS = 1_000_000
T0_NS = 1_000_000_000


def test_reports_carry_voltage_and_params_id_they_ran_with(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.003)
    f.run_to(T0_NS + 2 * MS)
    f.reconfigure(supply_voltage_v=14.0)  # pending while the pulse runs
    f.run_to(T0_NS + 40 * MS)
    f.command(0.003)
    f.run_to(T0_NS + 80 * MS)
    first, second = f.reports['']
    assert first.supply_voltage_v == 12.0 and second.supply_voltage_v == 14.0
    assert first.params_id == params_id(InjectorParams())
    assert second.params_id == params_id(InjectorParams(supply_voltage_v=14.0))
    assert first.params_id != second.params_id and len(first.params_id) == 8
    summary = f.server.summary()[0].values
    assert summary['supply_voltage_v'] == 14.0 and summary['params_id'] == second.params_id
    total = first.report.injected_mass_kg + second.report.injected_mass_kg
    assert total > 0 and summary['injected_mass_total_kg'] == pytest.approx(total, rel=1e-15)


def test_params_id_is_a_function_of_the_values():
    assert params_id(InjectorParams()) == params_id(InjectorParams())
    assert params_id(InjectorParams(stroke_m=0.3e-3)) != params_id(InjectorParams())


def test_served_fields_round_trip_through_the_codec(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.003)
    f.run_to(T0_NS + 40 * MS)
    (served,) = f.reports['']
    values = report_values(served.report, served.origin_ns, served.served_values)
    assert 'lateness_s' not in values, 'None (a ~/command) is left out'
    decoded = decode_report_values({k: value_text(v) for k, v in values.items()})
    assert decoded['supply_voltage_v'] == 12.0
    assert decoded['params_id'] == served.params_id
    assert decoded['lateness_s'] is None
    old = decode_report_values({k: value_text(v) for k, v in report_values(served.report).items()})
    assert old['supply_voltage_v'] is None and old['params_id'] is None
    with pytest.raises(ValueError):
        report_values(served.report, 0, {'bogus': 1.0})


# --- ~/supply_voltage ---------------------------------------------------------------------------
def test_supply_voltage_applies_mid_pulse_to_every_injector_at_once(feed):
    """Behaviour change: the input used to be a parameter change taken when each injector was
    next seated and idle (a running pulse kept its voltage); now every stepper follows it from
    the receipt instant, the running pulse too, and the parameter stays."""
    from injector_sim.serving import InputStatus

    f = feed(injector_names=['inj1', 'inj2'])
    f.at(T0_NS)
    f.command(0.004, 'inj1')
    f.run_to(T0_NS + 2 * MS)
    outcome = f.server.supply_voltage(13.5)
    f.take(outcome.batches)
    assert outcome.status == InputStatus.ACCEPTED and outcome.t_ns == T0_NS + 2 * MS
    for name in ('inj1', 'inj2'):
        assert f.injector(name).stepper.supply_voltage_v == 13.5
        assert f.counters(name)['supply_voltage_changes'] == 1
        assert f.counters(name)['parameter_changes'] == 0
    f.run_to(T0_NS + 40 * MS)
    on = [(t, s.voltage_v) for t, s in f.samples['inj1'] if T0_NS < t < T0_NS + 4 * MS]
    assert {v for t, v in on if t <= T0_NS + 2 * MS} == {12.0}, 'the grid up to the receipt'
    assert {v for t, v in on if t > T0_NS + 2 * MS} == {13.5}, 'the running pulse follows'
    f.command(0.004, 'inj1')
    f.run_to(T0_NS + 80 * MS)
    first, second = f.reports['inj1']
    assert (first.supply_voltage_v, second.supply_voltage_v) == (12.0, 13.5), 'at the start'
    assert first.params_id == second.params_id == params_id(InjectorParams()), \
        'the input is not a parameter'
    assert f.server.params.supply_voltage_v == 12.0 and f.server.supply_voltage_v == 13.5
    assert f.server.summary()[0].values['supply_voltage_v'] == 13.5


def test_a_dip_in_the_dead_time_delays_the_lift_off(feed):
    delays = []
    for dip in (None, 9.0):
        f = feed()
        f.at(T0_NS)
        f.command(0.004)
        f.run_to(T0_NS + 1 * MS)
        assert f.injector().stepper.mode == 0, 'still in the dead time'
        if dip is not None:
            f.take(f.server.supply_voltage(dip).batches)
        f.run_to(T0_NS + 40 * MS)
        (served,) = f.reports['']
        assert served.supply_voltage_v == 12.0
        delays.append(served.report.opening_delay_s)
    assert delays[1] > delays[0] * 1.05


def test_the_supply_input_outlives_restarts_and_yields_to_the_parameter(feed):
    f = feed()
    f.at(T0_NS)
    f.take(f.server.supply_voltage(10.0).batches)
    f.take(f.server.reset())
    assert f.injector().stepper.supply_voltage_v == 10.0, 'a reset keeps the battery'
    f.reconfigure(faults=['stuck_closed'])
    assert f.injector().stepper.supply_voltage_v == 10.0, 'so does a restart with a fault'
    f.reconfigure(faults=[])
    f.reconfigure(supply_voltage_v=14.0)
    f.run_to(T0_NS + 5 * MS)
    assert f.injector().stepper.supply_voltage_v == 14.0, 'the parameter set again: in force'
    assert f.server.supply_voltage(14.02).status.value == 'unchanged'
    f.take(f.server.supply_voltage(9.0).batches)
    f.reconfigure(supply_voltage_v=14.0)  # the same value: still the supply again
    f.run_to(T0_NS + 10 * MS)
    assert f.injector().stepper.supply_voltage_v == 14.0
    assert f.server.supply_voltage_v == 14.0


def test_supply_voltage_deadband_and_range(feed):
    from injector_sim.serving import InputStatus

    f = feed()
    assert f.server.supply_voltage(12.01).status == InputStatus.UNCHANGED
    f.at(T0_NS)
    assert f.server.supply_voltage(-3.0).status == InputStatus.REJECTED
    assert f.server.supply_voltage(float('nan')).status == InputStatus.REJECTED
    assert f.counters()['rejected_supply_voltages'] == 2
    assert f.server.supply_voltage(12.04).status == InputStatus.UNCHANGED
    assert f.server.supply_voltage(12.5).status == InputStatus.ACCEPTED
    assert f.injector().stepper.supply_voltage_v == 12.5
    assert f.server.supply_voltage(12.54).status == InputStatus.UNCHANGED, 'from the input'
    assert f.server.supply_voltage(12.0).status == InputStatus.ACCEPTED
    assert f.injector().stepper.supply_voltage_v == 12.0


def test_the_supply_input_has_one_owner_every_injector_follows(feed):
    f = feed(injector_names=['a', 'b'])
    f.at(T0_NS)
    assert all(i.supply is f.server.supply for i in f.server.injectors)
    f.take(f.server.supply_voltage(10.0).batches)
    f.reconfigure(faults=['a=stuck_closed'])  # restarts a's stepper, not b's
    f.take(f.server.reset())
    f.run_to(T0_NS + 5 * MS)
    assert [i.stepper.supply_voltage_v for i in f.server.injectors] == [10.0, 10.0]
    assert f.server.supply_voltage_v == 10.0
    f.reconfigure(supply_voltage_v=14.0)
    f.run_to(T0_NS + 10 * MS)
    assert f.server.supply_input_v is None
    assert [i.stepper.supply_voltage_v for i in f.server.injectors] == [14.0, 14.0]


def test_a_failure_to_build_the_model_is_a_bug_not_a_rejected_value(feed, monkeypatch):
    from injector_sim.model.automaton.stepper import InjectorModel
    from injector_sim.serving import InputStatus

    def broken(model, volts):
        raise RuntimeError('model building broke')

    f = feed()
    f.at(T0_NS)
    monkeypatch.setattr(InjectorModel, '_build_at_supply', broken)
    assert f.server.supply_voltage(9.0).status == InputStatus.FAILED
    c = f.counters()
    assert c['failed_supply_models'] == 1 and c['rejected_supply_voltages'] == 0
    ((level, text),) = f.logs
    assert level == 'error' and 'RuntimeError: model building broke' in text
    assert 'Traceback' in text
    assert f.server.supply_input_v is None
    assert f.server.supply_voltage_v == f.injector().stepper.supply_voltage_v
    assert 'failed_supply_models' in f.server.summary()[0].rises


# --- reset ------------------------------------------------------------------------------------
def test_reset_seats_the_model_and_clears_counters(feed):
    from injector_sim.model.automaton.stepper import Mode

    f = feed()
    f.at(T0_NS)
    f.command(math.nan)
    f.command(0.005)
    f.server.schedule(T0_NS, [''], [(50 * MS, [0.002])])
    f.run_to(T0_NS + 3 * MS)
    assert f.injector().stepper.mode != Mode.SEATED
    f.take(f.server.reset())
    injector = f.injector()
    (cut,) = f.reports['']
    assert 'report cut by a reset' in cut.report.warnings and cut.counters['commands'] == 2
    assert set(injector.counters.values()) == {0} and injector.scheduled == []
    assert injector.injected_mass_total_kg == 0.0
    f.run_to(T0_NS + 60 * MS)
    assert injector.stepper.mode == Mode.SEATED
    assert max(f.values('current_a')[-50:]) == 0.0, 'nothing runs after the reset'
    assert f.stamps()[-1] == T0_NS + 60 * MS
    assert injector.counters['samples'] == len([t for t in f.stamps() if t > T0_NS + 3 * MS])
    assert f.server.summary()[0].rises == {}
