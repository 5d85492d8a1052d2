"""Start-up of the installed node: process start to its first published sample.

What ``ros2 run injector_sim node`` (here ``scripts/run.sh node``) costs before it serves:
the interpreter, rclpy, the model and its compiled kernels (loaded from numba's cache of the
install, which setup fills; compiled on an empty one). The probe subscribes before the node
starts; the time is the first ``~/current`` sample's DDS source timestamp minus the wall clock
just before the process was started (both CLOCK_REALTIME on this machine), and the node's CPU
seconds by then (what machine load stretches least), with the load average of the minute
before. Per packaged preset (:func:`injector_sim.warm_up.preset_names`): the first start
(``cold``: after setup the first start of the install, with the page cache as it is), then
started again (``warm``). A measurement, asserting nothing.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from injector_sim.analysis import procstat
from injector_sim.processes import interrupt
from injector_sim.resources import find_executable, installed_env

RUNS = {'cold': 'first start (the installed cache, page cache as it is)',
        'warm': 'started again',
        'empty_cache': 'empty numba cache (an install without the warm-up)'}
"""The runs of :func:`measure_startup` per preset, in order (``empty_cache`` on request)."""
NODE_NAME = 'startup_probe_node'
TIMEOUT_S = 60.0


def measure_first_sample(install: Path | None, *, numba_cache_dir: Path | None = None,
                         node_args: Sequence[str] = (), command: Sequence[str] = ()) -> dict:
    """Start the node, wait for its first sample; ``numba_cache_dir``: run it with that
    NUMBA_CACHE_DIR (an empty one is a cold cache) instead of the installed cache;
    ``command``: what starts the node (default: the installed executable of ``install``),
    e.g. ``['bash', 'scripts/run.sh', 'node']``."""
    import rclpy
    from std_msgs.msg import Float64

    from injector_sim.ros.qos import reliable_qos
    from injector_sim.ros.waiting import wait_for

    env = installed_env(install) if install is not None else dict(os.environ)
    if numba_cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = str(numba_cache_dir)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('startup_probe', context=context)
    stamps: list[int] = []
    node.create_subscription(
        Float64, f'/{NODE_NAME}/current',
        lambda _m, info: stamps.append(info['source_timestamp']),
        reliable_qos(10))
    command = list(command or find_executable(
        'node', prefixes=[install] if install is not None else None)) + [
        '--ros-args', '-r', f'__node:={NODE_NAME}', *node_args]
    log = tempfile.TemporaryFile()
    load_average = os.getloadavg()[0]
    started_ns = time.time_ns()
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log,
                               stderr=subprocess.STDOUT, env=env)
    cpu_at_first_s = None
    try:
        wait_for(lambda: bool(stamps) or process.poll() is not None, TIMEOUT_S, spin=node,
                 step_s=0.005)
        if stamps:
            cpu_at_first_s = procstat.cpu_seconds(process.pid)
    finally:
        interrupt(process)
        returncode = process.returncode
        node.destroy_node()
        rclpy.shutdown(context=context)
    log.seek(0)
    tail = log.read().decode(errors='replace')[-1500:]
    log.close()
    first_s = (stamps[0] - started_ns) * 1e-9 if stamps else None
    return {'first_sample_s': first_s, 'node_cpu_s': cpu_at_first_s,
            'load_average': load_average,
            'node_exit_code': returncode,
            'numba_cache': 'empty' if numba_cache_dir is not None else 'installed',
            'command': command, 'log_tail': tail if first_s is None else ''}


def measure_startup(install: Path | None, *, warm_runs: int = 2,
                    empty_cache: bool = False) -> dict:
    """Per packaged preset (name -> runs): ``cold``, the first start (the installed cache),
    ``warm``, a list of ``warm_runs`` starts again, and with ``empty_cache`` a start on an
    empty NUMBA_CACHE_DIR (it compiles: tens of seconds)."""
    from injector_sim.warm_up import preset_names

    results = {}
    for name, path in preset_names().items():
        args = ['--params-file', str(path)]
        runs: dict = {'params_file': str(path),
                      'cold': measure_first_sample(install, node_args=args)}
        runs['warm'] = [measure_first_sample(install, node_args=args) for _ in range(warm_runs)]
        if empty_cache:
            with tempfile.TemporaryDirectory(prefix='injector_sim_numba_') as empty:
                runs['empty_cache'] = measure_first_sample(
                    install, numba_cache_dir=Path(empty), node_args=args)
        results[name] = runs
    return results


def each_run(results: dict):
    """(preset, run key, run) of :func:`measure_startup`'s results, in table order."""
    for preset, runs in results.items():
        for key in RUNS:
            for run in runs.get(key) if isinstance(runs.get(key), list) else [runs.get(key)]:
                if run is not None:
                    yield preset, key, run
