"""``bringup``: the injector bench (node, ECU demo, recorder) in one step, without ros2 launch;
``--node-only``: the node alone.

The same processes and parameters as ``ros2 launch injector_sim injector_bench.launch.py`` and
``injector.launch.py`` (all read ``injector_sim.ros.bringup``), started from the installed
workspace, in ``--namespace`` as ``PushROSNamespace`` would put them."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from injector_sim.errors import InputError
from injector_sim.ros.bringup import (
    LOG_LEVELS,
    MAX_CYLINDERS,
    bench_processes,
    node_process,
    run_bench,
)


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
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='ROS namespace of every process (default: the root)')
    node = parser.add_argument_group('the node alone (injector.launch.py)')
    node.add_argument('--node-only', action='store_true',
                      help='start only the injector node (no ECU demo, no recorder)')
    node.add_argument('--injector-names', default='', metavar='A,B',
                      help='names of the injectors served (default: one, unnamed)')
    node.add_argument('--use-sim-time', action='store_true', help='run on /clock')
    node.add_argument('--managed', action='store_true',
                      help='a managed (lifecycle) node: configure and activate it yourself')
    node.add_argument('--log-level', choices=LOG_LEVELS, help="the node's log level")


def run(args: argparse.Namespace) -> int:
    from injector_sim.ros.network import RANGE_VARIABLE, enforce_network_rule

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f'--duration {args.duration!r}: expected a finite time > 0 s')
    if args.out and Path(args.out).exists():
        raise InputError(f'--out {args.out}: exists already (the recorder makes a new bag)')
    if args.node_only and args.out:
        raise InputError('--out: --node-only starts no recorder')
    if args.node_only:
        names = [n for n in args.injector_names.split(',') if n]
        processes = [node_process(params_file=args.params, names=names,
                                  use_sim_time=args.use_sim_time, managed=args.managed,
                                  log_level=args.log_level)]
    else:
        processes = bench_processes(args.cylinders, args.out, args.params)
    domain = enforce_network_rule()
    print(f'bringup: ROS_DOMAIN_ID={domain}, discovery {os.environ[RANGE_VARIABLE]}; logs in '
          f'{args.logs}', file=sys.stderr)
    return run_bench(processes, Path(args.logs), args.duration, namespace=args.namespace)
