#!/usr/bin/env python3
"""The recorder killed with SIGKILL mid-run: how much of the recording survives?

    python benchmarks/record_kill.py --trials 5 --duration 10     # 4 injectors at 1 kHz

Per trial: the node (--injectors, 1 kHz) and the recorder as processes, a 5 ms pulse on every
injector every 20 ms for --duration s, then ``kill -9`` of the recorder. Then the bag is read as
it was left (the project's reader), finished with ``python -m injector_sim reindex`` and read by
rosbags and the mcap library. Printed per trial: seconds recoverable (first to last message),
seconds lost before the kill (the kill minus the last message's reception), how far the bag is
behind what a witness subscriber in this process had received of the node's first injector's
joint_states by the kill (the recorder's own loss: a stalled node sent nothing to lose),
messages, those the recorder's writer dropped (behind by more
than ``bag_writer.MAX_LAG_S``, counted in metadata.yaml), whether every reader agrees, the
reindex time.
Network rule: LOCALHOST discovery and a ROS_DOMAIN_ID of its own (scripts/ros_env.sh's
claim). Output under --out (default out/record_kill/<time>).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from record_soak import start, stop, wait_for_lines  # noqa: E402

from injector_sim.interface import OUTPUT_TOPICS  # noqa: E402
from injector_sim.ros.network import enforce_network_rule  # noqa: E402
from injector_sim.storage.bag_writer import DROPPED_KEY  # noqa: E402


def trial(out: Path, env: dict, names: list[str], duration_s: float) -> dict:
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from injector_sim import stamps
    from injector_sim.ros.schedule import take_pending
    from injector_sim.storage import bag
    from injector_sim.storage.recovery import mcap_file

    bag_dir = out / 'bag'
    node = start([sys.executable, '-m', 'injector_sim.ros.node', '--ros-args', '-p',
                  f'injector_names:=[{",".join(names)}]', '-p', 'qos_depth:=1000'],
                 out / 'node.log', env)
    recorder = None
    rclpy.init()
    ecu = rclpy.create_node('record_kill_ecu')
    try:
        if not wait_for_lines(out / 'node.log', 'serving', 1, 60, node):
            raise RuntimeError((out / 'node.log').read_text())
        recorder = start([sys.executable, '-m', 'injector_sim.ros.recorder', '-o',
                          str(bag_dir)], out / 'recorder.log', env)
        topics = len(OUTPUT_TOPICS) * len(names) + 1
        if not wait_for_lines(out / 'recorder.log', 'subscribed to', topics, 60, recorder):
            raise RuntimeError((out / 'recorder.log').read_text())
        pubs = [ecu.create_publisher(Float64, f'/injector/{n}/command', 10) for n in names]
        witnessed: list[int] = []  # what the node had published: stamps of a witness's samples
        witness = ecu.create_subscription(JointState, f'/injector/{names[0]}/joint_states',
                                          lambda _m: None, 1000)
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration_s:
            for pub in pubs:
                pub.publish(Float64(data=0.005))
            time.sleep(0.02)
            witnessed += [stamps.stamp_ns(m.header.stamp) for m in take_pending(witness)]
        witnessed += [stamps.stamp_ns(m.header.stamp) for m in take_pending(witness)]
        killed_ns = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait()
        stop(node)
    finally:
        ecu.destroy_node()
        rclpy.try_shutdown()
        for proc in (node, recorder):
            if proc is not None and proc.poll() is None:
                proc.kill()
    info = bag.bag_info(bag_dir)  # as left: the intact records
    in_bag = [stamps.stamp_ns(m.header.stamp) for _, _, _, m in bag.read_messages(
        bag_dir, [f'/injector/{names[0]}/joint_states'])]
    behind_s = (max(witnessed) - max(in_bag)) / 1e9 if witnessed and in_bag else float('nan')
    custom = bag.read_metadata(bag_dir).get('custom_data') or {}
    dropped = int(custom.get(DROPPED_KEY, 0))  # as of the last flush
    end_ns = info.start_ns + info.duration_ns
    t = time.monotonic()
    subprocess.run([sys.executable, '-m', 'injector_sim', 'reindex', str(bag_dir)], env=env,
                   check=True, capture_output=True)
    reindex_s = time.monotonic() - t
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    with Reader(bag_dir) as reader:
        rosbags_count = reader.message_count
    with mcap_file(bag_dir).open('rb') as stream:
        mcap_count = sum(1 for _ in make_reader(stream).iter_messages())
    return {'recorded_s': info.duration_ns / 1e9, 'lost_before_kill_s': (killed_ns - end_ns) / 1e9,
            'messages': info.message_count, 'readers_agree':
            rosbags_count == mcap_count == info.message_count, 'reindex_s': reindex_s,
            'bag_mb': mcap_file(bag_dir).stat().st_size / 1e6, 'dropped': dropped,
            'behind_witness_s': behind_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--trials', type=int, default=5)
    ap.add_argument('--duration', type=float, default=10.0, help='seconds before the kill')
    ap.add_argument('--injectors', type=int, default=4)
    ap.add_argument('--out', type=Path)
    args = ap.parse_args(argv)
    out = args.out or ROOT / 'out' / 'record_kill' / time.strftime('%Y%m%d-%H%M%S')
    enforce_network_rule()
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    names = [f'inj{k + 1}' for k in range(args.injectors)]
    results = []
    for k in range(args.trials):
        (out / str(k)).mkdir(parents=True, exist_ok=True)
        r = trial(out / str(k), env, names, args.duration)
        results.append(r)
        print(f'trial {k}: {r["recorded_s"]:.2f} s recoverable, {r["lost_before_kill_s"]:.3f} s '
              f'lost before the kill ({r["behind_witness_s"]:.3f} s behind what a witness had '
              f'received), {r["messages"]} messages ({r["bag_mb"]:.1f} MB), '
              f'{r["dropped"]} dropped by the writer (behind), readers '
              f'agree {r["readers_agree"]}, reindex {r["reindex_s"]:.2f} s', flush=True)
    lost = sorted(r['lost_before_kill_s'] for r in results)
    behind = sorted(r['behind_witness_s'] for r in results)
    print(f'record_kill: {len(results)} trials, {args.injectors} injectors, lost before the kill '
          f'{lost[0]:.3f}-{lost[-1]:.3f} s (median {lost[len(lost) // 2]:.3f} s), behind the '
          f'witness {behind[0]:.3f}-{behind[-1]:.3f} s, dropped by the writer '
          f'{sum(r["dropped"] for r in results)}, readers agree '
          f'in {sum(r["readers_agree"] for r in results)}')
    return 0 if all(r['readers_agree'] for r in results) else 1


if __name__ == '__main__':
    sys.exit(main())
