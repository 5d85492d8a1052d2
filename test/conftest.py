"""Test harness of injector_sim: network rule, installed workspace, ROS subprocesses.

Network rule (enforced here, whatever the caller's shell says), before anything imports rclpy:
ROS 2 discovery stays on this machine and this pytest run gets a ROS_DOMAIN_ID of its own from
the range 60..99 (or as INJECTOR_SIM_TEST_DOMAIN_RANGE / INJECTOR_SIM_TEST_DOMAIN_ID say, as for
the pytest plugin: injector_sim.ros.network.choose_domain), claimed with a lock file so
concurrent runs never share a domain.

Fixtures:
  repo_root       the source tree
  colcon_build    colcon_build(src_dir, ws_dir) -> install prefix (merged layout, venv python)
  copy_package_source  copy_package_source(dest) -> dest: what colcon needs of the package
  installed_ws    install prefix of the package under test: .build/install when it matches the
                  sources (scripts/bootstrap.sh keeps it so), else a fresh build in a tmp dir
  make_ros_env    make_ros_env(install_prefix) -> env dict for subprocesses
  ros_env         make_ros_env(installed_ws)
  ros_process     start(executable, *args, install=None, env=None) -> RosProcess, which has
                  .stop(expected_rc=0) (SIGINT, wait, assert the exit code); leftovers are killed
                  at teardown
  rclpy_node      an rclpy node in its own context (in the test process), shut down at teardown
  wait_for        wait_for(predicate, timeout_s, spin=node) -> bool (injector_sim.ros.waiting)
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent

# --- network rule (before anything imports rclpy) ---------------------------------------------
sys.path.insert(0, str(REPO_ROOT))
from injector_sim.resources import PACKAGE  # noqa: E402
from injector_sim.ros.network import (  # noqa: E402
    DomainError,
    child_env,
    choose_domain,
    localhost_discovery,
)
from injector_sim.ros.waiting import EXECUTOR_ATTRIBUTE, wait_for  # noqa: E402
from injector_sim.testing import Process as RosProcess  # noqa: E402  (one process wrapper)

localhost_discovery()
try:  # the plugin's choice too: INJECTOR_SIM_TEST_DOMAIN_RANGE / _ID, validated and locked
    ROS_DOMAIN_ID = choose_domain()
except DomainError as error:
    pytest.exit(f'test/conftest.py: {error}', returncode=pytest.ExitCode.USAGE_ERROR)
os.environ['ROS_DOMAIN_ID'] = str(ROS_DOMAIN_ID)

# In-process imports test the source tree (what you edit); subprocesses use the installed
# workspace (installed_ws). Put the source tree first whatever PYTHONPATH says.
if sys.path[:1] != [str(REPO_ROOT)]:
    sys.path.insert(0, str(REPO_ROOT))


def _load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / 'scripts' / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_source_hash = _load_script('source_hash')


def pytest_report_header(config) -> str:
    return (
        f'ROS_DOMAIN_ID={ROS_DOMAIN_ID} '
        f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
    )


# --- workspace ------------------------------------------------------------------------------
def _venv_python() -> Path:
    """The interpreter that builds and runs the package (the repo's .venv, else this one)."""
    venv = REPO_ROOT / '.venv' / 'bin' / 'python'
    return venv if venv.exists() else Path(sys.executable)


def _site_packages(prefix: Path) -> Path:
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    if found:
        return found[-1]
    return prefix / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}' / 'site-packages'


def make_ros_env(install: Path | None = None, base: dict[str, str] | None = None) -> dict:
    """Environment for a subprocess: network rule, our domain, the install on top of the venv."""
    env = child_env(dict(os.environ if base is None else base), ROS_DOMAIN_ID)
    venv_prefix = _venv_python().parent.parent

    def prepend(var: str, *values: Path) -> None:
        parts = [str(v) for v in values]
        parts += [p for p in env.get(var, '').split(os.pathsep) if p and p not in parts]
        env[var] = os.pathsep.join(parts)

    if install is not None:
        install = Path(install)
        prepend('AMENT_PREFIX_PATH', install, venv_prefix)
        prepend('PYTHONPATH', _site_packages(install))
    else:
        prepend('AMENT_PREFIX_PATH', venv_prefix)
    prepend('PATH', venv_prefix / 'bin')
    return env


def colcon_build(src: Path, ws: Path, timeout_s: float = 900.0) -> Path:
    """colcon-build the package(s) in ``src`` into ``ws``; returns the install prefix."""
    src, ws = Path(src), Path(ws)
    env = make_ros_env()
    for var in ('PYTHONPATH', 'COLCON_PREFIX_PATH'):
        env.pop(var, None)
    env['AMENT_PREFIX_PATH'] = str(_venv_python().parent.parent)
    cmd = [
        str(_venv_python()), '-m', 'colcon', '--log-base', str(ws / 'log'), 'build',
        '--paths', str(src), '--build-base', str(ws / 'build'),
        '--install-base', str(ws / 'install'), '--merge-install',
        '--event-handlers', 'console_direct+',
    ]  # fmt: skip
    proc = subprocess.run(
        cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=timeout_s, check=False
    )
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout}\n{proc.stderr}'
    return ws / 'install'


