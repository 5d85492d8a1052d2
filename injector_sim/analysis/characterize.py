"""Injector characterization: the sweeps and tables an ECU calibration is built from.

For each supply voltage and rail pressure, injected mass against pulse width; a straight line
through the long pulses (plunger held open) gives the static flow (slope) and the dead time
(where the line crosses zero mass). Short pulses fall off that line: the small-pulse
non-linearity. Exported as a rusEFI-style battery-voltage lag table (8 bins) and a
Speeduino-style opening time with voltage-correction bins (6 bins, percent of the opening time).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.params import InjectorParams

DEFAULT_WIDTHS_S = tuple(np.round(np.concatenate([
    np.arange(0.5e-3, 6e-3, 0.25e-3), np.arange(6e-3, 20.1e-3, 1e-3)]), 9))
DEFAULT_VOLTAGES_V = (8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0)
DEFAULT_INLET_PRESSURES_PA = (1.5e5, 2e5, 2.5e5, 3e5)
RUSEFI_VOLTAGE_BINS_V = (8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0)
SPEEDUINO_VOLTAGE_BINS_V = (8.0, 10.0, 12.0, 13.0, 14.0, 16.0)


@dataclass(frozen=True)
class PulseRow:
    supply_voltage_v: float
    inlet_pressure_pa: float
    pulse_width_s: float
    injected_mass_kg: float
    opening_delay_s: float | None
    full_open_s: float | None
    full_close_s: float | None


@dataclass(frozen=True)
class LineFit:
    supply_voltage_v: float
    inlet_pressure_pa: float
    static_flow_kg_per_s: float
    dead_time_s: float
    full_open_s: float | None
    full_close_s: float | None
    shortest_linear_width_s: float


PARALLEL_MIN_PULSES = 200
"""Below this many pulses a sweep runs in this process: starting workers costs more."""


SETTLE_S = 0.03
"""Each pulse is run this long past its end: the plunger has seated and the current decayed."""


def _operating_point(base: InjectorParams, voltage_v: float, pressure_pa: float,
                     widths_s: Sequence[float], cache_size: int | None = None) -> list[PulseRow]:
    """One pulse from rest per width at one supply voltage and rail pressure: events only,
    through the compiled automaton (the paper's model's trajectory memo shared by the
    widths); the stepper's reports."""
    params = base.replace(supply_voltage_v=voltage_v, inlet_pressure_pa=pressure_pa)
    options = {} if cache_size is None else {'cache_size': cache_size}
    automaton = CompiledAutomaton(params, **options)
    rows = []
    for width in widths_s:
        (report,) = automaton.run([(0.0, float(width))], [float(width) + SETTLE_S]).reports
        rows.append(PulseRow(voltage_v, pressure_pa, float(width), report.injected_mass_kg,
                             report.opening_delay_s, report.full_open_s, report.full_close_s))
    return rows


