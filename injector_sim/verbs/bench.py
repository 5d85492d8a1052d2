"""``bench``: stepper vs reference, event accuracy, and the node's CPU share and latencies."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from injector_sim.analysis import bench
from injector_sim.model.params import InjectorParams


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--seconds', type=float, default=10.0, metavar='S',
                        help='simulated seconds of the 50 Hz train for the stepper (default 10)')
    parser.add_argument('--reference-seconds', type=float, default=1.0, metavar='S',
                        help='simulated seconds for the scipy reference (default 1)')
    parser.add_argument('--node-seconds', type=float, default=30.0, metavar='S',
                        help='measurement window per node run (default 30; 0 skips the node)')
    parser.add_argument('--node-injectors', default='1,4', metavar='N,N',
                        help='injector counts for the node runs (default 1,4)')
    parser.add_argument('--node-pulse-hz', type=float, default=50.0, metavar='HZ',
                        help='commands per second to every injector (default 50; 0: none, '
                             'the idle CPU)')
    parser.add_argument('--node-width', type=float, default=bench.WIDTH_S, metavar='S',
                        help=f'commanded pulse width [s] (default {bench.WIDTH_S:g})')
    parser.add_argument('--node-listen-all', action='store_true',
                        help='the probe subscribes every output of every injector too (each '
                             'costs the node a DDS write per sample)')
    parser.add_argument('--node-arg', action='append', default=[], metavar='ARG',
                        help="extra ROS argument for the node, e.g. '-p batch_rate_hz:=200.0' "
                             '(repeatable)')
    parser.add_argument('--node-log-dir', metavar='DIR',
                        help="where the node's output goes (default: a new temporary dir)")
    parser.add_argument('--install', metavar='DIR', help='colcon install prefix of the node')
    parser.add_argument('--profile', action='store_true',
                        help='print a cProfile of the uncached stepper')
    parser.add_argument('--json', action='store_true', help='print the results as JSON')


def run(args: argparse.Namespace) -> int:
    from injector_sim.ros.network import enforce_network_rule

    params = InjectorParams()
    rc = 0
    results: dict = {'machine': bench.machine()}
    _say(f'stepper: {args.seconds:g} s of 5 ms pulses at 50 Hz')
    rows = {}
    for label, cache, rate in (('stepper, 1 kHz samples', True, 1000.0),
                               ('stepper, events only', True, 0.0),
                               ('stepper, 1 kHz samples, no cache', False, 1000.0),
                               ('stepper, events only, no cache', False, 0.0)):
        rows[label] = bench.run_stepper(params, args.seconds, cache=cache, sample_rate_hz=rate)
    for label, cache in (('compiled, events only', True), ('compiled, events only, no cache',
                                                           False)):
        rows[label] = bench.run_compiled(params, args.seconds, cache=cache)
    _say(f'reference: {args.reference_seconds:g} s')
    ours_ref = bench.run_stepper(params, args.reference_seconds, cache=True, sample_rate_hz=0.0,
                                 record_transitions=True)
    for method in ('LSODA', 'Radau'):
        rows[f'scipy {method}'] = bench.run_reference(params, args.reference_seconds, method)
        rows[f'scipy {method}']['worst_event_error_s'] = bench.worst_event_error_s(
            ours_ref['transitions'], rows[f'scipy {method}']['transitions'])
    rows['compiled, events only']['worst_event_error_s'] = bench.worst_event_error_s(
        bench.run_compiled(params, args.reference_seconds, cache=True)['transitions'],
        rows['scipy LSODA']['transitions'])
    fastest_reference = max(rows['scipy LSODA']['real_time_factor'],
                            rows['scipy Radau']['real_time_factor'])
    for row in rows.values():
        row.pop('transitions', None)
        row['vs_fastest_reference'] = row['real_time_factor'] / fastest_reference
    results['stepper'] = rows
    if args.profile:
        results['profile_uncached'] = bench.profile_cold_stepper(params)
    if args.node_seconds > 0:
        domain = enforce_network_rule()
        install = Path(args.install) if args.install else bench.default_install()
        results['node'] = []
        for count in [int(n) for n in args.node_injectors.split(',') if n.strip()]:
            _say(f'node: {count} injector(s), {args.node_seconds:g} s (ROS_DOMAIN_ID={domain})')
            row = bench.measure_node(count, args.node_seconds, install,
                                     pulses_hz=args.node_pulse_hz, width_s=args.node_width,
                                     listen_all=args.node_listen_all, node_args=args.node_arg,
                                     log_dir=args.node_log_dir and Path(args.node_log_dir))
            results['node'].append(row)
            if row['node_exit_code'] != 0:
                rc = 1
                _say(f"node exited with {row['node_exit_code']} (log {row['node_log']}):\n"
                     f"{row['node_log_tail']}")
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print(_table(results))
    return rc


def _say(text: str) -> None:
    print(f'bench: {text}', file=sys.stderr, flush=True)


def _table(results: dict) -> str:
    m = results['machine']
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}", '',
             f"{'run':38} {'real-time x':>12} {'vs scipy':>9} {'RHS evals':>10} "
             f"{'event err':>10}"]
    for label, row in results['stepper'].items():
        err = row.get('worst_event_error_s')
        lines.append(f"{label:38} {row['real_time_factor']:12.1f} "
                     f"{row['vs_fastest_reference']:9.1f} {row['rhs_evaluations']:10d} "
                     f"{'' if err is None else f'{err:.1e} s':>10}")
    if 'profile_uncached' in results:
        lines += ['', results['profile_uncached']]
    for row in results.get('node', []):
        commands = (f"a {row['width_s'] * 1e3:g} ms command every {1e3 / row['pulses_hz']:g} ms "
                    'per injector' if row['pulses_hz'] > 0 else 'no commands')
        lines += ['', f"node, {row['injectors']} injector(s) at 1 kHz, {commands}"
                  f"{', probe listening to all outputs' if row['listen_all'] else ''}"
                  f"{', ' + ' '.join(row['node_args']) if row['node_args'] else ''}, "
                  f"{row['seconds']:.0f} s: {100 * row['cpu_share_of_core']:.1f} % of a core; "
                  f"node exit code {row['node_exit_code']}"]
        if row['latency_commands']:
            lines.append(f"  latency from the command ({row['latency_commands']} to the first "
                         f"injector, {row['commands']} in all) to:  p50 / p99 / max [ms]")
            for kind, stats in row['latency_ms'].items():
                lines.append(f"  {kind:22} {stats['p50']:7.3f} {stats['p99']:7.3f} "
                             f"{stats['max']:7.3f}  over {stats['n']}")
    return '\n'.join(lines)
