"""``characterize`` with intervals: the dead-time and small-pulse tables carrying a posterior.

Given a fitted params file whose header names its posterior
(:mod:`injector_sim.analysis.posterior`), every table value gets a 95 % interval: the sweep is
run at the estimate and once per parameter stepped in the priors' coordinates (forward
differences, the same step as ``identify --predict``), and sigma^2 = g^T C g. Parameters that
move no pulse of a short and a long pulse at the sweep's extreme voltages and pressures are
left out (their gradient is zero: unused by the preset). The dead-time line of a stepped sweep
goes through the same widths as the estimate's, so a pulse crossing the "reached the stop"
criterion does not make the gradient jump.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from injector_sim.analysis.characterize import PulseRow, fit_lines, sweep
from injector_sim.analysis.datasheet import PulseCache
from injector_sim.analysis.identify import CI_Z
from injector_sim.analysis.joint_predict import GRADIENT_STEP, NEED_REL, flag_of, sigma_of
from injector_sim.analysis.posterior import Posterior
from injector_sim.model.params import InjectorParams, ParameterError

SCREEN_WIDTHS_S = (1.5e-3, 8e-3)
"""Pulse widths of the screen for parameters that move nothing."""


@dataclass(frozen=True)
class Interval:
    value: float | None
    sigma: float | None
    ci95: tuple[float, float] | None
    flag: str
    """'', 'wider than the need', 'not determined' or 'does not happen'."""


@dataclass(frozen=True)
class LineInterval:
    supply_voltage_v: float
    inlet_pressure_pa: float
    dead_time_s: Interval
    static_flow_kg_per_s: Interval


@dataclass(frozen=True)
class PulseInterval:
    supply_voltage_v: float
    inlet_pressure_pa: float
    pulse_width_s: float
    injected_mass_kg: Interval
    on_the_line: bool
    """The pulse is one of the dead-time line's (reached the stop and held it 1 ms)."""


@dataclass(frozen=True)
class IntervalTables:
    lines: list[LineInterval]
    pulses: list[PulseInterval]
    parameters: list[str]
    """The parameters the gradient was taken over (those the screen found moving a pulse)."""
    need_rel: float


def stepped(posterior: Posterior, name: str) -> tuple[InjectorParams, float]:
    """The estimate with ``name`` stepped in its prior's coordinate, and the step."""
    prior = posterior.priors[name]
    value = float(getattr(posterior.params, name))
    if prior.log:
        return posterior.params.replace(**{name: value * math.exp(GRADIENT_STEP)}), GRADIENT_STEP
    step = GRADIENT_STEP * abs(prior.value)
    return posterior.params.replace(**{name: value + step}), step


def moving_parameters(posterior: Posterior, voltages_v: Sequence[float],
                      pressures_pa: Sequence[float]) -> list[str]:
    """The posterior's parameters that change any report field of a :data:`SCREEN_WIDTHS_S`
    pulse at the lowest and highest voltage and pressure (the others have a zero gradient)."""
    cache = PulseCache()
    corners = [(v, p) for v in {min(voltages_v), max(voltages_v)}
               for p in {min(pressures_pa), max(pressures_pa)}]

    def signature(params: InjectorParams) -> list:
        out = []
        for volts, pressure in corners:
            at = params.replace(supply_voltage_v=volts, inlet_pressure_pa=pressure)
            for width in SCREEN_WIDTHS_S:
                r = cache.report(at, width)
                out.append((r.opening_delay_s, r.full_open_s, r.full_close_s,
                            r.injected_mass_kg))
        return out

    base = signature(posterior.params)
    moving = []
    for name in posterior.names:
        try:
            moved, _ = stepped(posterior, name)
        except ParameterError:
            moving.append(name)          # kept: its gradient is reported as unknown
            continue
        if signature(moved) != base:
            moving.append(name)
    return moving


def _line_widths(rows: Sequence[PulseRow]) -> dict[tuple[float, float], list[float]]:
    fits = {(f.supply_voltage_v, f.inlet_pressure_pa): f for f in fit_lines(rows)}
    widths: dict[tuple[float, float], list[float]] = {}
    for r in rows:
        key = (r.supply_voltage_v, r.inlet_pressure_pa)
        if key in fits and r.full_open_s is not None and r.full_close_s is not None \
                and r.pulse_width_s >= r.full_open_s + 1e-3:
            widths.setdefault(key, []).append(r.pulse_width_s)
    return widths


def _quantities(rows: Sequence[PulseRow], line_widths: dict[tuple[float, float], list[float]]
                ) -> np.ndarray:
    """[dead time, static flow per line key ..., mass per row ...] through the given widths."""
    masses = {(r.supply_voltage_v, r.inlet_pressure_pa, r.pulse_width_s): r.injected_mass_kg
              for r in rows}
    out = []
    for (volts, pressure), widths in line_widths.items():
        m = np.array([masses[(volts, pressure, w)] for w in widths])
        slope, intercept = np.polyfit(np.array(widths), m, 1)
        out += [-intercept / slope, slope]
    return np.array(out + [r.injected_mass_kg for r in rows])


