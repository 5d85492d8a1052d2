#!/usr/bin/env python3
"""CPU per sample of the node's publish path (``_Outputs.publish`` of ``ros/node.py``), one
injector, in this process, against readers in another process; optionally next to another
version of node.py, alternating, so the machine's load hits both alike.

    source scripts/ros_env.sh
    .venv/bin/python benchmarks/publish_path.py --topics all
    git show ad5e8ad:injector_sim/ros/node.py > /tmp/node_before.py
    .venv/bin/python benchmarks/publish_path.py --topics all --compare /tmp/node_before.py

The readers (every output topic, or ``signals`` only) belong to a node that is never spun, so
DDS delivers and acknowledges and no Python runs per message there. Batches of 5 samples (the
node's 200 Hz batches at 1 kHz), 0.5 ms apart. CPU is this process's (``time.process_time``:
the publishing thread and the DDS threads), per sample with all its subscribed topics.
The network rule of scripts/ros_env.sh applies (it must be sourced first).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

READERS = """
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node("publish_path_readers")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
stamped = ("/joint_states", "/signals")
subs = [node.create_subscription(JointState if t.endswith(stamped) else Float64, t,
                                 lambda m: None, qos, raw=True) for t in sys.argv[1:]]
while True:
    time.sleep(1)
"""


def load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--topics', choices=('all', 'signals'), default='all')
    parser.add_argument('--compare', type=Path, metavar='NODE_PY',
                        help='another node.py to measure alternately with this one')
    parser.add_argument('--repeats', type=int, default=6)
    parser.add_argument('--samples', type=int, default=1500, help='samples per repeat')
    args = parser.parse_args()

    import rclpy

    from injector_sim.interface import OUTPUT_TOPICS
    from injector_sim.model.automaton.stepper import InjectorStepper
    from injector_sim.model.params import InjectorParams

    versions = {'this': load(ROOT / 'injector_sim' / 'ros' / 'node.py', 'node_this')}
    if args.compare:
        versions['compare'] = load(args.compare, 'node_compare')
    topics = [t.name for t in OUTPUT_TOPICS] if args.topics == 'all' else ['signals']
    rclpy.init()
    node = rclpy.create_node('publish_path')
    qos = versions['this'].output_qos(1000)
    outputs = {label: module._Outputs(node, f'/publish_path/{label}/', qos, label)
               for label, module in versions.items()}
    readers = subprocess.Popen([sys.executable, '-c', READERS] + [
        f'/publish_path/{label}/{t}' for label in versions for t in topics])
    try:
        publishers = [p for o in outputs.values()
                      for p in [o.joint, o.signals] + [f[0] for f in o.floats]]
        deadline = time.monotonic() + 30
        while sum(p.get_subscription_count() for p in publishers) < len(versions) * len(topics):
            if time.monotonic() > deadline or readers.poll() is not None:
                sys.exit('the readers did not match')
            time.sleep(0.1)
        time.sleep(1.0)
        stepper = InjectorStepper(InjectorParams())
        stepper.command_pulse(0.001, 0.005)
        samples = stepper.sample([k * 1e-4 for k in range(1, 101)])  # through the pulse
        stamps = [k * 100_000 for k in range(1, 101)]
        batches = [(samples[i:i + 5], stamps[i:i + 5]) for i in range(0, 100, 5)]
        rounds = max(1, args.samples // 100)
        cpu_us: dict[str, list[float]] = {label: [] for label in outputs}
        for _ in range(args.repeats):
            for label, out in outputs.items():
                started = time.process_time()
                for _ in range(rounds):
                    for batch, batch_stamps in batches:
                        out.publish(batch, batch_stamps)
                        time.sleep(0.0005)
                cpu_us[label].append((time.process_time() - started) / (rounds * 100) * 1e6)
    finally:
        readers.kill()
        readers.wait()
    for label, values in cpu_us.items():
        print(f'{label:8} {args.topics:8} CPU per sample: median '
              f'{statistics.median(values):6.1f} us '
              f'({len(topics)} messages; {" ".join(f"{v:.1f}" for v in values)})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
