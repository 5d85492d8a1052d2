#!/usr/bin/env python3
"""The project's network rule, its one implementation: ROS 2 discovery stays on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the deprecated ``ROS_LOCALHOST_ONLY`` and
``ROS_STATIC_PEERS`` are dropped) and each run gets a ROS domain of its own, claimed with a lock
file in ``$TMPDIR/injector_sim_ros_domains`` so concurrent runs on one machine never share one.

The user's own network is one switch away: ``INJECTOR_SIM_DISCOVERY_RANGE=SUBNET``
(:data:`DISCOVERY_SWITCH`; unset or ``LOCALHOST``: this machine only) makes the scripts
(ros_env.sh, the ``bringup`` verb), the executables (:func:`apply_discovery_switch`, before
``rclpy.init``) and the launch file discover on the local subnet, keeping the user's
``ROS_STATIC_PEERS``. A subnet has no lock files shared by its machines, so there the domain is
the user's: ``INJECTOR_SIM_ROS_DOMAIN_ID``, the same on every machine. Test runs ignore the
switch (:func:`localhost_discovery`, :func:`child_env`); only a test's own network namespaces
use SUBNET. The executables also load the project's Fast DDS profile
(``config/fastdds_profile.xml``: socket buffers, :func:`apply_dds_profile`) unless the user
names one.

Ranges: scripts and benchmarks 20-59, test runs 60-99. ``INJECTOR_SIM_ROS_DOMAIN_ID`` picks the
domain explicitly (to talk to the node from several terminals), and a domain claimed by a
project script up the process tree (``_INJECTOR_SIM_DOMAIN_OWNER`` equal to ``ROS_DOMAIN_ID``)
is kept. Test runs (the pytest plugin) can choose too, see :func:`choose_domain`:
``INJECTOR_SIM_TEST_DOMAIN_ID`` (an explicit domain, locked like a claimed one) and
``INJECTOR_SIM_TEST_DOMAIN_RANGE`` (``60-99``: where to claim one). Every domain given is
checked (an integer in 0-101, the IDs ROS 2 documents as safe on Linux); a bad one is a
:class:`DomainError` naming the variable.

Two ways in, one implementation:

* imported (``injector_sim.ros.network``) by every Python process the project starts itself:
  tests (test/conftest.py, the pytest plugin), benchmarks, scripts, the CLI;
* run as a plain script by scripts/ros_env.sh (bash), with whatever ``python3`` is on PATH
  (ros_env.sh is sourced by scripts/bootstrap.sh before the venv exists): stdlib only, no
  package import, no ROS import. See :func:`shell_main`.

Lock lifetime. A domain is held by an exclusive ``flock`` on its lock file, and a flock belongs
to the *open file* it was taken on: it lasts as long as any descriptor of that open file does.
A Python process opens the file and keeps it open (in ``_locks``) until it exits. A bash shell
cannot keep a descriptor of a child, so it opens the file itself (``exec {fd}>>FILE``) and lets
this script take the flock on that inherited descriptor (``shell --hold FD``): the lock then
belongs to the shell's open file and outlives the script, held until the shell and every child
that inherited the descriptor have exited, exactly as a ``flock FD`` in bash would be.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import shlex
import sys
import tempfile
from collections.abc import Iterator, MutableMapping
from pathlib import Path

SCRIPT_DOMAIN_RANGE = range(20, 60)
TEST_DOMAIN_RANGE = range(60, 100)
EXPLICIT_VARIABLE = 'INJECTOR_SIM_ROS_DOMAIN_ID'
"""Picks the domain of scripts and benchmarks explicitly (no lock)."""
OWNER_VARIABLE = '_INJECTOR_SIM_DOMAIN_OWNER'
"""The domain a project process up the tree claimed; kept while ROS_DOMAIN_ID still equals it."""
TEST_EXPLICIT_VARIABLE = 'INJECTOR_SIM_TEST_DOMAIN_ID'
"""Picks the domain of a test run explicitly (locked: another run holding it is an error)."""
TEST_RANGE_VARIABLE = 'INJECTOR_SIM_TEST_DOMAIN_RANGE'
"""Where a test run claims its domain, ``FIRST-LAST`` inclusive (default 60-99)."""
VALID_DOMAINS = range(0, 102)
"""ROS_DOMAIN_IDs this project accepts: 0-101, the ones ROS 2 documents as safe on Linux (higher
ones collide with the ephemeral port range)."""
RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
LOCALHOST = 'LOCALHOST'
SUBNET = 'SUBNET'
DROPPED = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS')
"""Variables the rule removes (the deprecated localhost switch, peers off this machine)."""
DISCOVERY_SWITCH = 'INJECTOR_SIM_DISCOVERY_RANGE'
"""The user's opt-in to their own network: ``SUBNET``; unset or ``LOCALHOST``: this machine."""
DISCOVERY_RANGES = (LOCALHOST, SUBNET)
DDS_PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
"""Where Fast DDS (ROS 2 Jazzy's default RMW) reads its default XML profile from."""
DDS_PROFILE_NAME = 'fastdds_profile.xml'
"""The project's Fast DDS profile in ``config/`` (socket buffers; docs/multi_machine.md)."""
_locks: dict[int, object] = {}
"""Domains this process holds: domain -> its open lock file (closing it releases the lock)."""


