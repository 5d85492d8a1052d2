"""Identification runs end to end: problem -> free set -> fit -> analysis -> report and files.

:func:`identify_datasheet` and :func:`identify_traces` are what ``python -m injector_sim
identify`` runs; :func:`report_dict` is its JSON, :func:`format_report` its printed table and
:func:`output_files` the files it writes (an identified ROS params file, the JSON, a plot).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.datasheet import (
    DEFAULT_FREE as DATASHEET_FREE,
)
from injector_sim.analysis.datasheet import (
    Datasheet,
    DatasheetProblem,
    load_datasheet,
    plot_datasheet_fit,
)
from injector_sim.analysis.identify import (
    Analysis,
    FitResult,
    IdentificationError,
    analyse,
    fit_problem,
    free_parameters,
    independent_parameters,
    numeric_fields,
    resolve_field,
)
from injector_sim.analysis.magnetic_fit import free_for_magnetics, seated_inductance_field
from injector_sim.analysis.trace_csv import Trace, read_trace_csv
from injector_sim.analysis.trace_fit import (
    DEFAULT_FREE as TRACE_FREE,
)
from injector_sim.analysis.trace_fit import (
    TraceProblem,
    plot_trace_fit,
)
from injector_sim.analysis.units import UNITS, format_si
from injector_sim.model.params import InjectorParams, render_params_file

STRONG_CORRELATION = 0.9


@dataclass
class Outcome:
    kind: str
    inputs: list[str]
    problem: Any
    fit: FitResult
    analysis: Analysis
    dropped: list[str] = field(default_factory=list)
    """Default free parameters left out because no datum depends on them."""
    notes: list[str] = field(default_factory=list)


def choose_free(problem, base: InjectorParams, names: Sequence[str] | None,
                defaults: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None,
                what: str, seed: int = 0) -> tuple[list, list[str]]:
    """Free parameters: ``names`` if given (then each must influence the data), else
    ``defaults`` less those no datum depends on."""
    explicit = names is not None
    chosen = list(names) if explicit else [seated_inductance_field(base) if name ==
                                           'inductance_at_seat_h' else name
                                           for name in defaults]
    free = free_parameters(base, chosen, bounds if explicit else {
        k: v for k, v in (bounds or {}).items() if k in chosen})
    independent = independent_parameters(problem, base, free, seed=seed)
    if independent and (explicit or len(independent) == len(free)):
        if len(independent) == len(free):
            raise IdentificationError(
                f'the {what} cannot determine anything: no datum depends on '
                f'{", ".join(independent)} (at the start values and at a second point). '
                'Add data that do (e.g. opening delays at several voltages and pressures), or '
                'free other parameters')
        raise IdentificationError(
            f'the {what} cannot determine {", ".join(independent)}: no datum depends on '
            f'{"it" if len(independent) == 1 else "them"}. Drop '
            f'{"it" if len(independent) == 1 else "them"} from --free, or add data that '
            'depend on it')
    dropped = [f.name for f in free if f.name in independent]
    return [f for f in free if f.name not in independent], dropped


def identify_datasheet(datasheet: Datasheet | str | Path, base: InjectorParams, *,
                       free: Sequence[str] | None = None,
                       bounds: Mapping[str, tuple[float, float]] | None = None,
                       starts: int = 4, seed: int = 0, max_nfev: int = 40,
                       progress: Callable[[int, int, float], None] | None = None) -> Outcome:
    if not isinstance(datasheet, Datasheet):
        datasheet = load_datasheet(datasheet, base=base)
    problem = DatasheetProblem(datasheet)
    names, swaps = free_for_magnetics(base, free if free is not None else datasheet.free)
    # The datasheet's bounds hold for those of its parameters that are free; --bounds must
    # name free parameters.
    fields = numeric_fields(base)
    chosen_names = {resolve_field(n, fields, '--free') for n in (names or DATASHEET_FREE)}
    merged_bounds = {**{k: v for k, v in (datasheet.bounds or {}).items()
                        if k in chosen_names}, **(bounds or {})}
    chosen, dropped = choose_free(problem, base, names, DATASHEET_FREE, merged_bounds,
                                  'datasheet', seed)
    result = fit_problem(problem, base, chosen, starts=starts, seed=seed, max_nfev=max_nfev,
                         progress=progress)
    analysis = analyse(result, problem.scale_mode)
    inputs = [str(datasheet.path) if datasheet.path else datasheet.name]
    notes = swaps + [f'{name}: left out of the default free set, no target depends on it'
                     for name in dropped]
    return Outcome('datasheet', inputs, problem, result, analysis, dropped, notes)


def identify_traces(traces: Sequence[Trace | str | Path], base: InjectorParams, *,
                    free: Sequence[str] | None = None,
                    bounds: Mapping[str, tuple[float, float]] | None = None,
                    overrides: Mapping[str, Any] | None = None, starts: int = 4,
                    seed: int = 0, max_nfev: int = 40,
                    progress: Callable[[int, int, float], None] | None = None) -> Outcome:
    loaded = [t if isinstance(t, Trace) else read_trace_csv(t, base=base) for t in traces]
    if not loaded:
        raise IdentificationError('no trace given')
    problem = TraceProblem(loaded, base, overrides)
    free, swaps = free_for_magnetics(base, free)
    chosen, dropped = choose_free(problem, base, free, TRACE_FREE, bounds, 'trace', seed)
    result = fit_problem(problem, base, chosen, starts=starts, seed=seed, max_nfev=max_nfev,
                         progress=progress)
    # The drive edges are known to a sample interval: their uncertainty widens the intervals.
    analysis = analyse(result, problem.scale_mode, nuisance=problem.nuisance(result.params))
    notes = swaps + [f'{t.name}: {n}' for t in loaded for n in t.notes]
    notes += [f'{name}: left out of the default free set, no sample depends on it'
              for name in dropped]
    return Outcome('trace', [str(t.path) if t.path else t.name for t in loaded], problem,
                   result, analysis, dropped, notes)


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def report_dict(outcome: Outcome, files: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Everything the run found, JSON-ready (SI units; infinities as null)."""
    fit, analysis = outcome.fit, outcome.analysis
    names = [f.name for f in fit.free]
    correlation = [[_finite(float(v)) if np.isfinite(v) else None for v in row]
                   for row in analysis.correlation]
    strong = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            r = analysis.correlation[i, j]
            if np.isfinite(r) and abs(r) >= STRONG_CORRELATION:
                strong.append({'a': names[i], 'b': names[j], 'r': float(r)})
    return {
        'kind': outcome.kind,
        'inputs': outcome.inputs,
        'free': names,
        'starts': [{'start': s.start, 'estimate': s.estimate, 'chi2': s.cost,
                    'evaluations': s.evaluations, 'message': s.message} for s in fit.starts],
        'seconds': fit.seconds,
        'evaluations': fit.evaluations,
        'chi2': fit.cost,
        'residuals': int(fit.residuals.size),
        'dof': analysis.dof,
        'covariance_scale': analysis.residual_scale ** 2,
        'targets': outcome.problem.rows(fit.params),
        'parameters': [{
            'name': e.name, 'unit': e.unit, 'start': e.start, 'estimate': e.value,
            'sigma_rel': _finite(e.sigma_rel), 'ci95': [e.ci95[0], e.ci95[1]],
            'at_bound': e.at_bound, 'verdict': e.verdict} for e in analysis.estimates],
        'correlation': {'names': names, 'matrix': correlation},
        'strong_correlations': strong,
        'singular_values': [float(s) for s in analysis.singular_values],
        'flat_directions': [{'sigma_rel': _finite(float(d.sigma_rel)),
                             'components': d.components} for d in analysis.flat_directions],
        'not_determined': [e.name for e in analysis.estimates if e.verdict != 'determined'],
        'dropped_from_default_free': outcome.dropped,
        'notes': outcome.notes,
        'files': dict(files or {}),
    }


