"""Benchmarks: they measure and report; nothing here asserts a time.

1. The real-time stepper's real-time factor (simulated s per CPU s) on the paper's 5 ms pulse at
   50 Hz, one injector: sampled at 1 kHz like the node, and events only; with the trajectory
   cache (as served) and without it (every trajectory integrated afresh); and events only
   through the compiled automaton, with and without its trajectory memo.
2. The same pulse train through the scipy reference (LSODA and Radau) and the ratio.
3. The stepper's worst event-time error against the reference on that run.
4. The node as its own process: CPU share of one core (from /proc) serving 1 and 4 injectors at
   1 kHz, and command-to-sample latencies across processes (published by the node, received by
   the probe; see LATENCIES).
5. Node scaling (:func:`measure_scaling`): 1-16 injectors by what is subscribed (lazy, every
   output, ``~/signals`` only), in one node process or several, next to the rclpy floor (a
   bare rclpy publisher of the same messages, :func:`floor_main`, run as
   ``python -m injector_sim.analysis.bench floor``).
"""

from __future__ import annotations

import bisect
import cProfile
import io
import os
import pstats
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from injector_sim.analysis import procstat
from injector_sim.analysis.reference import solve_reference
from injector_sim.errors import InputError
from injector_sim.interface import OUTPUT_TOPICS, SIGNALS_TOPIC
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.params import InjectorParams
from injector_sim.processes import interrupt
from injector_sim.resources import find_executable, installed_env
from injector_sim.stamps import NS_PER_S, set_stamp, stamp_ns

PERIOD_S = 0.02
WIDTH_S = 0.005


def train(seconds: float) -> list[tuple[float, float]]:
    return [(k * PERIOD_S + 1e-4, WIDTH_S) for k in range(int(round(seconds / PERIOD_S)))]


def run_stepper(params: InjectorParams, seconds: float, *, cache: bool, sample_rate_hz: float,
                record_transitions: bool = False) -> dict:
    """Serve the train the way the node does: schedule each pulse on arrival, sample the grid."""
    model = InjectorModel(params, cache_size=64 if cache else 0)
    stepper = InjectorStepper(model, record_transitions=record_transitions)
    pulses = train(seconds)
    grid = np.arange(1, int(seconds * sample_rate_hz) + 1) / sample_rate_hz \
        if sample_rate_hz else np.array([seconds])
    started = time.process_time()
    k = 0
    for start, width in pulses:
        while k < len(grid) and grid[k] < start:
            stepper.advance_to(float(grid[k]))
            k += 1
        stepper.advance_to(start)
        stepper.command_pulse(start, width)
        stepper.pop_reports()
    while k < len(grid):
        stepper.advance_to(float(grid[k]))
        k += 1
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': model.rhs_evaluations, 'cache_hits': model.cache_hits,
            'samples': int(len(grid)) if sample_rate_hz else 0,
            'transitions': stepper.transitions}


def run_compiled(params: InjectorParams, seconds: float, *, cache: bool) -> dict:
    """The same train, events only, through the compiled automaton: the whole schedule in one
    run (compiled code loaded and a fresh memo before the clock starts)."""
    CompiledAutomaton(params, cache_size=0).run(train(0.02), [0.02])
    automaton = CompiledAutomaton(params, cache_size=64 if cache else 0)
    pulses = train(seconds)
    started = time.process_time()
    run = automaton.run(pulses, [seconds])
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': run.rhs_evaluations, 'cache_hits': run.cache_hits, 'samples': 0,
            'transitions': run.transitions}


SIMULATE_PERIOD_S = 0.02


def measure_simulate_cli(params_file: Path | None, pulses: int = 1001, repeats: int = 3
                         ) -> dict:
    """``simulate --pulses N --period 0.02 --json`` as its own process, measured from outside:
    the process CPU (user + system, in clock ticks) of the N-pulse run minus that of a
    one-pulse run (start-up, imports, compiled code loaded), against the N - 1 periods that
    adds; the least of ``repeats`` runs each (start-up varies by more than a short train
    costs)."""
    def cpu_of(count: int) -> float:
        command = [sys.executable, '-m', 'injector_sim', 'simulate', '--pulses', str(count),
                   '--period', str(SIMULATE_PERIOD_S), '--json']
        if params_file is not None:
            command += ['--params', str(params_file)]
        before = os.times()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        after = os.times()
        return (after.children_user - before.children_user) \
            + (after.children_system - before.children_system)

    cpu_of(1)  # numba's disk cache filled, if this is the first run after an install
    one = min(cpu_of(1) for _ in range(repeats))
    many = min(cpu_of(pulses) for _ in range(repeats))
    simulated = (pulses - 1) * SIMULATE_PERIOD_S
    return {'pulses': pulses, 'cpu_s': many, 'one_pulse_cpu_s': one,
            'real_time_factor': simulated / max(many - one, 1e-9)}