class DomainError(ValueError):
    """A domain (or range) given in the environment that cannot be used; says which and why."""


class SwitchError(DomainError):
    """:data:`DISCOVERY_SWITCH` set to something else than :data:`DISCOVERY_RANGES`."""


def parse_domain(text: str, source: str) -> int:
    """``text`` (from ``source``, a variable name) as a ROS_DOMAIN_ID in :data:`VALID_DOMAINS`."""
    try:
        domain = int(str(text).strip())
    except ValueError:
        raise DomainError(f'{source}={text!r} is not a ROS domain id (an integer in '
                          f'{VALID_DOMAINS[0]}-{VALID_DOMAINS[-1]})') from None
    if domain not in VALID_DOMAINS:
        raise DomainError(f'{source}={domain} is outside {VALID_DOMAINS[0]}-{VALID_DOMAINS[-1]}, '
                          'the ROS domain ids that are safe on Linux')
    return domain


def parse_range(text: str, source: str) -> range:
    """``'60-99'`` (inclusive; from ``source``) as a range of valid domains."""
    first, sep, last = str(text).strip().partition('-')
    if not sep:
        raise DomainError(f"{source}={text!r}: expected FIRST-LAST, e.g. '60-99'")
    low, high = parse_domain(first, source), parse_domain(last, source)
    if low > high:
        raise DomainError(f'{source}={text!r}: first domain {low} is above the last {high}')
    return range(low, high + 1)


# --- the environment ---------------------------------------------------------------------------
def discovery_range(env: MutableMapping[str, str]) -> str:
    """The discovery range :data:`DISCOVERY_SWITCH` in ``env`` asks for (default LOCALHOST)."""
    text = env.get(DISCOVERY_SWITCH, '').strip()
    if not text:
        return LOCALHOST
    if text.upper() not in DISCOVERY_RANGES:
        raise SwitchError(f'{DISCOVERY_SWITCH}={text!r}: expected {" or ".join(DISCOVERY_RANGES)}'
                          ' (unset: LOCALHOST, this machine only)')
    return text.upper()


def apply_rule(env: MutableMapping[str, str], discovery: str = LOCALHOST
               ) -> MutableMapping[str, str]:
    """``discovery`` (default localhost) in ``env`` (a dict or os.environ); returns it. The
    user's ROS_STATIC_PEERS are kept on a subnet, dropped on localhost."""
    env[RANGE_VARIABLE] = discovery
    for name in dropped_variables(discovery):
        env.pop(name, None)
    return env


def dropped_variables(discovery: str) -> tuple[str, ...]:
    """The variables :data:`DROPPED` that ``discovery`` removes (a subnet keeps the peers)."""
    return tuple(n for n in DROPPED if discovery == LOCALHOST or n != 'ROS_STATIC_PEERS')


