"""Benchmark of the node as its own process: its CPU share of one core (from /proc) serving
1 and 4 injectors at 1 kHz, and command-to-sample latencies across processes (published by the
node, received by the probe; see :data:`LATENCIES`). Measures and reports; asserts no time.
"""

from __future__ import annotations

import bisect
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from injector_sim.analysis import procstat
from injector_sim.analysis.bench import WIDTH_S
from injector_sim.interface import OUTPUT_TOPICS
from injector_sim.processes import interrupt
from injector_sim.resources import find_executable, installed_env
from injector_sim.stamps import stamp_ns


def node_command(install: Path | None) -> list[str]:
    """The installed executable (what `ros2 run injector_sim node` starts) if built, else the
    module from this interpreter."""
    return find_executable('node', prefixes=[install] if install is not None else None)


LATENCIES = {
    'voltage_published': 'first voltage sample > 0 of the pulse, as published (its DDS source '
                         "timestamp): the command's hop, the node's executor and work",
    'voltage_received': 'that sample as received here (adds the return hop and this probe)',
    'current_received': 'the current sample published with it, as received',
    'joint_state_received': 'the input-instant JointState sample (stamp off the 1 ms grid) as '
                            'received',
}
"""Command-to-sample latencies :func:`measure_node` reports (from the probe's publish())."""


