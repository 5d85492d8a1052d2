"""The one switch to the user's own network (injector_sim.ros.network.DISCOVERY_SWITCH): the
default stays on this machine, ``SUBNET`` is honoured by scripts/ros_env.sh, the scripts' Python
rule, the executables and the launch file, test runs ignore it, and nothing in test/ or
scripts/ uses SUBNET discovery outside network namespaces it makes itself.

No ROS participant starts here with a subnet range: the switch's effect is read from the
environment it produces (and an executable given a bad switch exits before ``rclpy.init``).
The two-host test (test/integration/test_two_hosts.py) runs the executables with it, inside
its own network namespaces (``ip netns``, made by injector_sim.ros.two_hosts).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

from injector_sim.ros import network

REPO_ROOT = Path(__file__).resolve().parents[2]
SCRIPT = REPO_ROOT / 'injector_sim' / 'ros' / 'network.py'
WIDE = network.SUBNET
"""The subnet range, named through the module (this file is allowed to, see the last test)."""
OWN_NAMESPACES = ('injector_sim.ros import two_hosts', 'injector_sim.ros.two_hosts')
"""How a file in test/ or scripts/ makes its own network namespaces: the two-host rig."""
SWITCH_HOMES = {'scripts/ros_env.sh': "the switch's shell side: documents it and hands the "
                                       "user's choice to network.py, never sets it"}
"""Files that name the subnet range because they implement the switch, not use it."""


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in (network.EXPLICIT_VARIABLE, network.OWNER_VARIABLE,
                        network.DISCOVERY_SWITCH)}
    return {**env, 'TMPDIR': str(tmp_path), **extra}


def _shell(tmp_path: Path, **extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), 'shell', '--pid', '0'],
                          env=_env(tmp_path, **extra), capture_output=True, text=True,
                          timeout=30, check=False)


@pytest.mark.parametrize(('value', 'expected'), [
    (None, 'LOCALHOST'), ('', 'LOCALHOST'), ('localhost', 'LOCALHOST'), ('subnet', WIDE),
    (f' {WIDE} ', WIDE)])
def test_the_switch_defaults_to_this_machine(value, expected):
    env = {} if value is None else {network.DISCOVERY_SWITCH: value}
    assert network.discovery_range(env) == expected


@pytest.mark.parametrize('value', ['LAN', 'SYSTEM_DEFAULT', 'OFF', '1'])
def test_a_bad_switch_names_the_variable_and_the_choices(value):
    with pytest.raises(network.SwitchError, match=rf'{network.DISCOVERY_SWITCH}=.*LOCALHOST or'):
        network.discovery_range({network.DISCOVERY_SWITCH: value})


def test_ros_env_stays_local_without_the_switch(tmp_path):
    """A stray ROS_AUTOMATIC_DISCOVERY_RANGE in the caller's shell is not the switch."""
    proc = _shell(tmp_path, ROS_AUTOMATIC_DISCOVERY_RANGE=WIDE, ROS_STATIC_PEERS='192.0.2.9')
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert 'export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in lines
    assert 'unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS' in lines


def test_ros_env_on_the_users_network_needs_their_domain(tmp_path):
    """Lock files are per machine: on a subnet the domain is the user's, the same everywhere."""
    proc = _shell(tmp_path, **{network.DISCOVERY_SWITCH: WIDE})
    assert proc.returncode == 2
    assert network.EXPLICIT_VARIABLE in proc.stderr and '_injsim_claim' not in proc.stdout
    proc = _shell(tmp_path, **{network.DISCOVERY_SWITCH: WIDE, network.EXPLICIT_VARIABLE: '7'})
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert f'export ROS_AUTOMATIC_DISCOVERY_RANGE={WIDE}' in lines
    assert 'unset ROS_LOCALHOST_ONLY' in lines  # the user's ROS_STATIC_PEERS are kept
    assert 'export ROS_DOMAIN_ID=7' in lines