def localhost_discovery() -> None:
    """The discovery part of the rule in ``os.environ``, whatever the switch says (tests)."""
    os.environ.pop(DISCOVERY_SWITCH, None)
    apply_rule(os.environ)


def apply_discovery_switch(env: MutableMapping[str, str] | None = None) -> str | None:
    """What an executable applies before ``rclpy.init``: the switch's discovery range and the
    project's DDS profile in ``env`` (default os.environ). Returns a note for stderr when it
    replaced a different ROS_AUTOMATIC_DISCOVERY_RANGE the user had set, else None. Raises
    :class:`SwitchError` for a bad switch."""
    env = os.environ if env is None else env
    discovery = discovery_range(env)
    before = env.get(RANGE_VARIABLE, '').strip().upper()
    apply_rule(env, discovery)
    apply_dds_profile(env)
    if not before or before == discovery:
        return None
    why = (f'{DISCOVERY_SWITCH}={SUBNET}' if discovery == SUBNET else
           f'injector_sim stays on this machine unless {DISCOVERY_SWITCH}={SUBNET}')
    return f'{RANGE_VARIABLE}={before} replaced by {discovery}: {why} (docs/multi_machine.md)'



def dds_profile_path() -> Path | None:
    """The project's Fast DDS profile: the installed or source tree copy (run as a plain script:
    the source tree's), None if there is none."""
    try:
        from injector_sim.resources import config_path
    except ImportError:
        path = Path(__file__).resolve().parents[2] / 'config' / DDS_PROFILE_NAME
        return path if path.is_file() else None
    try:
        return config_path(DDS_PROFILE_NAME)
    except FileNotFoundError:
        return None


