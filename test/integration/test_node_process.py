"""The installed node (lib/injector_sim/node) as its own process, talked to over DDS."""

from __future__ import annotations

import signal
import struct
import subprocess

import pytest

pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from injector_sim.analysis.procstat import cpu_seconds, rss_kib  # noqa: E402
from injector_sim.interface import DIAGNOSTICS_TOPIC, OUTPUT_TOPICS  # noqa: E402
from injector_sim.ros.qos import output_qos  # noqa: E402
from injector_sim.storage.report_codec import PULSE_STATUS_SUFFIX, decode_report_values  # noqa: E402

pytestmark = pytest.mark.integration

QOS = output_qos()
"""The probe's readers keep 1 s, like the node's writers: with 100 a probe starved by the flood
for more than 100 ms lost samples from its own reader history (seen once in CI: 289 ms)."""
STROKE_M = 0.4e-3
DEEP_QOS_DEPTH = 10_000
"""10 s of history on both sides (the node's ``qos_depth`` and the probe's readers) where one
test process reads two instances' current and lift: starved on a loaded machine it ran more
than 1 s behind and lost the pulse's samples, retry after retry (so those tests also judge the
pulse by the node's report, :meth:`Probe.pulse_reported`)."""


def _float64(data: bytes) -> float:
    """A std_msgs/Float64's value from its little-endian CDR (header 00 01 00 00, the double)."""
    assert data[1] == 1, 'expected little-endian CDR'
    return struct.unpack_from('<d', data, 4)[0]


class Probe:
    """Command publisher and current/lift subscriptions for one injector's topic prefix.

    Taken raw: a test process starved on a loaded machine that deserializes two 1 kHz topics
    per node falls more than the 1 s histories behind and loses the pulse's samples."""

    def __init__(self, node, prefix: str, depth: int | None = None):
        self.node = node
        qos = QOS if depth is None else output_qos(depth)
        self.current: list[float] = []
        self.lift: list[float] = []
        self.command = node.create_publisher(Float64, prefix + 'command', QOS)
        self.label = prefix.rstrip('/')
        self.reports: list[dict] = []
        self.diagnostics = node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self._take_reports, 100)
        self.subscriptions = [
            node.create_subscription(Float64, prefix + 'current',
                                     lambda d: self.current.append(_float64(d)), qos, raw=True),
            node.create_subscription(Float64, prefix + 'lift',
                                     lambda d: self.lift.append(_float64(d)), qos, raw=True)]

    def state(self) -> dict:
        """What this probe saw and matched (for a failure message)."""
        return {'current': (len(self.current), max(self.current, default=None)),
                'lift': (len(self.lift), max(self.lift, default=None)),
                'matched': [s.get_publisher_count() for s in self.subscriptions],
                'command_matched': self.command.get_subscription_count()}

    def _take_reports(self, array) -> None:
        self.reports.extend(
            decode_report_values({kv.key: kv.value for kv in status.values})
            for status in array.status if status.name == self.label + PULSE_STATUS_SUFFIX)

    def close(self) -> None:
        """Stop reading samples (what this process no longer spends time on)."""
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        self.subscriptions = []

    def connected(self) -> bool:
        return (self.command.get_subscription_count() > 0
                and self.node.count_publishers(self.command.topic_name.rsplit('/', 1)[0]
                                               + '/lift') > 0
                and len(self.lift) > 0)

    def pulse_seen(self, wait_for, timeout_s=60.0) -> bool:
        """Send 5 ms commands until the plunger is seen at the stop and the current high."""
        for _ in range(5):
            self.command.publish(Float64(data=0.005))
            if wait_for(lambda: max(self.lift, default=0.0) >= STROKE_M * 0.999
                        and max(self.current, default=0.0) > 2.0,
                        timeout_s / 5, spin=self.node):
                return True
        return False

    def pulse_reported(self, wait_for, timeout_s=60.0) -> bool:
        """Send a 5 ms command; true once this injector's node reports a pulse that reached the
        stop with the current high (a report a starved test process does not lose, unlike
        the pulse's few samples in a 1 kHz stream)."""
        mark = len(self.reports)
        self.command.publish(Float64(data=0.005))
        return wait_for(lambda: any((r['max_lift_m'] or 0.0) >= STROKE_M * 0.999
                                    and (r['peak_current_a'] or 0.0) > 2.0
                                    for r in self.reports[mark:]), timeout_s, spin=self.node)


