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
def test_supply_voltage_applies_when_seated_and_reports_say_so(feed):
    from injector_sim.serving import InputStatus

    f = feed(injector_names=['inj1', 'inj2'])
    f.at(T0_NS)
    f.command(0.004, 'inj1')
    f.run_to(T0_NS + 2 * MS)
    outcome = f.server.supply_voltage(13.5)
    f.take(outcome.batches)
    assert outcome.status == InputStatus.ACCEPTED
    assert f.injector('inj2').stepper.params.supply_voltage_v == 13.5, 'idle: at once'
    assert f.injector('inj1').stepper.params.supply_voltage_v == 12.0, 'pulse keeps its own'
    f.run_to(T0_NS + 40 * MS)
    assert f.injector('inj1').stepper.params.supply_voltage_v == 13.5
    f.command(0.004, 'inj1')
    f.run_to(T0_NS + 80 * MS)
    assert [r.supply_voltage_v for r in f.reports['inj1']] == [12.0, 13.5]
    assert f.counters('inj1')['supply_voltage_changes'] == 1
    assert f.server.params.supply_voltage_v == 13.5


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
    assert f.injector().stepper.params.supply_voltage_v == 12.5


# --- reset ------------------------------------------------------------------------------------
def test_reset_seats_the_model_and_clears_counters(feed):
    from injector_sim.model.stepper import Mode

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
