"""The harness itself: network rule and package metadata."""

import os
import subprocess
import sys


def test_network_rule_is_enforced():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in os.environ
    assert 'ROS_STATIC_PEERS' not in os.environ
    assert 60 <= int(os.environ['ROS_DOMAIN_ID']) < 100


def test_subprocess_env_keeps_the_rule(make_ros_env):
    env = make_ros_env(None, base={'ROS_DOMAIN_ID': '0', 'ROS_LOCALHOST_ONLY': '1'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']
    assert 'ROS_LOCALHOST_ONLY' not in env


def test_pip_wheel_is_refused(repo_root, tmp_path):
    """A wheel would put an executable named `node` on PATH (shadowing Node.js)."""
    env = {k: v for k, v in os.environ.items() if k != 'INJECTOR_SIM_ALLOW_WHEEL'}
    proc = subprocess.run(
        [sys.executable, 'setup.py', 'bdist_wheel', '--dist-dir', str(tmp_path)],
        cwd=repo_root, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode != 0
    assert 'colcon' in proc.stderr
    assert not list(tmp_path.glob('*.whl'))
