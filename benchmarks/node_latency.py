"""Measure the node's CPU share and command-to-first-sample latency (numbers in docs/node.md).

Not a test (pytest does not collect it). Run from the repo root:

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=51 PYTHONPATH=. \\
        /tmp/venv/bin/python benchmarks/node_latency.py --injectors 1 --duration 20

It starts ``python -m injector_sim.ros.node`` as a process (N injectors via ``injector_names``),
sends a 5 ms command to every injector every ``--period`` seconds, measures the node's CPU time
from /proc/<pid>/stat over ``--duration`` seconds, and, for the first injector, the time from
publishing a command to the first sample of the pulse: on ``~/voltage`` (first value > 0) as
published by the node (the sample's DDS source timestamp) and as received here (two DDS hops
plus this process's executor), and on ``~/joint_state`` as received (first stamp off the 1 ms
grid: the input-instant sample). With ``--listen-all`` it also subscribes every output topic
of every injector.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def cpu_ticks(pid: int) -> int:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--injectors', type=int, default=1)
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--period', type=float, default=0.05, help='command period [s]')
    parser.add_argument('--width', type=float, default=0.005, help='pulse width [s]')
    parser.add_argument('--no-commands', action='store_true')
    parser.add_argument('--listen-all', action='store_true')
    parser.add_argument('--node-arg', action='append', default=[],
                        help='extra ROS argument for the node, e.g. -p batch_rate_hz:=200.0')
    opts = parser.parse_args()


    names = [f'inj{i + 1}' for i in range(opts.injectors)] if opts.injectors > 1 else []
    ros_args = ['--ros-args']
    if names:
        ros_args += ['-p', f'injector_names:=[{",".join(names)}]']
    for arg in opts.node_arg:
        ros_args += arg.split(' ', 1)
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED='1')
    node_proc = subprocess.Popen([sys.executable, '-m', 'injector_sim.ros.node', *ros_args],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return measure(opts, names, node_proc)
    finally:
        if node_proc.poll() is None:
            node_proc.kill()


def measure(opts, names, node_proc) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    rclpy.init()
    probe = rclpy.create_node(f'bench_probe_{os.getpid()}')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    prefixes = [f'/injector/{n}/' for n in names] or ['/injector/']
    state = {'sent': None, 'sent_ns': None, 'volt': None, 'joint': None}
    latencies_volt: list[float] = []
    latencies_joint: list[float] = []
    latencies_node: list[float] = []

    def on_voltage(msg: Float64, info) -> None:
        if state['sent'] is not None and state['volt'] is None and msg.data > 0.0:
            state['volt'] = time.perf_counter()
            latencies_volt.append(state['volt'] - state['sent'])
            latencies_node.append((info['source_timestamp'] - state['sent_ns']) * 1e-9)

    def on_joint(msg: JointState) -> None:
        if state['sent'] is not None and state['joint'] is None and \
                msg.header.stamp.nanosec % 1_000_000 != 0:
            state['joint'] = time.perf_counter()
            latencies_joint.append(state['joint'] - state['sent'])

    probe.create_subscription(Float64, prefixes[0] + 'voltage', on_voltage, qos)
    probe.create_subscription(JointState, prefixes[0] + 'joint_state', on_joint, qos)
    if opts.listen_all:
        for prefix in prefixes:
            for topic in ('current', 'lift', 'force', 'voltage'):
                probe.create_subscription(Float64, prefix + topic, lambda m: None, qos)
            probe.create_subscription(JointState, prefix + 'joint_state', lambda m: None, qos)
    pubs = [probe.create_publisher(Float64, p + 'command', qos) for p in prefixes]
    from rclpy.executors import SingleThreadedExecutor  # EventsExecutor: no message info

    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(p.get_subscription_count() for p in pubs):
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:  # let discovery settle
        executor.spin_once(timeout_sec=0.05)

    hz = os.sysconf('SC_CLK_TCK')
    t_start, ticks_start = time.monotonic(), cpu_ticks(node_proc.pid)
    next_cmd = t_start
    while time.monotonic() - t_start < opts.duration:
        now = time.monotonic()
        if not opts.no_commands and now >= next_cmd:
            next_cmd += opts.period
            for pub in pubs[1:]:
                pub.publish(Float64(data=opts.width))
            state.update(volt=None, joint=None)
            state['sent_ns'] = time.time_ns()
            state['sent'] = time.perf_counter()
            pubs[0].publish(Float64(data=opts.width))
        executor.spin_once(timeout_sec=max(0.0, min(0.005, next_cmd - time.monotonic())))
    elapsed = time.monotonic() - t_start
    cpu = (cpu_ticks(node_proc.pid) - ticks_start) / hz / elapsed
    node_proc.send_signal(2)
    rc = node_proc.wait(timeout=15)
    print(f'injectors={opts.injectors} duration={elapsed:.1f}s commands='
          f'{"none" if opts.no_commands else f"{opts.width * 1e3:g}ms every {opts.period}s"} '
          f'listen_all={opts.listen_all} node_args={opts.node_arg}')
    print(f'node CPU: {100 * cpu:.1f} % of one core; exit code {rc}')
    for label, values in (('voltage sample published (source stamp)', latencies_node),
                          ('voltage sample received', latencies_volt),
                          ('joint_state sample received', latencies_joint)):
        if values:
            ms = sorted(v * 1e3 for v in values)
            p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]
            print(f'latency command published -> first {label} over {len(ms)}: '
                  f'median {statistics.median(ms):.3f} ms, p99 {p99:.3f} ms, '
                  f'max {ms[-1]:.3f} ms')
    executor.shutdown()
    probe.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
