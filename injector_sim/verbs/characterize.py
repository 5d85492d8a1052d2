"""``characterize``: sweep pulse width x supply voltage x rail pressure; CSV tables and a plot."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from injector_sim.analysis.characterize import (
    DEFAULT_INLET_PRESSURES_PA,
    DEFAULT_VOLTAGES_V,
    DEFAULT_WIDTHS_S,
    fit_lines,
    sweep,
    write_outputs,
)
from injector_sim.errors import InputError
from injector_sim.verbs import comma_floats
from injector_sim.verbs.simulate import params_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--params', metavar='FILE', help='ROS params file (default: packaged)')
    parser.add_argument('--driver', help='drive circuit (default: from the params file)')
    parser.add_argument('--widths', type=comma_floats, default=list(DEFAULT_WIDTHS_S),
                        metavar='S,S,...', help='pulse widths [s]')
    parser.add_argument('--voltages', type=comma_floats, default=list(DEFAULT_VOLTAGES_V),
                        metavar='V,V,...', help='supply voltages [V]')
    parser.add_argument('--inlet-pressures', type=comma_floats,
                        default=list(DEFAULT_INLET_PRESSURES_PA), metavar='PA,PA,...',
                        help='absolute rail pressures [Pa]')
    parser.add_argument('--out', default='out/characterize', metavar='DIR',
                        help='output directory (default: out/characterize)')
    parser.add_argument('--jobs', type=int, metavar='N',
                        help='worker processes (default: every core for big sweeps)')
    parser.add_argument('--detect-opening', action='store_true',
                        help='also the error of opening detection from the coil current over '
                             'voltage x pressure (opening_detection.csv)')
    parser.add_argument('--need', type=float, default=None, metavar='PERCENT',
                        help='with a fitted --params file (one whose header names its '
                             'posterior): values whose 95 %% half-width exceeds this are '
                             'flagged (default 3)')
    parser.add_argument('--no-intervals', action='store_true',
                        help='no intervals, even when the params file carries a posterior')
    parser.add_argument('--quiet', action='store_true', help='no progress on stderr')


def run(args: argparse.Namespace) -> int:
    args.supply_voltage = args.inlet_pressure = args.manifold_pressure = None
    base = params_from_args(args)
    for width in args.widths:
        if not width > 0.0:
            raise InputError(f'--widths: {width!r} is not a pulse width > 0 s')
    for pressure in args.inlet_pressures:
        base.replace(inlet_pressure_pa=pressure)
    for voltage in args.voltages:
        base.replace(supply_voltage_v=voltage)

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f'--jobs {args.jobs}: expected at least 1')
    started = time.monotonic()

    def progress(done: int, total: int) -> None:
        if args.quiet:
            return
        elapsed = time.monotonic() - started
        left = elapsed * (total - done) / done if done else math.nan
        print(f'\rcharacterize: {done}/{total} pulses, {elapsed:.0f} s, about {left:.0f} s '
              'left ', end='', file=sys.stderr, flush=True)

    rows = sweep(base, args.widths, args.voltages, args.inlet_pressures, progress, args.jobs)
    if not args.quiet:
        print(file=sys.stderr)
    fits = fit_lines(rows)
    nominal = base.inlet_pressure_pa if base.inlet_pressure_pa in args.inlet_pressures \
        else args.inlet_pressures[0]
    for path in write_outputs(rows, fits, Path(args.out), nominal):
        print(path)
    if args.params and not args.no_intervals:
        _intervals(args, base, nominal)
    elif args.need is not None:
        raise InputError('--need: only with a fitted --params file (it flags intervals)')
    if args.detect_opening:
        print(write_detection_table(base, args.voltages, args.inlet_pressures, Path(args.out)))
    return 0


def _intervals(args: argparse.Namespace, base, nominal_pressure_pa: float) -> None:
    """The dead-time and small-pulse tables with the intervals of the params file's posterior
    (nothing when its header names none)."""
    from injector_sim.analysis.characterize_intervals import (
        characterize_with_intervals,
        format_interval_tables,
        plot_interval_tables,
        write_interval_tables,
    )
    from injector_sim.analysis.joint_predict import NEED_REL
    from injector_sim.analysis.posterior import read_posterior

    posterior = read_posterior(args.params)
    if posterior is None:
        if args.need is not None:
            raise InputError(f'--need: {args.params} carries no posterior (its header names '
                             'none): fit it with identify --trace/--datasheet --priors')
        if not args.quiet:
            print(f'characterize: no intervals: {args.params} names no posterior in its header '
                  '(identify with priors writes one)', file=sys.stderr)
        return
    if args.need is not None and not args.need > 0.0:
        raise InputError(f'--need {args.need}: expected a positive percentage')
    if args.driver:
        posterior = dataclasses.replace(posterior, params=base)
    need_rel = NEED_REL if args.need is None else args.need / 100.0
    started = time.monotonic()

    def progress(done: int, total: int) -> None:
        if not args.quiet:
            print(f'\rcharacterize: intervals, {done}/{total} parameters, '
                  f'{time.monotonic() - started:.0f} s ', end='', file=sys.stderr, flush=True)

    tables = characterize_with_intervals(posterior, args.widths, args.voltages,
                                         args.inlet_pressures, need_rel=need_rel,
                                         jobs=args.jobs, progress=progress)
    if not args.quiet:
        print(file=sys.stderr)
    out = Path(args.out)
    for path in write_interval_tables(tables, out):
        print(path)
    print(plot_interval_tables(tables, out / 'intervals.png', nominal_pressure_pa,
                               f'characterize --params {args.params}: 95 % intervals'))
    voltage = min(args.voltages, key=lambda v: abs(v - base.supply_voltage_v))
    print(format_interval_tables(tables, nominal_pressure_pa, voltage))


def write_detection_table(base, voltages_v, inlet_pressures_pa, out_dir: Path) -> Path:
    """The opening-detection error over the sweep's voltages and pressures (200 kHz current
    sense, 5 mA rms noise, 12-bit ADC, three draws) as CSV."""
    import csv
    import dataclasses

    from injector_sim.analysis.detection import DETECTION_RATE_HZ, detection_error_table

    rows = detection_error_table(base, voltages_v, inlet_pressures_pa,
                                 sample_rate_hz=DETECTION_RATE_HZ)
    path = out_dir / 'opening_detection.csv'
    names = [f.name for f in dataclasses.fields(rows[0])]
    partial = path.with_suffix('.csv.part')
    with partial.open('w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for row in rows:
            writer.writerow(['' if getattr(row, n) is None else f'{getattr(row, n):.9g}'
                             for n in names])
    partial.replace(path)
    return path