def log(process) -> str:
    """The process's output so far (also after stop(), which closes the harness's handle)."""
    return process.log_path.read_text(errors='replace')


def assert_clean(process) -> None:
    out = log(process)
    assert 'Traceback' not in out, out
    assert 'Exception' not in out, out


def test_command_over_dds_and_sigint(ros_process, rclpy_node, wait_for):
    process = ros_process('node')
    probe = Probe(rclpy_node, '/injector/')
    assert wait_for(probe.connected, 60.0, spin=rclpy_node), process.output()
    assert probe.pulse_seen(wait_for), process.output()
    # After the pulse the plunger closes again.
    assert wait_for(lambda: probe.lift[-1] == 0.0 and probe.current[-1] == 0.0, 10.0,
                    spin=rclpy_node)
    process.stop(expected_rc=0)
    assert_clean(process)
    assert 'SIGINT: shutting down' in log(process)


def test_sigterm_exits_cleanly(ros_process, rclpy_node, wait_for):
    process = ros_process('node')
    probe = Probe(rclpy_node, '/injector/')
    assert wait_for(probe.connected, 60.0, spin=rclpy_node), process.output()
    process.proc.send_signal(signal.SIGTERM)
    try:
        rc = process.proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        raise AssertionError('node ignored SIGTERM:\n' + process.output()) from None
    assert rc == 0, process.output()
    assert_clean(process)
    assert 'SIGTERM: shutting down' in log(process)


def test_namespaced_and_renamed_instances(ros_process, rclpy_node, wait_for):
    deep = ('-p', f'qos_depth:={DEEP_QOS_DEPTH}')
    first = ros_process('node', '--ros-args', '-r', '__ns:=/cyl1', *deep)
    second = ros_process('node', '--ros-args', '-r', '__ns:=/cyl2', '-r', '__node:=inj2', *deep)
    probe1 = Probe(rclpy_node, '/cyl1/injector/', DEEP_QOS_DEPTH)
    probe2 = Probe(rclpy_node, '/cyl2/inj2/', DEEP_QOS_DEPTH)
    assert wait_for(lambda: probe1.connected() and probe2.connected(), 60.0, spin=rclpy_node), \
        first.output() + second.output()
    probe1.close()
    probe2.close()
    assert probe2.pulse_reported(wait_for), second.output()
    assert not probe1.reports, 'the other instance stays closed'
    assert probe1.pulse_reported(wait_for), (probe1.state(), first.output())
    assert len(probe2.reports) == 1
    first.stop(expected_rc=0)
    second.stop(expected_rc=0)
    assert_clean(first)
    assert_clean(second)


def test_several_injectors_in_one_process(ros_process, rclpy_node, wait_for):
    process = ros_process('node', '--ros-args', '-p', 'injector_names:=[inj1,inj2]',
                          '-p', f'qos_depth:={DEEP_QOS_DEPTH}')
    probes = [Probe(rclpy_node, f'/injector/{n}/', DEEP_QOS_DEPTH) for n in ('inj1', 'inj2')]
    assert wait_for(lambda: all(p.connected() for p in probes), 60.0, spin=rclpy_node), \
        process.output()
    for probe in probes:
        probe.close()
    assert probes[1].pulse_reported(wait_for), process.output()
    assert not probes[0].reports
    process.stop(expected_rc=0)
    assert_clean(process)


