"""`bench --startup` against the installed node: for each packaged preset, the cold and the
warm starts reach a first sample and the node exits cleanly. The times are printed (pytest
-s), not asserted (machine load)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from injector_sim.analysis.startup import each_run
from injector_sim.warm_up import preset_names

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_bench_startup_rows_reach_a_first_sample(installed_ws, ros_env, tmp_path):
    env = {**ros_env, 'INJECTOR_SIM_ROS_DOMAIN_ID': ros_env['ROS_DOMAIN_ID']}
    proc = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'bench', '--seconds', '0.05',
         '--reference-seconds', '0.02', '--workload-seconds', '0', '--node-seconds', '0',
         '--startup', '--install', str(installed_ws), '--json'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    startup = json.loads(proc.stdout)['startup']
    runs = list(each_run(startup))
    print(json.dumps([(preset, key, run['first_sample_s'], run['node_cpu_s'])
                      for preset, key, run in runs]))
    assert list(startup) == list(preset_names())
    assert [(preset, key) for preset, key, _ in runs] == [
        (preset, key) for preset in preset_names() for key in ('cold', 'warm', 'warm')]
    for preset, key, run in runs:
        assert run['first_sample_s'] is not None and run['first_sample_s'] > 0, run['log_tail']
        assert run['node_exit_code'] == 0 and run['node_cpu_s'] > 0, (preset, key)
