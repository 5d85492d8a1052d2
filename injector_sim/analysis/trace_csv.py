"""Measured coil traces read from CSV: time, coil voltage, coil current (optional lift).

A trace is a CSV file (format in docs/identification.md): a header row naming the columns with
their units (``time_s``, ``time [ms]``, ``current_ma``, ...; a name without a unit is taken as
SI and checked for plausibility), one row per sample, any sample rate from 100 kHz up. Comment
lines ``# inlet_pressure: 2 bar`` give operating conditions; a column named after a parameter
(``inlet_pressure_bar``) gives them per pulse (its mean over the pulse). The fit of the model
to traces is :mod:`injector_sim.analysis.trace_fit`.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.identify import IdentificationError, numeric_fields, resolve_field
from injector_sim.analysis.units import (
    UnitError,
    check_plausible,
    dimension_of,
    to_si,
    unit_factor,
)
from injector_sim.model.params import InjectorParams

ROLES: dict[str, tuple[str, tuple[str, ...]]] = {
    'time': ('s', ('time', 't')),
    'voltage': ('V', ('voltage', 'coil_voltage', 'u', 'u_coil')),
    'current': ('A', ('current', 'coil_current', 'i', 'i_coil')),
    'lift': ('m', ('lift', 'x', 'displacement', 'position')),
}
"""Column role -> (SI unit, accepted names)."""
MIN_SAMPLE_RATE_HZ = 95e3
"""100 kHz, with room for timing jitter."""


class TraceError(IdentificationError):
    """A trace that cannot be read or used."""


@dataclass
class Trace:
    path: Path | None
    t_s: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray
    lift_m: np.ndarray | None = None
    condition_columns: dict[str, np.ndarray] = field(default_factory=dict)
    header_conditions: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.name if self.path else 'trace'

    @property
    def sample_interval_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))


_BRACKETED = re.compile(r'^(.*?)\s*[\[(]\s*(.*?)\s*[\])]\s*$')


def _split_header(name: str) -> tuple[str, str | None]:
    """'current [mA]' / 'current (mA)' / 'current_ma' -> ('current', 'mA' or 'ma')."""
    name = name.strip()
    match = _BRACKETED.match(name)
    if match:
        return match.group(1).strip().lower().replace(' ', '_'), match.group(2)
    if '_' in name:
        stem, suffix = name.rsplit('_', 1)
        if dimension_of(suffix) is not None:
            return stem.strip().lower(), suffix
    return name.lower().replace(' ', '_'), None


def _role(stem: str) -> str | None:
    for role, (_, names) in ROLES.items():
        if stem in names:
            return role
    return None


def parse_trace(header: Sequence[str], rows: Sequence[Sequence[str]], *,
                comments: Sequence[str] = (), where: str = 'trace',
                path: Path | None = None, base: InjectorParams | None = None) -> Trace:
    """A trace from its header, data rows (strings) and comment lines."""
    base = base or InjectorParams()
    fields = numeric_fields(base)
    columns: dict[str, tuple[int, float, str]] = {}
    conditions: dict[str, tuple[int, float]] = {}
    notes = []
    ignored = []
    for k, raw in enumerate(header):
        stem, unit = _split_header(raw)
        role = _role(stem)
        if role is None:
            try:
                name = resolve_field(stem, fields, where)
            except IdentificationError:
                ignored.append(raw.strip())
                continue
            si_unit = fields[name].metadata.get('unit', '')
            try:
                factor = unit_factor(unit if unit is not None else si_unit, si_unit,
                                     f'{where}: column {raw.strip()!r}')
            except UnitError as error:
                raise TraceError(str(error)) from None
            conditions[name] = (k, factor)
            continue
        if role in columns:
            raise TraceError(f'{where}: two {role} columns ({header[columns[role][0]].strip()!r}'
                             f' and {raw.strip()!r})')
        si_unit = ROLES[role][0]
        if unit is None:
            notes.append(f'column {raw.strip()!r} has no unit: taken as {si_unit}')
        try:
            factor = unit_factor(unit if unit is not None else si_unit, si_unit,
                                 f'{where}: column {raw.strip()!r}')
        except UnitError as error:
            raise TraceError(str(error)) from None
        columns[role] = (k, factor, raw.strip())
    missing = [role for role in ('time', 'voltage', 'current') if role not in columns]
    if missing:
        raise TraceError(
            f'{where}: missing column{"s" if len(missing) > 1 else ""} {", ".join(missing)}; '
            f'found: {", ".join(h.strip() for h in header) or "(no header)"}. Expected time, '
            'voltage and current (optional lift), units in the names: time_s, voltage_v, '
            'current_a, lift_mm or "current [mA]"')
    if ignored:
        notes.append('ignored columns: ' + ', '.join(ignored))
    if len(rows) < 16:
        raise TraceError(f'{where}: {len(rows)} samples: too few to identify from')
    wanted = [columns[r][0] for r in columns] + [c[0] for c in conditions.values()]
    data = np.empty((len(rows), len(header)))
    data.fill(np.nan)
    for i, row in enumerate(rows):
        if len(row) < len(header):
            raise TraceError(f'{where}: data row {i + 1} has {len(row)} values, the header '
                             f'{len(header)}')
        for k in wanted:
            text = row[k].strip()
            try:
                data[i, k] = float(text)
            except ValueError:
                raise TraceError(f'{where}: data row {i + 1}, column {header[k].strip()!r}: '
                                 f'{text!r} is not a number') from None
            if not math.isfinite(data[i, k]):
                raise TraceError(f'{where}: data row {i + 1}, column {header[k].strip()!r}: '
                                 f'{text!r} is not finite')

    def column(role):
        k, factor, _ = columns[role]
        return data[:, k] * factor

    t = column('time')
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TraceError(f'{where}: time is not increasing at data row {i + 1} '
                         f'(t = {t[i]!r} s after {t[i - 1]!r} s)')
    interval = float(np.median(dt))
    if 1.0 / interval < MIN_SAMPLE_RATE_HZ:
        hint = ''
        if columns['time'][1] == 1.0:
            hint = (f'; if the time column is in ms (then {1e-3 / interval / 1e3:g} kHz), name '
                    'it time_ms or "time [ms]"')
        raise TraceError(f'{where}: sample rate {1.0 / interval:.4g} Hz is below 100 kHz: the '
                         f'opening kink cannot be resolved{hint}')
    gaps = np.flatnonzero(dt > 10.0 * interval)
    if gaps.size:
        notes.append(f'{gaps.size} gap(s) in the sampling, the first after t = '
                     f'{t[gaps[0]]:.6g} s')
    current = column('current')
    voltage = column('voltage')
    lift = column('lift') if 'lift' in columns else None
    for role, values, what in (('current', current, 'peak current'),
                               ('voltage', voltage, 'peak voltage'),
                               ('lift', lift, 'peak lift')):
        if values is None:
            continue
        peak = float(np.max(np.abs(values)))
        if peak == 0.0 and role != 'lift':
            raise TraceError(f'{where}: column {columns[role][2]!r} is zero throughout: '
                             'nothing to identify from')
        if role == 'voltage' and peak < 1.0:
            continue  # no pulse, not a unit: said when the pulses are looked for
        try:
            check_plausible(peak, ROLES[role][0], f'{where}: column {columns[role][2]!r}: '
                                                  f'{what}')
        except UnitError as error:
            unit_hint = {'current': 'current_ma or "current [mA]"',
                         'voltage': 'voltage_mv', 'lift': 'lift_mm or "lift [mm]"'}[role]
            raise TraceError(f'{error} (a column in other units is named e.g. {unit_hint})'
                             ) from None
    condition_columns = {}
    for name, (k, factor) in conditions.items():
        values = data[:, k] * factor
        unit = fields[name].metadata.get('unit', '')
        try:
            check_plausible(float(np.median(values)), unit,
                            f'{where}: column {header[k].strip()!r}')
        except UnitError as error:
            raise TraceError(str(error)) from None
        condition_columns[name] = values
    header_conditions = _header_conditions(comments, base, where)
    return Trace(path, t, voltage, current, lift, condition_columns, header_conditions, notes)


def _header_conditions(comments: Sequence[str], base: InjectorParams, where: str
                       ) -> dict[str, Any]:
    import dataclasses

    all_fields = {f.name: f for f in dataclasses.fields(base)}
    numeric = numeric_fields(base)
    result = {}
    for line in comments:
        text = line.lstrip('#').strip()
        key, sep, value = text.partition(':')
        if not sep:
            key, sep, value = text.partition('=')
        if not sep or not key.strip() or ' ' in key.strip():
            continue
        try:
            name = resolve_field(key.strip(), all_fields, where)
        except IdentificationError:
            continue
        value = value.strip()
        if name in numeric:
            unit = numeric[name].metadata.get('unit', '')
            try:
                si = to_si(value, unit, f'{where}: header {key.strip()}',
                           default_unit=None if unit else '')
                check_plausible(si, unit, f'{where}: header {key.strip()}')
            except UnitError as error:
                raise TraceError(str(error)) from None
            result[name] = si
        else:
            result[name] = value.strip('\'"')
    return result


def read_trace_csv(path: str | Path, *, base: InjectorParams | None = None) -> Trace:
    """Read and validate a trace CSV file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TraceError(f'trace {path} does not exist') from None
    except UnicodeDecodeError:
        raise TraceError(f'trace {path} is not a text (CSV) file') from None
    lines = text.splitlines()
    comments = [line for line in lines if line.lstrip().startswith('#')]
    body = [line for line in lines if line.strip() and not line.lstrip().startswith('#')]
    if not body:
        raise TraceError(f'{path}: no header row and no data')
    delimiter = ';' if ';' in body[0] and ',' not in body[0] else ','
    reader = list(csv.reader(body, delimiter=delimiter))
    header, rows = reader[0], reader[1:]
    if all(_is_number(cell) for cell in header):
        raise TraceError(f'{path}: the first row holds numbers, not column names: add a header '
                         'row (time_s,voltage_v,current_a[,lift_m])')
    return parse_trace(header, rows, comments=comments, where=str(path), path=path, base=base)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