def test_invalid_parameters_exit_1_without_traceback(ros_process, wait_for):
    process = ros_process('node', '--ros-args', '-p', 'stroke_m:=0.0')
    assert wait_for(lambda: not process.alive(), 60.0)
    assert process.proc.returncode == 1
    out = log(process)
    assert 'stroke_m=0.0 is not allowed' in out and 'Traceback' not in out, out


# --- reliability ---------------------------------------------------------------------------
def _run_node_once(ros_env, installed_ws, *args, timeout_s=60.0):
    exe = installed_ws / 'lib' / 'injector_sim' / 'node'
    return subprocess.run([str(exe), *args], env=ros_env, capture_output=True, text=True,
                          timeout=timeout_s, stdin=subprocess.DEVNULL, check=False)


@pytest.mark.parametrize(('text', 'named'), [
    ('    strok_m: 0.0005\n', "'strok_m' (did you mean 'stroke_m'?)"),
    ('    stroke_m: abc\n', "stroke_m='abc' has type str"),
    ('    qos_depth: 1.5\n', "'qos_depth'"),
    ('    publish_command_sample: 1\n', "'publish_command_sample'"),
    ('    stroke_m: [0.1,\n', 'params file'),
])
def test_invalid_params_file_exits_1_naming_the_key(ros_env, installed_ws, tmp_path, text,
                                                    named):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    supply_voltage_v: 12.0\n' + text)
    proc = _run_node_once(ros_env, installed_ws, '--ros-args', '--params-file', str(path))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert named in proc.stderr and 'Traceback' not in proc.stderr + proc.stdout, proc.stderr


