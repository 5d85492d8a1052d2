"""The package as colcon builds it: layout of a fresh install, and the installed node running.

The workspace is built here, into a temporary directory, from a copy of the sources; nothing in
the repo's .build is used.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from injector_sim.resources import EXECUTABLES, PACKAGE

pytestmark = pytest.mark.integration


@pytest.fixture(scope='module')
def fresh_ws(tmp_path_factory, colcon_build, copy_package_source) -> dict[str, Path]:
    ws = tmp_path_factory.mktemp('layout_ws')
    src = copy_package_source(ws / 'src' / PACKAGE)
    install = colcon_build(src, ws)
    return {'ws': ws, 'src': src, 'install': install}


def _venv_python(repo_root: Path) -> Path:
    venv = repo_root / '.venv' / 'bin' / 'python'
    return venv if venv.exists() else Path(sys.executable)


def test_colcon_lists_ament_python(fresh_ws, make_ros_env, repo_root):
    proc = subprocess.run(
        [str(_venv_python(repo_root)), '-m', 'colcon', '--log-base', os.devnull, 'list',
         '--paths', str(fresh_ws['src'])],
        env=make_ros_env(), capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    name, _path, kind = proc.stdout.strip().split('\t')
    assert (name, kind) == (PACKAGE, '(ros.ament_python)')


def test_ament_index_marker_and_share(fresh_ws):
    install = fresh_ws['install']
    assert (install / 'share/ament_index/resource_index/packages' / PACKAGE).is_file()
    assert (install / 'share' / PACKAGE / 'package.xml').is_file()
    for yaml_file in sorted((fresh_ws['src'] / 'config').glob('*.yaml')):
        assert (install / 'share' / PACKAGE / 'config' / yaml_file.name).is_file()


def test_executables_use_the_venv_python(fresh_ws, repo_root):
    for name in EXECUTABLES:
        exe = fresh_ws['install'] / 'lib' / PACKAGE / name
        assert exe.is_file(), f'{exe} missing'
        assert os.access(exe, os.X_OK), f'{exe} not executable'
        shebang = exe.read_text().splitlines()[0]
        assert shebang == f'#!{_venv_python(repo_root)}', shebang
    # nothing on a bin/ PATH dir that could shadow e.g. Node.js' `node`
    assert not (fresh_ws['install'] / 'bin' / 'node').exists()


def test_installed_package_finds_its_share_config(fresh_ws, make_ros_env, repo_root, tmp_path):
    proc = subprocess.run(
        [str(_venv_python(repo_root)), '-P', '-c',
         'import injector_sim.resources as r; print(r.__file__); print(r.default_params_path())'],
        cwd=tmp_path, env=make_ros_env(fresh_ws['install']), capture_output=True, text=True,
        timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    module_file, params = proc.stdout.split()
    assert Path(module_file).is_relative_to(fresh_ws['install'])
    assert (
        Path(params) == fresh_ws['install'] / 'share' / PACKAGE / 'config' / 'valtek_type30.yaml'
    )


def test_installed_node_publishes_current(fresh_ws, ros_process, rclpy_node, wait_for):
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Float64

    received: list[float] = []
    rclpy_node.create_subscription(  # best effort: matches reliable and best-effort publishers
        Float64, '/injector/current', lambda msg: received.append(msg.data),
        qos_profile_sensor_data,
    )  # fmt: skip
    node = ros_process('node', install=fresh_ws['install'])
    got = wait_for(lambda: bool(received) or not node.alive(), 30.0, spin=rclpy_node)
    assert node.alive(), f'node exited early with {node.proc.returncode}:\n{node.output()}'
    assert got and received, f'no message on /injector/current within 30 s:\n{node.output()}'
    node.stop(expected_rc=0)