def _in_unit(value: float | None, si_unit: str, unit: str, digits: int = 5) -> str:
    if value is None:
        return 'n/a'
    factor = UNITS.get(si_unit, {}).get(unit)
    if factor is None:
        return format_si(value, si_unit, digits)
    return f'{value / factor:.{digits}g} {unit}'


def format_report(report: Mapping[str, Any]) -> str:
    """The printed table of a run."""
    lines = []
    n_targets = len(report['targets'])
    lines.append(
        f'identify: {report["kind"]} {", ".join(report["inputs"])}: '
        f'{report["residuals"]} residuals'
        + (f' ({n_targets} targets)' if report['kind'] == 'datasheet' else
           f' ({n_targets} pulses)')
        + f', {len(report["free"])} free parameters, {len(report["starts"])} starts, '
        f'{report["seconds"]:.1f} s ({report["evaluations"]} evaluations)')
    best = min(s['chi2'] for s in report['starts'])
    reached = sum(s['chi2'] <= best * 1.01 + 1e-9 for s in report['starts'])
    others = sorted(s['chi2'] for s in report['starts'] if s['chi2'] > best * 1.01 + 1e-9)
    lines.append(f'chi^2 = {report["chi2"]:.4g}, dof {report["dof"]}, covariance scaled by '
                 f'{report["covariance_scale"]:.3g}; {reached} of {len(report["starts"])} '
                 'starts reached it' + (f' (the others ended at chi^2 '
                                        f'{", ".join(f"{c:.4g}" for c in others)})'
                                        if others else ''))
    lines.append('')
    if report['kind'] == 'datasheet':
        lines.append(f'{"target":58s} {"datasheet":>13s} {"tolerance":>11s} {"model":>13s} '
                     f'{"(m-d)/tol":>9s}')
        for row in report['targets']:
            unit = row['display_unit']
            label = f'{row["quantity"]} ({row["at"]})' if row['at'] else row['quantity']
            lines.append(
                f'{label[:58]:58s} {_in_unit(row["measured"], row["unit"], unit, 4):>13s} '
                f'{_in_unit(row["tolerance"], row["unit"], unit, 3):>11s} '
                f'{_in_unit(row["fitted"], row["unit"], unit, 5):>13s} '
                f'{row["normalized"]:+9.2f}' + ('  ' + '; '.join(row['notes'])
                                               if row['notes'] else ''))
    else:
        lines.append(f'{"pulse":46s} {"bins":>5s} {"noise":>8s} {"rms res":>8s} '
                     f'{"max res":>8s}   full open: {"detected":>9s} {"model":>9s}')
        for row in report['targets']:
            lines.append(
                f'{row["segment"][:46]:46s} {row["bins"]:5d} '
                f'{row["current_noise_a"] * 1e3:6.2f}mA {row["current_rms_residual_a"] * 1e3:6.2f}'
                f'mA {row["current_max_residual_a"] * 1e3:6.2f}mA   '
                f'{" " * 11}{_in_unit(row["detected_full_open_s"], "s", "ms", 4):>9s} '
                f'{_in_unit(row["model_full_open_s"], "s", "ms", 4):>9s}'
                + (f'  lift rms {row["lift_rms_residual_m"] * 1e6:.2f} um'
                   if 'lift_rms_residual_m' in row else ''))
    lines.append('')
    lines.append(f'{"parameter":34s} {"start":>11s} {"estimate":>12s} '
                 f'{"95 % interval":>27s} {"+-%":>7s}  verdict')
    for p in report['parameters']:
        sigma = p['sigma_rel']
        half = '   inf' if sigma is None else f'{100 * 1.96 * sigma:7.2f}'
        ci = f'[{p["ci95"][0]:.5g}, {p["ci95"][1]:.5g}]'
        lines.append(f'{p["name"]:34s} {p["start"]:11.5g} {p["estimate"]:12.6g} {ci:>27s} '
                     f'{half:>7s}  {p["verdict"]}' + (f' [{p["unit"]}]' if p['unit'] else ''))
    if report['strong_correlations']:
        lines.append('')
        lines.append(f'correlations |r| >= {STRONG_CORRELATION}: ' + ', '.join(
            f'{c["a"]} ~ {c["b"]} {c["r"]:+.3f}' for c in report['strong_correlations']))
    if report['flat_directions']:
        lines.append('')
        lines.append('flat directions (combinations the data let move by more than 5 %, one '
                     'sigma, relative):')
        for d in report['flat_directions']:
            sigma = 'unbounded' if d['sigma_rel'] is None else f'{100 * d["sigma_rel"]:.3g} %'
            lines.append(f'  {sigma:>10s}: ' + ' '.join(
                f'{w:+.2f} {n}' for n, w in sorted(d['components'].items(),
                                                  key=lambda kv: -abs(kv[1]))))
    else:
        lines.append('')
        lines.append('no flat directions: every free parameter combination is determined to '
                     'better than 5 % (one sigma)')
    for note in report['notes']:
        lines.append(f'note: {note}')
    if report['files']:
        lines.append('')
        lines.append('wrote: ' + ', '.join(report['files'].values()))
    return '\n'.join(lines)


