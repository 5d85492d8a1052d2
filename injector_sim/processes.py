"""Stopping a child process the way ROS executables expect: SIGINT (their clean shutdown), then
SIGKILL if it has not exited in time. Stdlib only; used by the bench, the bringup, the
start-up probe and the two-host rig."""

from __future__ import annotations

import signal
import subprocess

STOP_TIMEOUT_S = 20.0
"""How long a process gets to exit after SIGINT before it is killed."""


def interrupt(process: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> bool:
    """SIGINT ``process`` (if it still runs) and wait for it; SIGKILL after ``timeout_s``.
    Returns whether it had to be killed; its exit code is ``process.returncode``."""
    if process.poll() is not None:
        return False
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=timeout_s)
        return False
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        return True
