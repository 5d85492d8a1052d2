"""Parameter and fault changes, counters and summaries, the validator of the settings."""

from __future__ import annotations

import math

import pytest

from injector_sim.model.automaton.stepper import InjectorStepper, Mode
from injector_sim.model.params import InjectorParams, ParameterError
from injector_sim.serving import COUNTERS, SERVING_SETTINGS, RateLimitedLog, resolve_settings
from injector_sim.serving.injector import SETTLED_CURRENT_A
from injector_sim.serving.settings import DEFAULT_SETTINGS

MS = 1_000_000
T0_NS = 1_000_000_000


# --- parameters: validated together, applied when seated ---------------------------------
def test_parameters_apply_at_once_when_idle(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 2 * MS)
    f.reconfigure(supply_voltage_v=24.0)
    injector = f.injector()
    assert injector.stepper.params.supply_voltage_v == 24.0
    assert injector.pending_params is None and injector.counters['parameter_changes'] == 1
    f.command(0.002)
    assert f.values('voltage_v')[-1] == 24.0


def test_parameters_wait_until_seated_and_settled(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.005)
    f.run_to(T0_NS + 2 * MS)
    assert f.reconfigure(supply_voltage_v=24.0) == []
    injector = f.injector()
    assert injector.pending_params.supply_voltage_v == 24.0
    assert injector.stepper.params.supply_voltage_v == 12.0
    assert f.server.summary()[0].values['pending_parameters'] is True
    f.run_to(T0_NS + 4 * MS)
    assert f.values('voltage_v')[-1] == 12.0, 'the running pulse keeps its parameters'
    f.run_to(T0_NS + 30 * MS)
    assert injector.stepper.params.supply_voltage_v == 24.0
    assert injector.pending_params is None and injector.counters['parameter_changes'] == 1
    assert f.stamps() == sorted(f.stamps())
    assert sorted(set(f.stamps())) == [T0_NS] + list(range(T0_NS + MS, T0_NS + 31 * MS, MS)), \
        'the grid continues without a gap'
    (served,) = f.reports['']
    assert served.report.full_close_s == pytest.approx(2.137e-3, abs=2e-6)
    f.command(0.005)
    assert f.values('voltage_v')[-1] == 24.0


def test_the_swap_waits_for_seated_and_settled(feed):
    """Freewheeling, the current decays for tens of ms after the plunger seated: the swap
    waits for it (a new stepper starts without current)."""
    params = InjectorParams(driver='freewheel')
    f = feed(params)
    f.at(T0_NS)
    f.command(0.005)
    f.run_to(T0_NS + 2 * MS)
    f.reconfigure(supply_voltage_v=24.0)
    injector = f.injector()
    while injector.pending_params is not None:
        assert f.clock.t_ns < T0_NS + 500 * MS
        f.at(f.clock.t_ns + MS)
    t_swap_s = injector.stepper.t_s
    reference = InjectorStepper(params, t0_s=0.0)
    reference.command_pulse(0.0, 0.005)
    previous = reference.advance_to(t_swap_s - 1e-3)
    at_swap = reference.advance_to(t_swap_s)
    assert at_swap.mode == Mode.SEATED and abs(at_swap.current_a) <= SETTLED_CURRENT_A
    assert previous.mode == Mode.SEATED and abs(previous.current_a) > SETTLED_CURRENT_A
    assert t_swap_s > 0.02, 'well after the plunger seated'


BAD_CHANGES = [
    {'supply_voltage_v': math.nan}, {'stroke_m': 0.0}, {'stroke_m': 'abc'}, {'stroke_m': True},
    {'driver': 'bogus'}, {'kinetic_friction_coefficient': 0.9}, {'inlet_pressure_pa': 9e5},
    {'max_pulse_width_s': math.nan}, {'max_pulse_width_s': 'long'}, {'max_backlog_s': -1.0},
    {'max_backlog_s': 0.0}, {'publish_command_sample': 3}, {'publish_rate_hz': 10.0},
    {'qos_depth': 5}, {'faults': ['melted']}, {'faults': ['nobody=open_coil']},
    {'supply_voltage_v': 24.0, 'stroke_m': -1.0}, {'max_backlog_s': 0.1, 'faults': ['melted']},
]
"""NaN, range, type, choice, consistency, read-only, faults; valid ones with invalid ones."""


