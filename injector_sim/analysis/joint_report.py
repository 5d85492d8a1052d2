"""The report of a joint fit (:mod:`injector_sim.analysis.joint_fit`): JSON, printed tables, the
identified params file with its header, and the files ``identify`` writes."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from injector_sim.analysis.joint_fit import JointOutcome
from injector_sim.analysis.joint_predict import (
    NEED_REL,
    Prediction,
    default_conditions,
    predict_with_intervals,
    prediction_rows,
    suggest_measurements,
)
from injector_sim.analysis.posterior import (
    POSTERIOR_FILE,
    header_line,
    posterior_of,
    posterior_text,
)
from injector_sim.analysis.prediction_plot import plot_predictions, voltage_sweep
from injector_sim.analysis.units import format_si
from injector_sim.model.params import render_params_file


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


def joint_report(outcome: JointOutcome, predictions: Sequence[Prediction] | None = None,
                 files: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Everything the joint run found, JSON-ready (SI units; infinities as null)."""
    fit, analysis = outcome.fit, outcome.analysis
    determined = outcome.determined_by()
    parameters = []
    for f, e in zip(fit.free, analysis.estimates, strict=True):
        prior = outcome.priors[f.name]
        ratio, label = determined[f.name]
        parameters.append({
            'name': f.name, 'unit': f.unit, 'prior': prior.value, 'prior_kind': prior.kind,
            'prior_ci95': list(prior.ci95()), 'estimate': e.value, 'sigma_rel': e.sigma_rel,
            'ci95': [float(e.ci95[0]), float(e.ci95[1])], 'at_bound': e.at_bound,
            'posterior_over_prior_sigma': ratio, 'determined_by': label,
            'information': outcome.information.get(f.name)})
    suggestions = suggest_measurements(outcome, outcome.held)
    held = [{'name': n, 'prior': outcome.priors[n].value, 'prior_kind': outcome.priors[n].kind,
             'estimate': float(getattr(fit.params, n)),
             'prior_ci95': list(outcome.priors[n].ci95()),
             'information': outcome.information.get(n, 0.0),
             'propagated': n in outcome.coupled, 'would_determine_it': suggestions.get(n, '')}
            for n in outcome.held]
    rows = []
    for part, weight in zip(outcome.problem.parts, outcome.problem.weights, strict=True):
        rows.append({'kind': part.kind, 'weight': weight, 'rows': part.rows(fit.params)})
    return _finite({
        'kind': 'joint', 'inputs': outcome.inputs, 'free': [f.name for f in fit.free],
        'free_chosen_by': outcome.chosen_by, 'seconds': fit.seconds,
        'evaluations': fit.evaluations, 'chi2': fit.cost, 'residuals': int(fit.residuals.size),
        'sources': rows, 'parameters': parameters, 'held_at_prior': held,
        'flat_directions': [{'sigma_rel': d.sigma_rel, 'components': d.components}
                            for d in analysis.flat_directions],
        'predictions': prediction_rows(predictions or []), 'notes': outcome.notes,
        'files': dict(files or {})})


def _json_default(value: Any) -> Any:
    if hasattr(value, 'tolist'):
        return value.tolist()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')


def _conditions_text(conditions: Mapping[str, float]) -> str:
    parts = []
    if 'supply_voltage_v' in conditions:
        parts.append(f'{conditions["supply_voltage_v"]:.3g} V')
    if 'inlet_pressure_pa' in conditions:
        parts.append(f'{conditions["inlet_pressure_pa"] / 1e5:.3g} bar')
    return ', '.join(parts)


