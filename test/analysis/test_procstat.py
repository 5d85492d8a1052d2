"""The /proc reader the benchmarks and the flood test report with."""

import math
import os
import subprocess
import sys

from injector_sim.analysis import procstat


def test_reads_this_process():
    before = procstat.cpu_seconds(os.getpid())
    sum(range(200_000))
    assert 0.0 <= before <= procstat.cpu_seconds(os.getpid())
    rss = procstat.rss_kib(os.getpid())
    assert 0 < rss <= procstat.peak_rss_kib(os.getpid())  # the peak read after: never lower
    assert procstat.cpu_model()


def test_a_process_that_is_gone_reads_as_nan():
    proc = subprocess.run([sys.executable, '-c', 'import os; print(os.getpid())'],
                          capture_output=True, text=True, check=True)
    exited = int(proc.stdout)  # exited and reaped; Linux hands out pids in increasing order,
    # so it is not reused before the pid counter wraps around
    with open('/proc/sys/kernel/pid_max') as f:
        never = int(f.read()) + 1  # above the largest pid: no such process can exist
    for pid in (exited, never):
        assert not os.path.exists(f'/proc/{pid}'), pid
        assert math.isnan(procstat.cpu_seconds(pid))
        assert math.isnan(procstat.rss_kib(pid))
