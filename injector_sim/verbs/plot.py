"""``plot BAG``: voltage, current, lift and forces of every injector in a bag (Fig. 5/6)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from injector_sim.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', metavar='BAG', help='rosbag2 bag directory (or its .mcap file)')
    parser.add_argument('--out', metavar='FILE.png',
                        help='image to write (default: BAG.png next to the bag)')
    parser.add_argument('--start', type=float, default=0.0, metavar='S',
                        help='plot from S seconds after the first sample (default: 0)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='plot S seconds (default: to the end)')


def window(trace: dict[str, np.ndarray], start_s: float, duration_s: float | None) -> dict:
    t = trace['t_s']
    keep = t >= start_s
    if duration_s is not None:
        keep &= t <= start_s + duration_s
    return {key: np.asarray(values)[keep] for key, values in trace.items()}


def run(args: argparse.Namespace) -> int:
    from injector_sim.analysis.plot import BAG_FORCE_CURVES, plot_traces
    from injector_sim.storage.bag import BagError, read_traces

    if not (math.isfinite(args.start) and args.start >= 0.0):
        raise InputError(f'--start {args.start!r}: expected a finite time >= 0 s')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f'--duration {args.duration!r}: expected a finite time > 0 s')
    bag = Path(args.bag)
    traces = read_traces(bag)
    if not traces:
        raise BagError(f'{bag}: no injector topics (<ns>/voltage, current, lift, force, '
                       'joint_states) in the bag')
    traces = {name: window(trace, args.start, args.duration) for name, trace in traces.items()}
    if not any(len(trace['t_s']) for trace in traces.values()):
        raise InputError(f'--start {args.start:g} s: no samples in that window')
    out = Path(args.out) if args.out else bag.with_name(bag.name + '.png')
    counts = ', '.join(f'{name}: {len(trace["t_s"])} samples' for name, trace in traces.items())
    plot_traces(traces, out, title=f'{bag.name} ({counts})', force_curves=BAG_FORCE_CURVES)
    print(f'plot: {out}', file=sys.stderr)
    return 0
