"""The project's network rule for processes it starts itself (bench, demo helpers).

ROS 2 discovery stays on this machine and each run gets a ROS domain of its own, claimed with a
lock file in the range scripts/ros_env.sh uses, so concurrent runs never share one. Mirrors
scripts/ros_env.sh: INJECTOR_SIM_ROS_DOMAIN_ID picks the domain explicitly, and a domain claimed
by a project script up the process tree (_INJECTOR_SIM_DOMAIN_OWNER) is kept.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

SCRIPT_DOMAIN_RANGE = range(20, 60)
_lock = None


def enforce_network_rule() -> int:
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a claimed ROS_DOMAIN_ID; return it."""
    global _lock
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    for name in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS'):
        os.environ.pop(name, None)
    explicit = os.environ.get('INJECTOR_SIM_ROS_DOMAIN_ID')
    if explicit:
        os.environ['ROS_DOMAIN_ID'] = explicit
        return int(explicit)
    owner = os.environ.get('_INJECTOR_SIM_DOMAIN_OWNER')
    if owner and os.environ.get('ROS_DOMAIN_ID') == owner:
        return int(owner)
    lock_dir = Path(os.environ.get('TMPDIR', tempfile.gettempdir())) / 'injector_sim_ros_domains'
    lock_dir.mkdir(parents=True, exist_ok=True)
    n = len(SCRIPT_DOMAIN_RANGE)
    start = os.getpid() % n
    domain = SCRIPT_DOMAIN_RANGE[start]
    for i in range(n):
        candidate = SCRIPT_DOMAIN_RANGE[(start + i) % n]
        handle = open(lock_dir / f'{candidate}.lock', 'a')  # held open for the whole run
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _lock, domain = handle, candidate
        break
    os.environ['ROS_DOMAIN_ID'] = os.environ['_INJECTOR_SIM_DOMAIN_OWNER'] = str(domain)
    return domain
