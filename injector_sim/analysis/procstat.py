"""What Linux's /proc says about a process: its CPU time and memory (the benchmarks and the
tests that report them). Stdlib only. A process that is gone (or a field /proc lacks) reads as
NaN, so a measurement around a process that died early still reports."""

from __future__ import annotations

import os
from pathlib import Path

NAN = float('nan')


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (utime + stime of /proc/<pid>/stat)."""
    try:
        # the fields after the command name, which is in parentheses and may hold spaces
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return NAN


def status_kib(pid: int, key: str) -> float:
    """A memory line of /proc/<pid>/status in KiB, e.g. ``VmRSS`` (resident now) or ``VmHWM``
    (peak resident)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith(key + ':'):
                return float(line.split()[1])
    except (OSError, IndexError, ValueError):
        pass
    return NAN


def rss_kib(pid: int) -> float:
    """Resident memory of ``pid`` now [KiB]."""
    return status_kib(pid, 'VmRSS')


def peak_rss_kib(pid: int) -> float:
    """Peak resident memory of ``pid`` so far [KiB]."""
    return status_kib(pid, 'VmHWM')


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), 'unknown' where it says none."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return 'unknown'
