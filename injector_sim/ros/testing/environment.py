"""The network rule and the executables of a test run of :mod:`injector_sim.testing`: the
run's private ROS domain in ``os.environ``, the environment of its subprocesses, the command
lines of installed executables.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from injector_sim import resources
from injector_sim.resources import PACKAGE
from injector_sim.ros.network import child_env, choose_domain, localhost_discovery


def apply_network_rule() -> int:
    """LOCALHOST discovery and a private ROS_DOMAIN_ID in ``os.environ``; returns the domain.

    Idempotent within a process. ``INJECTOR_SIM_TEST_DOMAIN_ID`` selects the domain,
    ``INJECTOR_SIM_TEST_DOMAIN_RANGE`` (``60-99``) where one is claimed; both validated, the
    domain locked (:func:`injector_sim.ros.network.choose_domain`; raises its DomainError).
    """
    localhost_discovery()
    domain = choose_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    return domain


def network_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a subprocess of the test: ``base`` (default os.environ) under the
    network rule, on the test's domain, unbuffered Python output."""
    return child_env(dict(os.environ if base is None else base), apply_network_rule())


def find_executable(name: str = 'node', package: str = PACKAGE) -> list[str]:
    """The command line of executable ``name`` of the installed ``package`` (what ``ros2 run
    package name`` starts, found through the ament index: :func:`injector_sim.resources.
    find_executable`); ``$INJECTOR_SIM_NODE`` for injector_sim's ``node`` if set.
    FileNotFoundError says what is missing (the package, or which executables it has)."""
    if package == PACKAGE and name == 'node' and os.environ.get('INJECTOR_SIM_NODE'):
        return [os.environ['INJECTOR_SIM_NODE']]
    return resources.find_executable(name, package)


def executable(package: str, name: str) -> str:
    """Deprecated: ``find_executable(name, package)``, a command line. The path of an
    installed executable (FileNotFoundError if only ``python -m`` would run it)."""
    import warnings

    warnings.warn('injector_sim.testing.executable(package, name) is deprecated: use '
                  'find_executable(name, package), a command line', DeprecationWarning,
                  stacklevel=2)
    argv = find_executable(name, package)
    if len(argv) != 1:
        raise FileNotFoundError(f'{package} {name} is not installed (it would run as '
                                f'{" ".join(argv)})')
    return argv[0]
