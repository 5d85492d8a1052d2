"""Golden scenarios: behaviour pinned across refactors, compared bit for bit.

Each scenario is run through public entry points only (the ``simulate`` verb, the node's
topics), so the same code produces the golden files before a change and checks them after.
``python test/golden/scenarios.py`` rewrites ``data/``; do that only for an intended change of
behaviour, and say so in the commit.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

DATA = Path(__file__).resolve().parent / 'data'
MS = 1_000_000
T0_NS = 1_000_000_000
SNAPSHOT_COUNTERS = ('commands', 'merged_commands', 'rejected_commands', 'overruns',
                     'skipped_samples', 'fast_forwards', 'clock_resets')
"""Counters a pulse report carries as of when it is published, which depends on when the
sampler thread ran: not part of the pinned behaviour (the serving tests count them)."""
ADDED_REPORT_KEYS = ('lateness_s', 'supply_voltage_v', 'params_id')
"""Key/values the node's pulse reports gained after the golden files were made (what the
serving adds: storage.report_codec.SERVED_*): left out of the comparison, not re-pinned (the
serving and node tests check them)."""

SIMULATE_CASES = {
    'paper': [],
    **{f'train_{driver}': ['--driver', driver, '--pulses', '6', '--period', '0.0065',
                           '--pulse-width', '0.0045', '--sample-period', '5e-5']
       for driver in ('collapse', 'freewheel', 'flyback', 'peak_hold')},
    'short_pulses_14v': ['--supply-voltage', '14', '--pulse-width', '0.0025', '--pulses', '3',
                         '--period', '0.01', '--sample-period', '5e-5'],
}
"""Name -> extra arguments of ``python -m injector_sim simulate``: the paper's case and a
train per drive circuit with gaps short enough to re-open before seating."""

ADDED_REPORT_FIELDS = ('stop_bounces', 'seat_bounces')
"""Report fields added after the golden files were made (the extended model's bounce counts).
The paper's model never bounces, so they are 0 in every golden case; :func:`without_added`
drops them from a run's summary where the golden file has no such key, and only when 0."""


def without_added(summary: dict, golden: dict) -> dict:
    """``summary`` (or a node run) without the added report fields that ``golden`` lacks
    (each must be 0; the node publishes it as the string '0')."""
    def strip(run: dict, pinned: dict) -> dict:
        out = dict(run)
        for key in ADDED_REPORT_FIELDS:
            if key in out and key not in pinned and out[key] in (0, '0'):
                del out[key]
        return out

    out = strip(summary, golden)
    for reports in ('pulses', 'reports'):  # simulate's summary; the node's diagnostics
        if reports in summary and reports in golden:
            out[reports] = [strip(r, g) for r, g in zip(summary[reports], golden[reports],
                                                        strict=False)] + summary[reports][
                                                            len(golden[reports]):]
    return out


def run_simulate(args: list[str], tmp: Path) -> dict:
    """The JSON summary and the sampled trace of one ``simulate`` run."""
    trace = tmp / 'trace.csv'
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'simulate', '--json', '--trace', str(trace),
         *args], check=True, capture_output=True, text=True).stdout
    with trace.open(newline='') as f:
        rows = list(csv.reader(f))
    return {'summary': json.loads(out), 'trace': rows}