def params_file_text(outcome: Outcome, command: str = '') -> str:
    """render_params_file of the identified parameters, under a header saying how."""
    head = ['# Identified by injector_sim identify'
            + (f' (`{command}`)' if command else '') + ' from ' + ', '.join(outcome.inputs)
            + '.', '# Free parameters, estimate and 95 % interval:']
    for e in outcome.analysis.estimates:
        head.append(f'#   {e.name} = {e.value:.6g} [{e.ci95[0]:.5g}, {e.ci95[1]:.5g}] '
                    f'{e.unit} ({e.verdict})')
    head.append('# All other values are the start parameters. The rest of this file is '
                'render_params_file() of the result.')
    return '\n'.join(head) + '\n' + render_params_file(outcome.fit.params)


def output_files(outcome: Outcome, out_dir: Path, *, plot: bool = True, command: str = ''
                 ) -> tuple[dict[str, str], dict[str, Callable[[Path], object]], dict]:
    """(texts, figures, report) to write into ``out_dir``: params.yaml, identify.json and
    fit.png."""
    files = {'params': str(out_dir / 'params.yaml'), 'report': str(out_dir / 'identify.json')}
    if plot:
        files['plot'] = str(out_dir / 'fit.png')
    report = report_dict(outcome, files)
    texts = {'params.yaml': params_file_text(outcome, command),
             'identify.json': json.dumps(report, indent=2, default=_json_default) + '\n'}
    figures = {}
    if plot:
        title = f'identify: {", ".join(Path(i).name for i in outcome.inputs)}'
        if outcome.kind == 'datasheet':
            figures['fit.png'] = lambda path: plot_datasheet_fit(
                outcome.problem, outcome.fit.params, path, title)
        else:
            figures['fit.png'] = lambda path: plot_trace_fit(
                outcome.problem, outcome.fit.params, path, title)
    return texts, figures, report


def _json_default(value):
    if isinstance(value, np.floating | np.integer):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')