def format_joint_report(report: Mapping[str, Any]) -> str:
    """The printed tables of a joint run."""
    lines = [f'identify (joint, priors): {", ".join(report["inputs"])}: {report["residuals"]} '
             f'residuals, {len(report["free"])} free parameters (chosen by the '
             f'{report["free_chosen_by"]}), chi^2 = {report["chi2"]:.4g}, '
             f'{report["seconds"]:.1f} s ({report["evaluations"]} evaluations)']
    for source in report['sources']:
        lines.append(f'  {source["kind"]}: {len(source["rows"])} '
                     f'{"targets" if source["kind"] == "datasheet" else "pulses"}, weight '
                     f'{source["weight"]:.3g} (1 / its residual scale)')
    lines += ['', f'{"parameter":38s} {"prior":>11s} {"estimate":>12s} {"95 % interval":>25s} '
              f'{"post/prior":>10s}  determined by']
    for p in report['parameters']:
        ci = f'[{p["ci95"][0]:.5g}, {p["ci95"][1]:.5g}]'
        ratio = p['posterior_over_prior_sigma']
        lines.append(f'{p["name"]:38s} {p["prior"]:11.5g} {p["estimate"]:12.6g} {ci:>25s} '
                     f'{ratio:10.3f}  {p["determined_by"]}'
                     + (f', at {p["at_bound"]} bound' if p['at_bound'] else ''))
    seen = [h for h in report['held_at_prior'] if h['information'] or h['would_determine_it']]
    unseen = [h['name'] for h in report['held_at_prior'] if h not in seen]
    if seen:
        lines += ['', 'held, not freed (prior, its 95 % interval, the estimate: at the prior, '
                  'or moved to the joint MAP where the data see it), and what would determine '
                  'them:']
        for h in seen:
            ci = f'[{h["prior_ci95"][0]:.4g}, {h["prior_ci95"][1]:.4g}]'
            lines.append(f'  {h["name"]:38s} {h["prior"]:11.5g} {ci:>23s} {h["estimate"]:11.5g}'
                         f' {h["prior_kind"]:10s}'
                         f' {h["would_determine_it"] or "none of the menu sees it"}')
    if unseen:
        lines.append(f'not seen by the data nor by any measurement of the menu (unused by this '
                     f'preset or too small to matter), at their priors: {", ".join(unseen)}')
    if report['predictions']:
        lines += ['', f'{"prediction":18s} {"at":>15s} {"pulse":>7s} {"value":>11s} '
                  f'{"95 % interval":>25s} {"+-%":>6s}  flag']
        for p in report['predictions']:
            value = p['value']
            where = _conditions_text(p['conditions'])
            width = format_si(p['pulse_width_s'], 's', 3)
            if value is None or p['ci95'] is None:
                lines.append(f'{p["quantity"]:18s} {where:>15s} {width:>7s} {"":>11s} '
                             f'{"":>25s} {"":>6s}  {p["flag"]}')
                continue
            unit = p['unit']
            ci = (f'[{format_si(p["ci95"][0], unit, 4)}, {format_si(p["ci95"][1], unit, 4)}]'
                  if p['ci95'][0] is not None else 'unbounded')
            half = (100 * 1.96 * p['sigma'] / abs(value)) if p['sigma'] is not None and value \
                else math.inf
            lines.append(f'{p["quantity"]:18s} {where:>15s} {width:>7s} '
                         f'{format_si(value, unit, 4):>11s} {ci:>25s} {half:6.2f}  {p["flag"]}'
                         + (f'; would narrow it most: {p["decided_by"]}'
                            if p.get('decided_by') else ''))
    for note in report['notes']:
        lines.append(f'note: {note}')
    if report['files']:
        lines += ['', 'wrote: ' + ', '.join(report['files'].values())]
    return '\n'.join(lines)