def run_node(overrides: dict[str, object], script: list[tuple]) -> dict:
    """Drive an in-process sim-time node through ``script`` and collect what it publishes.

    ``script`` steps: ('run_to', t_ns) advances /clock in 0.5 ms steps, ('command', width_s) and
    ('gate', on) send an input at the current clock. Only messages are read (no node internals):
    after each clock step the harness waits for that instant's sample to arrive."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64

    from injector_sim.ros.node import InjectorNode
    from injector_sim.ros.qos import reliable_qos
    from injector_sim.ros.waiting import wait_for

    context = rclpy.Context()
    rclpy.init(context=context)
    params = [Parameter('use_sim_time', value=True),
              *(Parameter(k, value=v) for k, v in overrides.items())]
    node = InjectorNode(context=context, parameter_overrides=params)
    driver = rclpy.create_node('golden_driver', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(driver)
    qos = reliable_qos(10000)
    joints: list = []
    currents: list = []
    reports: list = []
    joint_topics = [t for t, _ in node.get_publisher_names_and_types_by_node(
        'injector', '/') if t.endswith('joint_state') or t.endswith('joint_states')]
    driver.create_subscription(
        JointState, joint_topics[0], lambda m: joints.append(
            [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.position[0], m.velocity[0],
             m.effort[0]]), qos)
    driver.create_subscription(Float64, '/injector/current', lambda m: currents.append(m.data),
                               qos)
    driver.create_subscription(
        DiagnosticArray, '/diagnostics', lambda a: reports.extend(
            {kv.key: kv.value for kv in s.values
             if kv.key not in SNAPSHOT_COUNTERS and kv.key not in ADDED_REPORT_KEYS}
            for s in a.status if s.name.endswith(': pulse')), qos)
    clock_pub = driver.create_publisher(Clock, '/clock', 10)
    cmd_pub = driver.create_publisher(Float64, '/injector/command', 10)
    gate_pub = driver.create_publisher(Bool, '/injector/gate', 10)

    def wait(predicate, what: str, timeout_s: float = 30.0) -> None:
        if not wait_for(predicate, timeout_s, spin=executor, step_s=0.005):
            raise TimeoutError(f'golden node run: {what}')

    def has_stamp(t_ns: int, count: int = 1) -> bool:
        return (sum(j[0] == t_ns for j in joints[-4:]) >= count
                and len(currents) >= len(joints))

    now_ns = 0

    def set_clock(t_ns: int) -> None:
        nonlocal now_ns
        now_ns = t_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 10**9)
        clock_pub.publish(msg)
        wait(lambda: node.get_clock().now().nanoseconds == t_ns, f'/clock {t_ns}')
        if t_ns % MS == 0:
            wait(lambda: has_stamp(t_ns), f'grid sample at {t_ns}')

    try:
        wait(lambda: cmd_pub.get_subscription_count() and clock_pub.get_subscription_count()
             and gate_pub.get_subscription_count(), 'node subscriptions')
        set_clock(T0_NS)
        for step, value in script:
            if step == 'run_to':
                while now_ns < value:
                    set_clock(min(value, now_ns + MS // 2))
            elif step == 'set_clock':
                set_clock(value)
            else:
                # The input's own sample follows any grid sample at the same instant.
                seen = sum(j[0] == now_ns for j in joints[-4:])
                (cmd_pub if step == 'command' else gate_pub).publish(
                    Float64(data=value) if step == 'command' else Bool(data=value))
                wait(lambda seen=seen: has_stamp(now_ns, seen + 1), f'{step} sample at {now_ns}')
        expected = sum(1 for step, _ in script if step == 'command')
        wait(lambda: len(reports) >= expected, f'{expected} pulse reports')
    finally:
        executor.shutdown()
        node.destroy_node()
        driver.destroy_node()
        rclpy.shutdown(context=context)
    joints.sort(key=lambda j: j[0])
    return {'joint_state': joints, 'current': currents, 'reports': reports}


NODE_CASES = {
    'node_paper': ({}, [
        ('run_to', T0_NS + 10 * MS), ('set_clock', T0_NS + 10 * MS + MS // 2 + 123),
        ('command', 0.005), ('run_to', T0_NS + 20 * MS + 250_000),
        ('command', 0.0025), ('run_to', T0_NS + 30 * MS),
        ('gate', True), ('run_to', T0_NS + 36 * MS + 77), ('gate', False),
        ('run_to', T0_NS + 50 * MS)]),
    'node_peak_hold': ({'driver': 'peak_hold', 'supply_voltage_v': 13.5}, [
        ('run_to', T0_NS + 3 * MS), ('set_clock', T0_NS + 3 * MS + 999),
        ('command', 0.006), ('run_to', T0_NS + 11 * MS + 1), ('command', 0.004),
        ('run_to', T0_NS + 30 * MS)]),
}
"""Name -> (node parameter overrides, script)."""


def dump(value) -> str:
    return json.dumps(value, indent=0, sort_keys=True)


def main() -> int:
    import tempfile

    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from injector_sim.ros.network import enforce_network_rule

    enforce_network_rule()
    DATA.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in SIMULATE_CASES.items():
            (DATA / f'{name}.json').write_text(dump(run_simulate(args, Path(tmp))))
            print('wrote', name)
    for name, (overrides, script) in NODE_CASES.items():
        (DATA / f'{name}.json').write_text(dump(run_node(overrides, script)))
        print('wrote', name)
    return 0


if __name__ == '__main__':
    sys.exit(main())
