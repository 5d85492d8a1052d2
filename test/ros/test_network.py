"""The network rule's one implementation (injector_sim/ros/network.py), from Python and from
bash (scripts/ros_env.sh): concurrent claims never share a domain, and a lock lives as long as
the process (or shell) that claimed it.

Every claim here uses a lock directory of its own (TMPDIR=tmp_path), so it neither sees nor
takes the machine's real domains.
"""

from __future__ import annotations

import os
import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path

import pytest

from injector_sim.ros import network

REPO_ROOT = Path(__file__).resolve().parents[2]
SCRIPT = REPO_ROOT / 'injector_sim' / 'ros' / 'network.py'
FREE = (20, 21, 22, 23)
"""The only free domains in the concurrency test: adjacent, so that most claimers, whatever pid
their search starts from, run into 20 first and race for it."""


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in (network.EXPLICIT_VARIABLE, network.OWNER_VARIABLE)}
    return {**env, 'TMPDIR': str(tmp_path), **extra}


def _lock_file(tmp_path: Path, domain: int) -> Path:
    folder = tmp_path / 'injector_sim_ros_domains'
    folder.mkdir(exist_ok=True)
    return folder / f'{domain}.lock'


def _is_held(tmp_path: Path, domain: int) -> bool:
    with open(_lock_file(tmp_path, domain), 'a') as handle:
        return not network.try_lock(handle.fileno())  # released again when closed


def _hold(stack: ExitStack, tmp_path: Path, domain: int):
    handle = stack.enter_context(open(_lock_file(tmp_path, domain), 'a'))
    assert network.try_lock(handle.fileno())
    return handle


def _shell(tmp_path: Path, hold_fd: int | None = None, **extra: str) -> list[str]:
    argv = [sys.executable, str(SCRIPT), 'shell', '--pid', '0']
    if hold_fd is not None:
        argv += ['--hold', str(hold_fd)]
    proc = subprocess.run(argv, env=_env(tmp_path, **extra), capture_output=True, text=True,
                          timeout=30, check=True, pass_fds=() if hold_fd is None else (hold_fd,))
    return proc.stdout.splitlines()


