"""`python -m injector_sim bench` against the installed node: it runs, the node exits cleanly
and every latency is measured. Nothing about the numbers is asserted (machine load moves them);
they are printed (pytest -s)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_bench_verb_measures_the_installed_node(installed_ws, ros_env, tmp_path):
    env = {**ros_env, 'INJECTOR_SIM_ROS_DOMAIN_ID': ros_env['ROS_DOMAIN_ID']}  # the test's
    proc = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'bench', '--seconds', '0.05',
         '--reference-seconds', '0.02', '--node-seconds', '1', '--node-injectors', '2',
         '--node-listen-all', '--node-arg', '-p batch_rate_hz:=200.0', '--install',
         str(installed_ws), '--node-log-dir', str(tmp_path), '--json'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (row,) = json.loads(proc.stdout)['node']
    print(json.dumps({k: v for k, v in row.items() if k != 'node_log_tail'}, indent=1))
    assert row['node_exit_code'] == 0, row['node_log_tail']
    assert row['commands'] == 2 * row['latency_commands'] > 0
    assert row['node_args'] == ['-p batch_rate_hz:=200.0'] and row['listen_all']
    assert all(stats['n'] > 0 for stats in row['latency_ms'].values()), row['latency_ms']
    assert 'Traceback' not in (tmp_path / 'node_2.log').read_text()