def measure_node(injectors: int, seconds: float, install: Path | None, *, pulses_hz: float = 50.0,
                 width_s: float = WIDTH_S, listen_all: bool = False,
                 node_args: Sequence[str] = (), warmup_s: float = 3.0,
                 log_dir: Path | None = None) -> dict:
    """Start the node (``node_args``: extra ROS arguments, e.g. ``-p batch_rate_hz:=200.0``),
    send a ``width_s`` command to every injector at ``pulses_hz`` (0: none) from this process,
    measure the node's CPU share over ``seconds`` and, for the first injector, each command's
    latencies (:data:`LATENCIES`). The probe listens to the first injector's voltage, current
    and joint_state only (subscribing more would load this process and show up as latency),
    unless ``listen_all``: then it subscribes every output of every injector too (each costs the
    node a DDS write per sample, and this probe, a Python executor, falls behind: its backlog
    shows in the "received" latencies). The node's output goes to
    ``<log_dir>/node_<injectors>.log``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from injector_sim.interface import JOINT_STATE, JOINT_STATE_TOPIC
    from injector_sim.ros.qos import output_qos
    from injector_sim.ros.waiting import wait_for

    names = [f'inj{i + 1}' for i in range(injectors)] if injectors > 1 else ['']
    args = ['--ros-args', '-r', '__node:=bench_injector']
    if injectors > 1:
        args += ['-p', f'injector_names:=[{",".join(names)}]']
    for arg in node_args:  # '-p batch_rate_hz:=200.0': an option and its value
        args += arg.split(' ', 1)
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix='injector_sim_bench_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f'node_{injectors}.log'
    with open(log_path, 'wb') as log:  # stdout and stderr: nothing the node says is lost
        process = subprocess.Popen(  # the install on top: the workspace need not be sourced
            node_command(install) + args, stdin=subprocess.DEVNULL, stdout=log,
            stderr=subprocess.STDOUT, env=installed_env(install) if install else None)
    # The probe has two threads too (publisher loop, executor): with the default 5 ms GIL
    # switch interval its own stamps would carry up to 5 ms of waiting for the interpreter.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_probe', context=context)
    qos = output_qos()
    probe = names[0]
    prefix = {n: '/bench_injector/' + (f'{n}/' if n else '') for n in names}
    voltages: list[tuple[int, float, int]] = []  # (arrival, value, source timestamp)
    currents: list[tuple[int, int]] = []  # (arrival, source timestamp)
    joints: list[tuple[int, int]] = []  # (arrival, stamp)
    node.create_subscription(Float64, prefix[probe] + 'voltage', lambda m, info: voltages.append(
        (time.monotonic_ns(), m.data, info['source_timestamp'])), qos)
    node.create_subscription(Float64, prefix[probe] + 'current', lambda m, info: currents.append(
        (time.monotonic_ns(), info['source_timestamp'])), qos)
    node.create_subscription(
        JointState, prefix[probe] + JOINT_STATE_TOPIC, lambda m: joints.append(
            (time.monotonic_ns(), stamp_ns(m.header.stamp))),
        qos)
    if listen_all:
        for name in names:
            for topic in OUTPUT_TOPICS:
                if name != probe or topic.name not in ('voltage', 'current', JOINT_STATE_TOPIC):
                    node.create_subscription(JointState if topic.msg_type == JOINT_STATE
                                             else Float64, prefix[name] + topic.name,
                                             lambda m: None, qos)
    publishers = {n: node.create_publisher(Float64, prefix[n] + 'command', 10) for n in names}
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    sent: list[tuple[int, int]] = []  # the probe injector's commands: (monotonic, wall) ns
    commands = 0
    try:
        wait_for(lambda: process.poll() is not None or (
            all(p.get_subscription_count() for p in publishers.values()) and currents), 30.0)
        time.sleep(warmup_s)
        cpu0, wall0 = procstat.cpu_seconds(process.pid), time.monotonic()
        next_s = wall0
        while time.monotonic() - wall0 < seconds and process.poll() is None:
            if pulses_hz > 0:
                for name in names:
                    if name == probe:
                        sent.append((time.monotonic_ns(), time.time_ns()))
                    publishers[name].publish(Float64(data=width_s))
                    commands += 1
                next_s += 1.0 / pulses_hz
            else:
                next_s += 0.1
            time.sleep(max(0.0, next_s - time.monotonic()))
        cpu1, wall1 = procstat.cpu_seconds(process.pid), time.monotonic()
        time.sleep(0.5)
    finally:
        returncode = stop_exit_code(process)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        spin.join(timeout=5)
        sys.setswitchinterval(switch_interval)
    latencies = command_latencies(sent, voltages, currents, joints)
    return {'injectors': injectors, 'seconds': wall1 - wall0,
            'cpu_share_of_core': (cpu1 - cpu0) / (wall1 - wall0), 'pulses_hz': pulses_hz,
            'width_s': width_s, 'listen_all': listen_all, 'node_args': list(node_args),
            'commands': commands, 'latency_commands': len(sent),
            'latency_ms': {kind: percentile_summary(values) for kind, values in latencies.items()},
            'current_samples_received': len(currents), 'node_exit_code': returncode,
            'node_log': str(log_path),
            'node_log_tail': log_path.read_text(errors='replace')[-2000:]}


def command_latencies(sent: Sequence[tuple[int, int]],
                      voltages: Sequence[tuple[int, float, int]],
                      currents: Sequence[tuple[int, int]], joints: Sequence[tuple[int, int]],
                      grid_ns: int = 1_000_000) -> dict[str, list[float]]:
    """Per command (``sent``: its monotonic and wall-clock ns) the :data:`LATENCIES` in ms.

    Samples are (monotonic ns of arrival, value, wall-clock ns of the DDS source timestamp) for
    the voltage, (arrival, source) for the current and (arrival, stamp) for the joint_state, in
    arrival order. A command's samples are found by the node's clock (source timestamp, stamp),
    not by arrival, so a probe that falls behind (``listen_all``) still pairs each command with
    its own pulse; its backlog shows in the "received" latencies only. A command whose pulse
    was not seen is left out."""
    out: dict[str, list[float]] = {kind: [] for kind in LATENCIES}
    volt_source = [v[2] for v in voltages]
    current_source = [c[1] for c in currents]
    joint_stamps = [j[1] for j in joints]
    for sent_mono, sent_wall in sent:
        rise = _first(voltages, bisect.bisect_left(volt_source, sent_wall),
                      lambda v: v[1] > 0.0)
        if rise is not None:
            out['voltage_published'].append((rise[2] - sent_wall) / 1e6)
            out['voltage_received'].append((rise[0] - sent_mono) / 1e6)
            i = bisect.bisect_left(current_source, rise[2])
            if i < len(currents):
                out['current_received'].append((currents[i][0] - sent_mono) / 1e6)
        off_grid = _first(joints, bisect.bisect_left(joint_stamps, sent_wall),
                          lambda j: j[1] % grid_ns != 0)
        if off_grid is not None:
            out['joint_state_received'].append((off_grid[0] - sent_mono) / 1e6)
    return out


def _first(items: Sequence, start: int, predicate):
    """The first of ``items[start:]`` for which ``predicate`` holds (no copy), else None."""
    for i in range(start, len(items)):
        if predicate(items[i]):
            return items[i]
    return None


def percentile_summary(values: Sequence[float]) -> dict:
    """Count, median, 99th percentile and maximum of ``values`` (NaN for none)."""
    data = np.array(values) if len(values) else np.array([np.nan])
    return {'n': len(values), 'p50': float(np.percentile(data, 50)),
            'p99': float(np.percentile(data, 99)), 'max': float(data.max())}


def stop_exit_code(process: subprocess.Popen) -> int:
    """SIGINT, then the exit code (killed after :data:`~injector_sim.processes.STOP_TIMEOUT_S`)."""
    interrupt(process)
    return process.returncode


def default_install() -> Path | None:
    """The project's colcon install (scripts/bootstrap.sh), when running from the source tree."""
    from injector_sim.resources import share_dir, source_root

    share = share_dir()
    if share is not None:
        return share.parent.parent
    root = source_root()
    candidate = root / '.build' / 'install' if root else None
    return candidate if candidate is not None and candidate.is_dir() else None
