#!/usr/bin/env python3
"""Soak test of the recorder: N injectors at 1 kHz recorded for --duration s, nothing lost?

    python benchmarks/record_soak.py --duration 60            # default 600 s, 4 injectors

Starts the node (``injector_sim.ros.node``, --injectors injectors, 1 kHz) and the recorder
(``injector_sim.ros.recorder``) as processes of their own, fires a 5 ms pulse on every
injector every
--pulse-period s, then stops the node (SIGINT), then the recorder (SIGINT), and checks the bag:

* per topic, messages recorded vs sent: the DDS publication sequence numbers the recorder saw
  (its summary table) and the bag's own counts (metadata.yaml, rosbags);
* per injector, joint_state stamps on the node's 1 ms grid without a gap from the first to the
  last recorded sample (grid samples expected = rate x span + 1), minus what the node itself
  skipped (its overrun counter in /diagnostics);
* the lift topic equals the joint_state position sample by sample (Float64 carries no stamp);
* the node's ``samples`` counter (its periodic /diagnostics status) against the stamps recorded.

Network rule: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own (claimed
from 20..59 with the lock files of scripts/ros_env.sh, or INJECTOR_SIM_ROS_DOMAIN_ID). Output:
the bag, logs and ``result.json`` under --out (default out/record_soak/<time>). Exit code 0 when
nothing was lost, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from injector_sim.analysis.procstat import cpu_seconds, peak_rss_kib  # noqa: E402
from injector_sim.interface import OUTPUT_TOPICS  # noqa: E402
from injector_sim.ros.network import enforce_network_rule  # noqa: E402
from injector_sim.ros.recorder import parse_summary  # noqa: E402
from injector_sim.ros.waiting import wait_for  # noqa: E402


def start(argv: list[str], log: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=open(log, 'wb'),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen, timeout_s: float = 60.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def wait_for_lines(log: Path, text: str, count: int, timeout_s: float, proc) -> bool:
    """``text`` at least ``count`` times in ``log`` within ``timeout_s`` (False when ``proc``
    exits first)."""
    def seen() -> bool:
        return log.exists() and log.read_text(errors='replace').count(text) >= count

    return wait_for(lambda: seen() or proc.poll() is not None, timeout_s, step_s=0.1) and seen()


def analyse(bag_dir: Path, injectors: list[str], rate_hz: float) -> dict:
    import numpy as np

    from injector_sim.storage import bag

    info = bag.bag_info(bag_dir)
    wanted = [f'/injector/{n}/{t}' for n in injectors for t in ('joint_states', 'lift')]
    stamps: dict[str, list[int]] = {n: [] for n in injectors}
    js_pos: dict[str, list[tuple[int, float]]] = {n: [] for n in injectors}
    lift: dict[str, list[tuple[int, float]]] = {n: [] for n in injectors}
    status: dict[str, list[tuple[int, dict]]] = {n: [] for n in injectors}
    for topic, _type, t_ns, msg in bag.read_messages(bag_dir, [*wanted, bag.DIAGNOSTICS_TOPIC]):
        if topic == bag.DIAGNOSTICS_TOPIC:
            for s in msg.status:
                name = s.hardware_id.rsplit('/', 1)[-1]
                if name in status and s.name.endswith(': status'):
                    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    status[name].append((stamp, {kv.key: kv.value for kv in s.values}))
            continue
        name, base = topic.split('/')[2], topic.split('/')[3]
        if base == 'joint_states':
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            stamps[name].append(stamp)
            js_pos[name].append((t_ns, float(msg.position[0])))
        else:
            lift[name].append((t_ns, float(msg.data)))
    period_ns = round(1e9 / rate_hz)
    result = {}
    for name in injectors:
        st = np.array(sorted(stamps[name]), dtype=np.int64)
        on_grid = st[(st - st[0]) % period_ns == 0] if len(st) else st
        expected = int((on_grid[-1] - on_grid[0]) // period_ns + 1) if len(on_grid) else 0
        skipped = max((int(v.get('skipped_samples', 0)) for _, v in status[name]), default=0)
        js = np.array(js_pos[name]) if js_pos[name] else np.zeros((0, 2))
        lf = np.array(lift[name]) if lift[name] else np.zeros((0, 2))
        index = bag._match_samples(lf[:, 0], js[:, 0]) if len(lf) and len(js) else []
        ok = [(0 <= i < len(js)) for i in index]
        equal = int(sum(1 for k, i in enumerate(index) if ok[k] and lf[k, 1] == js[i, 1]))
        node_check = None
        if len(status[name]) >= 2:
            (t1, v1), (t2, v2) = status[name][0], status[name][-1]
            published = int(v2['samples']) - int(v1['samples'])
            recorded = int(np.sum((st > t1) & (st <= t2)))
            node_check = {'node_samples_between_status': published,
                          'recorded_between_status': recorded}
        result[name] = {
            'joint_state_recorded': len(st), 'grid_samples_recorded': len(on_grid),
            'grid_samples_expected': expected, 'off_grid_samples': len(st) - len(on_grid),
            'grid_gaps': bag.sample_period_check(on_grid, rate_hz), 'node_skipped': skipped,
            'lift_recorded': len(lf), 'lift_equal_to_joint_state': equal,
            'nonzero_lift_samples': int(np.sum(js[:, 1] > 0)) if len(js) else 0,
            'node_counter': node_check}
    return {'topics': {t: i.count for t, i in info.topics.items()},
            'message_count': info.message_count, 'bag_duration_s': info.duration_ns / 1e9,
            'injectors': result}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0, help='seconds to record (600)')
    ap.add_argument('--injectors', type=int, default=4, help='injectors in the node (4)')
    ap.add_argument('--rate', type=float, default=1000.0, help='node publish rate [Hz] (1000)')
    ap.add_argument('--pulse-period', type=float, default=0.02,
                    help='a 5 ms pulse on every injector every S s; 0: none (0.02)')
    ap.add_argument('--qos-depth', type=int,
                    help="the node's qos_depth (history of its sample publishers; default: the "
                         "node's, 100 = 100 ms at 1 kHz)")
    ap.add_argument('--recorder-depth', type=int,
                    help="the recorder's --depth (its subscriptions' history; default 1000)")
    ap.add_argument('--recorder-take', choices=('wait_set', 'executor'), default='wait_set',
                    help="the recorder's --take: how it takes messages (default wait_set)")
    ap.add_argument('--out', type=Path, help='output dir (default out/record_soak/<time>)')
    args = ap.parse_args(argv)
    out = args.out or ROOT / 'out' / 'record_soak' / time.strftime('%Y%m%d-%H%M%S')
    out.mkdir(parents=True, exist_ok=True)
    bag_dir = out / 'bag'
    domain = enforce_network_rule()  # LOCALHOST discovery, a domain of its own in 20..59
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    names = [f'inj{k + 1}' for k in range(args.injectors)]
    node_log, rec_log = out / 'node.log', out / 'recorder.log'
    print(f'record_soak: ROS_DOMAIN_ID={domain}, {args.injectors} injectors at {args.rate:g} Hz, '
          f'{args.duration:g} s, output {out}', flush=True)

    import rclpy
    from std_msgs.msg import Float64

    node = start([sys.executable, '-m', 'injector_sim.ros.node', '--ros-args',
                  '-p', f'injector_names:=[{",".join(names)}]',
                  '-p', f'publish_rate_hz:={float(args.rate)}',
                  *(['-p', f'qos_depth:={args.qos_depth}'] if args.qos_depth else [])],
                 node_log, env)
    recorder = None
    rclpy.init()
    ecu = rclpy.create_node('record_soak_ecu')
    try:
        if not wait_for_lines(node_log, 'serving', 1, 30, node):
            print(f'record_soak: the node did not start:\n{node_log.read_text()}')
            return 1
        depth = ['--depth', str(args.recorder_depth)] if args.recorder_depth else []
        recorder = start([sys.executable, '-m', 'injector_sim.ros.recorder', '-o', str(bag_dir),
                          '--take', args.recorder_take, *depth], rec_log, env)
        topics = len(OUTPUT_TOPICS) * args.injectors + 1  # and /diagnostics
        if not wait_for_lines(rec_log, 'subscribed to', topics, 30, recorder):
            print(f'record_soak: the recorder did not subscribe:\n{rec_log.read_text()}')
            return 1
        time.sleep(1.0)  # the last subscriptions match
        pubs = [ecu.create_publisher(Float64, f'/injector/{n}/command', 10) for n in names]
        t0 = time.monotonic()
        cpu0 = {'node': cpu_seconds(node.pid), 'recorder': cpu_seconds(recorder.pid)}
        k = 0
        while time.monotonic() - t0 < args.duration:
            if node.poll() is not None or recorder.poll() is not None:
                print('record_soak: a process died early')
                break
            if args.pulse_period > 0:
                for pub in pubs:
                    pub.publish(Float64(data=0.005))
                k += 1
                time.sleep(max(0.0, t0 + k * args.pulse_period - time.monotonic()))
            else:
                time.sleep(min(1.0, args.duration))
        elapsed = time.monotonic() - t0
        cpu = {'node': cpu_seconds(node.pid) - cpu0['node'],
               'recorder': cpu_seconds(recorder.pid) - cpu0['recorder']}
        rss = {name: peak_rss_kib(proc.pid) / 1024
               for name, proc in (('node', node), ('recorder', recorder))}
        time.sleep(0.5)
        node_rc = stop(node)
        time.sleep(2.0)  # let the recorder take the node's last messages
        t_stop = time.monotonic()
        rec_rc = stop(recorder, timeout_s=300)
        finish_s = time.monotonic() - t_stop
    finally:
        ecu.destroy_node()
        rclpy.try_shutdown()
        for proc in (node, recorder):
            if proc is not None and proc.poll() is None:
                proc.kill()
    summary = parse_summary(rec_log.read_text(errors='replace'))
    t = time.monotonic()
    analysis = analyse(bag_dir, names, args.rate)
    analysis_s = time.monotonic() - t
    lost = {topic: row['sent'] - row['recorded'] for topic, row in summary.items()
            if row['sent'] is not None and row['sent'] != row['recorded']}
    bag_mismatch = {topic: (row['recorded'], analysis['topics'].get(topic))
                    for topic, row in summary.items()
                    if analysis['topics'].get(topic) != row['recorded']}
    problems = []
    if lost:
        problems.append(f'sequence gaps: {lost}')
    if bag_mismatch:
        problems.append(f'recorder count != bag count: {bag_mismatch}')
    for name, r in analysis['injectors'].items():
        if r['grid_gaps'] - r['node_skipped'] > 0:
            problems.append(f'{name}: {r["grid_gaps"]} joint_state grid gaps '
                            f'({r["node_skipped"]} skipped by the node)')
        if r['lift_equal_to_joint_state'] != r['lift_recorded']:
            problems.append(f'{name}: lift != joint_state position for '
                            f'{r["lift_recorded"] - r["lift_equal_to_joint_state"]} samples')
    size_mb = sum(p.stat().st_size for p in bag_dir.iterdir()) / 1e6
    # the bag's message rate (first to last message) over the window the CPU was measured in
    bag_rate = analysis['message_count'] / max(analysis['bag_duration_s'], 1e-9)
    cpu_per_message_us = 1e6 * cpu['recorder'] / elapsed / max(bag_rate, 1e-9)
    result = {'duration_s': elapsed, 'injectors': args.injectors, 'rate_hz': args.rate,
              'recorder_take': args.recorder_take, 'bag_msg_per_s': bag_rate,
              'recorder_cpu_us_per_message': cpu_per_message_us,
              'node_rc': node_rc, 'recorder_rc': rec_rc, 'recorder_finish_s': finish_s,
              'cpu_s': cpu, 'peak_rss_mb': rss, 'bag_mb': size_mb, 'analysis_s': analysis_s,
              'recorder_summary': summary, 'bag': analysis, 'problems': problems}
    (out / 'result.json').write_text(json.dumps(result, indent=2))
    sent = sum(r['sent'] or 0 for r in summary.values())
    recorded = sum(r['recorded'] for r in summary.values())
    print(f'record_soak: {elapsed:.1f} s, {len(summary)} topics, sent {sent}, recorded '
          f'{recorded} ({recorded / elapsed:.0f} msg/s), bag {analysis["message_count"]} '
          f'messages, {size_mb:.0f} MB; CPU node {cpu["node"] / elapsed:.0%}, recorder '
          f'{cpu["recorder"] / elapsed:.0%} ({cpu_per_message_us:.1f} us per message, '
          f'--recorder-take {args.recorder_take}); recorder peak RSS {rss["recorder"]:.0f} MB; '
          f'finish {finish_s:.1f} s; exit codes node {node_rc}, recorder {rec_rc}')
    for name, r in analysis['injectors'].items():
        print(f'  {name}: joint_state {r["grid_samples_recorded"]}/{r["grid_samples_expected"]} '
              f'grid samples (+{r["off_grid_samples"]} off grid), gaps {r["grid_gaps"]}, node '
              f'skipped {r["node_skipped"]}; lift == position {r["lift_equal_to_joint_state"]}/'
              f'{r["lift_recorded"]} ({r["nonzero_lift_samples"]} open); node counter '
              f'{r["node_counter"]}')
    print('record_soak: ' + ('; '.join(problems) if problems else 'nothing lost'))
    return 1 if problems or rec_rc != 0 else 0


if __name__ == '__main__':
    sys.exit(main())
