"""``simulate``: the paper's pulse (or a train) through the stepper; JSON, CSV trace, plot."""

from __future__ import annotations

import argparse
import json
import math
import sys

from injector_sim.analysis.json_text import indented_json
from injector_sim.analysis.simulate import pulse_train, simulate, write_trace_csv
from injector_sim.errors import InputError
from injector_sim.interface import SAMPLE_RATE_HZ
from injector_sim.model.params import DRIVER_KINDS, GAS_KINDS, InjectorParams, load_params_file
from injector_sim.resources import default_params_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--pulse-width', type=float, default=0.005, metavar='S',
                        help='pulse width [s] (default: 0.005, Table 2)')
    parser.add_argument('--params', metavar='FILE',
                        help='ROS params file (default: the packaged Valtek Type 30 config)')
    parser.add_argument('--supply-voltage', type=float, metavar='V', help='supply voltage [V]')
    parser.add_argument('--inlet-pressure', type=float, metavar='PA',
                        help='absolute rail pressure p1 [Pa]')
    parser.add_argument('--manifold-pressure', type=float, metavar='PA',
                        help='absolute manifold pressure p2 [Pa]')
    parser.add_argument('--driver', choices=DRIVER_KINDS, help='drive circuit')
    parser.add_argument('--pwm-duty', type=float, metavar='D',
                        help='hold-phase PWM duty, 0-1 (driver peak_hold)')
    parser.add_argument('--pwm-frequency', type=float, metavar='HZ',
                        help='hold-phase PWM frequency [Hz] (driver peak_hold)')
    parser.add_argument('--gas', choices=GAS_KINDS, help='injected gas (flow model)')
    parser.add_argument('--pulses', type=int, default=1, metavar='N', help='pulses in the train')
    parser.add_argument('--period', type=float, metavar='S', help='pulse period [s] of a train')
    parser.add_argument('--sample-period', type=float, default=1e-5, metavar='S',
                        help='trace sample period [s] (default: 1e-5)')
    parser.add_argument('--json', action='store_true', help='print a JSON summary on stdout')
    parser.add_argument('--detect-opening', action='store_true',
                        help='add to each pulse the opening an ECU detects from the coil current '
                             '(200 kHz current sense; docs/identification.md)')
    parser.add_argument('--sense-noise', type=float, default=0.0, metavar='A',
                        help='rms noise of that current sense, with a 12-bit ADC [A] '
                             '(default: 0, clean)')
    parser.add_argument('--trace', metavar='FILE.csv', help='write the sampled trace as CSV')
    parser.add_argument('--plot', metavar='FILE.png', help='plot Fig. 5 and Fig. 6 panels')
    parser.add_argument('--bag', metavar='DIR',
                        help="write the node's topics as a rosbag2 bag (MCAP), simulated time")
    parser.add_argument('--bag-rate', type=float, default=SAMPLE_RATE_HZ, metavar='HZ',
                        help=f'sample rate of the --bag topics [Hz] (default: {SAMPLE_RATE_HZ:g}, '
                             "the node's publish_rate_hz)")
    parser.add_argument('--replay', metavar='BAG',
                        help="re-run a recorded run's inputs (commands, schedule, gate, supply "
                             'voltage) with --params and compare its pulse reports with the '
                             'recorded ones (docs/recording.md)')


def params_from_args(args: argparse.Namespace) -> InjectorParams:
    params = load_params_file(args.params or default_params_path())
    changes = {name: value for name, value in (
        ('supply_voltage_v', args.supply_voltage), ('inlet_pressure_pa', args.inlet_pressure),
        ('manifold_pressure_pa', args.manifold_pressure), ('driver', args.driver),
        ('pwm_hold_duty', getattr(args, 'pwm_duty', None)),
        ('pwm_frequency_hz', getattr(args, 'pwm_frequency', None)),
        ('gas', getattr(args, 'gas', None)))
        if value is not None}
    return params.replace(**changes) if changes else params