def apply_dds_profile(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """The project's Fast DDS profile in ``env`` unless it names one already; returns it."""
    if not env.get(DDS_PROFILE_VARIABLE):
        path = dds_profile_path()
        if path is not None:
            env[DDS_PROFILE_VARIABLE] = str(path)
    return env


def child_env(base: dict[str, str], domain: int) -> dict[str, str]:
    """A copy of ``base`` for a child process under the rule on ``domain``, unbuffered output;
    localhost whatever the switch said (the switch is dropped: the test's processes)."""
    env = apply_rule(dict(base))
    env.pop(DISCOVERY_SWITCH, None)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def kept_domain(env: MutableMapping[str, str], explicit_variable: str = EXPLICIT_VARIABLE
                ) -> int | None:
    """The domain ``env`` asks for without a claim: ``explicit_variable`` if set, else the one a
    project process up the tree claimed (owner variable equal to ROS_DOMAIN_ID); else None."""
    explicit = env.get(explicit_variable)
    if explicit:
        return parse_domain(explicit, explicit_variable)
    owner = env.get(OWNER_VARIABLE)
    if owner and env.get('ROS_DOMAIN_ID') == owner:
        return parse_domain(owner, OWNER_VARIABLE)
    return None


# --- locks -------------------------------------------------------------------------------------
def lock_dir() -> Path:
    """Where the lock files are (shared by everyone on the machine: sticky, world-writable)."""
    path = Path(os.environ.get('TMPDIR') or tempfile.gettempdir()) / 'injector_sim_ros_domains'
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.chmod(path, 0o1777)
    except OSError:
        pass
    return path


def lock_path(domain: int) -> Path:
    return lock_dir() / f'{domain}.lock'


def try_lock(fd: int) -> bool:
    """An exclusive, non-blocking flock on the open file ``fd``; True when taken."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _candidates(domains: range, start: int) -> Iterator[int]:
    """``domains`` from a start derived from ``start`` (a pid), wrapping around."""
    n = len(domains)
    for i in range(n):
        yield domains[(start + i) % n]


def fallback_domain(domains: range, start: int) -> int:
    """The domain when every one of ``domains`` is taken: derived from ``start`` (no lock)."""
    return domains[start % len(domains)]


def claim_domain(domains: range, start: int | None = None) -> int:
    """A domain of ``domains`` whose lock file this process holds (until it exits); the one it
    holds already if any; a pid-derived one when all are taken."""
    held = next((d for d in _locks if d in domains), None)
    if held is not None:
        return held
    start = os.getpid() if start is None else start
    for domain in _candidates(domains, start):
        try:
            handle = open(lock_path(domain), 'a')  # held open for the whole run
        except OSError:
            continue
        if try_lock(handle.fileno()):
            _locks[domain] = handle
            return domain
        handle.close()
    return fallback_domain(domains, start)


def claim_explicit(domain: int, source: str, env: MutableMapping[str, str] | None = None) -> int:
    """Hold the lock of ``domain`` (asked for by ``source``) for this process; a
    :class:`DomainError` when another process holds it, unless that is a claimer up the process
    tree (``env``'s owner variable names it: a harness handing its domain down)."""
    if domain in _locks:
        return domain
    env = os.environ if env is None else env
    if env.get(OWNER_VARIABLE) == str(domain):
        return domain
    path = lock_path(domain)
    try:
        handle = open(path, 'a')
    except OSError as error:
        raise DomainError(f'{source}={domain}: cannot open its lock file {path}: '
                          f'{error}') from None
    if not try_lock(handle.fileno()):
        handle.close()
        raise DomainError(f'{source}={domain}: domain {domain} is in use by another run (its '
                          f'lock file {path} is held); pick another or leave {source} unset')
    _locks[domain] = handle
    return domain


def choose_domain(env: MutableMapping[str, str] | None = None,
                  explicit_variable: str = TEST_EXPLICIT_VARIABLE,
                  range_variable: str = TEST_RANGE_VARIABLE,
                  default: range = TEST_DOMAIN_RANGE) -> int:
    """The domain of a test run, held by this process: ``explicit_variable`` if set (validated
    and locked, :func:`claim_explicit`), else one claimed in ``range_variable``'s range (default
    ``default``); the one this process holds already if it holds one of that range. Raises
    :class:`DomainError` with the reason."""
    env = os.environ if env is None else env
    explicit = env.get(explicit_variable)
    if explicit:
        return claim_explicit(parse_domain(explicit, explicit_variable), explicit_variable, env)
    owner = env.get(OWNER_VARIABLE)
    text = env.get(range_variable)
    domains = parse_range(text, range_variable) if text else default
    if owner and env.get('ROS_DOMAIN_ID') == owner and int(owner) in domains:
        return parse_domain(owner, OWNER_VARIABLE)
    held = next((d for d in _locks if d in domains), None)
    if held is not None:
        return held
    domain = claim_domain(domains)
    if domain not in _locks:
        raise DomainError(f'every domain of {domains[0]}-{domains[-1]} is in use by another run '
                          f'(lock files in {lock_dir()}); widen {range_variable}')
    return domain


def free_domain(domains: range, start: int) -> int | None:
    """A domain of ``domains`` nobody holds right now (probed: its lock taken and released at
    once), or None. For a claim by another process, which must then take the lock itself."""
    for domain in _candidates(domains, start):
        try:
            with open(lock_path(domain), 'a') as handle:
                if try_lock(handle.fileno()):
                    return domain
        except OSError:
            continue
    return None


def subnet_domain_error() -> DomainError:
    return DomainError(f'{DISCOVERY_SWITCH}={SUBNET} needs the same ROS domain on every machine: '
                       f'export {EXPLICIT_VARIABLE} (0-101) too')


def enforce_network_rule(domains: range = SCRIPT_DOMAIN_RANGE,
                         explicit_variable: str = EXPLICIT_VARIABLE) -> int:
    """Apply the rule (or the switch's subnet) to ``os.environ`` (so to every child process too);
    return the domain: on a subnet the explicit one (else a :class:`DomainError`)."""
    discovery = discovery_range(os.environ)
    apply_rule(os.environ, discovery)
    domain = kept_domain(os.environ, explicit_variable)
    if domain is None and discovery == SUBNET:
        raise subnet_domain_error()
    if domain is None:
        domain = claim_domain(domains)
        os.environ[OWNER_VARIABLE] = str(domain)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    return domain


# --- the shell's side (scripts/ros_env.sh) -----------------------------------------------------
def shell_lines(env: MutableMapping[str, str], pid: int, hold_fd: int | None,
                domains: range = SCRIPT_DOMAIN_RANGE) -> list[str]:
    """Bash for ros_env.sh to ``eval``: the rule, and either ROS_DOMAIN_ID or the next step of
    the claim (see :func:`shell_main`)."""
    discovery = discovery_range(env)
    lines = [f'export {RANGE_VARIABLE}={discovery}']
    lines.append('unset ' + ' '.join(dropped_variables(discovery)))
    profile = None if env.get(DDS_PROFILE_VARIABLE) else dds_profile_path()
    if profile is not None:
        lines.append(f'export {DDS_PROFILE_VARIABLE}={shlex.quote(str(profile))}')
    domain = kept_domain(env)
    if domain is not None:
        return [*lines, f'export ROS_DOMAIN_ID={domain}', '_injsim_claim=']
    if discovery == SUBNET:
        raise subnet_domain_error()
    if hold_fd is not None:
        held = _domain_of_fd(hold_fd, domains)
        if held is not None and try_lock(hold_fd):
            return [*lines, f'export ROS_DOMAIN_ID={held} {OWNER_VARIABLE}={held}',
                    f'_INJSIM_DOMAIN_LOCK_FD={hold_fd}', '_injsim_claim=']
        lines.append(f'exec {hold_fd}>&-')  # lost the race for it: close, take the next one
    domain = free_domain(domains, pid)
    if domain is None:  # all taken: a pid-derived one, unlocked
        domain = fallback_domain(domains, pid)
        return [*lines, f'export ROS_DOMAIN_ID={domain} {OWNER_VARIABLE}={domain}',
                '_injsim_claim=']
    return [*lines, f'_injsim_claim={shlex.quote(str(lock_path(domain)))}']


def _domain_of_fd(fd: int, domains: range) -> int | None:
    """The domain whose lock file the open descriptor ``fd`` is, if any."""
    try:
        st = os.fstat(fd)
    except OSError:
        return None
    for domain in domains:
        try:
            other = os.stat(lock_path(domain))
        except OSError:
            continue
        if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
            return domain
    return None


def shell_main(argv: list[str] | None = None) -> int:
    """``python3 injector_sim/ros/network.py shell --pid $$ [--hold FD]``: print bash to eval.

    The claim from bash (scripts/ros_env.sh) is a short loop::

        eval "$(python3 network.py shell --pid $$)"        # rule; _injsim_claim=FILE or ''
        while [ -n "$_injsim_claim" ]; do
          exec {fd}>>"$_injsim_claim"                       # the shell opens the lock file
          eval "$(python3 network.py shell --pid $$ --hold $fd)"
        done

    ``--hold FD`` takes the flock on the shell's descriptor FD and, when it got it, prints
    ``export ROS_DOMAIN_ID=...`` (the lock stays with the shell's open file); when another run
    took that domain between the probe and the lock, it prints ``exec FD>&-`` and the next free
    lock file. Explicit and inherited domains are printed at once, without a claim.
    """
    parser = argparse.ArgumentParser(prog='network.py', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    shell = sub.add_parser('shell', help='print the rule as bash for scripts/ros_env.sh')
    shell.add_argument('--pid', type=int, default=os.getppid(),
                       help='where the search for a free domain starts (the shell: $$)')
    shell.add_argument('--hold', type=int, metavar='FD',
                       help="take the lock on the shell's open descriptor FD")
    args = parser.parse_args(argv)
    try:
        lines = shell_lines(os.environ, args.pid, args.hold)
    except DomainError as error:
        print(f'network.py: {error}', file=sys.stderr)
        return 2
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(shell_main())
