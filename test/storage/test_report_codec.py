"""A pulse report through its wire form (``KeyValue`` strings) and back."""

import random

import pytest

from injector_sim.model.automaton.reports import PulseReport
from injector_sim.stamps import NS_PER_S
from injector_sim.storage.report_codec import (
    NOT_AVAILABLE,
    REPORT_COUNTERS,
    REPORT_FIELDS,
    REPORT_NUMBER_FIELDS,
    decode_report_values,
    parse_stamp,
    report_values,
    stamp_text,
    value_text,
)


def _wire(values: dict) -> dict[str, str]:
    return {k: value_text(v) for k, v in values.items()}


def _nine_digits(value: float | None) -> float | None:
    return None if value is None else float(f'{value:.9g}')


@pytest.mark.parametrize('t_ns', [0, 1, NS_PER_S - 1, NS_PER_S, 1_765_000_000_123_456_789,
                                  2**31 * NS_PER_S - 1])
def test_stamp_text_is_exact(t_ns):
    text = stamp_text(t_ns)
    assert parse_stamp(text) == t_ns
    assert text.split('.')[1] == f'{t_ns % NS_PER_S:09d}'


def test_a_report_comes_back_as_it_went():
    rng = random.Random(7)
    for _ in range(50):
        report = PulseReport(
            start_s=rng.uniform(0.0, 100.0), width_s=rng.uniform(1e-4, 0.02),
            opening_delay_s=rng.choice([None, rng.uniform(1e-4, 3e-3)]),
            opening_time_s=rng.choice([None, rng.uniform(1e-4, 3e-3)]),
            full_open_s=rng.choice([None, rng.uniform(1e-3, 5e-3)]),
            full_close_s=rng.choice([None, rng.uniform(1e-3, 5e-3)]),
            max_lift_m=rng.uniform(0.0, 4e-4), peak_current_a=rng.uniform(0.0, 5.0),
            injected_mass_kg=rng.uniform(0.0, 1e-5),
            warnings=rng.choice([[], ['no full opening'], ['a', 'b']]),
            stop_bounces=rng.randrange(3), seat_bounces=rng.randrange(3))
        origin_ns = rng.randrange(0, 10**18)
        served = {'lateness_s': rng.choice([None, 0.0, rng.uniform(0, 1e-3)]),
                  'supply_voltage_v': rng.uniform(6.0, 16.0), 'params_id': 'a1b2c3d4'}
        counters = {name: rng.randrange(10**6) for name in REPORT_COUNTERS}
        values = report_values(report, origin_ns, served)
        back = decode_report_values(_wire({**values, **counters}))

        assert back['start_stamp_ns'] == origin_ns + round(report.start_s * NS_PER_S)
        for name in REPORT_NUMBER_FIELDS:
            assert back[name] == _nine_digits(getattr(report, name)), name
        assert back['warnings'] == '; '.join(report.warnings)
        assert back['lateness_s'] == _nine_digits(served['lateness_s'])
        assert back['supply_voltage_v'] == _nine_digits(served['supply_voltage_v'])
        assert back['params_id'] == 'a1b2c3d4'
        assert {name: back[name] for name in REPORT_COUNTERS} == counters


def test_every_report_field_is_on_the_wire():
    values = report_values(PulseReport(start_s=0.0))
    assert set(REPORT_FIELDS) <= set(values)
    assert values['opening_delay_s'] is None
    assert _wire(values)['opening_delay_s'] == NOT_AVAILABLE


def test_missing_served_fields_and_counters_decode_as_absent():
    back = decode_report_values(_wire(report_values(PulseReport(start_s=1.0))))
    assert back['lateness_s'] is None and back['params_id'] is None
    assert not set(REPORT_COUNTERS) & set(back)


def test_an_unknown_served_field_is_refused():
    with pytest.raises(ValueError, match='not a served report field'):
        report_values(PulseReport(start_s=0.0), 0, {'colour': 'red'})