def run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    if args.replay:
        return replay(args.replay, params, as_json=args.json)
    pulses = pulse_train(args.pulse_width, args.pulses, args.period)
    if not args.sample_period > 0.0:
        raise InputError(f'--sample-period {args.sample_period!r}: expected > 0 s')
    # Each output samples at its own rate, and only when asked for: the JSON alone costs the
    # events only.
    sampled = None
    if args.trace or args.plot:
        sampled = simulate(params, pulses, sample_period_s=args.sample_period)
    if args.bag:
        from injector_sim.storage.bag import write_simulation_bag

        if not (math.isfinite(args.bag_rate) and args.bag_rate > 0.0):
            raise InputError(f'--bag-rate {args.bag_rate!r}: expected a finite rate > 0 Hz')
        at_bag_rate = simulate(params, pulses, sample_period_s=1.0 / args.bag_rate)
        counts = write_simulation_bag(at_bag_rate, args.bag, rate_hz=args.bag_rate)
        print(f'bag: {args.bag} ({sum(counts.values())} messages)', file=sys.stderr)
    result = sampled or (at_bag_rate if args.bag else
                         simulate(params, pulses, sample_period_s=None))
    summary = result.summary()
    if args.detect_opening:
        from injector_sim.analysis.detection import detect_train

        if not (math.isfinite(args.sense_noise) and args.sense_noise >= 0.0):
            raise InputError(f'--sense-noise {args.sense_noise!r}: expected a finite rms >= 0 A')
        detections = detect_train(params, pulses, noise_a=args.sense_noise)
        for pulse, found in zip(summary['pulses'], detections, strict=True):
            pulse['detected_full_open_s'] = found.full_open_s if found else None
            pulse['detected_motion_start_s'] = found.motion_start_s if found else None
    if args.trace:
        write_trace_csv(sampled, args.trace)
        print(f'trace: {args.trace}', file=sys.stderr)
    if args.plot:
        from injector_sim.analysis.plot import plot_traces

        title = (f'{len(pulses)} x {args.pulse_width * 1e3:g} ms at '
                 f'{params.supply_voltage_v:g} V, driver {params.driver}')
        plot_traces({'injector': sampled.trace}, args.plot, title=title)
        print(f'plot: {args.plot}', file=sys.stderr)
    if args.json:
        print(indented_json(summary))
    else:
        for k, pulse in enumerate(summary['pulses']):
            print(_describe(k, pulse))
    return 0


def _ms(value: float | None) -> str:
    return 'n/a' if value is None else f'{value * 1e3:.3f} ms'


def _describe(k: int, pulse: dict) -> str:
    text = (f'pulse {k}: opening delay {_ms(pulse["opening_delay_s"])}, opening '
            f'{_ms(pulse["opening_time_s"])}, full open {_ms(pulse["full_open_s"])}, full close '
            f'{_ms(pulse["full_close_s"])} after the pulse, max lift '
            f'{pulse["max_lift_m"] * 1e3:.3f} mm, peak current {pulse["peak_current_a"]:.3f} A, '
            f'injected {pulse["injected_mass_kg"] * 1e6:.3f} mg')
    if 'detected_full_open_s' in pulse:
        text += (f'; detected from the current: full open {_ms(pulse["detected_full_open_s"])}, '
                 f'motion start {_ms(pulse["detected_motion_start_s"])}')
    if pulse['warnings']:
        text += ' [' + '; '.join(pulse['warnings']) + ']'
    return text


def replay(bag: str, params: InjectorParams, *, as_json: bool = False) -> int:
    """``simulate --replay BAG``: the comparison per node, as text or JSON."""
    from injector_sim.analysis.replay import describe, replay_bag, summary_dict
    from injector_sim.storage.bag import BagError

    results = replay_bag(bag, params)
    if not results:
        raise BagError(f'{bag}: no injector inputs recorded (command, gate, schedule, '
                       'supply_voltage): nothing to replay')
    if as_json:
        print(json.dumps([summary_dict(r) for r in results], indent=2))
    else:
        print('\n'.join(describe(r) for r in results))
    return 0