def test_invalid_changes_are_rejected_and_change_nothing(feed):
    """Rejected with a reason, and parameters, stepper, counters and every later output are
    as in a run without the calls (bit for bit)."""
    runs = []
    for with_bad_changes in (False, True):
        f = feed()
        f.at(T0_NS)
        f.command(0.005)
        f.run_to(T0_NS + 2 * MS)  # mid-pulse
        server, injector = f.server, f.injector()

        def state(server=server, injector=injector):
            s = injector.stepper
            return (server.params, dict(server.settings),
                    injector.pending_params, injector.fault, id(s), s.t_s, s.mode,
                    s.schedule.intervals, dict(injector.counters))

        if with_bad_changes:
            before = state()
            for changes in BAD_CHANGES:
                with pytest.raises(ParameterError):
                    server.reconfigure(changes)
                assert state() == before, changes
            assert server.reconfigure({'use_sim_time': True}) == [], 'not ours: ignored'
        f.run_to(T0_NS + 20 * MS)
        runs.append((f.samples[''], [(r.report, r.counters) for r in f.reports['']]))
    assert runs[0] == runs[1]


def test_limits_change_at_once(feed):
    f = feed()
    f.at(T0_NS)
    f.reconfigure(max_pulse_width_s=0.01, max_backlog_s=0.01, publish_command_sample=False)
    assert f.command(0.02).status.value == 'rejected'
    f.command(0.005)
    assert f.stamps() == [T0_NS], 'no input sample'
    f.at(T0_NS + 100 * MS)
    assert f.counters()['skipped_samples'] == 90


# --- faults: at once ------------------------------------------------------------------------
def test_faults_apply_at_once(feed):
    f = feed(injector_names=['a', 'b'], faults=['b=stuck_closed'])
    a, b = f.injector('a'), f.injector('b')
    assert (a.fault, b.fault) == ('none', 'stuck_closed')
    assert b.counters['fault_changes'] == 1 and a.counters['fault_changes'] == 0
    assert ('warning', '/injector/b: fault stuck_closed: plunger seized on the seat: current '
            'rises as an RL circuit, no lift, no flow') in f.logs
    f.at(T0_NS)
    f.command(0.005, 'a')
    f.command(0.005, 'b')
    f.run_to(T0_NS + 25 * MS)
    assert max(f.values('lift_m', 'a')) == pytest.approx(0.4e-3)
    assert max(f.values('lift_m', 'b')) == 0.0
    assert f.reports['b'][0].report.injected_mass_kg == 0.0
    f.command(0.010, 'b')
    f.run_to(T0_NS + 27 * MS)
    batches = f.reconfigure(faults=['a=stuck_open'])
    assert (a.fault, b.fault) == ('stuck_open', 'none')
    (closed,) = [batch for batch in batches if batch.injector is b]
    assert len(closed.reports) == 1, 'the report in progress is closed at once'
    f.run_to(T0_NS + 28 * MS)
    assert f.values('lift_m', 'a')[-1] == pytest.approx(0.4e-3)


def test_a_fault_change_applies_pending_parameters(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.005)
    f.run_to(T0_NS + 2 * MS)
    f.reconfigure(supply_voltage_v=24.0)
    injector = f.injector()
    assert injector.pending_params is not None
    f.reconfigure(faults=['open_coil'])
    assert injector.pending_params is None and injector.params.supply_voltage_v == 24.0
    assert injector.stepper.params.supply_voltage_v == 24.0
    assert injector.stepper.params.coil_resistance_ohm == 1e7
    assert injector.counters['parameter_changes'] == 1


# --- counters and summaries -------------------------------------------------------------------
def test_reports_carry_the_counters_as_of_their_issue(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.0005)
    f.command(math.nan)
    f.run_to(T0_NS + 10 * MS)
    f.command(0.005)
    f.run_to(T0_NS + 30 * MS)
    short, full = f.reports['']
    assert short.counters == {'commands': 1, 'merged_commands': 0, 'rejected_commands': 1,
                              'overruns': 0, 'skipped_samples': 0, 'fast_forwards': 0,
                              'clock_resets': 0}
    assert 'pulse too short to open' in short.report.warnings
    assert full.counters['commands'] == 2
    c = f.counters()
    assert c['pulses'] == 2 and c['warned_pulses'] == 1