def sweep(base: InjectorParams, widths_s: Sequence[float] = DEFAULT_WIDTHS_S,
          voltages_v: Sequence[float] = DEFAULT_VOLTAGES_V,
          inlet_pressures_pa: Sequence[float] = DEFAULT_INLET_PRESSURES_PA,
          progress: Callable[[int, int], None] | None = None,
          jobs: int | None = None, cache_size: int | None = None) -> list[PulseRow]:
    """One pulse from rest per (voltage, pressure, width), in that nesting (pressure outermost).

    ``jobs`` worker processes share the operating points (default: every core, once the sweep
    is big enough to pay for starting them); the rows are the same, in the same order, for any
    number of jobs. ``progress(done, total)`` is called as operating points finish.
    ``cache_size``: the trajectory cache of each operating point's model (default: the
    model's; 0: none, for benchmarks; the rows are the same)."""
    points = [(float(v), float(p)) for p in inlet_pressures_pa for v in voltages_v]
    widths = [float(w) for w in widths_s]
    total = len(points) * len(widths)
    if jobs is None:
        jobs = (os.cpu_count() or 1) if total >= PARALLEL_MIN_PULSES else 1
    results: list[list[PulseRow] | None] = [None] * len(points)
    done = 0
    if jobs <= 1 or len(points) == 1:
        for k, (voltage, pressure) in enumerate(points):
            results[k] = _operating_point(base, voltage, pressure, widths, cache_size)
            done += len(widths)
            if progress is not None:
                progress(done, total)
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(points))) as pool:
            futures = {pool.submit(_operating_point, base, voltage, pressure, widths,
                                   cache_size): k
                       for k, (voltage, pressure) in enumerate(points)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                done += len(widths)
                if progress is not None:
                    progress(done, total)
    return [row for rows in results for row in rows]


def fit_lines(rows: Sequence[PulseRow]) -> list[LineFit]:
    """Least-squares line through the pulses that reach the stop and stay there at least 1 ms
    (and close from it): mass = static_flow * (width - dead_time)."""
    fits = []
    keys = sorted({(r.supply_voltage_v, r.inlet_pressure_pa) for r in rows})
    for voltage, pressure in keys:
        group = [r for r in rows if (r.supply_voltage_v, r.inlet_pressure_pa) == (voltage,
                                                                                  pressure)]
        linear = [r for r in group if r.full_open_s is not None
                  and r.pulse_width_s >= r.full_open_s + 1e-3 and r.full_close_s is not None]
        if len(linear) < 2:
            continue
        widths = np.array([r.pulse_width_s for r in linear])
        masses = np.array([r.injected_mass_kg for r in linear])
        slope, intercept = np.polyfit(widths, masses, 1)
        opening = next(r for r in linear)
        fits.append(LineFit(voltage, pressure, float(slope), float(-intercept / slope),
                            opening.full_open_s, opening.full_close_s, float(widths.min())))
    return fits


def _interpolate(fits: Sequence[LineFit], pressure: float, bins: Sequence[float]) -> list[float]:
    chosen = sorted((f.supply_voltage_v, f.dead_time_s) for f in fits
                    if f.inlet_pressure_pa == pressure)
    if len(chosen) < 2:
        return [math.nan] * len(bins)
    volts, dead = zip(*chosen, strict=True)
    return [float(np.interp(v, volts, dead, left=math.nan, right=math.nan)) for v in bins]


def rusefi_battery_lag_table(fits: Sequence[LineFit], pressure: float,
                             bins: Sequence[float] = RUSEFI_VOLTAGE_BINS_V
                             ) -> list[tuple[float, float]]:
    """(battery voltage [V], injector lag [ms]) rows; NaN where the injector cannot open."""
    return [(v, d * 1e3) for v, d in zip(bins, _interpolate(fits, pressure, bins), strict=True)]


def speeduino_opening_table(fits: Sequence[LineFit], pressure: float,
                            reference_voltage_v: float = 13.0,
                            bins: Sequence[float] = SPEEDUINO_VOLTAGE_BINS_V
                            ) -> tuple[float, list[tuple[float, float]]]:
    """(injector opening time [ms] at the reference voltage, [(voltage, correction %)])."""
    (reference,) = _interpolate(fits, pressure, [reference_voltage_v])
    values = _interpolate(fits, pressure, bins)
    return reference * 1e3, [(v, 100.0 * d / reference) for v, d in zip(bins, values,
                                                                         strict=True)]


def write_outputs(rows: Sequence[PulseRow], fits: Sequence[LineFit], out_dir: Path,
                  nominal_pressure_pa: float) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    path = out_dir / 'pulses.csv'
    with path.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['supply_voltage_v', 'inlet_pressure_pa', 'pulse_width_s',
                         'injected_mass_kg', 'opening_delay_s', 'full_open_s', 'full_close_s'])
        for r in rows:
            writer.writerow([r.supply_voltage_v, r.inlet_pressure_pa, r.pulse_width_s,
                             f'{r.injected_mass_kg:.6e}', _blank(r.opening_delay_s),
                             _blank(r.full_open_s), _blank(r.full_close_s)])
    written.append(path)
    path = out_dir / 'characteristic.csv'
    with path.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['supply_voltage_v', 'inlet_pressure_pa', 'static_flow_kg_per_s',
                         'dead_time_s', 'full_open_s', 'full_close_s'])
        for f in fits:
            writer.writerow([f.supply_voltage_v, f.inlet_pressure_pa,
                             f'{f.static_flow_kg_per_s:.6e}', f'{f.dead_time_s:.6e}',
                             _blank(f.full_open_s), _blank(f.full_close_s)])
    written.append(path)
    path = out_dir / 'rusefi_battery_lag.csv'
    pressures = sorted({f.inlet_pressure_pa for f in fits})
    with path.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['battery_voltage_v'] + [f'lag_ms_at_{p / 1e3:g}kPa' for p in pressures])
        tables = [rusefi_battery_lag_table(fits, p) for p in pressures]
        for k, voltage in enumerate(RUSEFI_VOLTAGE_BINS_V):
            writer.writerow([voltage] + [f'{t[k][1]:.3f}' for t in tables])
    written.append(path)
    path = out_dir / 'speeduino_injector.csv'
    opening_ms, corrections = speeduino_opening_table(fits, nominal_pressure_pa)
    with path.open('w', newline='') as handle:
        handle.write(f'# Speeduino-style injector settings, rail {nominal_pressure_pa / 1e3:g} '
                     'kPa abs; injOpen at 13 V, injBatRates in percent of it\n')
        writer = csv.writer(handle)
        writer.writerow(['injOpen_ms', f'{opening_ms:.3f}'])
        writer.writerow(['brvBins_v', 'injBatRates_percent'])
        for voltage, percent in corrections:
            writer.writerow([voltage, f'{percent:.1f}'])
    written.append(path)
    written.append(plot_characteristic(rows, fits, out_dir / 'characteristic.png',
                                       nominal_pressure_pa))
    return written