def test_sourced_ros_env_exports_the_switchs_range_and_the_dds_profile(tmp_path):
    script = ('source scripts/ros_env.sh >/dev/null && echo "$ROS_AUTOMATIC_DISCOVERY_RANGE '
              '$ROS_DOMAIN_ID $FASTRTPS_DEFAULT_PROFILES_FILE"')
    env = _env(tmp_path, **{network.DISCOVERY_SWITCH: WIDE, network.EXPLICIT_VARIABLE: '9'})
    env.pop(network.DDS_PROFILE_VARIABLE, None)
    out = subprocess.run(['bash', '-c', script], cwd=REPO_ROOT, env=env, capture_output=True,
                         text=True, timeout=180, check=True).stdout.split()
    assert out[:2] == [WIDE, '9']
    assert Path(out[2]).name == network.DDS_PROFILE_NAME and Path(out[2]).is_file()
    bad = subprocess.run(['bash', '-c', script], cwd=REPO_ROOT, env={
        **env, network.DISCOVERY_SWITCH: 'LAN'}, capture_output=True, text=True, timeout=180)
    assert bad.returncode != 0 and network.DISCOVERY_SWITCH in bad.stderr


def test_the_scripts_python_rule_honours_the_switch(monkeypatch, tmp_path):
    for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):  # restored afterwards
        monkeypatch.setenv(name, os.environ[name])
    monkeypatch.setenv('TMPDIR', str(tmp_path))
    monkeypatch.setattr(network, '_locks', {})
    monkeypatch.setenv(network.DISCOVERY_SWITCH, WIDE)
    monkeypatch.delenv(network.OWNER_VARIABLE, raising=False)
    monkeypatch.delenv(network.EXPLICIT_VARIABLE, raising=False)
    with pytest.raises(network.DomainError, match=network.EXPLICIT_VARIABLE):
        network.enforce_network_rule()
    monkeypatch.setenv(network.EXPLICIT_VARIABLE, '11')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.7')
    assert network.enforce_network_rule() == 11
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == WIDE
    assert os.environ['ROS_STATIC_PEERS'] == '192.0.2.7'
    monkeypatch.delenv(network.DISCOVERY_SWITCH)
    assert network.enforce_network_rule() == 11
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in os.environ


def test_executables_apply_the_switch_and_say_what_they_replaced():
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': WIDE, 'ROS_STATIC_PEERS': '192.0.2.7'}
    note = network.apply_discovery_switch(env)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and 'ROS_STATIC_PEERS' not in env
    assert note and network.DISCOVERY_SWITCH in note and 'stays on this machine' in note
    assert Path(env[network.DDS_PROFILE_VARIABLE]).name == network.DDS_PROFILE_NAME
    env = {network.DISCOVERY_SWITCH: WIDE, 'ROS_STATIC_PEERS': '192.0.2.7',
           network.DDS_PROFILE_VARIABLE: '/the/users/own.xml'}
    assert network.apply_discovery_switch(env) is None
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == WIDE and env['ROS_STATIC_PEERS']
    assert env[network.DDS_PROFILE_VARIABLE] == '/the/users/own.xml'  # the user's profile wins
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    assert network.apply_discovery_switch(env) is None


def test_test_processes_stay_local_whatever_the_switch(monkeypatch):
    env = network.child_env({network.DISCOVERY_SWITCH: WIDE}, 77)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert network.DISCOVERY_SWITCH not in env and env['ROS_DOMAIN_ID'] == '77'
    monkeypatch.setenv(network.DISCOVERY_SWITCH, WIDE)
    network.localhost_discovery()
    assert network.DISCOVERY_SWITCH not in os.environ
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.parametrize('executable', ['node', 'record', 'ecu_demo'])
def test_an_executable_refuses_a_bad_switch_before_any_ros(executable, installed_ws, ros_env):
    exe = installed_ws / 'lib' / 'injector_sim' / executable
    env = {**ros_env, network.DISCOVERY_SWITCH: 'LAN'}
    args = ['-o', str(installed_ws / 'never_made')] if executable == 'record' else []
    proc = subprocess.run([str(exe), *args], env=env, capture_output=True, text=True, timeout=180,
                          check=False)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert f"{network.DISCOVERY_SWITCH}='LAN'" in proc.stderr
    assert not (installed_ws / 'never_made').exists()


