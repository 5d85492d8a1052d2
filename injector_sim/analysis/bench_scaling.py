"""Benchmark of node scaling: 1-16 injectors by what is subscribed (lazy, every output,
``~/signals`` only), in one node process or several, next to the rclpy floor (a bare rclpy
publisher of the same messages, :mod:`injector_sim.analysis.bench_rclpy_floor`). Measures and
reports; asserts no time.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from injector_sim.analysis import procstat
from injector_sim.analysis.bench import WIDTH_S
from injector_sim.analysis.bench_node import node_command, percentile_summary, stop_exit_code
from injector_sim.errors import InputError
from injector_sim.interface import OUTPUT_TOPICS, SIGNALS_TOPIC
from injector_sim.resources import installed_env
from injector_sim.stamps import NS_PER_S, stamp_ns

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
            command = [sys.executable, '-m', 'injector_sim.analysis.bench_rclpy_floor', node_name,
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
        exit_codes = [stop_exit_code(p) for p in processes]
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
            'lag_ms': percentile_summary(lag_ms), 'skipped_samples': None if floor else skipped,
            'counted': counted, 'samples_counted_by': counted_by,
            'ready': ready, 'commands': sent, 'pulses_hz': 0.0 if floor else pulses_hz,
            'exit_codes': exit_codes, 'logs': [str(p) for p in logs],
            'log_tails': [p.read_text(errors='replace')[-2000:] for p in logs],
            'load_average': os.getloadavg()}


NAN = float('nan')


def _cpu(processes: Sequence[subprocess.Popen]) -> float:
    return sum(procstat.cpu_seconds(p.pid) for p in processes)
