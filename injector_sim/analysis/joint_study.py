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
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from injector_sim.analysis.datasheet import Datasheet, PulseCache, parse_datasheet, predict
from injector_sim.analysis.examples import (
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
def flow_sheet(truth: InjectorParams, seed: int) -> Datasheet:
    """The flow sheet (:func:`~injector_sim.analysis.examples.flow_sheet_document`) of
    ``truth``, parsed."""
    return parse_datasheet(flow_sheet_document(truth, seed), base=truth)


def capture(truth: InjectorParams, path: Path, seed: int) -> Path:
    """The scope capture of :data:`MEASURED` (noise, 12-bit ADCs) written to ``path``."""
    columns = synthesize_trace(truth, [MEASURED], sample_rate_hz=200e3, seed=seed,
                               channels=('voltage_v', 'current_a', 'inlet_pressure_pa'),
                               t_end_s=14e-3)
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
    interval, flag."""
    cache = PulseCache()
    rows = []
    for p in predict_with_intervals(outcome, conditions):
        truth_value = true_value(truth, p, cache)
        row = {'quantity': p.quantity, 'conditions': p.conditions, 'predicted': p.value,
               'true': truth_value, 'flag': p.flag, 'error': None, 'inside': None,
               'half_width': None}
        if p.value is not None and truth_value:
            row['error'] = p.value / truth_value - 1.0
            row['inside'] = bool(p.ci95[0] <= truth_value <= p.ci95[1])
            row['half_width'] = (p.ci95[1] - p.value) / abs(p.value)
        rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--params', help='start parameters (default: the shipped ones)')
    parser.add_argument('--out', default='out/joint_study', help='folder for the captures')
    args = parser.parse_args(argv)
    base = load_params_file(args.params) if args.params else InjectorParams()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for seed, (name, changes) in enumerate(sorted(ROUND_TRIPS.items()), start=1):
        truth = base.replace(**changes)
        path = capture(truth, out / f'{name}.csv', seed)
        for label, sheet in (('trace + flow sheet', flow_sheet(truth, seed)),
                             ('trace alone', None)):
            started = time.perf_counter()
            outcome = identify_joint(base, traces=[path], datasheet=sheet)
            rows = judge(outcome, truth)
            seconds = time.perf_counter() - started
            judged = [r for r in rows if r['inside'] is not None]
            print(f'{name}, {label}: free {", ".join(f.name for f in outcome.fit.free)}; '
                  f'{sum(r["inside"] for r in judged)} of {len(judged)} intervals hold the '
                  f'truth; {seconds:.1f} s')
            print(f'  {"quantity":18s} {"U":>5s} {"p1":>5s} {"predicted":>11s} {"true":>11s} '
                  f'{"error":>7s} {"+-95%":>7s} inside flag')
            for r in rows:
                c = r['conditions']
                if r['error'] is None:
                    print(f'  {r["quantity"]:18s} {c["supply_voltage_v"]:5.3g} '
                          f'{c["inlet_pressure_pa"] / 1e5:5.3g}  {r["flag"] or "n/a"}')
                    continue
                print(f'  {r["quantity"]:18s} {c["supply_voltage_v"]:5.3g} '
                      f'{c["inlet_pressure_pa"] / 1e5:5.3g} {r["predicted"]:11.5g} '
                      f'{r["true"]:11.5g} {100 * r["error"]:+6.2f}% '
                      f'{100 * r["half_width"]:6.2f}% {"yes" if r["inside"] else "NO":>6s} '
                      f'{r["flag"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