def _sweep_quantities(params: InjectorParams, widths: Sequence[float],
                      voltages: Sequence[float], pressures: Sequence[float],
                      line_widths: dict[tuple[float, float], list[float]]) -> np.ndarray:
    return _quantities(sweep(params, widths, voltages, pressures, jobs=1), line_widths)


def _interval(value: float, gradient: np.ndarray, covariance: np.ndarray, need_rel: float
              ) -> Interval:
    if not math.isfinite(value) or value == 0.0:
        return Interval(None, None, None, 'does not happen')
    sigma = sigma_of(gradient, covariance)
    half = CI_Z * sigma
    return Interval(value, sigma, (value - half, value + half), flag_of(value, half, need_rel))


def characterize_with_intervals(posterior: Posterior, widths_s: Sequence[float],
                                voltages_v: Sequence[float], pressures_pa: Sequence[float], *,
                                need_rel: float = NEED_REL, jobs: int | None = None,
                                progress: Callable[[int, int], None] | None = None
                                ) -> IntervalTables:
    """The dead time and static flow per (voltage, pressure) and the mass of every pulse of the
    sweep, each with its 95 % interval from ``posterior``."""
    widths = [float(w) for w in widths_s]
    voltages = [float(v) for v in voltages_v]
    pressures = [float(p) for p in pressures_pa]
    rows = sweep(posterior.params, widths, voltages, pressures, jobs=1)
    line_widths = _line_widths(rows)
    values = _quantities(rows, line_widths)
    names = moving_parameters(posterior, voltages, pressures)
    index = [posterior.names.index(n) for n in names]
    covariance = posterior.covariance[np.ix_(index, index)]
    gradient = np.full((values.size, len(names)), np.nan)
    steps: list[tuple[int, InjectorParams, float]] = []
    for j, name in enumerate(names):
        try:
            moved, step = stepped(posterior, name)
        except ParameterError:
            continue
        steps.append((j, moved, step))
    jobs = jobs if jobs is not None else min(os.cpu_count() or 1, len(steps))
    args = (widths, voltages, pressures, line_widths)
    if jobs <= 1:
        for done, (j, moved, step) in enumerate(steps, start=1):
            gradient[:, j] = (_sweep_quantities(moved, *args) - values) / step
            if progress is not None:
                progress(done, len(steps))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [(j, step, pool.submit(_sweep_quantities, moved, *args))
                       for j, moved, step in steps]
            for done, (j, step, future) in enumerate(futures, start=1):
                gradient[:, j] = (future.result() - values) / step
                if progress is not None:
                    progress(done, len(steps))
    lines, k = [], 0
    for volts, pressure in line_widths:
        lines.append(LineInterval(
            volts, pressure,
            _interval(values[k], gradient[k], covariance, need_rel),
            _interval(values[k + 1], gradient[k + 1], covariance, need_rel)))
        k += 2
    pulses = []
    for row, value, g in zip(rows, values[k:], gradient[k:], strict=True):
        key = (row.supply_voltage_v, row.inlet_pressure_pa)
        pulses.append(PulseInterval(row.supply_voltage_v, row.inlet_pressure_pa,
                                    row.pulse_width_s, _interval(value, g, covariance, need_rel),
                                    row.pulse_width_s in line_widths.get(key, [])))
    return IntervalTables(lines, pulses, names, need_rel)


def _cells(interval: Interval) -> list[str]:
    if interval.value is None or interval.ci95 is None:
        return ['', '', '', interval.flag]
    return [f'{interval.value:.6e}', f'{interval.ci95[0]:.6e}', f'{interval.ci95[1]:.6e}',
            interval.flag]


