#!/usr/bin/env python3
"""Print what the injector node publishes, for a few seconds (a tiny `ros2 topic echo`).

    python scripts/echo_topics.py --duration 5                  # every topic under /injector
    python scripts/echo_topics.py /injector/current /injector/lift --require /injector/current

Topic types are discovered from the graph, so this works with whatever the node publishes.
Each topic is printed at most --rate times per second; a summary follows at the end. Exit code 1
when a --require'd topic got no message. Run it through the project's environment
(scripts/ros_env.sh, done by scripts/demo.sh); the network rule is enforced here too.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from injector_sim.ros.network import apply_discovery_switch  # noqa: E402

# Network rule, before rclpy is imported: discovery stays on this machine unless the user's
# switch says otherwise, as for the node it listens to (docs/multi_machine.md).
apply_discovery_switch()


def _msg_class(type_name: str):
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _brief(msg) -> str:
    fields = msg.get_fields_and_field_types()
    if list(fields) == ['data']:
        return repr(msg.data)
    text = ', '.join(f'{k}={getattr(msg, k)!r}' for k in fields if k != 'header')
    return text if len(text) <= 160 else text[:157] + '...'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('topics', nargs='*', help='topics to echo (default: all under --prefix)')
    ap.add_argument('--prefix', default='/injector', help='namespace to echo (default /injector)')
    ap.add_argument('--duration', type=float, default=5.0, help='seconds to listen')
    ap.add_argument('--rate', type=float, default=2.0, help='max printed lines per topic and s')
    ap.add_argument(
        '--require',
        action='append',
        default=[],
        metavar='TOPIC',
        help='fail unless TOPIC received at least one message (repeatable)',
    )
    args = ap.parse_args(argv)
    if 'ROS_DOMAIN_ID' not in os.environ:
        print('echo_topics: ROS_DOMAIN_ID unset; source scripts/ros_env.sh first', file=sys.stderr)
        return 2

    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node('injector_sim_echo_topics')
    wanted = set(args.topics)  # empty: everything under --prefix
    counts: dict[str, int] = {}
    last: dict[str, str] = {}
    last_print: dict[str, float] = {}
    peak: dict[str, float] = {}  # largest scalar value since the last printed line
    subs = {}

    def callback_for(topic: str):
        def callback(msg) -> None:
            counts[topic] = counts.get(topic, 0) + 1
            last[topic] = _brief(msg)
            value = getattr(msg, 'data', None)
            if isinstance(value, float):
                peak[topic] = max(value, peak.get(topic, value))
            now = time.monotonic()
            if now - last_print.get(topic, -1e9) >= 1.0 / max(args.rate, 1e-3):
                last_print[topic] = now
                extra = f'  (max since last line: {peak.pop(topic):.6g})' if topic in peak else ''
                print(f'{topic}: {last[topic]}{extra}', flush=True)

        return callback

    deadline = time.monotonic() + args.duration
    try:
        while time.monotonic() < deadline:
            for topic, types in node.get_topic_names_and_types():
                if topic in subs:
                    continue
                under_prefix = topic.startswith(args.prefix.rstrip('/') + '/')
                if (
                    topic not in wanted
                    and topic not in args.require
                    and (wanted or not under_prefix)
                ):
                    continue
                try:
                    cls = _msg_class(types[0])
                except (ImportError, AttributeError, ValueError):
                    print(f'{topic}: cannot import {types[0]}, skipped', file=sys.stderr)
                    subs[topic] = None
                    continue
                subs[topic] = node.create_subscription(
                    cls, topic, callback_for(topic), qos_profile_sensor_data
                )
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()

    print(f'--- {args.duration:g} s on ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}:')
    for topic in sorted(set(subs) | wanted | set(args.require)):
        print(f'{topic}: {counts.get(topic, 0)} messages, last: {last.get(topic, "-")}')
    missing = [t for t in args.require if not counts.get(t)]
    if missing:
        print(f'echo_topics: no message on {", ".join(missing)}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