def copy_package_source(dest: Path) -> Path:
    """Copy what colcon needs of the package into ``dest`` (no venv, builds, tests)."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for name in ('package.xml', 'setup.py', 'setup.cfg', 'pyproject.toml', 'README.md'):
        if (REPO_ROOT / name).exists():
            shutil.copy2(REPO_ROOT / name, dest / name)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc')
    for name in ('resource', 'config', 'launch', 'docs', PACKAGE):
        if (REPO_ROOT / name).is_dir():
            shutil.copytree(REPO_ROOT / name, dest / name, ignore=ignore)
    return dest


def install_is_fresh(install: Path) -> bool:
    stamp = install / _source_hash.STAMP_NAME
    if not (install / 'lib' / PACKAGE / 'node').exists() or not stamp.exists():
        return False
    return stamp.read_text().strip() == _source_hash.source_hash(REPO_ROOT)


@pytest.fixture(scope='session')
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(name='colcon_build', scope='session')
def _colcon_build_fixture() -> Callable[[Path, Path], Path]:
    return colcon_build


@pytest.fixture(name='copy_package_source', scope='session')
def _copy_package_source_fixture() -> Callable[[Path], Path]:
    return copy_package_source


@pytest.fixture(name='make_ros_env', scope='session')
def _make_ros_env_fixture() -> Callable[..., dict]:
    return make_ros_env


@pytest.fixture(scope='session')
def installed_ws(tmp_path_factory) -> Path:
    """Install prefix of the package under test (merged colcon layout)."""
    default = REPO_ROOT / '.build' / 'install'
    if install_is_fresh(default):
        return default
    ws = tmp_path_factory.mktemp('installed_ws')
    return colcon_build(copy_package_source(ws / 'src' / PACKAGE), ws)


@pytest.fixture
def ros_env(installed_ws) -> dict:
    return make_ros_env(installed_ws)


@pytest.fixture
def ros_process(request, tmp_path) -> Iterator[Callable[..., RosProcess]]:
    """Factory: start(executable, *args, install=None, env=None) -> RosProcess.

    ``install`` defaults to installed_ws (only then is that fixture set up).
    """
    started: list[RosProcess] = []

    def start(executable: str, *args: str, install: Path | None = None, env=None) -> RosProcess:
        prefix = Path(install) if install is not None else request.getfixturevalue('installed_ws')
        exe = prefix / 'lib' / PACKAGE / executable
        assert exe.exists(), f'{exe} is not installed'
        log = tmp_path / f'{executable}.{len(started)}.log'
        process = RosProcess([str(exe), *args], env or make_ros_env(prefix), log)
        started.append(process)
        return process

    yield start
    for process in started:
        process.kill()


@pytest.fixture
def rclpy_context() -> Iterator:
    """An rclpy context of the test's own, in the test process (shut down after it)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def rclpy_node(request, rclpy_context) -> Iterator:
    """An rclpy node in a context of its own, in the test process."""
    import rclpy

    node = rclpy.create_node(
        f'test_{os.getpid()}_{abs(hash(request.node.nodeid)) % 100000}', context=rclpy_context
    )
    try:
        yield node
    finally:
        executor = getattr(node, EXECUTOR_ATTRIBUTE, None)  # made by wait_for(spin=node)
        if executor is not None:
            executor.shutdown()
        node.destroy_node()


@pytest.fixture(name='wait_for', scope='session')
def _wait_for_fixture() -> Callable[..., bool]:
    return wait_for


# --- numba ------------------------------------------------------------------------------------
NOT_COMPILING = ('numba does not compile in this process (INJECTOR_SIM_JIT=0, NUMBA_DISABLE_JIT=1 '
                 'or numba missing): compiled against Python would compare Python with Python')


def numba_compiles() -> bool:
    """Whether the kernels are compiled here: the one place the tests decide it."""
    from injector_sim.model.solver import jit

    return jit.ENABLED and not jit.numba.config.DISABLE_JIT


@pytest.fixture
def requires_numba() -> None:
    """Skip, saying why, where the kernels run as Python."""
    if not numba_compiles():
        pytest.skip(NOT_COMPILING)


@pytest.fixture
def fresh_process_json() -> Callable[..., dict]:
    """``run(script, *args, timeout_s=600) -> dict``: ``script`` in a fresh interpreter (the
    repository first on its path, run from the repository root), which must exit 0 (its stderr
    shown if not); the JSON of the last line it prints. For what only a new process can tell:
    what it imported, which kernels it loaded."""

    def run(script: str, *args: str, timeout_s: float = 600.0) -> dict:
        env = {**os.environ, 'PYTHONPATH': str(REPO_ROOT)}
        proc = subprocess.run([sys.executable, '-c', script, *args], cwd=REPO_ROOT, env=env,
                              capture_output=True, text=True, timeout=timeout_s, check=False)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.strip().splitlines()[-1])

    return run


@pytest.fixture
def compiled_and_python(requires_numba) -> Callable[..., tuple[dict, dict]]:
    """``run(script, timeout_s=600) -> (compiled, python)``: the JSON ``script`` prints, run in
    a process with the kernels compiled and in one with ``INJECTOR_SIM_JIT=0``. The script
    reports ``jit.ENABLED`` as ``'jit'``; each run is checked to be what it claims."""

    def run(script: str, timeout_s: float = 600.0) -> tuple[dict, dict]:
        outs = []
        for jit_on in ('1', '0'):
            env = dict(os.environ, INJECTOR_SIM_JIT=jit_on)
            env['PYTHONPATH'] = os.pathsep.join([str(REPO_ROOT), env.get('PYTHONPATH', '')])
            done = subprocess.run([sys.executable, '-c', script], env=env, capture_output=True,
                                  text=True, check=True, timeout=timeout_s)
            outs.append(json.loads(done.stdout))
        compiled, python = outs
        assert compiled['jit'] is True and python['jit'] is False
        return compiled, python

    return run
