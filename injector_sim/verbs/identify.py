"""``identify``: fit the model to a datasheet or to measured coil traces; params file, report,
plot. Also the opening-detection error table."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from injector_sim.analysis.identify import parse_bounds, write_outputs_atomically
from injector_sim.analysis.units import check_plausible
from injector_sim.errors import InputError
from injector_sim.model.params import DRIVER_KINDS, load_params_file, render_params_file
from injector_sim.resources import default_params_path
from injector_sim.verbs import comma_floats


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--datasheet', metavar='FILE.yaml',
                        help='datasheet targets with units and tolerances (with --trace: '
                             'fitted together, with priors)')
    parser.add_argument('--trace', metavar='FILE.csv', action='append',
                        help='measured trace: time, coil voltage, coil current [, lift] '
                             '(repeat for several files, fitted together)')
    parser.add_argument('--magnetics', action='store_true',
                        help='fit the reluctance network (coil turns, gap at the stop, leakage '
                             'inductance) to L(0) and Eq. 9 of --params over its stroke; writes '
                             'params.yaml with the fitted values and their source')
    parser.add_argument('--detection-table', action='store_true',
                        help='print the opening-detection error over voltage x pressure '
                             '(model traces with noise and a 12-bit ADC)')
    parser.add_argument('--priors', action='store_true',
                        help='fit with the documented priors (docs/identification.md): the '
                             'MAP, the free set chosen by the data unless --free, predictions '
                             'with intervals; implied by --trace with --datasheet')
    parser.add_argument('--max-free', type=int, default=None, metavar='N',
                        help='with priors: free at most N parameters (default 8)')
    parser.add_argument('--predict', metavar='U/P1[/WIDTH],...',
                        help="with priors: conditions to predict at, e.g. '9V/2bar,14V/3bar/3ms' "
                             '(absolute rail pressure; default 9, 12, 16 V at the start rail '
                             'pressure and 1 bar more, 5 ms)')
    parser.add_argument('--need', type=float, default=None, metavar='PERCENT',
                        help='with priors: predictions whose 95 %% half-width exceeds this are '
                             'flagged (default 3)')
    parser.add_argument('--params', metavar='FILE',
                        help='start parameters, a ROS params file (default: the packaged one)')
    parser.add_argument('--driver', choices=DRIVER_KINDS,
                        help='drive circuit of the measurement (default: from --params)')
    parser.add_argument('--free', metavar='NAME,NAME,...',
                        help='parameters to fit (default: the free list of the datasheet, else '
                             'coil resistance, L(0), seat area, spring stiffness, plunger mass '
                             '[, discharge coefficient for datasheets], those the data depend '
                             'on)')
    parser.add_argument('--bounds', metavar='NAME=LO:HI,...',
                        help='bounds of free parameters, SI or with units (inductance_at_seat_h'
                             '=5mH:30mH); default start/4 to start*4')
    parser.add_argument('--starts', type=int, default=None, metavar='N',
                        help='least-squares starts: the start values, then seeded random points '
                             '(default 4; with priors 1, the prior)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the random starts')
    parser.add_argument('--max-evaluations', type=int, default=40, metavar='N',
                        help='least-squares iterations per start (default 40)')
    parser.add_argument('--inlet-pressure', type=float, metavar='PA',
                        help='absolute rail pressure of traces that do not carry it')
    parser.add_argument('--manifold-pressure', type=float, metavar='PA',
                        help='absolute manifold pressure of traces that do not carry it')
    parser.add_argument('--out', metavar='DIR',
                        help='output directory (default: out/identify/<input name>)')
    parser.add_argument('--no-plot', action='store_true', help='do not write fit.png')
    parser.add_argument('--quiet', action='store_true', help='no progress on stderr')
    table = parser.add_argument_group('--detection-table')
    table.add_argument('--voltages', type=comma_floats, default=[9.0, 10.0, 12.0, 14.0, 16.0],
                       metavar='V,V,...', help='supply voltages [V]')
    table.add_argument('--inlet-pressures', type=comma_floats, default=[1.5e5, 2e5, 3e5, 4e5],
                       metavar='PA,PA,...', help='absolute rail pressures [Pa]')
    table.add_argument('--sample-rate', type=float, default=1e6, metavar='HZ',
                       help='sample rate of the synthetic current (default 1 MHz)')
    table.add_argument('--noise', type=float, default=5e-3, metavar='A',
                       help='current noise rms before the ADC (default 0.005 A)')
    table.add_argument('--realisations', type=int, default=3, metavar='N',
                       help='noise draws per point (default 3)')
    table.add_argument('--widths', type=comma_floats, default=[10e-3], metavar='S,S,...',
                       help='pulse widths [s] (default 0.01)')


def _base(args: argparse.Namespace):
    base = load_params_file(args.params or default_params_path())
    return base.replace(driver=args.driver) if args.driver else base


def run(args: argparse.Namespace) -> int:
    data = bool(args.datasheet or args.trace)
    if sum((data, bool(args.detection_table), bool(args.magnetics))) != 1:
        raise InputError('give one of --datasheet/--trace (either or both), --detection-table, '
                         '--magnetics; they are not allowed together')
    if args.detection_table:
        return _detection_table(args)
    if args.magnetics:
        return _magnetics(args)
    from injector_sim.analysis.identify_report import (
        format_report,
        identify_datasheet,
        identify_traces,
        output_files,
    )

    joint = bool(args.priors or (args.datasheet and args.trace))
    if args.starts is None:
        args.starts = 1 if joint else 4
    if args.starts < 1:
        raise InputError(f'--starts {args.starts}: expected at least 1')
    base = _base(args)
    free = [v.strip() for v in args.free.split(',') if v.strip()] if args.free else None
    bounds = parse_bounds(args.bounds, base) if args.bounds else None
    started = time.perf_counter()

    def progress(done: int, total: int, cost: float) -> None:
        if not args.quiet:
            print(f'identify: start {done}/{total} done, best chi^2 {cost:.4g} '
                  f'({time.perf_counter() - started:.1f} s)', file=sys.stderr, flush=True)

    common = dict(free=free, bounds=bounds, starts=args.starts, seed=args.seed,
                  max_nfev=args.max_evaluations, progress=progress)
    overrides = _overrides(args)
    if joint:
        return _joint(args, base, free, bounds, overrides, progress)
    if args.datasheet:
        outcome = identify_datasheet(args.datasheet, base, **common)
    else:
        outcome = identify_traces(args.trace, base, overrides=overrides, **common)
    out_dir = _out_dir(args)
    texts, figures, report = output_files(outcome, out_dir, plot=not args.no_plot,
                                          command=_command_line(args))
    write_outputs_atomically(out_dir, texts, figures)
    print(format_report(report))
    return 0


def _overrides(args: argparse.Namespace) -> dict[str, float]:
    overrides = {}
    for name, value in (('inlet_pressure_pa', args.inlet_pressure),
                        ('manifold_pressure_pa', args.manifold_pressure)):
        if value is not None:
            check_plausible(value, 'Pa', f'--{name[:-3].replace("_", "-")}')
            overrides[name] = value
    return overrides


def _out_dir(args: argparse.Namespace) -> Path:
    if args.out:
        return Path(args.out)
    stems = [Path(p).stem for p in (args.trace or [])] + (
        [Path(args.datasheet).stem] if args.datasheet else [])
    return Path('out') / 'identify' / (stems[0] + (f'+{len(stems) - 1}' if len(stems) > 1
                                                   else ''))


def _joint(args, base, free, bounds, overrides, progress) -> int:
    from injector_sim.analysis.joint_fit import MAX_AUTO_FREE, identify_joint
    from injector_sim.analysis.joint_predict import NEED_REL, parse_conditions
    from injector_sim.analysis.joint_report import format_joint_report, joint_output_files

    conditions = parse_conditions(args.predict, base) if args.predict else None
    if args.need is not None and not args.need > 0.0:
        raise InputError(f'--need {args.need}: expected a positive percentage')
    need_rel = NEED_REL if args.need is None else args.need / 100.0
    outcome = identify_joint(base, traces=args.trace or (), datasheet=args.datasheet,
                             free=free, bounds=bounds, overrides=overrides,
                             starts=args.starts, seed=args.seed,
                             max_nfev=args.max_evaluations,
                             max_free=args.max_free or MAX_AUTO_FREE, progress=progress)
    out_dir = _out_dir(args)
    texts, figures, report = joint_output_files(outcome, out_dir, plot=not args.no_plot,
                                                command=_command_line(args),
                                                conditions=conditions, need_rel=need_rel)
    write_outputs_atomically(out_dir, texts, figures)
    print(format_joint_report(report))
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The identify command that made a result (for the params file's header)."""
    parts = ['python -m injector_sim identify']
    if args.magnetics:
        parts.append('--magnetics')
    if args.datasheet:
        parts.append(f'--datasheet {shlex.quote(args.datasheet)}')
    for path in args.trace or []:
        parts.append(f'--trace {shlex.quote(path)}')
    for option, value in (('--params', args.params), ('--driver', args.driver),
                          ('--free', args.free), ('--bounds', args.bounds),
                          ('--inlet-pressure', args.inlet_pressure),
                          ('--manifold-pressure', args.manifold_pressure)):
        if value is not None:
            parts.append(f'{option} {shlex.quote(str(value))}')
    if args.priors:
        parts.append('--priors')
    if args.predict:
        parts.append(f'--predict {shlex.quote(args.predict)}')
    if args.need is not None:
        parts.append(f'--need {args.need:g}')
    parts.append(f'--starts {args.starts} --seed {args.seed}')
    return ' '.join(parts)


