"""`python -m injector_sim bench` against the installed node: it runs, the node exits cleanly
and every latency is measured. Nothing about the numbers is asserted (machine load moves them);
they are printed (pytest -s)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TIMEOUT_S = 900
"""A bench run takes 1-2 min on a quiet machine and several times that on a loaded CI machine
(seen past 180 s): generous, it costs nothing when the bench is quick."""


def test_bench_verb_measures_the_installed_node(installed_ws, ros_env, tmp_path, repo_root):
    """As README writes it: ``.venv/bin/python -m injector_sim bench`` in the clone, the
    workspace not sourced (no PYTHONPATH, no AMENT_PREFIX_PATH): the node still starts."""
    env = {k: v for k, v in ros_env.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['INJECTOR_SIM_ROS_DOMAIN_ID'] = ros_env['ROS_DOMAIN_ID']  # the test's
    proc = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'bench', '--seconds', '0.05',
         '--reference-seconds', '0.02', '--workload-seconds', '0.05',
         '--workload-reference-seconds', '0.02', '--node-seconds', '1', '--node-injectors', '2',
         '--node-listen-all', '--node-arg', '-p batch_rate_hz:=200.0', '--no-startup',
         '--simulate-pulses', '0',
         '--install',
         str(installed_ws), '--node-log-dir', str(tmp_path), '--json'],
        cwd=repo_root, env=env, capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = json.loads(proc.stdout)
    assert {(r['model'], r['workload']) for r in results['workloads']} == {
        (m, w) for m in ('paper', 'extended')
        for w in ('paper_train', 'ecu_closed_loop', 'characterize_sweep')}
    (row,) = results['node']
    print(json.dumps({k: v for k, v in row.items() if k != 'node_log_tail'}, indent=1))
    assert row['node_exit_code'] == 0, row['node_log_tail']
    assert row['commands'] == 2 * row['latency_commands'] > 0
    assert row['node_args'] == ['-p batch_rate_hz:=200.0'] and row['listen_all']
    assert all(stats['n'] > 0 for stats in row['latency_ms'].values()), row['latency_ms']
    assert 'Traceback' not in (tmp_path / 'node_2.log').read_text()


def test_bench_scaling_table_measures_node_and_floor(installed_ws, ros_env, tmp_path):
    """The scaling table's runs, short and with one injector: every row measured, processes
    exit 0, the counters read from the node's (and the floor's) own status."""
    env = {**ros_env, 'INJECTOR_SIM_ROS_DOMAIN_ID': ros_env['ROS_DOMAIN_ID']}
    proc = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'bench', '--seconds', '0.05',
         '--reference-seconds', '0.02', '--workload-seconds', '0', '--node-seconds', '0',
         '--simulate-pulses', '0', '--scaling',
         '--scaling-injectors', '1', '--scaling-subscriptions', 'lazy,signals',
         '--scaling-seconds', '1', '--install', str(installed_ws), '--node-log-dir',
         str(tmp_path), '--json'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(proc.stdout)['scaling']
    for row in rows:
        print(json.dumps({k: v for k, v in row.items() if k != 'log_tails'}))
    assert [(r['layout'], r['subscription']) for r in rows] == [
        ('node', 'lazy'), ('node', 'signals'), ('rclpy floor', 'signals')]
    for row in rows:
        assert row['ready'] and row['counted'] and row['exit_codes'] == [0], row['log_tails']
        assert row['injectors'] == row['processes'] == 1
        assert row['samples_per_s'] > 0
        assert row['messages_per_s'] == row['samples_per_s'] * len(row['topics'])
        assert (row['lag_ms']['n'] > 0) == (row['subscription'] == 'signals')
        assert 'Traceback' not in ''.join(row['log_tails'])
    node_lazy, node_signals, floor = rows
    assert node_lazy['topics'] == [] and node_signals['topics'] == floor['topics'] == ['signals']
    assert node_lazy['skipped_samples'] >= 0 and node_signals['skipped_samples'] >= 0
    assert floor['skipped_samples'] is None and floor['commands'] == 0
    assert node_lazy['commands'] > 0 and node_signals['commands'] > 0


def test_scaling_runs_split_the_large_counts_into_processes():
    from injector_sim.analysis import bench_scaling
    from injector_sim.verbs.bench import _scaling_runs

    assert bench_scaling.process_layout(5, 2) == [['inj1', 'inj2'], ['inj3', 'inj4'], ['inj5']]
    assert bench_scaling.process_layout(3) == [['inj1', 'inj2', 'inj3']]
    args = argparse.Namespace(scaling_injectors='8,16', scaling_subscriptions='lazy,all',
                              scaling_split=8, scaling_floor=True)
    runs = [(r['layout'], r['injectors'], r['subscription'], r['processes'])
            for r in _scaling_runs(args)]
    assert runs == [('node', 8, 'lazy', 1), ('node', 8, 'all', 1), ('node', 16, 'lazy', 1),
                    ('node', 16, 'all', 1), ('node', 16, 'lazy', 2), ('node', 16, 'all', 2),
                    (bench_scaling.FLOOR, 8, 'all', 1), (bench_scaling.FLOOR, 16, 'all', 1)]
    with pytest.raises(ValueError, match='unknown subscription'):
        _scaling_runs(argparse.Namespace(**{**vars(args), 'scaling_subscriptions': 'every'}))
