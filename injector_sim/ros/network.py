"""The project's network rule, for every process it starts itself (tests, benchmarks, the
testing plugin, our entry points): ROS 2 discovery stays on this machine, and each run gets a
ROS domain of its own, claimed with a lock file so concurrent runs never share one.

Ranges (the same lock files as scripts/ros_env.sh): scripts and benchmarks 20-59, test runs
60-99. Mirrors scripts/ros_env.sh: INJECTOR_SIM_ROS_DOMAIN_ID picks the domain explicitly, and a
domain claimed by a project script up the process tree (_INJECTOR_SIM_DOMAIN_OWNER) is kept.
No ROS import here: conftest.py applies the rule before anything imports rclpy.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

SCRIPT_DOMAIN_RANGE = range(20, 60)
TEST_DOMAIN_RANGE = range(60, 100)
_locks: dict[int, object] = {}


def localhost_discovery() -> None:
    """ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; drop the deprecated and the peer variables."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    for name in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS'):
        os.environ.pop(name, None)


def child_env(base: dict[str, str], domain: int) -> dict[str, str]:
    """A copy of ``base`` for a child process under the rule on ``domain``, unbuffered output."""
    env = dict(base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    for name in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS'):
        env.pop(name, None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def claim_domain(domains: range) -> int:
    """A domain of ``domains`` whose lock file this process holds (until it exits); a
    pid-derived one when all are taken."""
    lock_dir = Path(os.environ.get('TMPDIR', tempfile.gettempdir())) / 'injector_sim_ros_domains'
    try:
        lock_dir.mkdir(parents=True, exist_ok=True)
        os.chmod(lock_dir, 0o1777)
    except OSError:
        pass
    n = len(domains)
    start = os.getpid() % n
    for i in range(n):
        domain = domains[(start + i) % n]
        if domain in _locks:
            return domain
        try:
            handle = open(lock_dir / f'{domain}.lock', 'a')  # held open for the whole run
        except OSError:
            continue
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _locks[domain] = handle
        return domain
    return domains[start]


def enforce_network_rule(domains: range = SCRIPT_DOMAIN_RANGE,
                         explicit_variable: str = 'INJECTOR_SIM_ROS_DOMAIN_ID') -> int:
    """Apply the rule to ``os.environ`` (so to every child process too); return the domain."""
    localhost_discovery()
    explicit = os.environ.get(explicit_variable)
    if explicit:
        os.environ['ROS_DOMAIN_ID'] = explicit
        return int(explicit)
    owner = os.environ.get('_INJECTOR_SIM_DOMAIN_OWNER')
    if owner and os.environ.get('ROS_DOMAIN_ID') == owner:
        return int(owner)
    domain = claim_domain(domains)
    os.environ['ROS_DOMAIN_ID'] = os.environ['_INJECTOR_SIM_DOMAIN_OWNER'] = str(domain)
    return domain
