"""Identification from a datasheet: targets with units and tolerances, predicted by the model.

A datasheet (YAML, format in docs/identification.md) lists *targets*, each a quantity with a
value, a tolerance and the conditions it holds at (supply voltage, rail and manifold pressure,
pulse width, any other ``InjectorParams`` field). The quantities are

* a pulse report field of one pulse from rest (``opening_delay``, ``opening_time``,
  ``full_open``, ``full_close``, ``max_lift``, ``peak_current``, ``injected_mass``),
* the injected-mass line through two long pulses (``dead_time``: where the line crosses zero
  mass, ``static_flow``: its slope), as :mod:`injector_sim.analysis.characterize` defines them,
* any numeric ``InjectorParams`` field measured directly (``coil_resistance``, ...).

:class:`DatasheetProblem` gives the engine in :mod:`injector_sim.analysis.identify` the
tolerance-weighted residuals; simulations are cached per (parameters, pulse width).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.identify import (
    IdentificationError,
    numeric_fields,
    resolve_field,
)
from injector_sim.analysis.units import (
    UnitError,
    check_plausible,
    format_si,
    split_quantity,
    to_si,
    unit_factor,
)
from injector_sim.model.automaton.compiled_automaton import pulse_report
from injector_sim.model.params import InjectorParams, ParameterError

REPORT_QUANTITIES = {'opening_delay_s': 's', 'opening_time_s': 's', 'full_open_s': 's',
                     'full_close_s': 's', 'max_lift_m': 'm', 'peak_current_a': 'A',
                     'injected_mass_kg': 'kg'}
"""Pulse report fields a datasheet can target, with their SI units."""
LINE_QUANTITIES = {'dead_time_s': 's', 'static_flow_kg_per_s': 'kg/s'}
"""Quantities of the mass-versus-width line through two long pulses."""
DEFAULT_PULSE_WIDTH_S = 5e-3
"""Pulse of the report quantities unless a target says otherwise (the paper's, Table 2)."""
DEFAULT_LINE_WIDTHS_S = (8e-3, 12e-3)
"""Pulses of the dead-time/static-flow line unless a target says otherwise: long enough to
reach the stop and stay there at the supply voltages datasheets quote."""
DEFAULT_TOLERANCE_REL = 0.02
"""Tolerance of a target that gives none: 2 % of its value."""
SETTLE_S = 0.05
"""Simulated time after a pulse ends, for the plunger to close."""
DEFAULT_FREE = ('coil_resistance_ohm', 'inductance_at_seat_h', 'seat_area_m2',
                'spring_stiffness_n_per_m', 'plunger_mass_kg', 'discharge_coefficient')
"""Free parameters unless chosen (those the datasheet's targets depend on)."""
SPECIAL_CONDITIONS = ('pulse_width', 'line_widths')


class DatasheetError(IdentificationError):
    """A datasheet that cannot be read or used."""


@dataclass(frozen=True)
class Target:
    quantity: str
    """Canonical name: a report field, a line quantity or an InjectorParams field."""
    kind: str
    """'report', 'line' or 'parameter'."""
    value: float
    tolerance: float
    unit: str
    """SI unit of value and tolerance."""
    display_unit: str
    """The unit the datasheet used (for tables)."""
    conditions: tuple[tuple[str, Any], ...] = ()
    pulse_width_s: float = DEFAULT_PULSE_WIDTH_S
    line_widths_s: tuple[float, float] = DEFAULT_LINE_WIDTHS_S
    source: str = ''

    @property
    def name(self) -> str:
        """The quantity without its unit suffix (``opening_delay``)."""
        for suffix in ('_kg_per_s', '_s', '_m', '_a', '_kg'):
            if self.kind != 'parameter' and self.quantity.endswith(suffix):
                return self.quantity[:-len(suffix)]
        return self.quantity

    def describe_conditions(self, params: InjectorParams | None = None,
                            nominal: Mapping[str, Any] | None = None) -> str:
        """Compact conditions (U 10 V, p1 1.5 bar, 3 ms pulse), leaving out those equal to
        ``nominal`` (the datasheet's own conditions) and the default pulse widths."""
        parts = []
        for key, value in self.conditions:
            if nominal is not None and nominal.get(key) == value:
                continue
            unit = _field_unit(params or InjectorParams(), key)
            text = format_si(value, unit, 4) if unit else value
            parts.append(f'{SHORT_NAMES.get(key, key)} {text}')
        if self.kind == 'report' and (self.pulse_width_s != DEFAULT_PULSE_WIDTH_S
                                      or self.quantity == 'injected_mass_kg'):
            parts.append(f'{format_si(self.pulse_width_s, "s", 4)} pulse')
        elif self.kind == 'line' and self.line_widths_s != DEFAULT_LINE_WIDTHS_S:
            parts.append('line ' + '/'.join(format_si(w, 's', 3) for w in self.line_widths_s))
        return ', '.join(parts)

    @property
    def label(self) -> str:
        where = self.describe_conditions()
        return f'{self.name} ({where})' if where else self.name


SHORT_NAMES = {'supply_voltage_v': 'U', 'inlet_pressure_pa': 'p1', 'manifold_pressure_pa': 'p2'}
"""Short names of the common conditions in tables."""


@dataclass
class Datasheet:
    path: Path | None
    name: str
    targets: list[Target]
    free: list[str] | None = None
    bounds: dict[str, tuple[float, float]] | None = None
    conditions: dict[str, Any] = field(default_factory=dict)


def _short(name: str) -> str:
    for suffix in ('_pa', '_v', '_s', '_k', '_hz'):
        if name.endswith(suffix):
            return name[:-len(suffix)]
    return name


def _field_unit(params: InjectorParams, name: str) -> str:
    fields = numeric_fields(params)
    return fields[name].metadata.get('unit', '') if name in fields else ''


def _all_fields(params: InjectorParams) -> dict[str, Any]:
    import dataclasses

    return {f.name: f for f in dataclasses.fields(params)}


def _quantity(key: str, params: InjectorParams, where: str) -> tuple[str, str, str]:
    """(canonical name, kind, SI unit) of a target quantity."""
    if not isinstance(key, str) or not key:
        raise DatasheetError(f'{where}: quantity must be a name, got {key!r}')
    for kind, table in (('report', REPORT_QUANTITIES), ('line', LINE_QUANTITIES)):
        names = list(table)
        try:
            name = resolve_field(key, names, where)
        except IdentificationError:
            continue
        return name, kind, table[name]
    fields = numeric_fields(params)
    try:
        name = resolve_field(key, fields, where)
    except IdentificationError:
        known = [q[:-2] if q.endswith('_s') else q for q in REPORT_QUANTITIES]
        raise DatasheetError(
            f'{where}: unknown quantity {key!r}; known: ' + ', '.join(
                [*known, 'dead_time', 'static_flow'])
            + ', or a parameter name (e.g. coil_resistance)') from None
    return name, 'parameter', fields[name].metadata.get('unit', '')


def _conditions(raw: Any, params: InjectorParams, where: str) -> dict[str, Any]:
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise DatasheetError(f'{where}: expected a mapping of condition to value, got {raw!r}')
    fields = _all_fields(params)
    numeric = numeric_fields(params)
    result: dict[str, Any] = {}
    for key, value in raw.items():
        if key == 'pulse_width':
            result[key] = _positive_time(value, f'{where}: pulse_width')
            continue
        if key == 'line_widths':
            if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
                raise DatasheetError(f'{where}: line_widths: expected two pulse widths')
            widths = tuple(_positive_time(v, f'{where}: line_widths') for v in value)
            if widths[1] <= widths[0]:
                raise DatasheetError(f'{where}: line_widths: the second must be the longer')
            result[key] = widths
            continue
        try:
            name = resolve_field(str(key), fields, where)
        except IdentificationError as error:
            raise DatasheetError(str(error)) from None
        if name in numeric:
            unit = numeric[name].metadata.get('unit', '')
            try:
                si = to_si(value, unit, f'{where}: {key}', default_unit=None if unit else '')
                check_plausible(si, unit, f'{where}: {key}')
            except UnitError as error:
                raise DatasheetError(str(error)) from None
            result[name] = si
        else:
            result[name] = value
    return result


def _positive_time(value: Any, what: str) -> float:
    try:
        seconds = to_si(value, 's', what)
        check_plausible(seconds, 's', what)
    except UnitError as error:
        raise DatasheetError(str(error)) from None
    if seconds <= 0.0:
        raise DatasheetError(f'{what}: {value!r} is not a pulse width > 0')
    return seconds


def _target(raw: Mapping[str, Any], inherited: Mapping[str, Any], conditions: Mapping[str, Any],
            params: InjectorParams, where: str) -> Target:
    merged = {**inherited, **raw}
    unknown = sorted(set(merged) - {'quantity', 'value', 'tolerance', 'unit', 'at', 'source',
                                    'points'})
    if unknown:
        raise DatasheetError(f'{where}: unknown key {unknown[0]!r} (expected quantity, value, '
                             'tolerance, unit, at, source, points)')
    if 'quantity' not in merged:
        raise DatasheetError(f'{where}: missing key quantity')
    name, kind, si_unit = _quantity(merged['quantity'], params, where)
    what = f'{where} ({merged["quantity"]})'
    if 'value' not in merged:
        raise DatasheetError(f'{what}: missing key value')
    default_unit = merged.get('unit')
    try:
        if default_unit is not None:
            unit_factor(str(default_unit), si_unit, f'{what}: unit')
        _, written_unit = split_quantity(merged['value'], f'{what}: value')
        display_unit = written_unit or (default_unit or si_unit)
        value = to_si(merged['value'], si_unit, f'{what}: value',
                      default_unit=default_unit if default_unit is not None
                      else ('' if not si_unit else None))
        check_plausible(value, si_unit, f'{what}: value')
        tolerance_raw = merged.get('tolerance')
        if tolerance_raw is None:
            tolerance = abs(value) * DEFAULT_TOLERANCE_REL
        elif isinstance(tolerance_raw, str) and tolerance_raw.strip().endswith('%'):
            percent, _ = split_quantity(tolerance_raw.strip()[:-1], f'{what}: tolerance')
            tolerance = abs(value) * percent / 100.0
        else:
            tolerance = abs(to_si(tolerance_raw, si_unit, f'{what}: tolerance',
                                  default_unit=display_unit if si_unit else ''))
    except UnitError as error:
        raise DatasheetError(str(error)) from None
    if not tolerance > 0.0:
        raise DatasheetError(f'{what}: tolerance must be > 0')
    at = {**conditions, **_conditions(merged.get('at'), params, f'{what}: at')}
    width = at.pop('pulse_width', DEFAULT_PULSE_WIDTH_S)
    line_widths = at.pop('line_widths', DEFAULT_LINE_WIDTHS_S)
    try:
        params.replace(**at)
    except ParameterError as error:
        raise DatasheetError(f'{what}: conditions not allowed: {error}') from None
    return Target(name, kind, value, tolerance, si_unit, display_unit,
                  tuple(sorted(at.items())) if kind != 'parameter' else (), width,
                  line_widths, str(merged.get('source', '')))


def parse_datasheet(document: Any, *, base: InjectorParams | None = None,
                    where: str = 'datasheet', path: Path | None = None) -> Datasheet:
    """A datasheet from its parsed YAML ``document``."""
    base = base or InjectorParams()
    if not isinstance(document, Mapping):
        raise DatasheetError(f'{where}: expected a mapping with a targets list')
    unknown = sorted(set(document) - {'injector', 'conditions', 'targets', 'free', 'bounds',
                                      'notes', 'source'})
    if unknown:
        raise DatasheetError(f'{where}: unknown key {unknown[0]!r} (expected injector, '
                             'conditions, targets, free, bounds, notes, source)')
    conditions = _conditions(document.get('conditions'), base, f'{where}: conditions')
    raw_targets = document.get('targets')
    if not isinstance(raw_targets, list) or not raw_targets:
        raise DatasheetError(f'{where}: no targets: a datasheet needs a non-empty targets list '
                             '(nothing to identify from)')
    targets: list[Target] = []
    for k, raw in enumerate(raw_targets, start=1):
        here = f'{where}: target {k}'
        if not isinstance(raw, Mapping):
            raise DatasheetError(f'{here}: expected a mapping, got {raw!r}')
        if 'points' in raw:
            points = raw['points']
            if not isinstance(points, list) or not points:
                raise DatasheetError(f'{here}: points must be a non-empty list')
            inherited = {k2: v for k2, v in raw.items() if k2 != 'points'}
            for j, point in enumerate(points, start=1):
                if not isinstance(point, Mapping):
                    raise DatasheetError(f'{here} point {j}: expected a mapping')
                targets.append(_target(point, inherited, conditions, base,
                                       f'{here} point {j}'))
        else:
            targets.append(_target(raw, {}, conditions, base, here))
    free = document.get('free')
    if free is not None:
        if isinstance(free, str):
            free = [v.strip() for v in free.split(',') if v.strip()]
        if not isinstance(free, list) or not all(isinstance(v, str) for v in free):
            raise DatasheetError(f'{where}: free must be a list of parameter names')
    bounds = None
    if document.get('bounds') is not None:
        raw_bounds = document['bounds']
        if not isinstance(raw_bounds, Mapping):
            raise DatasheetError(f'{where}: bounds must map a parameter to [lower, upper]')
        bounds = {}
        fields = numeric_fields(base)
        for key, pair in raw_bounds.items():
            name = resolve_field(str(key), fields, f'{where}: bounds')
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise DatasheetError(f'{where}: bounds {key}: expected [lower, upper]')
            unit = fields[name].metadata.get('unit', '')
            try:
                bounds[name] = tuple(to_si(v, unit, f'{where}: bounds {key}', default_unit=unit)
                                     for v in pair)
            except UnitError as error:
                raise DatasheetError(str(error)) from None
    return Datasheet(path, str(document.get('injector', path.stem if path else 'datasheet')),
                     targets, free, bounds, conditions)


def load_datasheet(path: str | Path, *, base: InjectorParams | None = None) -> Datasheet:
    """Read and validate a datasheet YAML file."""
    import yaml

    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise DatasheetError(f'datasheet {path} does not exist') from None
    except yaml.YAMLError as error:
        raise DatasheetError(f'datasheet {path} is not valid YAML: {error}') from None
    return parse_datasheet(document, base=base, where=str(path), path=path)


# --- the model's predictions --------------------------------------------------------------------
class PulseCache:
    """Reports of single pulses from rest, per (parameters, width); least recently used out."""

    def __init__(self, size: int = 4096) -> None:
        self._reports: OrderedDict[tuple, Any] = OrderedDict()
        self.size = size
        self.simulations = 0

    def report(self, params: InjectorParams, width_s: float):
        key = (params, width_s)
        found = self._reports.get(key)
        if found is not None:
            self._reports.move_to_end(key)
            return found
        report = pulse_report(params, width_s, width_s + SETTLE_S)
        self.simulations += 1
        self._reports[key] = report
        if len(self._reports) > self.size:
            self._reports.popitem(last=False)
        return report


def conditions_applied(params: InjectorParams, target: Target) -> InjectorParams:
    return params.replace(**dict(target.conditions)) if target.conditions else params


def line_fit(params: InjectorParams, widths_s: tuple[float, float], cache: PulseCache
             ) -> tuple[float, float, list[str]]:
    """(static flow [kg/s], dead time [s], notes) of the mass line through two pulses."""
    first, second = (cache.report(params, w) for w in widths_s)
    notes = []
    if first.full_open_s is None or first.full_open_s > widths_s[0]:
        notes.append(f'the {widths_s[0] * 1e3:g} ms pulse does not reach the stop: not on the '
                     'linear part')
    flow = (second.injected_mass_kg - first.injected_mass_kg) / (widths_s[1] - widths_s[0])
    if flow <= 0.0:
        return 0.0, widths_s[1], notes + ['the injector does not open']
    return flow, widths_s[0] - first.injected_mass_kg / flow, notes


def predict(params: InjectorParams, target: Target, cache: PulseCache
            ) -> tuple[float, list[str]]:
    """The model's value of ``target`` (SI) and notes; an event that does not happen is
    replaced by its continuous limit (opening later than the pulse: the pulse width; no
    closing: 0), so the fit can walk out of a region where the injector does not open."""
    if target.kind == 'parameter':
        return float(getattr(params, target.quantity)), []
    at = conditions_applied(params, target)
    if target.kind == 'line':
        flow, dead, notes = line_fit(at, target.line_widths_s, cache)
        return (flow if target.quantity == 'static_flow_kg_per_s' else dead), notes
    report = cache.report(at, target.pulse_width_s)
    value = getattr(report, target.quantity)
    if value is not None:
        return float(value), []
    if target.quantity == 'full_close_s':
        return 0.0, ['the plunger does not close (or never opened)']
    return target.pulse_width_s, [f'no {target.name} within the {target.pulse_width_s * 1e3:g} '
                                  'ms pulse']


class DatasheetProblem:
    """Tolerance-weighted residuals (model - datasheet) / tolerance of every target."""

    scale_mode = 'inflate'
    kind = 'datasheet'

    def __init__(self, datasheet: Datasheet) -> None:
        self.datasheet = datasheet
        self.targets = datasheet.targets
        self.cache = PulseCache()

    def residuals(self, params: InjectorParams) -> np.ndarray:
        return np.array([(predict(params, t, self.cache)[0] - t.value) / t.tolerance
                         for t in self.targets])

    def rows(self, params: InjectorParams) -> list[dict[str, Any]]:
        rows = []
        for t in self.targets:
            fitted, notes = predict(params, t, self.cache)
            rows.append({
                'quantity': t.name, 'kind': t.kind,
                'at': t.describe_conditions(params, self.datasheet.conditions),
                'conditions': dict(t.conditions), 'pulse_width_s': t.pulse_width_s,
                'line_widths_s': list(t.line_widths_s), 'unit': t.unit,
                'display_unit': t.display_unit, 'measured': t.value, 'tolerance': t.tolerance,
                'fitted': fitted, 'residual': fitted - t.value,
                'normalized': (fitted - t.value) / t.tolerance, 'source': t.source,
                'notes': notes})
        return rows


def default_free(datasheet: Datasheet) -> list[str]:
    """The datasheet's own ``free`` list, else :data:`DEFAULT_FREE`."""
    return list(datasheet.free) if datasheet.free else list(DEFAULT_FREE)


# --- plot ---------------------------------------------------------------------------------------
def plot_datasheet_fit(problem: DatasheetProblem, params: InjectorParams, path: Path,
                       title: str = '') -> Path:
    """Targets (with their tolerances) against the fitted model's curves: opening delay or
    dead time over supply voltage per rail pressure, injected mass over pulse width, the
    normalised residual of every target, and the fitted pulse (current and lift)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from injector_sim.analysis.simulate import simulate

    targets = problem.targets
    cache = problem.cache
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    # 1. times over supply voltage
    ax = axes[0, 0]
    timed = [t for t in targets if t.unit == 's' and t.kind in ('report', 'line')]
    groups: dict[tuple, list[Target]] = {}
    for t in timed:
        key = (t.quantity, tuple((k, v) for k, v in t.conditions if k != 'supply_voltage_v'),
               t.pulse_width_s, t.line_widths_s)
        groups.setdefault(key, []).append(t)
    for (_, others, _width, _lines), group in groups.items():
        volts = [dict(t.conditions).get('supply_voltage_v', params.supply_voltage_v)
                 for t in group]
        sweep = np.arange(min(volts) - 1.0, max(volts) + 1.01, 0.5)
        model = []
        for v in sweep:
            probe = _retarget(group[0], 'supply_voltage_v', float(v))
            try:
                model.append(predict(params, probe, cache)[0] * 1e3)
            except ParameterError:
                model.append(math.nan)
        label = ', '.join([group[0].name] + [_condition_text(params, k, v) for k, v in others])
        line = ax.plot(sweep, model, '-', lw=1.2, label=f'model: {label}')
        ax.errorbar(volts, [t.value * 1e3 for t in group],
                    yerr=[t.tolerance * 1e3 for t in group], fmt='o', ms=5,
                    color=line[0].get_color(), capsize=3)
    ax.set(xlabel='supply voltage [V]', ylabel='time [ms]',
           title='datasheet times (points, +-tolerance) vs model (lines)')
    ax.grid(alpha=0.3)
    if groups:
        ax.legend(fontsize=7)
    # 2. injected mass over width
    ax = axes[0, 1]
    masses = [t for t in targets if t.quantity == 'injected_mass_kg']
    mass_groups: dict[tuple, list[Target]] = {}
    for t in masses:
        mass_groups.setdefault(t.conditions, []).append(t)
    for conditions, group in mass_groups.items():
        widths = np.linspace(0.5e-3, max(t.pulse_width_s for t in group) * 1.2, 80)
        model = [predict(params, Target('injected_mass_kg', 'report', 0.0, 1.0, 'kg', 'mg',
                                        conditions, float(w)), cache)[0] * 1e6
                 for w in widths]
        label = ', '.join(_condition_text(params, k, v) for k, v in conditions) or 'nominal'
        line = ax.plot(widths * 1e3, model, '-', lw=1.2, label=f'model: {label}')
        ax.errorbar([t.pulse_width_s * 1e3 for t in group], [t.value * 1e6 for t in group],
                    yerr=[t.tolerance * 1e6 for t in group], fmt='o', ms=5, capsize=3,
                    color=line[0].get_color())
    ax.set(xlabel='pulse width [ms]', ylabel='injected mass [mg]',
           title='mass per pulse' if masses else 'mass per pulse (no targets)')
    ax.grid(alpha=0.3)
    if mass_groups:
        ax.legend(fontsize=7)
    # 3. normalised residuals
    ax = axes[1, 0]
    rows = problem.rows(params)
    values = [r['normalized'] for r in rows]
    ax.barh(range(len(rows)), values, color=['tab:red' if abs(v) > 1 else 'tab:blue'
                                             for v in values])
    ax.axvspan(-1, 1, color='tab:green', alpha=0.1)
    names = [f'{r["quantity"]} ({r["at"]})' if r['at'] else r['quantity'] for r in rows]
    ax.set_yticks(range(len(rows)), names, fontsize=6)
    ax.invert_yaxis()
    ax.set(xlabel='(model - datasheet) / tolerance', title='residual per target')
    ax.grid(alpha=0.3, axis='x')
    # 4. the fitted pulse
    ax = axes[1, 1]
    pulse = DEFAULT_PULSE_WIDTH_S
    result = simulate(params, [(0.0, pulse)], t_end_s=pulse + 5e-3, sample_period_s=1e-5)
    trace = result.trace
    ax.plot(trace['t_s'] * 1e3, trace['current_a'], color='tab:orange', label='I [A]')
    ax.set(xlabel='t [ms]', ylabel='I [A]', title=(
        f'fitted model: {pulse * 1e3:g} ms pulse at {params.supply_voltage_v:g} V, '
        f'{params.inlet_pressure_pa / 1e5:g}/{params.manifold_pressure_pa / 1e5:g} bar'))
    twin = ax.twinx()
    twin.plot(trace['t_s'] * 1e3, trace['lift_m'] * 1e3, color='tab:green', label='x [mm]')
    twin.set_ylabel('x [mm]')
    for t in targets:
        nominal = conditions_applied(params, t) == params
        if t.kind != 'report' or t.unit != 's' or not nominal or t.pulse_width_s != pulse:
            continue
        offset = pulse if t.quantity == 'full_close_s' else 0.0
        twin.axvline((t.value + offset) * 1e3, color='k', ls=':', lw=1)
        twin.text((t.value + offset) * 1e3, params.stroke_m * 1e3 * 1.02, t.name, fontsize=7,
                  rotation=90, va='bottom')
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _condition_text(params: InjectorParams, key: str, value: Any) -> str:
    unit = _field_unit(params, key)
    return f'{SHORT_NAMES.get(key, _short(key))} {format_si(value, unit, 3) if unit else value}'


def _retarget(target: Target, name: str, value: float) -> Target:
    conditions = dict(target.conditions)
    conditions[name] = value
    return Target(target.quantity, target.kind, target.value, target.tolerance, target.unit,
                  target.display_unit, tuple(sorted(conditions.items())), target.pulse_width_s,
                  target.line_widths_s)