def run_reference(params: InjectorParams, seconds: float, method: str) -> dict:
    pulses = train(seconds)
    started = time.process_time()
    solution = solve_reference(params, pulses, seconds, method=method, rtol=1e-10)
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': solution.rhs_evaluations, 'transitions': solution.transitions}


def worst_event_error_s(ours, theirs) -> float:
    if [(a.from_mode, a.to_mode, a.reason) for a in ours] != \
            [(b.from_mode, b.to_mode, b.reason) for b in theirs]:
        return float('inf')
    return max((abs(a.t_s - b.t_s) for a, b in zip(ours, theirs, strict=True)), default=0.0)


def profile_cold_stepper(params: InjectorParams, seconds: float = 1.0, top: int = 12) -> str:
    profiler = cProfile.Profile()
    profiler.enable()
    run_stepper(params, seconds, cache=False, sample_rate_hz=1000.0)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats('tottime').print_stats(top)
    return out.getvalue()


# --- the node as its own process ------------------------------------------------------------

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
        returncode = _stop(process)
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
            'latency_ms': {kind: _stats(values) for kind, values in latencies.items()},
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


def _stats(values: Sequence[float]) -> dict:
    data = np.array(values) if len(values) else np.array([np.nan])
    return {'n': len(values), 'p50': float(np.percentile(data, 50)),
            'p99': float(np.percentile(data, 99)), 'max': float(data.max())}


def machine() -> dict:
    return {'cpu': procstat.cpu_model(), 'cores': os.cpu_count(), 'python': sys.version.split()[0],
            'load_average': os.getloadavg()}


def default_install() -> Path | None:
    """The project's colcon install (scripts/bootstrap.sh), when running from the source tree."""
    from injector_sim.resources import share_dir, source_root

    share = share_dir()
    if share is not None:
        return share.parent.parent
    root = source_root()
    candidate = root / '.build' / 'install' if root else None
    return candidate if candidate is not None and candidate.is_dir() else None


# --- node scaling: many injectors, by what is subscribed, next to what rclpy itself costs ---

SUBSCRIPTIONS = {
    'lazy': 'nothing subscribed but /diagnostics: the node publishes no sample',
    'all': 'every output topic of every injector subscribed',
    'signals': "only each injector's stamped all-signals topic (~/<name>/signals) subscribed",
}
"""What the probe subscribes in a scaling run (:func:`measure_scaling`)."""

FLOOR = 'rclpy floor'
"""The layout of a run of :func:`floor_main` (a bare rclpy publisher) in place of the node."""


def subscribed_topics(subscription: str) -> tuple[str, ...]:
    """The output topics of each injector that ``subscription`` (:data:`SUBSCRIPTIONS`) reads."""
    if subscription not in SUBSCRIPTIONS:
        raise InputError(f'unknown subscription {subscription!r}; '
                         f'one of {", ".join(SUBSCRIPTIONS)}')
    return {'lazy': (), 'all': tuple(t.name for t in OUTPUT_TOPICS),
            'signals': (SIGNALS_TOPIC,)}[subscription]


def process_layout(injectors: int, per_process: int | None = None) -> list[list[str]]:
    """Injector names ``inj1..`` split into processes of at most ``per_process`` (None: one)."""
    names = [f'inj{i + 1}' for i in range(injectors)]
    size = per_process or injectors
    return [names[i:i + size] for i in range(0, injectors, size)]


def cdr_stamp_ns(data: bytes) -> int:
    """The header stamp of a serialised stamped message (CDR: a 4-byte encapsulation header,
    then ``header.stamp`` as int32 sec, uint32 nanosec in the byte order the header states),
    read without deserialising the message."""
    sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * NS_PER_S + nanosec