def write_interval_tables(tables: IntervalTables, out_dir: Path) -> list[Path]:
    """``dead_time_intervals.csv`` (per voltage and pressure) and
    ``small_pulse_intervals.csv`` (every pulse short of the dead-time line)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / 'dead_time_intervals.csv'
    with path.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['supply_voltage_v', 'inlet_pressure_pa', 'dead_time_s',
                         'dead_time_lo95_s', 'dead_time_hi95_s', 'dead_time_flag',
                         'static_flow_kg_per_s', 'static_flow_lo95_kg_per_s',
                         'static_flow_hi95_kg_per_s', 'static_flow_flag'])
        for line in tables.lines:
            writer.writerow([line.supply_voltage_v, line.inlet_pressure_pa,
                             *_cells(line.dead_time_s), *_cells(line.static_flow_kg_per_s)])
    small = out_dir / 'small_pulse_intervals.csv'
    with small.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['supply_voltage_v', 'inlet_pressure_pa', 'pulse_width_s',
                         'injected_mass_kg', 'injected_mass_lo95_kg', 'injected_mass_hi95_kg',
                         'flag'])
        for p in tables.pulses:
            if not p.on_the_line:
                writer.writerow([p.supply_voltage_v, p.inlet_pressure_pa, p.pulse_width_s,
                                 *_cells(p.injected_mass_kg)])
    return [path, small]


def _text(interval: Interval, factor: float) -> tuple[str, str, str]:
    if interval.value is None or interval.ci95 is None:
        return '', '', ''
    half = 100.0 * (interval.ci95[1] - interval.value) / abs(interval.value)
    return (f'{interval.value * factor:.4g}',
            f'[{interval.ci95[0] * factor:.4g}, {interval.ci95[1] * factor:.4g}]',
            f'{half:.2f}')


def format_interval_tables(tables: IntervalTables, pressure_pa: float, voltage_v: float) -> str:
    """The dead-time table at ``pressure_pa`` and the small-pulse table at ``voltage_v`` and
    ``pressure_pa``, each value with its 95 % interval and flag."""
    need = f'{100 * tables.need_rel:g} %'
    lines = [f'dead time and static flow at {pressure_pa / 1e5:g} bar abs, 95 % intervals '
             f'(flagged: half-width over the need of {need}):',
             f'{"U [V]":>6s} {"dead time [ms]":>14s} {"95 % interval":>18s} {"+-%":>6s} '
             f'{"flag":20s} {"static flow [g/s]":>17s} {"95 % interval":>18s} {"+-%":>6s}  flag']
    for line in (x for x in tables.lines if x.inlet_pressure_pa == pressure_pa):
        dead, flow = _text(line.dead_time_s, 1e3), _text(line.static_flow_kg_per_s, 1e3)
        lines.append(f'{line.supply_voltage_v:6.3g} {dead[0]:>14s} {dead[1]:>18s} {dead[2]:>6s} '
                     f'{line.dead_time_s.flag:20s} {flow[0]:>17s} {flow[1]:>18s} {flow[2]:>6s}'
                     f'  {line.static_flow_kg_per_s.flag}')
    lines += ['', f'small pulses at {voltage_v:g} V, {pressure_pa / 1e5:g} bar abs (short of the '
              'dead-time line):',
              f'{"width [ms]":>10s} {"mass [mg]":>10s} {"95 % interval":>20s} {"+-%":>6s}  flag']
    for p in tables.pulses:
        if p.on_the_line or p.inlet_pressure_pa != pressure_pa \
                or p.supply_voltage_v != voltage_v:
            continue
        mass = _text(p.injected_mass_kg, 1e6)
        lines.append(f'{p.pulse_width_s * 1e3:10.4g} {mass[0]:>10s} {mass[1]:>20s} '
                     f'{mass[2]:>6s}  {p.injected_mass_kg.flag}')
    return '\n'.join(lines)


def plot_interval_tables(tables: IntervalTables, path: Path, pressure_pa: float,
                         title: str = '') -> Path:
    """Dead time against voltage (a band per rail pressure) and the small-pulse masses against
    width at ``pressure_pa`` (a band per voltage), the need dotted around each."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 5.2))
    need = tables.need_rel
    for pressure in sorted({x.inlet_pressure_pa for x in tables.lines}):
        group = [x.dead_time_s for x in tables.lines if x.inlet_pressure_pa == pressure]
        volts = [x.supply_voltage_v for x in tables.lines if x.inlet_pressure_pa == pressure]
        _band(left, volts, group, 1e3, need, f'{pressure / 1e5:g} bar abs')
    left.set(xlabel='supply voltage [V]', ylabel='dead time [ms]',
             title='dead time with its 95 % interval (dotted: the need)')
    voltages = sorted({p.supply_voltage_v for p in tables.pulses})
    for volts in voltages[::max(1, len(voltages) // 4)]:
        group = [p for p in tables.pulses if p.supply_voltage_v == volts
                 and p.inlet_pressure_pa == pressure_pa and not p.on_the_line]
        _band(right, [p.pulse_width_s * 1e3 for p in group],
              [p.injected_mass_kg for p in group], 1e6, need, f'{volts:g} V')
    right.set(xlabel='pulse width [ms]', ylabel='injected mass [mg]',
              title=f'small pulses at {pressure_pa / 1e5:g} bar abs, 95 % intervals')
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _band(ax, x: Sequence[float], intervals: Sequence[Interval], factor: float, need: float,
          label: str) -> None:
    keep = [(xi, iv) for xi, iv in zip(x, intervals, strict=True)
            if iv.value is not None and iv.ci95 is not None]
    if not keep:
        return
    xs = np.array([k[0] for k in keep])
    value = np.array([k[1].value for k in keep]) * factor
    lo = np.array([k[1].ci95[0] for k in keep]) * factor
    hi = np.array([k[1].ci95[1] for k in keep]) * factor
    (line,) = ax.plot(xs, value, '.-', label=label)
    ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.22, lw=0)
    for sign in (-1.0, 1.0):
        ax.plot(xs, value * (1.0 + sign * need), ':', color=line.get_color(), lw=0.9)