def _detection_table(args: argparse.Namespace) -> int:
    from injector_sim.analysis.detection import detection_error_table, format_detection_table

    base = _base(args)
    started = time.perf_counter()
    rows = detection_error_table(base, args.voltages, args.inlet_pressures,
                                 sample_rate_hz=args.sample_rate, noise_a=args.noise,
                                 realisations=args.realisations, seed=args.seed,
                                 pulse_widths_s=args.widths)
    print(format_detection_table(rows))
    if not args.quiet:
        print(f'detection table: {len(rows)} points in {time.perf_counter() - started:.1f} s',
              file=sys.stderr)
    return 0


def _magnetics(args: argparse.Namespace) -> int:
    """The network fitted to the measured inductance of --params, as a params file."""
    from injector_sim.analysis.magnetic_fit import (
        FITTED_FIELDS,
        fit_magnetic_network,
        fitted_sources,
        inductance_match,
    )
    from injector_sim.model.elements.magnetics import MagneticCircuit

    base = _base(args)
    fitted = fit_magnetic_network(base)
    command = _command_line(args).replace(f' --starts {args.starts} --seed {args.seed}', '')
    source = args.params or str(default_params_path())
    head = [f'# The reluctance network of {source} fitted to its L(0) and Eq. 9 over the '
            f'{base.stroke_m * 1e3:g} mm stroke', f'# (`{command}`); every other value as there.']
    text = '\n'.join(head) + '\n' + render_params_file(fitted, fitted_sources(fitted, command))
    out_dir = Path(args.out) if args.out else Path('out') / 'identify' / 'magnetics'
    write_outputs_atomically(out_dir, {'params.yaml': text})
    match = inductance_match(MagneticCircuit.from_params(fitted), fitted)
    for name in FITTED_FIELDS:
        print(f'{name}: {getattr(base, name)!r} -> {getattr(fitted, name)!r}')
    print(f'max |L - L(Eq. 9)| / L over the stroke: {100 * match.max_inductance_error:.2f} %')
    print(f"wrote: {out_dir / 'params.yaml'}")
    return 0
