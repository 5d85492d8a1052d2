"""bench_node.command_latencies: commands paired with their own pulse by the node's clock."""

import pytest

from injector_sim.analysis.bench_node import LATENCIES, command_latencies

MS = 1_000_000


def test_a_probe_that_lags_still_pairs_each_command_with_its_pulse():
    # Two commands 20 ms apart (monotonic and wall clock 1000 s apart); the node publishes the
    # rise 1 ms after each (voltage, then current at the same instant, an off-grid joint_state
    # stamp); the probe receives everything 300 ms late, so both pulses arrive after the second
    # command was sent.
    wall0, lag = 1000_000 * MS, 300 * MS
    sent = [(0, wall0), (20 * MS, wall0 + 20 * MS)]
    voltages, currents, joints = [], [], []
    for t in range(0, 40 * MS, MS // 2):
        on = any(s <= t - MS <= s + 4 * MS for s, _ in sent)  # 5 ms pulses, 1 ms late
        voltages.append((t + lag, 12.0 if on else 0.0, wall0 + t))
        currents.append((t + lag + 1000, wall0 + t + 1000))
        joints.append((t + lag + 2000, wall0 + t))  # every other stamp off the 1 ms grid
    out = command_latencies(sent, voltages, currents, joints)
    assert out['voltage_published'] == pytest.approx([1.0, 1.0])
    assert out['voltage_received'] == pytest.approx([301.0, 301.0])
    assert out['current_received'] == pytest.approx([301.001, 301.001])
    assert out['joint_state_received'] == pytest.approx([300.502, 300.502])


def test_a_command_without_a_pulse_is_left_out():
    out = command_latencies([(0, 0)], [(MS, 0.0, MS)], [], [])
    assert LATENCIES and out == {k: [] for k in LATENCIES}


@pytest.mark.parametrize('measure', ['measure_simulate_cli', 'measure_simulate_warm'])
def test_simulate_rows_subtract_the_one_pulse_run(measure):
    """``bench``'s ``simulate --json`` rows: the verb as processes interleaved with a one-pulse
    run (``measure_simulate_cli``), or its ``main`` called in one warm process with its CPU
    clock around each call (``measure_simulate_warm``); each reports the simulated seconds the
    longer train adds per CPU second it adds (no bound on either: the machine's load moves
    both)."""
    from injector_sim.analysis import bench

    row = getattr(bench, measure)(None, pulses=3, **(
        {'pairs': 1} if measure == 'measure_simulate_cli' else {'repeats': 1}))
    assert row['pulses'] == 3 and row['pairs'] == 1
    assert row['cpu_s'] > 0.0 and row['one_pulse_cpu_s'] > 0.0
    added_s = row['cpu_s'] - row['one_pulse_cpu_s']
    assert row['added_cpu_s'] == pytest.approx(added_s)
    if added_s > 0.0:
        assert row['real_time_factor'] == pytest.approx(2 * bench.SIMULATE_PERIOD_S / added_s)
    else:  # start-up spread beyond what two more pulses cost: no factor
        assert row['real_time_factor'] is None


def test_simulate_row_takes_the_median_of_the_pairs_and_their_range():
    from injector_sim.analysis.bench import simulate_cli_row

    row = simulate_cli_row(1001, ones_s=[1.0, 1.3, 0.9, 1.1, 1.2],
                           manys_s=[1.05, 1.28, 0.95, 1.14, 1.24])
    assert row['added_cpu_s'] == pytest.approx(0.04)
    assert (row['added_cpu_least_s'], row['added_cpu_most_s']) == pytest.approx((-0.02, 0.05))
    assert row['real_time_factor'] == pytest.approx(20.0 / 0.04)
    assert row['real_time_factor_least'] == pytest.approx(20.0 / 0.05)
    assert row['real_time_factor_most'] is None  # a pair that added no CPU bounds nothing
    assert row['one_pulse_cpu_s'] == pytest.approx(1.1)
    assert row['one_pulse_cpu_spread_s'] == pytest.approx(0.4)
