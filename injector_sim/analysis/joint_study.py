"""Round trips of the joint fit on injectors whose truth it never sees, judged where it did not
measure: ``python -m injector_sim.analysis.joint_study [--params FILE]``.

Each truth moves several parameters off the start (prior) values, some of them ones that are
rarely freed. The fit sees what a user would measure (:data:`MEASURED`: one scope capture at
12 V, 2 bar, with noise and 12-bit ADCs, and a flow sheet: static flow and the mass of a 4 ms and
a 6 ms pulse, 2 %), and its predictions are compared with the truth at :data:`UNSEEN` conditions
(other supply voltages and rail pressures).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.datasheet import Datasheet, PulseCache, parse_datasheet, predict
from injector_sim.analysis.examples import (
    FLOW_SHEET_MASS_WIDTHS_MS,
    FLOW_SHEET_NOISE_FRACTION,
    BenchPulse,
    flow_sheet_document,
    synthesize_trace,
    trace_csv_text,
)
from injector_sim.analysis.joint_fit import JointOutcome, identify_joint
from injector_sim.analysis.joint_predict import (
    Prediction,
    predict_with_intervals,
    report_target,
)
from injector_sim.model.params import InjectorParams, load_params_file

ROUND_TRIPS: dict[str, dict[str, float]] = {
    'coil_seat_spring_mass_moved': {
        'coil_resistance_ohm': 3.3, 'inductance_at_seat_h': 12.0e-3, 'seat_area_m2': 9.5e-6,
        'spring_stiffness_n_per_m': 760.0, 'plunger_mass_kg': 5.4e-3,
        'discharge_coefficient': 0.72, 'spring_preload_m': 0.78e-3},
    'rarely_freed_moved': {
        'inductance_gradient_h_per_m': 1.05, 'stroke_m': 0.42e-3, 'seat_area_m2': 10.0e-6,
        'discharge_coefficient': 0.75, 'nozzle_diameter_m': 2.4e-3},
}
"""name -> changes of the truth from the start values; the fit never sees them."""
MEASURED = BenchPulse(1.0137e-3, 8e-3, {'supply_voltage_v': 12.0, 'inlet_pressure_pa': 2e5})
"""The scope capture: one 8 ms pulse at 12 V, 2 bar rail, 1 bar manifold, 200 kHz."""
UNSEEN = ({'supply_voltage_v': 9.5, 'inlet_pressure_pa': 2e5},
          {'supply_voltage_v': 14.0, 'inlet_pressure_pa': 2e5},
          {'supply_voltage_v': 12.0, 'inlet_pressure_pa': 2.6e5},
          {'supply_voltage_v': 14.0, 'inlet_pressure_pa': 3e5})
"""Conditions the fit did not see."""
def flow_sheet(truth: InjectorParams, seed: int,
               mass_widths_ms: Sequence[float] = FLOW_SHEET_MASS_WIDTHS_MS,
               added: Sequence[str] = ()) -> Datasheet:
    """The flow sheet (:func:`~injector_sim.analysis.examples.flow_sheet_document`) of
    ``truth``, parsed: static flow and the mass of a pulse of each of ``mass_widths_ms`` (the
    shipped example's widths unless given), and the switch-off record's full close and the
    low-voltage flow point when ``added`` names them (noise of the sheet's fraction of their
    tolerance)."""
    document = flow_sheet_document(truth, seed, mass_widths_ms=mass_widths_ms)
    if 'switch-off' in added:
        close, _ = predict(truth, report_target('full_close_s', MEASURED.conditions),
                           PulseCache())
        noisy = close + FLOW_SHEET_NOISE_FRACTION * SWITCH_OFF_TOLERANCE_S * \
            np.random.default_rng([seed, 1]).normal()
        document['targets'].append({'quantity': 'full_close', 'value': f'{noisy * 1e3:.4g} ms',
                                    'tolerance': f'{SWITCH_OFF_TOLERANCE_S * 1e3:g} ms'})
    if 'low-voltage-flow' in added:
        mass, _ = predict(truth, report_target('injected_mass_kg', LOW_VOLTAGE_FLOW),
                          PulseCache())
        noisy = mass * (1.0 + FLOW_SHEET_NOISE_FRACTION * LOW_VOLTAGE_FLOW_TOLERANCE
                        * np.random.default_rng([seed, 2]).normal())
        document['targets'].append({
            'quantity': 'injected_mass', 'value': f'{noisy * 1e6:.4g} mg',
            'tolerance': f'{100 * LOW_VOLTAGE_FLOW_TOLERANCE:g} %',
            'at': {'supply_voltage': f'{LOW_VOLTAGE_FLOW["supply_voltage_v"]:g} V',
                   'pulse_width': '5 ms'}})
    return parse_datasheet(document, base=truth)


SECOND_PRESSURE = BenchPulse(16.0291e-3, 8e-3, {'supply_voltage_v': 12.0,
                                                'inlet_pressure_pa': 3e5})
"""A second pulse of the capture at another rail pressure (12 V, 3 bar), for ``--add``."""
SECOND_VOLTAGE = BenchPulse(31.0443e-3, 8e-3, {'supply_voltage_v': 9.5,
                                               'inlet_pressure_pa': 2e5})
"""A pulse of the capture at the lowest supply voltage predicted (9.5 V, 2 bar), for ``--add``:
8 ms, long enough to reach the stop there, so the 5 ms pulse predicted is not what it shows."""
SWITCH_OFF_TOLERANCE_S = 0.05e-3
"""A switch-off record's full close (lift sensor or the clamp phase's end), one sigma."""
LOW_VOLTAGE_FLOW = {'supply_voltage_v': 9.5, 'inlet_pressure_pa': 2e5}
"""Where the flow point of ``--add low-voltage-flow`` is taken (a 5 ms pulse): at 9.5 V the
pulse ends just before the plunger reaches the stop, so its mass and closing hang on how far it
got, which nothing measured at 12 V pins."""
LOW_VOLTAGE_FLOW_TOLERANCE = 0.02
"""That flow point's tolerance (relative, one sigma), the flow sheet's."""
ADDED = {
    'second-pressure': 'a second pulse of the capture at 12 V, 3 bar',
    'second-voltage': 'a pulse of the capture at 9.5 V, 2 bar (8 ms)',
    'switch-off': 'a switch-off record: the full close of a 5 ms pulse at 12 V, 2 bar, '
                  '+-0.05 ms',
    'low-voltage-flow': 'a flow point at 9.5 V: the mass of a 5 ms pulse at 9.5 V, 2 bar, 2 %',
}
"""Measurements the study can add to the trace and flow sheet (``--add``), to show which would
decide what the two leave open."""
ADDED_PULSES = {'second-pressure': SECOND_PRESSURE, 'second-voltage': SECOND_VOLTAGE}
"""The added measurements that are pulses of the capture."""


def capture(truth: InjectorParams, path: Path, seed: int, added: Sequence[str] = ()) -> Path:
    """The scope capture of :data:`MEASURED` (noise, 12-bit ADCs), with the pulses of
    :data:`ADDED_PULSES` that ``added`` names, written to ``path``."""
    pulses = [MEASURED, *(pulse for name, pulse in ADDED_PULSES.items() if name in added)]
    columns = synthesize_trace(truth, pulses, sample_rate_hz=200e3, seed=seed,
                               channels=('voltage_v', 'current_a', 'inlet_pressure_pa'),
                               t_end_s=pulses[-1].start_s + 13e-3)
    path.write_text(trace_csv_text(columns, ('manifold_pressure: 1 bar',)))
    return path


def true_value(truth: InjectorParams, prediction: Prediction, cache: PulseCache
               ) -> float | None:
    """The truth's value of what ``prediction`` predicts (None: the event does not happen)."""
    value, notes = predict(truth, report_target(prediction.quantity, prediction.conditions,
                                                prediction.pulse_width_s), cache)
    return None if notes else value