def test_runs_as_a_plain_script_with_the_standard_library_only(tmp_path):
    """ros_env.sh runs it before the venv exists: no site-packages (-S), no package import."""
    proc = subprocess.run([sys.executable, '-I', '-S', str(SCRIPT), 'shell', '--pid', '3'],
                          cwd=tmp_path, env={'PATH': os.environ['PATH'], 'TMPDIR': str(tmp_path)},
                          capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert 'export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in lines
    assert 'unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS' in lines
    assert f'_injsim_claim={_lock_file(tmp_path, 23)}' in lines  # 20 + 3: free, so named


def test_concurrent_claims_get_different_domains_shell_and_python(tmp_path):
    """Two bash shells sourcing scripts/ros_env.sh and two Python processes (what benchmarks
    and scripts call) claim at the same time while only four domains are free: four different
    domains, each locked while its claimer lives, all free again once they exit."""
    shell = 'source scripts/ros_env.sh >/dev/null; echo "${ROS_DOMAIN_ID}"; read -r _'
    python = ('import sys; sys.path.insert(0, sys.argv[1]); '
              'from injector_sim.ros.network import enforce_network_rule; '
              'print(enforce_network_rule(), flush=True); sys.stdin.readline()')
    argvs = [['bash', '-c', shell], [sys.executable, '-c', python, str(REPO_ROOT)]] * 2
    with ExitStack() as stack:
        for domain in network.SCRIPT_DOMAIN_RANGE:
            if domain not in FREE:
                _hold(stack, tmp_path, domain)
        claimers = [subprocess.Popen(argv, cwd=REPO_ROOT, env=_env(tmp_path), text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
                    for argv in argvs]
        try:
            domains = [int(c.stdout.readline()) for c in claimers]
            assert sorted(domains) == list(FREE), domains
            assert all(_is_held(tmp_path, d) for d in domains), domains
        finally:
            for claimer in claimers:
                claimer.communicate('\n', timeout=30)
    assert [c.returncode for c in claimers] == [0] * len(claimers)
    assert not any(_is_held(tmp_path, d) for d in FREE)


def test_the_shell_holds_the_lock_on_its_own_descriptor(tmp_path):
    """`shell --hold FD` locks the open file FD of its parent: the lock outlives network.py and
    ends when the parent closes FD."""
    fd = os.open(_lock_file(tmp_path, 21), os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    try:
        lines = _shell(tmp_path, hold_fd=fd)
        assert f'export ROS_DOMAIN_ID=21 {network.OWNER_VARIABLE}=21' in lines
        assert f'_INJSIM_DOMAIN_LOCK_FD={fd}' in lines and '_injsim_claim=' in lines
        assert _is_held(tmp_path, 21)
    finally:
        os.close(fd)
    assert not _is_held(tmp_path, 21)


def test_a_shell_that_lost_the_race_closes_and_moves_on(tmp_path):
    """Another run took the domain between the probe and the shell's lock: network.py tells the
    shell to close that descriptor and names the next free lock file."""
    with ExitStack() as stack:
        _hold(stack, tmp_path, 20)
        fd = os.open(_lock_file(tmp_path, 20), os.O_WRONLY | os.O_APPEND)
        try:
            lines = _shell(tmp_path, hold_fd=fd)
        finally:
            os.close(fd)
    assert f'exec {fd}>&-' in lines
    assert f'_injsim_claim={_lock_file(tmp_path, 21)}' in lines
    assert not any(line.startswith('export ROS_DOMAIN_ID') for line in lines)


@pytest.mark.parametrize(('extra', 'expected'), [
    ({network.EXPLICIT_VARIABLE: '7'}, 'export ROS_DOMAIN_ID=7'),
    ({network.OWNER_VARIABLE: '33', 'ROS_DOMAIN_ID': '33'}, 'export ROS_DOMAIN_ID=33'),
])
def test_explicit_and_inherited_domains_are_kept_without_a_claim(tmp_path, extra, expected):
    lines = _shell(tmp_path, **extra)
    assert expected in lines and '_injsim_claim=' in lines
    assert not list((tmp_path / 'injector_sim_ros_domains').glob('*.lock'))


def test_a_stale_owner_does_not_keep_a_domain():
    env = {network.OWNER_VARIABLE: '33', 'ROS_DOMAIN_ID': '5'}
    assert network.kept_domain(env) is None
    assert network.kept_domain({**env, 'MY_DOMAIN': '9'}, 'MY_DOMAIN') == 9


def test_a_process_claims_one_domain_per_range():
    """The harness claimed this run's test domain: claiming again returns it (the pytest plugin
    and the harness agree)."""
    assert network.claim_domain(network.TEST_DOMAIN_RANGE) == int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture
def own_locks(tmp_path, monkeypatch):
    """Claims of this test in a lock directory (and a lock table) of their own."""
    monkeypatch.setenv('TMPDIR', str(tmp_path))
    monkeypatch.setattr(network, '_locks', {})
    yield network._locks
    for handle in network._locks.values():
        handle.close()


@pytest.mark.parametrize(('value', 'words'), [
    ('abc', "INJECTOR_SIM_TEST_DOMAIN_ID='abc' is not a ROS domain id"),
    ('300', 'INJECTOR_SIM_TEST_DOMAIN_ID=300 is outside 0-101'),
    ('-1', 'INJECTOR_SIM_TEST_DOMAIN_ID=-1 is outside 0-101'),
])
def test_a_bad_explicit_test_domain_is_refused_naming_it(own_locks, value, words):
    with pytest.raises(network.DomainError, match=words.replace('(', r'\(')):
        network.choose_domain({network.TEST_EXPLICIT_VARIABLE: value})
    assert not own_locks


def test_an_explicit_test_domain_is_locked_and_one_another_run_holds_is_refused(
        own_locks, tmp_path):
    assert network.choose_domain({network.TEST_EXPLICIT_VARIABLE: '7'}) == 7
    assert _is_held(tmp_path, 7) and 7 in own_locks
    with ExitStack() as stack:
        _hold(stack, tmp_path, 8)  # another run
        with pytest.raises(network.DomainError, match='domain 8 is in use by another run'):
            network.choose_domain({network.TEST_EXPLICIT_VARIABLE: '8'})
        # unless it is handed down by the claimer up the tree
        env = {network.TEST_EXPLICIT_VARIABLE: '8', network.OWNER_VARIABLE: '8'}
        assert network.choose_domain(env) == 8


@pytest.mark.parametrize(('value', 'words'), [
    ('60', 'expected FIRST-LAST'), ('9-5', 'first domain 9 is above the last 5'),
    ('50-200', 'INJECTOR_SIM_TEST_DOMAIN_RANGE=200 is outside 0-101'),
])
def test_a_bad_test_range_is_refused(own_locks, value, words):
    with pytest.raises(network.DomainError, match=words):
        network.choose_domain({network.TEST_RANGE_VARIABLE: value})


def test_the_test_range_is_configurable_and_a_full_one_is_an_error(own_locks, tmp_path):
    with ExitStack() as stack:
        _hold(stack, tmp_path, 10)
        env = {network.TEST_RANGE_VARIABLE: '10-11'}
        assert network.choose_domain(env) == 11 and _is_held(tmp_path, 11)
        assert network.choose_domain(env) == 11  # held already: the same
        own_locks.pop(11).close()
        _hold(stack, tmp_path, 11)
        with pytest.raises(network.DomainError, match='every domain of 10-11 is in use'):
            network.choose_domain(env)


def test_the_shell_reports_a_bad_explicit_domain_without_a_traceback(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), 'shell', '--pid', '0'],
                          env=_env(tmp_path, **{network.EXPLICIT_VARIABLE: 'abc'}),
                          capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 2 and "INJECTOR_SIM_ROS_DOMAIN_ID='abc'" in proc.stderr
    assert 'Traceback' not in proc.stderr
