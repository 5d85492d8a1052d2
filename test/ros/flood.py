"""Command flood for the node's overload test: publish ~RATE commands per second for DURATION
seconds on TOPIC (std_msgs/Float64, reliable), cycling through valid widths and garbage (NaN,
+-inf, negative, zero, above max_pulse_width_s). Localhost only, bounded in count and time.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=96 python test/ros/flood.py \\
        --rate 10000 --duration 10

Prints one JSON line: {"sent": N, "seconds": S, "rate_hz": N / S}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

WIDTHS = (0.002, math.nan, 0.0005, math.inf, -1e-3, 0.005, 0.0, 0.2, -math.inf, 1e300,
          0.001, 5e-5)
"""Valid widths (most overlap at 10 kHz: a storm of merging commands) and garbage."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=10000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--topic', default='/injector/command')
    parser.add_argument('--valid-only', action='store_true', help='no garbage widths')
    args = parser.parse_args(argv)
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        print('flood: refusing to run without ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST',
              file=sys.stderr)
        return 2
    duration_s = min(args.duration, 120.0)
    rate_hz = min(args.rate, 20000.0)

    import rclpy
    from std_msgs.msg import Float64

    from injector_sim.ros.qos import reliable_qos
    from injector_sim.ros.waiting import wait_for

    rclpy.init()
    node = rclpy.create_node(f'flood_{os.getpid()}')
    pub = node.create_publisher(Float64, args.topic, reliable_qos(100))
    if not wait_for(pub.get_subscription_count, 30.0):
        print(f'flood: nobody subscribes {args.topic}', file=sys.stderr)
        return 1
    time.sleep(0.2)
    widths = [w for w in WIDTHS if not args.valid_only or (0.0 < w <= 0.1)]
    msg = Float64()
    sent = 0
    start = time.monotonic()
    end = start + duration_s
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - start) * rate_hz) + 1
        while sent < due:
            msg.data = widths[sent % len(widths)]
            pub.publish(msg)
            sent += 1
        time.sleep(0.0002)
    seconds = time.monotonic() - start
    print(json.dumps({'sent': sent, 'seconds': round(seconds, 3),
                      'rate_hz': round(sent / seconds, 1)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