def _blank(value: float | None) -> str:
    return '' if value is None else f'{value:.6e}'


def plot_characteristic(rows: Sequence[PulseRow], fits: Sequence[LineFit], path: Path,
                        nominal_pressure_pa: float) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax = axes[0, 0]
    for voltage in sorted({r.supply_voltage_v for r in rows})[::2]:
        group = [r for r in rows if r.supply_voltage_v == voltage
                 and r.inlet_pressure_pa == nominal_pressure_pa]
        ax.plot([r.pulse_width_s * 1e3 for r in group],
                [r.injected_mass_kg * 1e6 for r in group], '.-', label=f'{voltage:g} V')
    ax.set(xlabel='pulse width [ms]', ylabel='injected mass [mg]',
           title=f'mass vs pulse width at {nominal_pressure_pa / 1e5:g} bar abs')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    for voltage in sorted({r.supply_voltage_v for r in rows})[::2]:
        group = [r for r in rows if r.supply_voltage_v == voltage
                 and r.inlet_pressure_pa == nominal_pressure_pa and r.pulse_width_s <= 6e-3]
        fit = [f for f in fits if f.supply_voltage_v == voltage
               and f.inlet_pressure_pa == nominal_pressure_pa]
        line = ax.plot([r.pulse_width_s * 1e3 for r in group],
                       [r.injected_mass_kg * 1e6 for r in group], '.-', label=f'{voltage:g} V')
        if fit:
            w = np.linspace(fit[0].dead_time_s, 6e-3, 20)
            ax.plot(w * 1e3, fit[0].static_flow_kg_per_s * (w - fit[0].dead_time_s) * 1e6, '--',
                    color=line[0].get_color(), lw=0.8)
    ax.set(xlabel='pulse width [ms]', ylabel='injected mass [mg]',
           title='small pulses against the linear fit (dashed)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    for pressure in sorted({f.inlet_pressure_pa for f in fits}):
        group = [f for f in fits if f.inlet_pressure_pa == pressure]
        ax.plot([f.supply_voltage_v for f in group], [f.dead_time_s * 1e3 for f in group], 'o-',
                label=f'{pressure / 1e5:g} bar abs')
    ax.set(xlabel='supply voltage [V]', ylabel='dead time [ms]', title='dead time vs voltage')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    group = [f for f in fits if f.inlet_pressure_pa == nominal_pressure_pa]
    ax.plot([f.supply_voltage_v for f in group], [f.full_open_s * 1e3 for f in group], 'o-',
            label='full opening (from pulse start)')
    ax.plot([f.supply_voltage_v for f in group], [f.full_close_s * 1e3 for f in group], 's-',
            label='full closing (from pulse end)')
    ax.set(xlabel='supply voltage [V]', ylabel='time [ms]',
           title='opening and closing times vs voltage')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