def joint_params_text(outcome: JointOutcome, report: Mapping[str, Any], command: str = ''
                      ) -> str:
    """render_params_file of the estimate under a header: free parameters with intervals and
    what determined them, and the predictions with their intervals."""
    head = ['# Identified by injector_sim identify (joint fit with priors)'
            + (f' (`{command}`)' if command else '') + ' from ' + ', '.join(outcome.inputs)
            + '.', '# Free parameters: estimate [95 % interval], determined by:']
    for p in report['parameters']:
        head.append(f'#   {p["name"]} = {p["estimate"]:.6g} [{p["ci95"][0]:.5g}, '
                    f'{p["ci95"][1]:.5g}] {p["unit"]} ({p["determined_by"]})')
    if report['predictions']:
        head.append('# Predictions (one pulse from rest), 95 % interval:')
        for p in report['predictions']:
            if p['value'] is None or p['ci95'] is None or p['ci95'][0] is None:
                continue
            head.append(f'#   {p["quantity"]} at {_conditions_text(p["conditions"])}, '
                        f'{p["pulse_width_s"] * 1e3:.3g} ms: {p["value"]:.5g} '
                        f'[{p["ci95"][0]:.5g}, {p["ci95"][1]:.5g}] {p["unit"]}'
                        + (f' ({p["flag"]})' if p['flag'] else '')
                        + (f'; would narrow it most: {p["decided_by"]}'
                           if p.get('decided_by') else ''))
    for label, text in (('data', 'Determined by the data'),
                        ('data and prior', 'By the data and the prior together'),
                        ('prior', 'Only by the prior (free, but the data did not shrink it)')):
        names = [p['name'] for p in report['parameters']
                 if p['determined_by'].split(',')[0] == label]
        head.append(f'# {text}: ' + (', '.join(names) or 'none'))
    moved = [h['name'] for h in report['held_at_prior'] if h['propagated']]
    held = [h['name'] for h in report['held_at_prior'] if not h['propagated']]
    head.append(f'# Held, but seen by the data: moved with the free ones to the joint MAP, '
                f'{len(moved)}: ' + (', '.join(moved) or 'none'))
    head.append(f'# Held at their priors (the start parameters), {len(held)}: '
                + ', '.join(held))
    head.append(header_line(POSTERIOR_FILE))
    head.append('# The rest of this file is render_params_file() of the result.')
    return '\n'.join(head) + '\n' + render_params_file(outcome.fit.params)


def joint_output_files(outcome: JointOutcome, out_dir: Path, *, plot: bool = True,
                       command: str = '', conditions: Sequence[Mapping[str, float]] | None = None,
                       need_rel: float = NEED_REL
                       ) -> tuple[dict[str, str], dict[str, Callable[[Path], object]], dict]:
    """(texts, figures, report) to write into ``out_dir``: params.yaml, identify.json and
    fit.png (the trace fit when there are traces, else the datasheet's)."""
    from injector_sim.analysis.datasheet import plot_datasheet_fit
    from injector_sim.analysis.trace_fit import plot_trace_fit

    files = {'params': str(out_dir / 'params.yaml'), 'posterior': str(out_dir / POSTERIOR_FILE),
             'report': str(out_dir / 'identify.json')}
    if plot:
        files['plot'] = str(out_dir / 'fit.png')
        files['predictions_plot'] = str(out_dir / 'predictions.png')
    posterior = posterior_of(outcome)
    conditions = conditions if conditions is not None else default_conditions(outcome.fit.base)
    predictions = predict_with_intervals(posterior, conditions, need_rel=need_rel,
                                         measurements=True)
    report = joint_report(outcome, predictions, files)
    texts = {'params.yaml': joint_params_text(outcome, report, command),
             POSTERIOR_FILE: posterior_text(posterior),
             'identify.json': json.dumps(report, indent=2, default=_json_default) + '\n'}
    figures = {}
    if plot:
        part = outcome.problem.parts[0]
        title = f'identify: {", ".join(Path(i).name for i in outcome.inputs)}'
        draw = plot_trace_fit if part.kind == 'trace' else plot_datasheet_fit
        figures['fit.png'] = lambda path: draw(part, outcome.fit.params, path, title)
        curves = predict_with_intervals(posterior, voltage_sweep(conditions), need_rel=need_rel)
        figures['predictions.png'] = lambda path: plot_predictions(
            curves, path, f'predictions with 95 % intervals, {title}', predictions, need_rel)
    return texts, figures, report
