"""docs/examples/ecu_example as a user's own package: copied into a workspace of its own,
colcon-built next to the installed injector_sim, and its tests run by pytest in a subprocess
with the environment docs/testing.md tells a user to set up. docs/testing.md shows that
package's files verbatim: checked here, so the two cannot drift."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from injector_sim.ros.network import OWNER_VARIABLE

pytestmark = pytest.mark.integration

EXAMPLE = 'docs/examples/ecu_example'
GUIDE = 'docs/testing.md'
SHOWN = re.compile(r'<!-- file: (?P<path>\S+) -->\n```\w*\n(?P<body>.*?)```', re.DOTALL)
"""A file the guide shows: the marker comment naming it, then one fenced code block."""


def shown_files(text: str) -> dict[str, str]:
    return {m['path']: m['body'] for m in SHOWN.finditer(text)}


def test_guide_shows_the_example_package_verbatim(repo_root):
    shown = shown_files((repo_root / GUIDE).read_text())
    example = repo_root / EXAMPLE
    for name in ('test/conftest.py', 'test/test_ecu.py', 'ecu_example/ecu.py'):
        assert f'{EXAMPLE}/{name}' in shown, f'{GUIDE} does not show {name}'
    for path, body in shown.items():
        assert body == (repo_root / path).read_text(), f'{GUIDE} differs from {path}'
    assert (example.parent / 'COLCON_IGNORE').is_file()  # not built with the main package


def test_example_package_builds_and_its_tests_pass(repo_root, installed_ws, colcon_build,
                                                   make_ros_env, tmp_path):
    ws = tmp_path / 'ws'
    src = ws / 'src' / 'ecu_example'
    shutil.copytree(repo_root / EXAMPLE, src,
                    ignore=shutil.ignore_patterns('__pycache__', '*.pyc', '.pytest_cache'))
    install = colcon_build(src, ws)
    assert (install / 'lib' / 'ecu_example' / 'ecu').is_file()

    # the user's environment: the venv and injector_sim's install (ros_env.sh), then their own
    env = make_ros_env(installed_ws)
    env.pop(OWNER_VARIABLE, None)  # their pytest run claims a domain of its own
    for var in ('INJECTOR_SIM_TEST_DOMAIN_ID', 'INJECTOR_SIM_NODE', 'PYTEST_ADDOPTS'):
        env.pop(var, None)
    proc = subprocess.run(  # what the guide tells a user: their install's local_setup, pytest
        ['bash', '-c', 'source "$1/local_setup.bash" && exec python -m pytest -v '
         '-p no:cacheprovider test', 'bash', str(install)],
        cwd=src, env=env, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert '2 passed' in proc.stdout, proc.stdout