def measure_scaling(injectors: int, subscription: str, seconds: float, install: Path | None, *,
                    per_process: int | None = None, floor: bool = False,
                    pulses_hz: float = 50.0, width_s: float = WIDTH_S, warmup_s: float = 2.0,
                    log_dir: Path | None = None) -> dict:
    """Serve ``injectors`` at 1 kHz in node processes of ``per_process`` injectors each (None:
    one process), or run the bare rclpy publisher of the same topics (``floor``), and measure
    over ``seconds``: the summed CPU share of one core (/proc), messages per second published
    (the node's own ``samples`` counter, from its status on /diagnostics, times the topics
    subscribed), the stamp-to-arrival lag of the first injector's ``~/signals`` in each process
    (the sample's stamp to its DDS reception timestamp here, so this probe's executor is not
    in it) and the samples the node skipped (its ``skipped_samples`` counter). A node too busy
    to publish its status around the window (its sampler behind, holding the lock) leaves
    ``skipped_samples`` None and the rate counted by the probe instead
    (``samples_counted_by``): the distinct stamps of those lag samples, times the injectors of
    each process.

    ``subscription`` (:data:`SUBSCRIPTIONS`) picks what is subscribed. Every subscription but
    those lag samples and /diagnostics belongs to a second node of this probe that is never
    spun: DDS matches and receives them (the publisher pays what it pays for any reader) and
    this process's Python does nothing per message, so the probe cannot fall behind and stall
    nothing. The node gets a ``width_s`` command at ``pulses_hz`` per injector (the floor none).
    Each process's output goes to
    ``<log_dir>/scaling_<node|floor>_<injectors>_<subscription>_<k>.log``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from injector_sim.interface import (
        COMMAND_TOPIC,
        DIAGNOSTICS_TOPIC,
        JOINT_STATE,
        OUTPUTS_BY_NAME,
    )
    from injector_sim.ros.qos import DIAGNOSTICS_QOS, output_qos
    from injector_sim.ros.waiting import wait_for
    from injector_sim.storage.report_codec import STATUS_SUFFIX

    topics = subscribed_topics(subscription)
    layout = process_layout(injectors, per_process)
    kind = 'floor' if floor else 'node'
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix='injector_sim_bench_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    node_names = [f'bench_{kind}_{k + 1}' for k in range(len(layout))]
    processes, logs = [], []
    for k, (node_name, names) in enumerate(zip(node_names, layout, strict=True)):
        if floor:
            command = [sys.executable, '-m', 'injector_sim.analysis.bench', 'floor', node_name,
                       ','.join(names)]
        else:
            command = node_command(install) + [
                '--ros-args', '-r', f'__node:={node_name}',
                '-p', f'injector_names:=[{",".join(names)}]']
        logs.append(log_dir / f'scaling_{kind}_{injectors}_{subscription}_{k + 1}.log')
        with open(logs[-1], 'wb') as log:
            processes.append(subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=installed_env(install) if install else None))
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('bench_scaling_probe', context=context)
    sinks = rclpy.create_node('bench_scaling_sinks', context=context)  # never spun
    reliable = output_qos()
    status_marker = STATUS_SUFFIX.encode()
    statuses: dict[str, list[tuple[int, int, int]]] = {}  # name: (stamp, samples, skipped)
    lags: list[tuple[int, int, int]] = []  # (reception ns, stamp ns, process) of lag samples

    def on_diagnostics(data: bytes) -> None:
        if status_marker not in data:  # pulse reports: not decoded
            return
        msg = deserialize_message(data, DiagnosticArray)
        stamp = stamp_ns(msg.header.stamp)
        for status in msg.status:
            if status.name.endswith(STATUS_SUFFIX):
                values = {kv.key: kv.value for kv in status.values}
                statuses.setdefault(status.name, []).append(
                    (stamp, int(values.get('samples', 0)),
                     int(values.get('skipped_samples', 0))))

    probe.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                              DIAGNOSTICS_QOS, raw=True)
    sink_subscriptions = []
    for k, (node_name, names) in enumerate(zip(node_names, layout, strict=True)):
        for name in names:
            for topic in topics:
                path = f'/{node_name}/{name}/{topic}'
                msg_type = JointState if OUTPUTS_BY_NAME[topic].msg_type == JOINT_STATE \
                    else Float64
                if name == names[0] and topic == SIGNALS_TOPIC:
                    probe.create_subscription(
                        JointState, path, lambda data, info, k=k: lags.append(
                            (info['received_timestamp'], cdr_stamp_ns(data), k)), reliable,
                        raw=True)
                else:
                    sink_subscriptions.append(sinks.create_subscription(
                        msg_type, path, lambda data: None, reliable, raw=True))
    commands = [probe.create_publisher(Float64, f'/{node_name}/{name}/{COMMAND_TOPIC}', 10)
                for node_name, names in zip(node_names, layout, strict=True) for name in names] \
        if not floor and pulses_hz > 0 else []
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    sent, ready = 0, False
    cpu0 = cpu1 = probe0 = probe1 = NAN
    wall0 = wall1 = time.monotonic()
    wall0_ns = wall1_ns = time.time_ns()
    try:
        ready = wait_for(lambda: any(p.poll() is not None for p in processes) or (
            len(statuses) >= injectors and all(s.get_publisher_count() for s in sink_subscriptions)
            and all(p.get_subscription_count() for p in commands)
            and (SIGNALS_TOPIC not in topics or len(lags) > 0)), 60.0) \
            and all(p.poll() is None for p in processes)
        if ready:
            time.sleep(warmup_s)
            cpu0, probe0 = _cpu(processes), time.process_time()
            wall0, wall0_ns = time.monotonic(), time.time_ns()
            next_s = wall0
            while time.monotonic() - wall0 < seconds and all(p.poll() is None for p in processes):
                if commands:
                    for publisher in commands:
                        publisher.publish(Float64(data=width_s))
                    sent += len(commands)
                    next_s += 1.0 / pulses_hz
                else:
                    next_s += 0.1
                time.sleep(max(0.0, next_s - time.monotonic()))
            cpu1, probe1 = _cpu(processes), time.process_time()
            wall1, wall1_ns = time.monotonic(), time.time_ns()
            wait_for(lambda: all(v[-1][0] >= wall1_ns for v in statuses.values()), 10.0)
    finally:
        exit_codes = [_stop(p) for p in processes]
        executor.shutdown()
        probe.destroy_node()
        sinks.destroy_node()
        rclpy.shutdown(context=context)
        spin.join(timeout=5)
    samples_per_s, skipped = 0.0, 0
    window_ns = wall1_ns - wall0_ns
    counted = len(statuses) >= injectors
    for values in statuses.values():
        before = [v for v in values if v[0] <= wall0_ns]
        after = [v for v in values if v[0] >= wall1_ns]
        if before and after:
            (t0, n0, s0), (t1, n1, s1) = before[-1], after[0]
            samples_per_s += (n1 - n0) / ((t1 - t0) / NS_PER_S)
            skipped += s1 - s0
        else:
            counted = False
    counted_by = 'node status'
    if not counted:  # a status around the window did not arrive: the node was too busy
        skipped, counted_by = None, 'probe'
        samples_per_s = sum(
            len(names) * len({stamp for _, stamp, k in lags if k == first and
                              wall0_ns <= stamp <= wall1_ns}) / (window_ns / NS_PER_S)
            for first, names in enumerate(layout)) if SIGNALS_TOPIC in topics else NAN
    lag_ms = [(rx - stamp) / 1e6 for rx, stamp, _ in lags if wall0_ns <= stamp <= wall1_ns]
    window_s = wall1 - wall0
    return {'layout': FLOOR if floor else 'node', 'injectors': injectors,
            'processes': len(layout), 'subscription': subscription, 'topics': list(topics),
            'seconds': window_s,
            'cpu_share_of_core': (cpu1 - cpu0) / window_s if window_s > 0 else NAN,
            'probe_cpu_share_of_core': (probe1 - probe0) / window_s if window_s > 0 else NAN,
            'samples_per_s': samples_per_s, 'messages_per_s': samples_per_s * len(topics),
            'lag_ms': _stats(lag_ms), 'skipped_samples': None if floor else skipped,
            'counted': counted, 'samples_counted_by': counted_by,
            'ready': ready, 'commands': sent, 'pulses_hz': 0.0 if floor else pulses_hz,
            'exit_codes': exit_codes, 'logs': [str(p) for p in logs],
            'log_tails': [p.read_text(errors='replace')[-2000:] for p in logs],
            'load_average': os.getloadavg()}


NAN = float('nan')


def _cpu(processes: Sequence[subprocess.Popen]) -> float:
    return sum(procstat.cpu_seconds(p.pid) for p in processes)


def _stop(process: subprocess.Popen) -> int:
    """SIGINT, then the exit code (killed after :data:`~injector_sim.processes.STOP_TIMEOUT_S`)."""
    interrupt(process)
    return process.returncode


def floor_main(argv: Sequence[str]) -> int:
    """``python -m injector_sim.analysis.bench floor NODE_NAME inj1,inj2,..``: a bare rclpy
    publisher, what rclpy itself costs for the node's output. Per injector the node's output
    topics (same types and QoS), and, like the node's sampler, a thread that wakes at 200 Hz and
    publishes the due 1 kHz grid samples on every topic that has a subscriber, each sample a
    message of the straightforward rclpy kind (one reused message, its fields set, publish());
    a status per injector on /diagnostics every second with its ``samples`` count. No model,
    no inputs. Runs until SIGINT or SIGTERM, then exits 0."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Header

    from injector_sim.interface import DIAGNOSTICS_TOPIC, JOINT_STATE, SIGNAL_NAMES, joint_name
    from injector_sim.ros.qos import DIAGNOSTICS_QOS, output_qos
    from injector_sim.serving import SERVING_SETTINGS
    from injector_sim.storage.report_codec import STATUS_SUFFIX

    node_name, names = argv[0], [n for n in argv[1].split(',') if n]
    period_ns = round(NS_PER_S / SERVING_SETTINGS['publish_rate_hz'].default)
    batch_s = 1.0 / SERVING_SETTINGS['batch_rate_hz'].default
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # SIGINT: see the end
    node = rclpy.create_node(node_name)
    qos = output_qos()
    outputs = []  # per injector: [(publisher, message, kind)]
    for name in names:
        topics = []
        for topic in OUTPUT_TOPICS:
            if topic.name == SIGNALS_TOPIC:
                msg, what = JointState(name=list(SIGNAL_NAMES)), 'signals'
            elif topic.msg_type == JOINT_STATE:
                msg, what = JointState(name=[joint_name(name)]), 'joint'
            else:
                msg, what = Float64(), 'float'
            topics.append((node.create_publisher(type(msg), f'~/{name}/{topic.name}', qos),
                           msg, what))
        outputs.append(topics)
    samples = dict.fromkeys(names, 0)
    diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
    stopping = threading.Event()

    def publish_status() -> None:
        now = node.get_clock().now().to_msg()
        diagnostics.publish(DiagnosticArray(header=Header(stamp=now), status=[DiagnosticStatus(
            name=f'{node.get_fully_qualified_name()}/{n}{STATUS_SUFFIX}', hardware_id=n,
            values=[KeyValue(key='samples', value=str(samples[n]))]) for n in names]))

    def publish_loop() -> None:
        next_ns = time.time_ns() // period_ns * period_ns
        while not stopping.wait(batch_s):
            due = range(next_ns + period_ns, time.time_ns() + 1, period_ns)
            if not due:
                continue
            next_ns = due[-1]
            for name, topics in zip(names, outputs, strict=True):
                for publisher, msg, what in topics:
                    if not publisher.get_subscription_count():
                        continue
                    for t_ns in due:
                        value = t_ns * 1e-12
                        if what == 'float':
                            msg.data = value
                        else:
                            set_stamp(msg.header.stamp, t_ns)
                            if what == 'joint':
                                msg.position, msg.velocity, msg.effort = [value], [value], [value]
                            else:
                                msg.position = [value] * len(SIGNAL_NAMES)
                        publisher.publish(msg)
                samples[name] += len(due)

    node.create_timer(1.0, publish_status)
    thread = threading.Thread(target=publish_loop, name='floor_publisher', daemon=True)
    thread.start()
    # SIGINT stops the publisher thread before the context is shut down, never during a publish
    signal.signal(signal.SIGINT, lambda *_: stopping.set())
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stopping.is_set():
        executor.spin_once(timeout_sec=0.1)
    thread.join(timeout=5)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    if sys.argv[1:2] != ['floor'] or len(sys.argv) != 4:
        sys.exit('usage: python -m injector_sim.analysis.bench floor NODE_NAME NAME,NAME,..')
    sys.exit(floor_main(sys.argv[2:]))