def judge(outcome: JointOutcome, truth: InjectorParams,
          conditions: Sequence[Mapping[str, float]] = UNSEEN) -> list[dict[str, Any]]:
    """Per prediction at ``conditions``: predicted, true, relative error, inside the 95 %
    interval, flag and, when flagged, the measurement that would narrow it most."""
    cache = PulseCache()
    rows = []
    for p in predict_with_intervals(outcome, conditions, measurements=True):
        truth_value = true_value(truth, p, cache)
        row = {'quantity': p.quantity, 'conditions': p.conditions, 'predicted': p.value,
               'true': truth_value, 'flag': p.flag, 'decided_by': p.decided_by, 'error': None,
               'inside': None, 'half_width': None}
        if p.value is not None and truth_value:
            row['error'] = p.value / truth_value - 1.0
            row['inside'] = bool(p.ci95[0] <= truth_value <= p.ci95[1])
            row['half_width'] = (p.ci95[1] - p.value) / abs(p.value)
        rows.append(row)
    return rows


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Of judged rows (:func:`judge`): how many intervals hold the truth, the worst |error| per
    quantity, and the worst |error| of the predictions not flagged as wider than the need."""
    judged = [r for r in rows if r['inside'] is not None]
    within = [r for r in judged if not r['flag']]
    worst = {}
    for r in judged:
        worst[r['quantity']] = max(worst.get(r['quantity'], 0.0), abs(r['error']))
    return {'judged': len(judged), 'inside': sum(bool(r['inside']) for r in judged),
            'worst_error': worst, 'within_need': len(within),
            'worst_within_need': max((abs(r['error']) for r in within), default=0.0)}


def round_trip(base: InjectorParams, name: str, out: Path, sheet: bool = True,
               mass_widths_ms: Sequence[float] = FLOW_SHEET_MASS_WIDTHS_MS,
               added: Sequence[str] = ()) -> tuple[InjectorParams, JointOutcome]:
    """The :data:`ROUND_TRIPS` truth ``name`` on ``base``: its capture (with ``added``) written
    under ``out`` and fitted, with its flow sheet when ``sheet``; (truth, outcome)."""
    seed = sorted(ROUND_TRIPS).index(name) + 1
    truth = base.replace(**ROUND_TRIPS[name])
    path = capture(truth, out / f'{name}.csv', seed, added)
    datasheet = flow_sheet(truth, seed, mass_widths_ms, added) if sheet else None
    return truth, identify_joint(base, traces=[path], datasheet=datasheet)


def run_study(base: InjectorParams, out: Path, label: str = '', print_rows: bool = True,
              mass_widths_ms: Sequence[float] = FLOW_SHEET_MASS_WIDTHS_MS,
              added: Sequence[str] = ()) -> dict[str, list[dict[str, Any]]]:
    """Every :data:`ROUND_TRIPS` truth on ``base``, fitted on the capture with and without the
    flow sheet (with ``added`` measurements, :data:`ADDED`: with the flow sheet only); judged
    rows per '<truth>, <data>' (printed as they come)."""
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in sorted(ROUND_TRIPS):
        cases = [('trace + flow sheet', True)] + ([] if added else [('trace alone', False)])
        for data, sheet in cases:
            print(f'{label}{name}, {data}: fitting and predicting ...', file=sys.stderr,
                  flush=True)
            started = time.perf_counter()
            truth, outcome = round_trip(base, name, out, sheet, mass_widths_ms, added)
            rows = judge(outcome, truth)
            seconds = time.perf_counter() - started
            summary = summarise(rows)
            results[f'{name}, {data}'] = rows
            print(f'{label}{name}, {data}: free {", ".join(f.name for f in outcome.fit.free)};'
                  f' {summary["inside"]} of {summary["judged"]} intervals hold the truth; '
                  f'{seconds:.1f} s', flush=True)
            if print_rows:
                _print_rows(rows)
    return results


def _print_rows(rows: Sequence[Mapping[str, Any]]) -> None:
    print(f'  {"quantity":18s} {"U":>5s} {"p1":>5s} {"predicted":>11s} {"true":>11s} '
          f'{"error":>7s} {"+-95%":>7s} inside flag')
    for r in rows:
        c = r['conditions']
        where = f'{c["supply_voltage_v"]:5.3g} {c["inlet_pressure_pa"] / 1e5:5.3g}'
        if r['error'] is None:
            print(f'  {r["quantity"]:18s} {where}  {r["flag"] or "n/a"}')
            continue
        print(f'  {r["quantity"]:18s} {where} {r["predicted"]:11.5g} {r["true"]:11.5g} '
              f'{100 * r["error"]:+6.2f}% {100 * r["half_width"]:6.2f}% '
              f'{"yes" if r["inside"] else "NO":>6s} {r["flag"]}'
              + (f'; {r["decided_by"]}' if r['decided_by'] else ''))


def format_summary(results: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]) -> str:
    """One row per preset and data: intervals holding the truth, worst |error| per quantity,
    and how many predictions were within the need, with their worst |error|."""
    lines = [f'{"preset":10s} {"data":19s} {"inside":>9s} {"delay":>6s} {"open":>6s} '
             f'{"close":>6s} {"mass":>6s} {"not flagged":>12s} {"worst":>6s}']
    for preset, per_case in results.items():
        for data in ('trace + flow sheet', 'trace alone'):
            rows = [r for case, case_rows in per_case.items() if case.endswith(data)
                    for r in case_rows]
            if not rows:
                continue
            s = summarise(rows)
            worst = [100 * s['worst_error'].get(q, 0.0) for q in QUANTITIES]
            lines.append(f'{preset:10s} {data:19s} {s["inside"]:>4d} / {s["judged"]:<3d} '
                         + ' '.join(f'{w:5.2f}%' for w in worst)
                         + f' {s["within_need"]:>12d} {100 * s["worst_within_need"]:5.2f}%')
    lines.append('(worst |error| per quantity over every unseen condition and truth; "not '
                 'flagged": predictions whose 95 % half-width is within the 3 % need)')
    return '\n'.join(lines)


QUANTITIES = ('opening_delay_s', 'full_open_s', 'full_close_s', 'injected_mass_kg')


def format_per_condition(results: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]
                         ) -> str:
    """Per preset, data and unseen condition: the error (and 95 % half-width) of the worst of
    the truths per quantity, '*' where flagged (wider than the need or not determined), and
    how many of that condition's intervals hold the truth."""
    lines = [f'{"preset":10s} {"data":19s} {"U [V]":>5s} {"p1 [bar]":>8s} '
             + ' '.join(f'{q.rsplit("_", 1)[0]:>17s}' for q in QUANTITIES) + '  inside']
    for preset, per_case in results.items():
        for data in ('trace + flow sheet', 'trace alone'):
            rows = [r for case, case_rows in per_case.items() if case.endswith(data)
                    for r in case_rows]
            for c in UNSEEN:
                here = [r for r in rows if r['conditions'] == c and r['inside'] is not None]
                if not here:
                    continue
                cells = []
                for q in QUANTITIES:
                    of_q = [r for r in here if r['quantity'] == q]
                    if not of_q:
                        cells.append(f'{"n/a":>17s}')
                        continue
                    w = max(of_q, key=lambda r: abs(r['error']))
                    cells.append(f'{100 * w["error"]:+6.2f}% (+-{100 * w["half_width"]:5.1f})'
                                 + ('*' if w['flag'] else ' '))
                lines.append(f'{preset:10s} {data:19s} {c["supply_voltage_v"]:5.3g} '
                             f'{c["inlet_pressure_pa"] / 1e5:8.3g} ' + ' '.join(cells)
                             + f'  {sum(bool(r["inside"]) for r in here)} / {len(here)}')
    lines.append('(error of the worst truth per quantity, its 95 % half-width in %; *: flagged '
                 'wider than the need or not determined)')
    return '\n'.join(lines)


