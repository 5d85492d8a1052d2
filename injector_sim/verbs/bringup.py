"""``bringup``: the injector bench (node, ECU demo, recorder) in one step, without ros2 launch.

The same processes and parameters as ``ros2 launch injector_sim injector_bench.launch.py``
(both read ``injector_sim.ros.bringup``), started from the installed workspace."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from injector_sim.ros.bringup import MAX_CYLINDERS, bench_processes, run_bench


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--cylinders', type=int, default=4, metavar='N',
                        help=f'injectors served and commanded, 1..{MAX_CYLINDERS} (default: 4)')
    parser.add_argument('--out', metavar='DIR',
                        help='record a bag into DIR (must not exist); default: no recorder')
    parser.add_argument('--params', metavar='FILE', help='ROS params file for the node')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='stop after S seconds (default: until Ctrl-C)')
    parser.add_argument('--logs', default='out/bringup', metavar='DIR',
                        help="each process's log (default: out/bringup)")


def run(args: argparse.Namespace) -> int:
    from injector_sim.ros.network import enforce_network_rule

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f'--duration {args.duration!r}: expected a finite time > 0 s')
    if args.out and Path(args.out).exists():
        raise ValueError(f'--out {args.out}: exists already (the recorder makes a new bag)')
    processes = bench_processes(args.cylinders, args.out, args.params)
    domain = enforce_network_rule()
    print(f'bringup: ROS_DOMAIN_ID={domain}, discovery LOCALHOST; logs in {args.logs}',
          file=sys.stderr)
    return run_bench(processes, Path(args.logs), args.duration)
