"""The sample grid on an integer-nanosecond clock, inputs on it, backlog and clock jumps."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from injector_sim.model.automaton.stepper import InjectorStepper, Mode
from injector_sim.model.params import InjectorParams
from injector_sim.serving import InputStatus

REPO = Path(__file__).resolve().parents[2]
MS = 1_000_000
T0_NS = 1_000_000_000


def test_the_core_never_imports_rclpy():
    code = ('import sys, injector_sim.serving, injector_sim.settings; '
            'sys.exit(any(m == "rclpy" or m.startswith("rclpy.") for m in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], cwd=REPO, check=False).returncode == 0


def test_nothing_before_the_clock_starts(feed):
    f = feed()
    assert f.at(0) == [] and f.server.origin_ns is None
    outcome = f.command(0.005)
    assert outcome.status == InputStatus.NO_CLOCK and outcome.batches == []
    assert f.gate(True).status == InputStatus.NO_CLOCK
    assert f.counters()['commands'] == 0 and f.counters()['gate_edges'] == 0
    assert not f.injector().gate
    assert any('clock has not started' in text for _, text in f.logs)
    assert f.server.summary() == []


def test_origin_is_the_first_reading_rounded_down_to_the_period(feed):
    f = feed(publish_rate_hz=400.0)  # 2.5 ms
    f.at(T0_NS + 1_234_567)
    assert f.server.period_ns == 2_500_000
    assert f.server.origin_ns == T0_NS and f.stamps() == [T0_NS]


def test_every_grid_instant_exactly_once_whatever_the_readings(feed):
    f = feed()
    for t_ns in (T0_NS, T0_NS + 1, T0_NS + 999_999, T0_NS + MS, T0_NS + MS, T0_NS + 7 * MS + 5,
                 T0_NS + 7 * MS + 6, T0_NS + 8 * MS, T0_NS + 30 * MS - 1):
        f.at(t_ns)
    assert f.stamps() == [T0_NS + k * MS for k in range(30)]
    assert f.counters()['samples'] == 30 and f.counters()['overruns'] == 0


def test_grid_stamps_do_not_drift(feed):
    f = feed(publish_rate_hz=3000.0)  # 333333.33 ns, rounded to 333333
    f.at(T0_NS)
    f.at(T0_NS + 200 * MS)  # 0.2 s at once: within the backlog
    f.at(T0_NS + 400 * MS - 1)
    period = f.server.period_ns
    origin = f.server.origin_ns
    assert period == 333_333 and origin == T0_NS - 1000
    assert f.stamps() == [origin + k * period for k in range(len(f.stamps()))]
    assert f.stamps()[-1] <= T0_NS + 400 * MS - 1 < f.stamps()[-1] + period
    model_times = [s.t_s for _, s in f.samples['']]
    assert model_times == [k * period / 1e9 for k in range(len(model_times))]
    assert f.counters()['overruns'] == 0


def pulse_run(f, width_s=0.005, offset_ns=MS // 2 + 123) -> int:
    """Clock from 1 s, command at 1.010 s + offset, run to 1.040 s; returns the command ns."""
    f.at(T0_NS)
    f.run_to(T0_NS + 10 * MS)
    f.at(T0_NS + 10 * MS + offset_ns)
    outcome = f.command(width_s)
    assert outcome.status == InputStatus.ACCEPTED and outcome.t_ns == f.clock.t_ns
    f.run_to(T0_NS + 40 * MS)
    return outcome.t_ns


def test_samples_are_the_stepper_states_at_their_stamps(feed):
    f = feed()
    t_cmd = pulse_run(f)
    stamps = f.stamps()
    assert [s for s in stamps if s % MS] == [t_cmd], 'one extra sample at the command instant'
    assert sorted(set(s for s in stamps if s % MS == 0)) == \
        list(range(T0_NS, T0_NS + 41 * MS, MS))
    stepper = InjectorStepper(InjectorParams(), t0_s=0.0)
    expected = []
    for stamp in stamps:
        if stamp == t_cmd:
            stepper.command_pulse((t_cmd - T0_NS) / 1e9, 0.005)
        expected.append(stepper.advance_to((stamp - T0_NS) / 1e9))
    assert [s for _, s in f.samples['']] == expected
    i = stamps.index(t_cmd)
    assert f.values('voltage_v')[i - 1:i + 1] == [0.0, 12.0]
    (served,) = f.reports['']
    assert served.start_ns == t_cmd
    assert served.report.full_close_s == pytest.approx(2.137e-3, abs=2e-6)


def test_a_command_first_publishes_the_grid_up_to_its_instant(feed):
    f = feed()
    f.at(T0_NS)
    f.clock.t_ns = T0_NS + 3 * MS + 400  # the sampler has not run since 1.000 s
    outcome = f.command(0.002)
    (batch,) = outcome.batches
    assert batch.stamps_ns == [T0_NS + MS, T0_NS + 2 * MS, T0_NS + 3 * MS, T0_NS + 3 * MS + 400]
    assert [s.voltage_v for s in batch.samples] == [0.0, 0.0, 0.0, 12.0]
    f.at(T0_NS + 3 * MS + 500)
    assert f.stamps()[-1] == T0_NS + 3 * MS + 400, 'no grid instant due yet'


def test_a_command_on_a_grid_instant_samples_before_and_after(feed):
    """The grid sample shows the state before the input, the input sample (same stamp, after
    it) the state after: the same whether or not the sampler got to the instant first."""
    runs = []
    for sampler_first in (False, True):
        f = feed()
        f.at(T0_NS)
        f.run_to(T0_NS + 5 * MS)
        f.clock.t_ns = T0_NS + 6 * MS
        if sampler_first:
            f.at(T0_NS + 6 * MS)
        f.command(0.005)
        f.run_to(T0_NS + 9 * MS)
        runs.append(f.samples[''])
        stamps = f.stamps()
        i = stamps.index(T0_NS + 6 * MS)
        assert stamps[i + 1] == T0_NS + 6 * MS
        assert f.values('voltage_v')[i:i + 2] == [0.0, 12.0]
    assert runs[0] == runs[1]


def test_merged_and_level_preserving_inputs_make_no_input_sample(feed):
    f = feed()
    f.at(T0_NS)
    f.command(0.005)
    f.at(T0_NS + 2 * MS + 10)
    outcome = f.command(0.005)  # during the pulse: merged, the level does not change
    assert outcome.status == InputStatus.MERGED
    assert f.stamps()[-1] == T0_NS + 2 * MS
    c = f.counters()
    assert c['merged_commands'] == 1 and c['input_samples'] == 1
    assert c['coalesced_input_samples'] == 0
    assert f.gate(False).status == InputStatus.UNCHANGED
    f.run_to(T0_NS + 20 * MS)
    (served,) = f.reports['']
    assert served.report.width_s == pytest.approx(0.00700001, abs=1e-12)
    assert 'command merged with the active pulse' in served.report.warnings
    assert served.counters['merged_commands'] == 1


def test_input_samples_are_coalesced_to_one_per_grid_period(feed):
    """Separate 20 us pulses every 100 us: each is an injection with a report, at most one
    input sample per grid period."""
    f = feed()
    f.at(T0_NS)
    for k in range(1, 101):
        f.clock.t_ns = T0_NS + k * 100_000
        assert f.command(20e-6).status == InputStatus.ACCEPTED
    f.run_to(T0_NS + 20 * MS)
    c = f.counters()
    assert c['commands'] == 100 and c['merged_commands'] == 0
    assert c['input_samples'] + c['coalesced_input_samples'] == 100
    assert c['input_samples'] == 11, 'one in each grid period from 0 to 10 ms'
    assert len(f.reports['']) == 100
    stamps = f.stamps()
    assert stamps == sorted(stamps) and len(stamps) == 21 + 11


def test_command_storm_keeps_the_grid_and_one_interval(feed):
    garbage = (math.nan, math.inf, -math.inf, -1e-3, 0.0, -0.0, 0.2, 1e300, -5e-324)
    f = feed()
    f.at(T0_NS)
    sent = rejected = 0
    for step in range(50):
        f.at(T0_NS + step * MS + 500_000)
        for k in range(30):
            width = garbage[(step + k) % len(garbage)] if k % 3 == 0 else 0.002 + 1e-5 * k
            outcome = f.command(width)
            rejected += outcome.status == InputStatus.REJECTED
            sent += 1
        assert len(f.injector().stepper.schedule.intervals) <= 1
    f.run_to(T0_NS + 80 * MS)
    c = f.counters()
    assert c['rejected_commands'] == rejected == 50 * 10
    assert c['commands'] == sent - rejected and c['merged_commands'] == c['commands'] - 1
    assert c['input_samples'] == 1
    stamps = f.stamps()
    assert stamps == sorted(stamps) and len(stamps) == 81 + 1
    assert all(math.isfinite(x) for _, s in f.samples[''] for x in s)
    (served,) = f.reports['']
    assert 'command merged with the active pulse' in served.report.warnings


@pytest.mark.parametrize('width_s', [math.nan, math.inf, -math.inf, -1.0, 0.0, 0.2, 1e300])
def test_bad_widths_are_rejected_without_reading_the_clock(feed, width_s):
    f = feed()
    outcome = f.command(width_s)  # the clock has not started: rejection comes first
    assert outcome.status == InputStatus.REJECTED and outcome.batches == []
    assert f.counters()['rejected_commands'] == 1 and f.counters()['commands'] == 0
    (level, text), = f.logs
    assert level == 'warning' and 'rejected command' in text
    assert 'max_pulse_width_s=0.1 s' in text


def test_publish_command_sample_off(feed):
    f = feed(publish_command_sample=False)
    pulse_run(f)
    assert all(s % MS == 0 for s in f.stamps())
    assert f.counters()['input_samples'] == 0


def test_gate_drives_like_a_command(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    assert f.gate(True).status == InputStatus.ACCEPTED
    assert f.gate(True).status == InputStatus.UNCHANGED
    f.run_to(T0_NS + 10 * MS)
    f.gate(False)
    f.run_to(T0_NS + 30 * MS)
    assert f.counters()['gate_edges'] == 2 and f.counters()['input_samples'] == 2
    (served,) = f.reports['']
    assert served.report.width_s == pytest.approx(0.005, abs=1e-12)
    assert served.report.opening_delay_s == pytest.approx(2.170e-3, abs=2e-6)
    assert served.start_ns == T0_NS + 5 * MS


def test_backlog_skips_the_oldest_and_counts(feed):
    f = feed(max_backlog_s=0.05)
    f.at(T0_NS)
    f.command(0.005)
    f.at(T0_NS + 1000 * MS)  # one second at once
    c = f.counters()
    assert c['overruns'] == 1 and c['skipped_samples'] == 1000 - 50
    assert f.stamps()[-50:] == list(range(T0_NS + 951 * MS, T0_NS + 1001 * MS, MS))
    assert f.stamps()[:-50] == [T0_NS, T0_NS], 'the grid and the input sample at 1 s'
    # The model advanced exactly through the skipped instants: the pulse was reported.
    (served,) = f.reports['']
    assert served.report.full_close_s == pytest.approx(2.137e-3, abs=2e-6)
    assert served.counters['overruns'] == 1 and served.counters['skipped_samples'] == 950
    assert any('fell behind by 1000.0 ms: skipping 950 samples' in t for _, t in f.logs)
    assert c['fast_forwards'] == 0


def test_forward_jump_is_fast_forwarded_onto_the_exact_trajectory(feed):
    """+30 s with the gate held on and peak_hold (one step per PWM edge): skipped (overrun),
    fast-forwarded (restart 1 s before the end of the jump with the same inputs, PWM phase
    kept), and on the exact trajectory after."""
    f = feed(InjectorParams(driver='peak_hold'))
    f.at(T0_NS)
    f.run_to(T0_NS + 3 * MS)
    t_gate_ns = T0_NS + 3 * MS + 123_457
    f.clock.t_ns = t_gate_ns
    f.gate(True)
    f.run_to(T0_NS + 20 * MS)
    jump_ns = T0_NS + 20 * MS + 30_000 * MS
    f.at(jump_ns)
    f.run_to(jump_ns + 5 * MS)
    c = f.counters()
    assert c['overruns'] == 1 and c['fast_forwards'] == 1
    assert c['skipped_samples'] == 30_000 - 250  # max_backlog_s 0.25 s is published
    tail = [(t, s) for t, s in f.samples[''] if t > jump_ns - 250 * MS]
    assert [t for t, _ in tail] == list(range(jump_ns - 249 * MS, jump_ns + 6 * MS, MS))
    exact = InjectorStepper(InjectorParams(driver='peak_hold'), t0_s=0.0)
    exact.set_gate((t_gate_ns - T0_NS) / 1e9, True)
    for t_ns, sample in tail:
        want = exact.advance_to((t_ns - T0_NS) / 1e9)
        assert sample.lift_m == pytest.approx(want.lift_m, abs=1e-12)
        assert sample.current_a == pytest.approx(want.current_a, abs=1e-9)
    assert min(s.lift_m for _, s in tail) == pytest.approx(0.4e-3), 'held open by the PWM'
    (cut,) = f.reports['']
    assert 'report cut by a forward clock jump (fast-forwarded)' in cut.report.warnings
    assert cut.start_ns == t_gate_ns


def test_pulses_inside_a_fast_forward_are_counted(feed):
    """A node starved beyond ``max_catch_up_s``: scheduled injections that start and end in
    the stretch it does not integrate have no report, each counted (``skipped_pulses``), so
    every injection received is a pulse, merged, rejected or skipped."""
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    starts_ms = (100, 300, 500, 700, 900)
    outcome = f.server.schedule(T0_NS, [''], [(t * MS, [0.002]) for t in starts_ms])
    f.take(outcome.batches)
    f.at(T0_NS + 3000 * MS)  # skipped to 2.75 s, restarted 1 s before: after every pulse
    c = f.counters()
    assert c['fast_forwards'] == 1 and c['scheduled_commands'] == 5
    assert (c['pulses'], c['skipped_pulses']) == (0, 5)
    assert f.server.summary()[0].rises['skipped_pulses'] == 5


def test_huge_forward_jump_restarts_near_its_end(feed):
    """+1 h with the gate on and peak_hold: integrating through would be 7.2 million PWM edges;
    the model restarts max_catch_up_s before the end of the jump instead."""
    f = feed(InjectorParams(driver='peak_hold'))
    f.at(T0_NS)
    f.gate(True)
    f.run_to(T0_NS + 10 * MS)
    f.at(T0_NS + 3600 * 10**9)
    injector = f.injector()
    assert injector.counters['fast_forwards'] == 1
    stepper = injector.stepper
    assert stepper.t_s == pytest.approx(3600.0) and stepper.mode == Mode.OPEN
    (in_progress,) = stepper.finish()
    restart_s = 3600.0 - 0.25 - 1.0  # the backlog is published, 1 s before it integrated
    pwm_period_s = stepper.model.pwm.period_s
    assert restart_s - pwm_period_s < in_progress.start_s <= restart_s + 1e-9


def test_clock_jumping_back_restarts_seated(feed):
    """A bag replayed in a loop: the clock goes back mid-pulse. The model restarts seated at
    the new reading; the open pulse is reported (stamped on the clock it started on)."""
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    f.clock.t_ns = T0_NS + 5 * MS + 300
    t_cmd = f.command(0.010).t_ns
    f.run_to(T0_NS + 9 * MS)
    injector = f.injector()
    assert injector.stepper.mode != Mode.SEATED
    back_ns = T0_NS - 500 * MS + 77
    f.at(back_ns)
    assert injector.counters['clock_resets'] == 1
    assert f.server.origin_ns == back_ns - 77 and injector.stepper.t_s == 0.0
    assert injector.stepper.mode == Mode.SEATED and injector.stepper.level == 0
    f.run_to(back_ns + 20 * MS)
    stamps = f.stamps()
    after = stamps[stamps.index(back_ns - 77):]
    assert after == list(range(back_ns - 77, back_ns - 77 + 21 * MS, MS))
    assert all(s.lift_m == 0.0 and s.current_a == 0.0 for _, s in f.samples[''][-21:])
    (served,) = f.reports['']
    assert 'report cut by the clock jumping back' in served.report.warnings
    assert served.start_ns == t_cmd
    assert served.counters['clock_resets'] == 0, 'issued before the reset was counted'
    assert any('clock jumped back' in text for _, text in f.logs)


def test_several_injectors_are_independent(feed):
    f = feed(injector_names=['inj1', 'inj2'])
    f.at(T0_NS)
    f.command(0.005, 'inj1')
    f.run_to(T0_NS + 20 * MS)
    assert max(f.values('lift_m', 'inj1')) == pytest.approx(4e-4)
    assert max(f.values('lift_m', 'inj2')) == 0.0
    assert f.stamps('inj2') == list(range(T0_NS, T0_NS + 21 * MS, MS))
    assert len(f.reports['inj1']) == 1 and f.reports['inj2'] == []
    assert [i.label for i in f.server.injectors] == ['/injector/inj1', '/injector/inj2']


def test_the_same_clock_readings_give_identical_outputs(feed):
    runs = []
    for _ in range(2):
        f = feed()
        pulse_run(f)
        runs.append((f.samples[''], [r.report for r in f.reports['']]))
    assert runs[0] == runs[1]