PRESETS = {'paper': None, 'extended': 'valtek_type30_extended.yaml'}
"""The presets of the study: the shipped parameters, and the extended example."""


def main(argv: Sequence[str] | None = None) -> int:
    from injector_sim.resources import example_path

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='start parameters (repeatable; default: the paper preset and the '
                             'extended example, config/examples/valtek_type30_extended.yaml)')
    parser.add_argument('--out', default='out/joint_study', help='folder for the captures')
    parser.add_argument('--summary-only', action='store_true',
                        help='no per-prediction rows, the summary table only')
    parser.add_argument('--mass-widths', default=','.join(
        f'{w:g}' for w in FLOW_SHEET_MASS_WIDTHS_MS), metavar='MS,MS,...',
        help="pulse widths [ms] of the flow sheet's masses (default: %(default)s)")
    parser.add_argument('--add', default='', metavar='NAME,...',
                        help='measurements added to the trace and flow sheet: '
                             + '; '.join(f'{k}: {v}' for k, v in ADDED.items()))
    args = parser.parse_args(argv)
    added = [a.strip() for a in args.add.split(',') if a.strip()]
    unknown = [a for a in added if a not in ADDED]
    if unknown:
        parser.error(f'--add: unknown {", ".join(unknown)} (known: {", ".join(ADDED)})')
    widths = [float(w) for w in args.mass_widths.split(',') if w.strip()]
    if args.params:
        bases = {Path(p).stem: load_params_file(p) for p in args.params}
    else:
        bases = {name: load_params_file(example_path(file)) if file else InjectorParams()
                 for name, file in PRESETS.items()}
    started = time.perf_counter()
    results = {name: run_study(base, Path(args.out) / name, f'{name}: ',
                               not args.summary_only, widths, added)
               for name, base in bases.items()}
    print()
    print(format_per_condition(results))
    print()
    print(format_summary(results))
    print(f'{time.perf_counter() - started:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