def test_summary_rises_are_since_the_previous_summary(feed):
    f = feed()
    f.at(T0_NS)
    (first,) = f.server.summary()
    assert first.rises == {} and first.name == '' and first.label == '/injector'
    assert list(first.values) == ['mode', 'fault', 'model_time_s', 'gate',
                                  'pending_parameters', 'pending_scheduled', 'last_lateness_s',
                                  'max_lateness_s', 'min_schedule_margin_s',
                                  'injected_mass_total_kg', 'supply_voltage_v',
                                  'params_id', *COUNTERS]
    f.command(-1.0)
    f.command(math.inf)
    f.command(0.005)
    f.at(T0_NS + 3 * MS)
    f.command(0.005)  # merged
    (second,) = f.server.summary()
    assert second.rises == {'rejected_commands': 2, 'merged_commands': 1}
    assert second.values['mode'] == 'moving' and second.values['commands'] == 2
    assert second.values['model_time_s'] == 0.003
    f.at(T0_NS + 4 * MS)
    (third,) = f.server.summary()
    assert third.rises == {}


# --- the settings' declarations and their one validator --------------------------------------
@pytest.mark.parametrize(('changes', 'message'), [
    ({'max_pulse_width_s': 0.0},
     'max_pulse_width_s=0.0 is not allowed: expected a finite number > 0 and <= 3600'),
    ({'max_backlog_s': math.nan}, 'max_backlog_s=nan is not allowed'),
    ({'max_catch_up_s': 3601.0}, '<= 3600'),
    ({'publish_rate_hz': 0.5}, 'expected a finite number >= 1 and <= 100000'),
    ({'qos_depth': 5.0}, 'qos_depth=5.0 is not allowed: expected an integer >= 1'),
    ({'qos_depth': True}, 'qos_depth=True is not allowed'),
    ({'publish_command_sample': 3}, 'expected true or false'),
    ({'injector_names': ['a', 'a']}, 'names must be unique'),
    ({'injector_names': ['1a']}, "'1a' is not a valid name"),
    ({'injector_names': 'a'}, 'expected a list of strings'),
    ({'faults': ['melted']}, "names unknown fault 'melted'"),
    ({'faults': ['c=stuck_open'], 'injector_names': ['a']}, 'names no injector of this node'),
    ({'faults': ['a=stuck_open']}, 'names no injector'),
    ({'bogus': 1}, "unknown setting 'bogus'"),
])
def test_invalid_settings_are_named(changes, message):
    with pytest.raises(ParameterError) as error:
        resolve_settings(changes)
    assert message in str(error.value)


def test_bounds_are_inclusive_unless_declared_exclusive():
    for name, setting in SERVING_SETTINGS.items():
        setting.check(name, setting.default)
        if setting.minimum is None:
            continue
        low = setting.kind(setting.minimum)
        if setting.exclusive_minimum:
            with pytest.raises(ParameterError, match=f'> {setting.minimum:g}'):
                setting.check(name, low)
        else:
            setting.check(name, low)
        setting.check(name, setting.kind(setting.maximum))
    resolve_settings({'publish_rate_hz': 1.0, 'qos_depth': 1, 'diagnostics_period_s': 0.01})


def test_read_only_settings_keep_their_value_at_runtime():
    with pytest.raises(ParameterError, match='publish_rate_hz is read-only'):
        resolve_settings({'publish_rate_hz': 10.0}, base=DEFAULT_SETTINGS)
    assert resolve_settings({'publish_rate_hz': 1000.0}, base=DEFAULT_SETTINGS) == \
        DEFAULT_SETTINGS
    assert resolve_settings({'publish_rate_hz': 10.0})['publish_rate_hz'] == 10.0


def test_startup_and_runtime_use_the_same_validator(feed):
    with pytest.raises(ParameterError, match='max_backlog_s=0.0 is not allowed'):
        feed(max_backlog_s=0.0)
    f = feed()
    with pytest.raises(ParameterError, match='max_backlog_s=0.0 is not allowed'):
        f.reconfigure(max_backlog_s=0.0)


def test_rate_limited_log_formats_only_what_it_logs():
    lines, now = [], [0.0]
    log = RateLimitedLog(lambda level, text: lines.append((level, text)), clock=lambda: now[0])
    formatted = []

    def message(text):
        return lambda: formatted.append(text) or text

    log.throttled('a', message('a1'))
    log.throttled('a', message('a2'))
    log.throttled('b', message('b1'), level='error')
    now[0] = 1.0
    log.throttled('a', message('a3'))
    log('info', 'always')
    assert lines == [('warning', 'a1'), ('error', 'b1'), ('warning', 'a3'), ('info', 'always')]
    assert formatted == ['a1', 'b1', 'a3']
