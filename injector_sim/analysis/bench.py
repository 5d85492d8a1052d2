"""Benchmarks (issue 8): they measure and report; nothing here asserts a time.

1. The real-time stepper's real-time factor (simulated s per CPU s) on the paper's 5 ms pulse at
   50 Hz, one injector: sampled at 1 kHz like the node, and events only; with the trajectory
   cache (as served) and without it (every trajectory integrated afresh).
2. The same pulse train through the scipy reference (LSODA and Radau) and the ratio.
3. The stepper's worst event-time error against the reference on that run.
4. The node as its own process: CPU share of one core (from /proc) serving 1 and 4 injectors at
   1 kHz, and command-to-first-current-sample latency across processes.
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from injector_sim.analysis import procstat
from injector_sim.analysis.reference import solve_reference
from injector_sim.model.params import InjectorParams
from injector_sim.model.stepper import InjectorModel, InjectorStepper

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
    if install is not None and (install / 'lib' / 'injector_sim' / 'node').is_file():
        return [str(install / 'lib' / 'injector_sim' / 'node')]
    return [sys.executable, '-m', 'injector_sim.ros.node']


def measure_node(injectors: int, seconds: float, install: Path | None, *, pulses_hz: float = 50.0,
                 warmup_s: float = 3.0) -> dict:
    """Start the node, drive every injector with 5 ms pulses at ``pulses_hz`` from this process,
    measure the node's CPU share over ``seconds`` and each command's latency to its first
    current sample."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    names = [f'inj{i + 1}' for i in range(injectors)] if injectors > 1 else ['']
    args = ['--ros-args', '-r', '__node:=bench_injector']
    if injectors > 1:
        args += ['-p', f'injector_names:={names!r}'.replace("'", '"')]
    process = subprocess.Popen(node_command(install) + args, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    # The probe has two threads too (publisher loop, executor): with the default 5 ms GIL
    # switch interval its own stamps would carry up to 5 ms of waiting for the interpreter.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_probe', context=context)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    # The probe listens to the first injector only: subscribing to every injector's samples
    # would load this process (not the node) and show up as latency.
    probe = names[0]
    arrivals: dict[str, list[tuple[int, float]]] = {probe: []}
    voltages: dict[str, list[tuple[int, float]]] = {probe: []}
    publishers = {}
    for name in names:
        prefix = '/bench_injector/' + (f'{name}/' if name else '')
        publishers[name] = node.create_publisher(Float64, prefix + 'command', 10)
        if name != probe:
            continue
        node.create_subscription(
            Float64, prefix + 'current',
            lambda m, n=name: arrivals[n].append((time.monotonic_ns(), m.data)), qos)
        node.create_subscription(
            Float64, prefix + 'voltage',
            lambda m, n=name: voltages[n].append((time.monotonic_ns(), m.data)), qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    sent: dict[str, list[int]] = {n: [] for n in names}
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not (
                all(p.get_subscription_count() for p in publishers.values()) and arrivals[probe]):
            time.sleep(0.05)
        time.sleep(warmup_s)
        cpu0, wall0 = procstat.cpu_seconds(process.pid), time.monotonic()
        next_s = wall0
        while time.monotonic() - wall0 < seconds:
            for name in names:
                sent[name].append(time.monotonic_ns())
                publishers[name].publish(Float64(data=WIDTH_S))
            next_s += 1.0 / pulses_hz
            time.sleep(max(0.0, next_s - time.monotonic()))
        cpu1, wall1 = procstat.cpu_seconds(process.pid), time.monotonic()
        time.sleep(0.5)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            returncode = process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            returncode = process.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        spin.join(timeout=5)
        sys.setswitchinterval(switch_interval)
    cpu_share = (cpu1 - cpu0) / (wall1 - wall0)
    latencies = []
    for name in (probe,):
        volts = voltages[name]
        currents = arrivals[name]
        for t_pub in sent[name]:
            rise = next((t for t, v in volts if t >= t_pub and v > 0.0), None)
            if rise is None:
                continue
            first = next((t for t, _ in currents if t >= rise), None)
            if first is not None:
                latencies.append((first - t_pub) / 1e6)
    lat = np.array(latencies) if latencies else np.array([np.nan])
    samples = sum(len(a) for a in arrivals.values())
    return {'injectors': injectors, 'seconds': wall1 - wall0, 'cpu_share_of_core': cpu_share,
            'commands': sum(len(s) for s in sent.values()), 'latency_commands': len(sent[probe]),
            'latencies_measured': len(latencies),
            'latency_ms_p50': float(np.percentile(lat, 50)),
            'latency_ms_p99': float(np.percentile(lat, 99)), 'latency_ms_max': float(lat.max()),
            'current_samples_received': samples, 'node_exit_code': returncode,
            'node_stderr_tail': process.stderr.read()[-500:] if process.stderr else ''}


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
