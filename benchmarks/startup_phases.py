"""Where the installed node's start goes, phase by phase, from exec to the first sample a
subscriber receives: per packaged preset, ``runs`` starts, each a timeline of stamps taken in
the node process (wrapped entry points, no change to the node) and by the probe.

    source scripts/ros_env.sh && .venv/bin/python benchmarks/startup_phases.py [runs [preset ...]]

The node runs as ``python -X importtime`` of this file (``--child``) with the install on
PYTHONPATH, which then calls the installed node's ``main``; every stamp is CLOCK_REALTIME
minus the instant before the process was started. Imports: -X importtime's cumulative times of
the top-level packages. numba: each dispatcher's compile call (a cache load, or a compile),
with its duration. Probe: when it matched the node's ``~/current`` writer, when the first
sample arrived, and that sample's source stamp (what ``bench --startup`` reports). Medians
over the runs, with the load average. Docs: docs/performance.md, Start-up.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAMPS_ENV = 'STARTUP_PHASES_FILE'
STARTED_ENV = 'STARTUP_PHASES_STARTED_NS'
NODE_NAME = 'startup_phases_node'
PREFIX = os.environ.get('STARTUP_PHASES_PREFIX', '').split()
"""STARTUP_PHASES_PREFIX='chrt -f 1': the node at real-time priority (what an idle machine
would give on this shared one)."""
IMPORTTIME = os.environ.get('STARTUP_PHASES_IMPORTTIME', '1') != '0'
"""STARTUP_PHASES_INSTALL=DIR: another colcon install (e.g. a build of main, to compare); run
with its FASTRTPS_DEFAULT_PROFILES_FILE, which the probe reads too."""
"""STARTUP_PHASES_IMPORTTIME=0: no -X importtime (which stretches the imports it times)."""


def _child() -> int:
    """The node process: wrap the entry points, stamp them, run the installed node's main."""
    started_ns = int(os.environ[STARTED_ENV])
    stamps: dict[str, float] = {}
    kernels: list[tuple[str, float, float]] = []

    def stamp(name: str) -> None:
        stamps.setdefault(name, (time.time_ns() - started_ns) * 1e-9)

    def timed(owner, attribute: str, name: str) -> None:
        original = getattr(owner, attribute)

        def wrapper(*args, **kwargs):
            stamp(name + ' begin')
            try:
                return original(*args, **kwargs)
            finally:
                stamp(name + ' end')
        setattr(owner, attribute, wrapper)

    stamp('interpreter up')
    import rclpy
    stamp('rclpy imported')
    import injector_sim.ros.node as node_module
    stamp('node module imported')
    import rclpy.node
    import rclpy.publisher

    from injector_sim.serving import injector as served

    server_class = node_module.InjectorServer
    timed(server_class, 'catch_up', 'first catch_up')
    timed(rclpy, 'init', 'rclpy.init')
    timed(rclpy.node.Node, '__init__', 'rcl node (participant)')
    timed(node_module, 'declare_model_parameters', 'declare model parameters')
    timed(node_module, 'declare_settings', 'declare settings')
    timed(node_module, 'InjectorServer', 'server build')
    timed(served, 'model_for', 'model build')
    timed(served, 'stepper_for', 'stepper build')
    timed(node_module.InjectorNode, 'create_interface', 'create interface')
    timed(node_module, 'load_kernels', 'load_kernels')
    publish = rclpy.publisher.Publisher.publish

    def first_publish(self, msg):
        if self.topic_name.endswith('/current'):
            stamp('first publish of ~/current')
        return publish(self, msg)
    rclpy.publisher.Publisher.publish = first_publish
    try:
        from numba.core import dispatcher
    except ImportError:
        dispatcher = None
    if dispatcher is not None:
        compile_for = dispatcher.Dispatcher.compile

        def compile_timed(self, sig):
            begin = time.time_ns()
            try:
                return compile_for(self, sig)
            finally:
                kernels.append((self.py_func.__name__, (begin - started_ns) * 1e-9,
                                (time.time_ns() - begin) * 1e-9))
        dispatcher.Dispatcher.compile = compile_timed
    sys.argv = ['node', *sys.argv[2:]]
    try:
        return node_module.main()
    finally:
        Path(os.environ[STAMPS_ENV]).write_text(json.dumps({'stamps': stamps,
                                                            'kernels': kernels}))