class _Action:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class _StubModule(types.ModuleType):
    """A launch package (not on PyPI): every name in it a recorder of what it is given."""

    def __getattr__(self, name: str):
        if name.startswith('__'):
            raise AttributeError(name)
        return type(name, (_Action,), {})


LAUNCH_MODULES = ('launch', 'launch.actions', 'launch.events', 'launch.substitutions',
                  'launch_ros', 'launch_ros.actions', 'launch_ros.event_handlers',
                  'launch_ros.events', 'launch_ros.events.lifecycle', 'lifecycle_msgs',
                  'lifecycle_msgs.msg')
LAUNCH_FILES = sorted((REPO_ROOT / 'launch').glob('*.launch.py'))


def _launch_description(monkeypatch, path: Path, env: dict[str, str]) -> list:
    """The launch file's actions, the launch packages stubbed: only what the file hands them is
    under test."""
    for name in LAUNCH_MODULES:
        monkeypatch.setitem(sys.modules, name, _StubModule(name))
    sys.modules['launch'].LaunchDescription = lambda actions: actions
    for key in (network.DISCOVERY_SWITCH, 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.delenv(key, raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    namespace: dict = {'__name__': path.stem.replace('.', '_')}
    exec(compile(path.read_text(), path.name, 'exec'), namespace)
    return namespace['generate_launch_description']()


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize(('env', 'expected'), [
    ({}, 'LOCALHOST'), ({'ROS_AUTOMATIC_DISCOVERY_RANGE': WIDE}, 'LOCALHOST'),
    ({network.DISCOVERY_SWITCH: WIDE}, WIDE)])
def test_the_launch_files_set_the_switchs_range_and_nothing_else(monkeypatch, path, env,
                                                                 expected):
    actions = _launch_description(monkeypatch, path, env)
    ranges = [a.args for a in actions if type(a).__name__ == 'SetEnvironmentVariable']
    assert ranges == [('ROS_AUTOMATIC_DISCOVERY_RANGE', expected)]
    declared = [a.args[0] for a in actions if type(a).__name__ == 'DeclareLaunchArgument']
    assert not [name for name in declared if 'discovery' in name]  # no second switch


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_the_launch_files_refuse_a_bad_switch(monkeypatch, path):
    with pytest.raises(network.SwitchError):
        _launch_description(monkeypatch, path, {network.DISCOVERY_SWITCH: 'LAN'})


def test_nothing_in_test_or_scripts_uses_a_subnet_outside_its_own_namespaces():
    """The network rule's hook: a file of test/ or scripts/ (or benchmarks/, .ci/) that names
    the subnet range (or another range than LOCALHOST) makes its own network namespaces,
    through the two-host rig; this file, which only reads the switch's environment, is the
    one exception."""
    pattern = re.compile(r'\b(SUBNET|SYSTEM_DEFAULT)\b|ROS_STATIC_PEERS=')
    offenders = []
    for folder in ('test', 'scripts', 'benchmarks', '.ci'):
        for path in sorted((REPO_ROOT / folder).rglob('*')):
            if not path.is_file() or path.suffix not in ('.py', '.sh', '.bash', '') \
                    or '__pycache__' in path.parts or path == Path(__file__):
                continue
            text = path.read_text(errors='replace')
            name = str(path.relative_to(REPO_ROOT))
            if pattern.search(text) and name not in SWITCH_HOMES \
                    and not any(s in text for s in OWN_NAMESPACES):
                offenders.append(name)
    assert not offenders, offenders