@pytest.mark.slow
def test_command_flood_keeps_rate_grid_and_memory(ros_process, rclpy_node, wait_for, ros_env,
                                                  repo_root):
    """A 10 kHz flood of merging and garbage commands from another process (localhost; 5 s,
    INJECTOR_SIM_FLOOD_S to change): nothing is lost (JointState stamps on the 1 ms grid without
    a gap the node did not count, ~1000 a second through the flood), RSS stays bounded, and
    afterwards the node serves a command as before.

    Only what machine load cannot break is asserted. How late the samples arrive (stamp to
    arrival) and at what rate this probe takes them is load, not the node: printed
    (``flood result``), not asserted. The probe takes joint_states raw and reads only the
    stamp (a starved Python probe deserializing 1 kHz falls minutes behind). A reliable reader
    starved longer than the histories loses samples silently (Fast DDS reports no
    message_lost for it): gaps that reach the probe while it runs behind are its own, counted
    and printed (``probe_lost``); any other gap must be one the node counted."""
    import json
    import os
    import sys
    import time

    from sensor_msgs.msg import JointState

    flood_s = float(os.environ.get('INJECTOR_SIM_FLOOD_S', '5'))
    probe_behind_s = 0.5  # a quiet machine's probe lags 5-20 ms
    process = ros_process('node')
    joints: list[tuple[int, float]] = []  # (stamp ns, arrival monotonic s)

    def take_stamp(data: bytes) -> None:
        assert data[1] == 1, 'expected little-endian CDR'  # encapsulation header 00 01
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        joints.append((sec * 10**9 + nanosec, time.monotonic()))

    statuses: list = []
    pulses: list = []
    joint_sub = rclpy_node.create_subscription(JointState, '/injector/joint_states', take_stamp,
                                               QOS, raw=True)
    rclpy_node.create_subscription(
        DiagnosticArray, DIAGNOSTICS_TOPIC,
        lambda m: (statuses.extend(s for s in m.status if s.name.endswith(': status')),
                   pulses.extend(s for s in m.status if s.name.endswith(PULSE_STATUS_SUFFIX))),
        100)
    command = rclpy_node.create_publisher(Float64, '/injector/command', QOS)
    # RSS from when the node's memory has settled with its outputs matched and flowing (DDS
    # buffers grow for ~4 s, 18-30 MB); the bound is on what the flood adds.
    assert wait_for(lambda: len(joints) > 5000 and statuses and
                    command.get_subscription_count() > 0, 60.0, spin=rclpy_node), \
        process.output()
    rss = {'before': rss_kib(process.pid)}
    cpu_before = cpu_seconds(process.pid)
    flood = subprocess.Popen(
        [sys.executable, str(repo_root / 'test/ros/flood.py'), '--rate', '10000',
         '--duration', str(flood_s)], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: False, 1.0, spin=rclpy_node)  # discovery, flood start
        t_start, flood_start_ns = time.monotonic(), time.time_ns()
        rss_during = []
        while flood.poll() is None and time.monotonic() - t_start < flood_s + 30:
            wait_for(lambda: False, 0.5, spin=rclpy_node)
            rss_during.append(rss_kib(process.pid))
        out, err = flood.communicate(timeout=30)
    finally:
        if flood.poll() is None:
            flood.kill()
    assert flood.returncode == 0, err
    t_end, flood_end_ns = time.monotonic(), time.time_ns()
    cpu_flood = (cpu_seconds(process.pid) - cpu_before) / (t_end - t_start + 1.0)
    sent = json.loads(out.strip().splitlines()[-1])
    # The probe catches up with the flood's samples, then recovery: a command after the flood
    # opens the injector fully (the node's pulse report for it: /diagnostics is light enough
    # for a starved probe, 1 kHz lift is not).
    assert wait_for(lambda: joints and joints[-1][0] > flood_end_ns + 500_000_000, 120.0,
                    spin=rclpy_node), (joints[-1][0] - flood_end_ns) / 1e9 if joints else None
    rclpy_node.destroy_subscription(joint_sub)
    mark, command_ns = len(pulses), time.time_ns()
    command.publish(Float64(data=0.005))

    def recovered() -> bool:
        reports = [decode_report_values({kv.key: kv.value for kv in p.values})
                   for p in pulses[mark:]]
        return any(r['start_stamp_ns'] >= command_ns and r['max_lift_m'] >= STROKE_M * 0.999
                   for r in reports)

    assert wait_for(recovered, 60.0, spin=rclpy_node), process.output()
    wait_for(lambda: False, 1.5, spin=rclpy_node)  # a status after the pulse
    rss['after'] = rss_kib(process.pid)
    rss['max_during'] = max(rss_during)
    assert process.alive(), process.output()
    # Through the flood, by the node's stamps (asserted) and by arrival here (reported).
    in_flood = [(s, a) for s, a in joints if flood_start_ns <= s < flood_end_ns]
    per_second = [sum(1 for _, a in in_flood if t <= a < t + 1.0)
                  for t in [t_start + k for k in range(int(t_end - t_start) - 1)]]
    flood_rate = len(in_flood) / ((flood_end_ns - flood_start_ns) / 1e9)
    # Time lock: grid stamps in order without gaps; stamp to arrival lag reported. A gap whose
    # next sample reached the probe more than probe_behind_s late is the probe's own loss (it
    # was starved, and a history, the node's or its own, overflowed); any other is the node's.
    offset_s = time.time() - time.monotonic()
    grid = [(s, a) for s, a in joints if s % 1_000_000 == 0]
    lags = [a + offset_s - s / 1e9 for s, a in grid]
    steps = [b[0] - a[0] for a, b in zip(grid, grid[1:], strict=False)]
    gaps = [(step // 1_000_000 - 1, lag) for step, lag in zip(steps, lags[1:], strict=True)
            if step > 1_000_000]
    probe_lost = sum(n for n, lag in gaps if lag >= probe_behind_s)
    missing = sum(n for n, lag in gaps if lag < probe_behind_s)
    c = {kv.key: kv.value for kv in statuses[-1].values}
    summary = {'flood': sent, 'node_cpu': round(cpu_flood, 3), 'arrivals_per_s': per_second,
               'stamps_per_s_over_flood': round(flood_rate, 1), 'rss_kib': rss,
               'grid_samples': len(grid), 'grid_missing': missing,
               'probe_lost': probe_lost, 'lag_ms_first_last_max': [
                   round(1e3 * lags[0], 2), round(1e3 * lags[-1], 2), round(1e3 * max(lags), 2)],
               'counters': {k: c[k] for k in ('commands', 'merged_commands', 'rejected_commands',
                                              'input_samples', 'coalesced_input_samples',
                                              'overruns', 'skipped_samples')}}
    print('flood result:', json.dumps(summary))
    assert sent['rate_hz'] > 1000, summary  # a flood: more commands than grid samples
    assert int(c['rejected_commands']) > 0 and int(c['merged_commands']) > 0, summary
    # Nothing is lost unaccounted: every grid instant is published or counted as skipped by
    # the node (on this 2-core machine the flood, the node and this probe are three busy
    # processes, and a starved sampler skips past max_backlog_s: how often depends on the
    # load, so the counts are reported, not bounded). Skipped samples come in overruns.
    assert (int(c['skipped_samples']) > 0) == (int(c['overruns']) > 0), summary
    off_grid = sum(1 for s, _ in joints if s % 1_000_000)
    assert off_grid <= int(c['input_samples']), summary
    assert all(step > 0 for step in steps), summary  # in order, none twice
    assert missing <= int(c['skipped_samples']), summary
    assert grid[0][0] < flood_start_ns and grid[-1][0] > flood_end_ns, summary
    assert rss['after'] - rss['before'] < 20_000 and rss['max_during'] - rss['before'] < 40_000, \
        summary
    process.stop(expected_rc=0)
    assert_clean(process)


@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_pulse_stops_node_and_recorder_cleanly(ros_process, rclpy_node, wait_for,
                                                          tmp_path, sig):
    """Node and recorder running, commands being sent; both signalled mid-pulse: both exit 0,
    the bag is finished (metadata.yaml) and readable with rosbags."""
    import time

    from rosbags.rosbag2 import Reader

    node = ros_process('node')
    bag_dir = tmp_path / 'bag'
    recorder = ros_process('record', '-o', str(bag_dir))
    voltage: list[float] = []
    rclpy_node.create_subscription(Float64, '/injector/voltage',
                                   lambda d: voltage.append(_float64(d)), QOS, raw=True)
    command = rclpy_node.create_publisher(Float64, '/injector/command', QOS)
    assert wait_for(lambda: command.get_subscription_count() > 0 and voltage
                    and log(recorder).count('subscribed to') >= len(OUTPUT_TOPICS) + 1, 60.0,
                    spin=rclpy_node), \
        node.output() + recorder.output()
    wait_for(lambda: False, 0.5, spin=rclpy_node)
    for _ in range(20):
        command.publish(Float64(data=0.005))
        wait_for(lambda: False, 0.02, spin=rclpy_node)
    n = len(voltage)
    command.publish(Float64(data=0.08))
    assert wait_for(lambda: any(v > 0.0 for v in voltage[n:]), 60.0, spin=rclpy_node), \
        log(node)
    time.sleep(0.01)  # inside the 80 ms pulse
    node.proc.send_signal(sig)
    recorder.proc.send_signal(sig)
    for process in (node, recorder):
        try:
            process.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            raise AssertionError(f'{process.argv[0]} ignored {sig!r}:\n' + log(process)) \
                from None
    assert node.proc.returncode == 0, log(node)
    assert recorder.proc.returncode == 0, log(recorder)
    assert_clean(node)
    assert_clean(recorder)
    assert (bag_dir / 'metadata.yaml').exists(), log(recorder)
    with Reader(bag_dir) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == sum(counts.values())
    assert counts.get('/injector/voltage', 0) > 100, counts
    assert counts.get('/diagnostics', 0) > 0, counts