def _imports(stderr: str) -> dict[str, float]:
    """-X importtime's cumulative seconds of each top-level import (first level only)."""
    out: dict[str, float] = {}
    for line in stderr.splitlines():
        if not line.startswith('import time:') or 'cumulative' in line:
            continue
        _, cumulative, name = (part for part in line[len('import time:'):].split('|'))
        if name.startswith(' ') and not name.startswith('  '):
            top = name.strip().split('.')[0]
            out[top] = out.get(top, 0.0) + int(cumulative) * 1e-6
    return out


def run_once(params_file: Path, install: Path) -> dict:
    import rclpy
    from std_msgs.msg import Float64

    from injector_sim.processes import interrupt
    from injector_sim.resources import installed_env
    from injector_sim.ros.qos import reliable_qos

    env = installed_env(install)
    stamps_file = Path(tempfile.mkstemp(prefix='startup_phases_')[1])
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('startup_phases_probe', context=context)
    received: list[tuple[int, int]] = []
    subscription = probe.create_subscription(
        Float64, f'/{NODE_NAME}/current',
        lambda _m, info: received.append((time.time_ns(), info['source_timestamp'])),
        reliable_qos(10))
    load = os.getloadavg()[0]
    matched_ns = None
    started_ns = time.time_ns()
    env.update({STAMPS_ENV: str(stamps_file), STARTED_ENV: str(started_ns)})
    stderr = tempfile.TemporaryFile()
    process = subprocess.Popen(
        [*PREFIX, sys.executable, *(['-X', 'importtime'] if IMPORTTIME else []), __file__,
         '--child',
         '--ros-args', '-r', f'__node:={NODE_NAME}', '--params-file', str(params_file)],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr)
    deadline = time.monotonic() + 30.0
    while not received and time.monotonic() < deadline and process.poll() is None:
        _spin(probe, context)
        if matched_ns is None and subscription.get_publisher_count():
            matched_ns = time.time_ns()
    time.sleep(1.5)  # the kernels' load after the first sample
    interrupt(process)
    probe.destroy_node()
    rclpy.shutdown(context=context)
    stderr.seek(0)
    imports = _imports(stderr.read().decode(errors='replace'))
    stderr.close()
    child = json.loads(stamps_file.read_text() or '{}')
    stamps_file.unlink()
    stamps = child.get('stamps', {})
    if matched_ns is not None:
        stamps['probe matched the writer'] = (matched_ns - started_ns) * 1e-9
    if received:
        stamps['probe received (wall)'] = (received[0][0] - started_ns) * 1e-9
        stamps['first sample (source stamp)'] = (received[0][1] - started_ns) * 1e-9
    return {'load': load, 'stamps': stamps, 'imports': imports,
            'kernels': child.get('kernels', [])}


_EXECUTORS: dict = {}


def _spin(node, context) -> None:
    from rclpy.executors import SingleThreadedExecutor

    executor = _EXECUTORS.get(id(context))
    if executor is None:
        executor = _EXECUTORS[id(context)] = SingleThreadedExecutor(context=context)
        executor.add_node(node)
    executor.spin_once(timeout_sec=0.002)


def main() -> None:
    from injector_sim.analysis.bench_node import default_install
    from injector_sim.ros.network import enforce_network_rule
    from injector_sim.warm_up import preset_names

    enforce_network_rule()
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    install = Path(os.environ['STARTUP_PHASES_INSTALL']) if os.environ.get(
        'STARTUP_PHASES_INSTALL') else default_install()
    only = sys.argv[2:]
    for preset, path in preset_names().items():
        if only and preset not in only:
            continue
        results = [run_once(path, install) for _ in range(runs)]
        loads = [round(r['load'], 1) for r in results]
        print(f'\n{preset} ({path.name}), {runs} starts, load {loads}')
        names = sorted({n for r in results for n in r['stamps']},
                       key=lambda n: statistics.median(
                           r['stamps'][n] for r in results if n in r['stamps']))
        for name in names:
            values = [r['stamps'][name] for r in results if name in r['stamps']]
            print(f'  {name:34} median {statistics.median(values):6.3f} s   '
                  f'{" ".join(f"{v:.3f}" for v in values)}')
        print('  imports (cumulative, median s): ' + ', '.join(
            f'{k} {statistics.median(r["imports"].get(k, 0.0) for r in results):.3f}'
            for k in sorted(results[0]['imports'], key=lambda k: -results[0]['imports'][k])[:8]))
        print('  numba dispatcher compile calls (first run: at s, took s): ' + ', '.join(
            f'{name} {at:.2f}+{took:.3f}' for name, at, took in results[0]['kernels'][:12]))


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--child':
        sys.exit(_child())
    main()
