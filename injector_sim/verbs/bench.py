"""``bench``: stepper vs reference, event accuracy, ``simulate``, ``characterize`` and
``identify`` as processes, the node's CPU share and latencies, and (``--scaling``) the
node-scaling table next to the rclpy floor."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from injector_sim.analysis import bench, bench_node, bench_scaling, bench_verbs, workloads
from injector_sim.errors import InputError
from injector_sim.model.params import InjectorParams
from injector_sim.resources import example_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--seconds', type=float, default=10.0, metavar='S',
                        help='simulated seconds of the 50 Hz train for the stepper (default 10)')
    parser.add_argument('--reference-seconds', type=float, default=1.0, metavar='S',
                        help='simulated seconds for the scipy reference (default 1)')
    parser.add_argument('--workload-seconds', type=float, default=2.0, metavar='S',
                        help='simulated seconds of each stepper workload (paper train, ECU '
                             'closed loop with a cranking dip and alternator ripple, a '
                             'characterize sweep) on each model (default 2; 0 skips them)')
    parser.add_argument('--workload-reference-seconds', type=float, default=0.2, metavar='S',
                        help='simulated seconds of the scipy reference on each workload '
                             '(default 0.2; 0 skips it)')
    parser.add_argument('--workload-models', default=','.join(workloads.MODELS), metavar='M,M',
                        help=f'models of the workloads (default {",".join(workloads.MODELS)})')
    parser.add_argument('--simulate-pulses', type=int, default=1001, metavar='N',
                        help='pulses of the `simulate --period 0.02 --json` process run on each '
                             'preset, measured from outside (default 1001; 0 skips it)')
    parser.add_argument('--simulate-pairs', type=int, default=9, metavar='N',
                        help='interleaved pairs of that run and a one-pulse run, the median '
                             'difference taken (default 9)')
    parser.add_argument('--verb-runs', type=int, default=3, metavar='N',
                        help='runs per preset of `characterize` and `identify --trace` as '
                             'processes, CPU medians and their ratio (default 3; 0 skips them)')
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
    parser.add_argument('--scaling', action='store_true',
                        help='the node-scaling table: injector counts x what is subscribed, '
                             'next to the rclpy floor and the multi-process layout')
    parser.add_argument('--scaling-injectors', default='1,2,4,8,16', metavar='N,N',
                        help='injector counts of the scaling table (default 1,2,4,8,16)')
    parser.add_argument('--scaling-subscriptions', default=','.join(bench_scaling.SUBSCRIPTIONS),
                        metavar='S,S', help='what the probe subscribes, of: ' + '; '.join(
                            f'{k}: {v}' for k, v in bench_scaling.SUBSCRIPTIONS.items())
                        + f' (default {",".join(bench_scaling.SUBSCRIPTIONS)})')
    parser.add_argument('--scaling-seconds', type=float, default=5.0, metavar='S',
                        help='measurement window per scaling run (default 5)')
    parser.add_argument('--scaling-split', type=int, default=8, metavar='N',
                        help='counts above N are also run as processes of N injectors each, '
                             'CPU summed (default 8; 0: never)')
    parser.add_argument('--scaling-floor', action=argparse.BooleanOptionalAction, default=True,
                        help='also run the bare rclpy publisher of the same topics and counts '
                             '(default on; never for lazy, which publishes nothing)')
    parser.add_argument('--startup', action=argparse.BooleanOptionalAction, default=None,
                        help="the node's start-up to its first sample, per preset: the "
                             'first start (cold) and started again (warm), wall and CPU '
                             '(default: with the node runs, --node-seconds > 0)')
    parser.add_argument('--startup-empty-cache', action='store_true',
                        help='--startup also on an empty numba cache (compiles: a minute)')
    parser.add_argument('--install', metavar='DIR', help='colcon install prefix of the node')
    parser.add_argument('--profile', action='store_true',
                        help='print a cProfile of the uncached stepper')
    parser.add_argument('--json', action='store_true', help='print the results as JSON')


POSITIVE_OPTIONS = ('seconds', 'reference_seconds', 'node_width', 'scaling_seconds')
"""Options that must be a finite number > 0 (each is a stretch of time a rate is taken over)."""
NON_NEGATIVE_OPTIONS = ('workload_seconds', 'workload_reference_seconds', 'node_seconds',
                        'node_pulse_hz')
"""Options that must be a finite number >= 0 (0 skips that part, or sends no commands)."""


def check_arguments(args: argparse.Namespace) -> None:
    """Raise :class:`InputError` naming the first option whose value is not allowed."""
    for name in POSITIVE_OPTIONS + NON_NEGATIVE_OPTIONS:
        value = getattr(args, name)
        positive = name in POSITIVE_OPTIONS
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            raise InputError(f'--{name.replace("_", "-")} {value!r}: expected a finite number '
                             + ('> 0' if positive else '>= 0'))
    if args.simulate_pairs < 1:
        raise InputError(f'--simulate-pairs {args.simulate_pairs!r}: expected at least 1')
    if args.verb_runs < 0:
        raise InputError(f'--verb-runs {args.verb_runs!r}: expected 0 or more')
    _workload_models(args)


def _workload_models(args: argparse.Namespace) -> tuple[str, ...]:
    models = tuple(m.strip() for m in args.workload_models.split(',') if m.strip())
    unknown = sorted(set(models) - set(workloads.MODELS))
    if unknown:
        raise InputError(f'--workload-models: unknown {unknown}; known: '
                         f'{", ".join(workloads.MODELS)}')
    return models


def run(args: argparse.Namespace) -> int:
    from injector_sim.ros.network import enforce_network_rule

    check_arguments(args)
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
    rows['extended compiled, events only, no cache'] = bench.run_compiled(
        workloads.model_params('extended'), args.seconds, cache=False)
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
    if args.workload_seconds > 0:
        models = _workload_models(args)
        results['workloads'] = workloads.run_workloads(
            args.workload_seconds, args.workload_reference_seconds, models=models,
            progress=lambda text: _say(f'workloads: {text}'))
    if args.simulate_pulses > 1:
        _say(f'simulate --pulses {args.simulate_pulses} --json as a process, both presets')
        results['simulate_cli'] = {
            model: bench.measure_simulate_cli(
                None if model == 'paper' else example_path('valtek_type30_extended.yaml'),
                args.simulate_pulses, args.simulate_pairs) for model in workloads.MODELS}
        results['simulate_warm'] = {
            model: bench.measure_simulate_warm(
                None if model == 'paper' else example_path('valtek_type30_extended.yaml'),
                args.simulate_pulses, args.simulate_pairs) for model in workloads.MODELS}
    if args.verb_runs > 0:
        _say(f'characterize and identify --trace as processes, both presets, '
             f'{args.verb_runs} runs each')
        results['verbs'] = bench_verbs.measure_verbs(args.verb_runs)
    if args.profile:
        results['profile_uncached'] = bench.profile_cold_stepper(params)
    if args.node_seconds > 0:
        domain = enforce_network_rule()
        install = Path(args.install) if args.install else bench_node.default_install()
        results['node'] = []
        for count in [int(n) for n in args.node_injectors.split(',') if n.strip()]:
            _say(f'node: {count} injector(s), {args.node_seconds:g} s (ROS_DOMAIN_ID={domain})')
            row = bench_node.measure_node(count, args.node_seconds, install,
                                     pulses_hz=args.node_pulse_hz, width_s=args.node_width,
                                     listen_all=args.node_listen_all, node_args=args.node_arg,
                                     log_dir=args.node_log_dir and Path(args.node_log_dir))
            results['node'].append(row)
            if row['node_exit_code'] != 0:
                rc = 1
                _say(f"node exited with {row['node_exit_code']} (log {row['node_log']}):\n"
                     f"{row['node_log_tail']}")
    if args.startup or (args.startup is None and args.node_seconds > 0):
        from injector_sim.analysis.startup import each_run, measure_startup

        domain = enforce_network_rule()
        _say(f'start-up: the node to its first sample, cold and warm (ROS_DOMAIN_ID={domain})')
        install = Path(args.install) if args.install else bench_node.default_install()
        results['startup'] = measure_startup(install, empty_cache=args.startup_empty_cache)
        if any(run['first_sample_s'] is None for *_, run in each_run(results['startup'])):
            rc = 1
    if args.scaling:
        domain = enforce_network_rule()
        install = Path(args.install) if args.install else bench_node.default_install()
        results['scaling'] = []
        for spec in _scaling_runs(args):
            _say(f"scaling: {spec['layout']}, {spec['injectors']} injector(s) in "
                 f"{spec['processes']} process(es), {spec['subscription']}, "
                 f'{args.scaling_seconds:g} s (ROS_DOMAIN_ID={domain})')
            row = bench_scaling.measure_scaling(
                spec['injectors'], spec['subscription'], args.scaling_seconds, install,
                per_process=spec['per_process'], floor=spec['layout'] == bench_scaling.FLOOR,
                pulses_hz=args.node_pulse_hz, width_s=args.node_width,
                log_dir=args.node_log_dir and Path(args.node_log_dir))
            results['scaling'].append(row)
            if not row['ready'] or any(row['exit_codes']):
                rc = 1
                _say(f"not measured or a process failed: ready {row['ready']}, exit codes "
                     f"{row['exit_codes']} (logs {row['logs']}):\n" + '\n'.join(row['log_tails']))
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print(_table(results))
    return rc


def _scaling_runs(args: argparse.Namespace) -> list[dict]:
    """The runs of the scaling table, in table order: the node per count and subscription, the
    multi-process layout of the counts above ``--scaling-split``, then the rclpy floor."""
    counts = [int(n) for n in args.scaling_injectors.split(',') if n.strip()]
    subscriptions = [s.strip() for s in args.scaling_subscriptions.split(',') if s.strip()]
    for subscription in subscriptions:
        bench_scaling.subscribed_topics(subscription)  # an unknown one fails before any run
    split = args.scaling_split
    runs = [dict(layout='node', injectors=n, subscription=s, per_process=None, processes=1)
            for n in counts for s in subscriptions]
    runs += [dict(layout='node', injectors=n, subscription=s, per_process=split,
                  processes=len(bench_scaling.process_layout(n, split)))
             for n in counts if 0 < split < n for s in subscriptions]
    if args.scaling_floor:
        runs += [dict(layout=bench_scaling.FLOOR, injectors=n, subscription=s, per_process=None,
                      processes=1) for n in counts for s in subscriptions if s != 'lazy']
    return runs


def _say(text: str) -> None:
    print(f'bench: {text}', file=sys.stderr, flush=True)


def _factor(value: float | None, width: int = 12) -> str:
    """A real-time factor, or 'none' where the run added no CPU to measure it by."""
    return f'{value:{width}.1f}' if value is not None else f"{'none':>{width}}"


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
    simulate_rows = [(f'simulate --json {how}, {model}', row)
                     for key, how in (('simulate_cli', 'process'), ('simulate_warm', 'warm'))
                     for model, row in results.get(key, {}).items()]
    for label, row in simulate_rows:
        lines.append(f"{label:38} {_factor(row['real_time_factor'])}"
                     f"   ({row['pulses']} pulses minus one, median of {row['pairs']} pairs: "
                     f"{1e3 * row['added_cpu_s']:.0f} ms CPU added, "
                     f"{1e3 * row['added_cpu_least_s']:.0f} to {1e3 * row['added_cpu_most_s']:.0f}"
                     f" ms, {_factor(row['real_time_factor_least'], 0)} to "
                     f"{_factor(row['real_time_factor_most'], 0)}; one pulse "
                     f"{row['one_pulse_cpu_s']:.2f} s, spread "
                     f"{1e3 * row['one_pulse_cpu_spread_s']:.0f} ms)")
    if results.get('verbs'):
        lines += ['', *bench_verbs.format_verb_rows(results['verbs'])]
    if results.get('workloads'):
        lines += ['', 'stepper workloads (CPU/injector: share of one core for one injector '
                  'in real time):', *workloads.format_rows(results['workloads'])]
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
    if results.get('startup'):
        from injector_sim.analysis.startup import RUNS, each_run

        lines += ['', 'node start-up, process start to the first sample: wall [s], node CPU by '
                  'then [s], load average of the minute before:']
        for preset, key, run in each_run(results['startup']):
            first, cpu = run['first_sample_s'], run['node_cpu_s']
            lines.append(f"  {preset:9} {RUNS[key]:52} "
                         f"{'none' if first is None else f'{first:6.2f}'}"
                         f"{'' if cpu is None else f'  ({cpu:.2f} CPU)'}"
                         f"  load {run['load_average']:.1f}"
                         f"{'' if first is not None else '  ' + run['log_tail'][-200:]}")
    if results.get('scaling'):
        lines += ['', _scaling_table(results['scaling'])]
    return '\n'.join(lines)


def _scaling_table(rows: list[dict]) -> str:
    first = rows[0]
    lines = [f"node scaling: 1 kHz per injector, {first['seconds']:.0f} s windows; node rows: a "
             f"{first['pulses_hz']:g} Hz command per injector; lag: sample stamp to DDS "
             "arrival at the probe, first injector of each process; CPU summed over processes; "
             "~: counted by the probe, ?: no status from the node around the window",
             f"{'layout':16} {'injectors':>9} {'subscribed':>10} {'CPU % core':>10} "
             f"{'msgs/s':>8} {'lag p50':>8} {'lag p99':>8} {'skipped':>7} {'probe %':>7}"]
    for row in rows:
        layout = row['layout'] if row['processes'] == 1 else \
            f"node {row['processes']} procs"
        lag = row['lag_ms']
        skipped = '-' if row['layout'] == bench_scaling.FLOOR else \
            '?' if row['skipped_samples'] is None else str(row['skipped_samples'])
        messages = row['messages_per_s']
        lines.append(
            f"{layout:16} {row['injectors']:9d} {row['subscription']:>10} "
            f"{100 * row['cpu_share_of_core']:10.1f} "
            f"{'?' if messages != messages else _approx(row) + f'{messages:.0f}':>8} "
            f"{_ms(lag['p50'])} {_ms(lag['p99'])} {skipped:>7} "
            f"{100 * row['probe_cpu_share_of_core']:7.1f}")
    return '\n'.join(lines)


def _approx(row: dict) -> str:
    """'~' for a rate the probe counted (the node published no status around the window)."""
    return '' if row.get('samples_counted_by') == 'node status' else '~'


def _ms(value: float) -> str:
    return f"{'-':>8}" if value != value else f'{value:6.2f}ms'

