"""Identification from measured coil traces (:mod:`injector_sim.analysis.trace_csv`): the
weighted residuals of a parameter set over the traces' pulses, and the fit's figure.

The pulses are found from the voltage edges (half each pulse's on level, interpolated); each
pulse is simulated from rest with its measured supply voltage (the mean over the pulse, ends
trimmed) and conditions. The samples are averaged into 10 us bins (less data, the noise
averaged), bins touching a drive edge are left out (the edge instant is known to half a
sample; the joint fit fits each edge's shift with the parameters,
:meth:`TraceProblem.shift_edges`), and the residual of a bin is (model - measured) / (noise /
sqrt(samples in the bin)); the noise of each channel is estimated from the data (second
differences, median absolute deviation; at least the ADC step / sqrt(12)).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.detection import detect_opening, pulse_edges
from injector_sim.analysis.identify import numeric_fields
from injector_sim.analysis.trace_csv import Trace, TraceError
from injector_sim.analysis.units import format_si
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.params import InjectorParams, ParameterError

BIN_S = 10e-6
"""Samples are averaged into bins of about this length (no averaging at <= 100 kHz)."""
REST_FRACTION = 0.03
"""Before each pulse the current must be below this share of the trace's peak current."""
MIN_PRE_TRIGGER_S = 50e-6
DEFAULT_FREE = ('coil_resistance_ohm', 'inductance_at_seat_h', 'seat_area_m2',
                'spring_stiffness_n_per_m', 'plunger_mass_kg')
"""Free parameters unless chosen."""
EDGE_BOUND_SAMPLES = 3.0
"""A fitted drive edge stays within this many sample intervals of the detected one."""


def noise_sigma(values: np.ndarray, masks: Sequence[np.ndarray] | None = None) -> float:
    """Robust noise estimate: MAD of second differences / sqrt(6) (over the stretches
    ``masks`` select, each on its own), at least the ADC step / sqrt(12) (the step taken as
    the smallest difference between distinct values)."""
    pieces = [values[m] for m in masks if np.count_nonzero(m) > 8] if masks else []
    pieces = pieces or [values]
    d2 = np.concatenate([v[2:] - 2.0 * v[1:-1] + v[:-2] for v in pieces])
    sigma = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0)
    distinct = np.unique(values)
    steps = np.diff(distinct)
    step = float(np.min(steps)) if steps.size else 0.0
    floor = max(step / math.sqrt(12.0), 1e-9 * float(np.max(np.abs(values))), 1e-15)
    return max(sigma, floor)


# --- the fit problem ----------------------------------------------------------------------------
@dataclass
class Segment:
    trace: Trace
    index: int
    t0_s: float
    """Absolute start of the segment: the model starts from rest here."""
    start_s: float
    """Pulse start relative to t0."""
    width_s: float
    conditions: dict[str, Any]
    times_s: np.ndarray
    """Bin centres relative to t0."""
    current_a: np.ndarray
    current_sigma_a: np.ndarray
    current_used: np.ndarray
    """Bins whose current enters the fit: from just before the pulse until the coil is at rest
    again (a current ADC clips the noise of a resting coil, which holds nothing to fit)."""
    lift_m: np.ndarray | None
    lift_sigma_m: np.ndarray | None
    lift_used: np.ndarray | None
    """Likewise for the lift: until the plunger rests on the seat again."""
    raw: slice

    @property
    def label(self) -> str:
        parts = [f'{self.trace.name} pulse {self.index + 1}',
                 f'{self.width_s * 1e3:.3g} ms', f'{self.conditions["supply_voltage_v"]:.3g} V']
        if 'inlet_pressure_pa' in self.conditions:
            parts.append(f'{self.conditions["inlet_pressure_pa"] / 1e5:.3g} bar')
        return ', '.join(parts)


def segments_of(trace: Trace, base: InjectorParams,
                overrides: Mapping[str, Any] | None = None) -> list[Segment]:
    """The pulses of ``trace`` as segments from rest, binned, with their conditions:
    a condition column's mean over the pulse, else the trace header, else ``overrides``."""
    t = trace.t_s
    pulses = pulse_edges(t, trace.voltage_v)
    if not pulses:
        raise TraceError(f'{trace.name}: the voltage never switches on: no pulse to identify '
                         'from')
    dt = trace.sample_interval_s
    peak = float(np.max(trace.current_a))
    # Noise from the samples inside the pulses: outside, a current ADC that cannot read below
    # zero clips the noise and would make it look smaller.
    inside_any = [(t > s + 20 * dt) & (t < e - 20 * dt) for s, e in pulses]
    sigma_i = noise_sigma(trace.current_a, inside_any)
    sigma_x = noise_sigma(trace.lift_m, inside_any) if trace.lift_m is not None else None
    per_bin = max(1, int(round(BIN_S / dt)))
    segments = []
    cursor = 0
    for k, (start, end) in enumerate(pulses):
        if start - t[0] < MIN_PRE_TRIGGER_S and k == 0:
            raise TraceError(f'{trace.name}: the trace starts {(start - t[0]) * 1e6:.0f} us '
                             f'before the first pulse: record at least '
                             f'{MIN_PRE_TRIGGER_S * 1e6:.0f} us of pre-trigger')
        if end >= t[-1] - dt:
            raise TraceError(f'{trace.name}: pulse {k + 1} is still on at the end of the trace')
        before = (t < start) & (t > start - 0.2e-3)
        rest = float(np.median(np.abs(trace.current_a[before]))) if np.any(before) else 0.0
        if rest > REST_FRACTION * peak + 5 * sigma_i:
            raise TraceError(f'{trace.name}: pulse {k + 1} starts with {rest:.3g} A in the '
                             'coil: each pulse must start from rest (leave the injector time '
                             'to close between pulses)')
        seg_end = t[-1] if k == len(pulses) - 1 else pulses[k + 1][0] - min(
            0.5e-3, 0.25 * (pulses[k + 1][0] - end))
        first = cursor
        last = int(np.searchsorted(t, seg_end, side='right'))
        count = (last - first) // per_bin * per_bin
        idx = slice(first, first + count)
        cursor = last
        tb = t[idx].reshape(-1, per_bin)
        keep = np.ones(tb.shape[0], bool)
        for edge in (start, end):
            keep &= ~((tb[:, 0] - 1.5 * dt <= edge) & (tb[:, -1] + 1.5 * dt >= edge))
        t0 = float(t[first])
        times = tb.mean(axis=1)[keep] - t0
        current = trace.current_a[idx].reshape(-1, per_bin).mean(axis=1)[keep]
        lift = lift_sigma = lift_used = None
        if trace.lift_m is not None:
            lift = trace.lift_m[idx].reshape(-1, per_bin).mean(axis=1)[keep]
            lift_sigma = np.full(lift.size, sigma_x / math.sqrt(per_bin))
            lift_used = _until_rest(times + t0, lift, start, end,
                                    REST_FRACTION * float(np.max(trace.lift_m)) + 5 * sigma_x)
        used = _until_rest(times + t0, current, start, end, REST_FRACTION * peak + 5 * sigma_i)
        inside = (t >= start) & (t <= end)
        conditions = dict(overrides or {})
        conditions.update(trace.header_conditions)
        # Means, not medians: the median of a channel whose noise dithers an ADC lands on an
        # ADC level, half a step off when the true value lies between two (14 V on a 12-bit
        # 0-20 V channel read 14.0024 V: the fitted seat area came out 9 % low).
        for name, values in trace.condition_columns.items():
            conditions[name] = float(np.mean(values[inside]))
        on = trace.voltage_v[inside]
        trim = max(1, on.size // 20)
        conditions['supply_voltage_v'] = float(np.mean(on[trim:-trim] if on.size > 2 * trim
                                                       else on))
        try:
            base.replace(**conditions)
        except ParameterError as error:
            raise TraceError(f'{trace.name} pulse {k + 1}: conditions not allowed: {error}'
                             ) from None
        segments.append(Segment(trace, k, t0, start - t0, end - start, conditions, times,
                                current, np.full(current.size, sigma_i / math.sqrt(per_bin)),
                                used, lift, lift_sigma, lift_used, slice(first, first + count)))
    return segments


def _until_rest(times: np.ndarray, values: np.ndarray, start: float, end: float,
                rest_level: float) -> np.ndarray:
    """Bins from 0.1 ms before the pulse until 0.2 ms after ``values`` is back at rest."""
    back = np.flatnonzero((times > end) & (np.abs(values) < rest_level))
    rested = times[back[0]] if back.size else times[-1]
    return (times > start - 0.1e-3) & (times <= max(rested, end) + 0.2e-3)


class TraceProblem:
    """Noise-weighted residuals of the model's current (and lift) against the measured bins of
    every pulse of every trace."""

    scale_mode = 'always'
    kind = 'trace'

    def __init__(self, traces: Sequence[Trace], base: InjectorParams,
                 overrides: Mapping[str, Any] | None = None) -> None:
        self.traces = list(traces)
        self.detected = [s for trace in self.traces for s in segments_of(trace, base, overrides)]
        """The segments at the detected drive edges; :attr:`segments` are at the fitted ones."""
        self.segments = list(self.detected)
        self.edge_shifts_s = np.zeros(2 * len(self.detected))
        """Each pulse's (start, end) shift from its detected edges (:meth:`shift_edges`)."""
        self._last: tuple[InjectorParams, list, bool] | None = None
        self._check_gaps(base)

    def _check_gaps(self, base: InjectorParams) -> None:
        """Each pulse is simulated from rest: the plunger must have closed before the next
        pulse. The current cannot tell (a collapse driver cuts it at once while the plunger
        still moves), so the start parameters' closing time is the yardstick."""
        for seg, following in zip(self.segments, self.segments[1:], strict=False):
            if following.trace is not seg.trace:
                continue
            stepper = stepper_for(base.replace(**seg.conditions))
            stepper.command_pulse(0.0, seg.width_s)
            stepper.advance_to(seg.width_s + 0.05)
            (report,) = stepper.finish()
            gap = (following.t0_s + following.start_s) - (seg.t0_s + seg.start_s + seg.width_s)
            closing = report.full_close_s
            if closing is not None and closing + 0.2e-3 > gap:
                raise TraceError(
                    f'{seg.trace.name}: pulse {following.index + 1} starts {gap * 1e3:.3g} ms '
                    f'after pulse {seg.index + 1} ends, but the plunger takes about '
                    f'{closing * 1e3:.3g} ms to close (start parameters): each pulse must '
                    'start from rest; leave a longer gap')

    def simulate(self, params: InjectorParams) -> list[tuple[np.ndarray, np.ndarray, Any]]:
        """(current, lift, report) of the model at every segment's bins."""
        return self._runs(params, reports=True)

    def _runs(self, params: InjectorParams, reports: bool
              ) -> list[tuple[np.ndarray, np.ndarray, Any]]:
        """:meth:`simulate`, the reports (a run on to the closing) only if asked: the
        residuals need the bins alone, the same numbers either way."""
        if self._last is not None and self._last[0] == params and (
                self._last[2] or not reports):
            return self._last[1]
        out = [self._run_segment(seg, params, reports) for seg in self.segments]
        self._last = (params, out, reports)
        return out

    @staticmethod
    def _run_segment(seg: Segment, params: InjectorParams, report: bool = False
                     ) -> tuple[np.ndarray, np.ndarray, Any]:
        """One segment from rest: (current, lift, its report if asked, else None); each
        segment is its own run."""
        # Without a lift channel only the bins whose current is fitted are sampled.
        wanted = seg.current_used if seg.lift_m is None else seg.current_used | seg.lift_used
        stepper = stepper_for(params.replace(**seg.conditions))
        stepper.command_pulse(seg.start_s, seg.width_s)
        samples = stepper.sample_array(seg.times_s[wanted], ('current_a', 'lift_m'))
        current = np.full(seg.times_s.size, np.nan)
        lift = np.full(seg.times_s.size, np.nan)
        current[wanted], lift[wanted] = samples.T
        if not report:
            return current, lift, None
        stepper.advance_to(max(seg.times_s[-1], seg.start_s + seg.width_s) + 0.05)
        reports = stepper.finish()
        return current, lift, reports[0] if reports else None

    def nuisance(self, params: InjectorParams) -> tuple[np.ndarray, np.ndarray]:
        """(Jacobian of the residuals with respect to each pulse's start and end instant,
        their standard deviation): an edge between two samples is known to one sample
        interval, so sigma = dt / sqrt(12)."""
        columns, sigmas = [], []
        for k, seg in enumerate(self.segments):
            step = 0.1 * seg.trace.sample_interval_s
            for edge in ('start', 'end'):
                shifted = []
                for sign in (1.0, -1.0):
                    moved = dataclasses.replace(
                        seg, start_s=seg.start_s + (sign * step if edge == 'start' else 0.0),
                        width_s=seg.width_s + sign * step * (1.0 if edge == 'end' else -1.0))
                    shifted.append(self._residuals(params, {k: moved}))
                columns.append((shifted[0] - shifted[1]) / (2.0 * step))
                sigmas.append(seg.trace.sample_interval_s / math.sqrt(12.0))
        return np.column_stack(columns), np.array(sigmas)

    def edge_prior_sigma_s(self) -> np.ndarray:
        """Prior spread of each pulse's start and end shift (the order of :meth:`nuisance`):
        one sample interval (an edge is found to within a sample)."""
        return np.repeat([seg.trace.sample_interval_s for seg in self.detected], 2)

    def shift_edges(self, shifts_s: Sequence[float]) -> None:
        """Move each pulse's (start, end) by ``shifts_s`` from its detected edges, each within
        :data:`EDGE_BOUND_SAMPLES` sample intervals."""
        bound = EDGE_BOUND_SAMPLES * self.edge_prior_sigma_s()
        shifts = np.clip(np.asarray(shifts_s, dtype=float), -bound, bound)
        self.edge_shifts_s = shifts
        self.segments = [dataclasses.replace(seg, start_s=seg.start_s + shifts[2 * k],
                                             width_s=seg.width_s + shifts[2 * k + 1]
                                             - shifts[2 * k])
                         for k, seg in enumerate(self.detected)]
        self._last = None

    def residuals(self, params: InjectorParams) -> np.ndarray:
        return self._residuals(params)

    def _residuals(self, params: InjectorParams, replaced: Mapping[int, Segment] | None = None
                   ) -> np.ndarray:
        """The residuals, with the segments of ``replaced`` (by index) in place of the
        problem's: only those are run again (each segment is its own run from rest)."""
        segments, runs = self.segments, self._runs(params, reports=False)
        if replaced:
            segments = [replaced.get(k, s) for k, s in enumerate(segments)]
            runs = [self._run_segment(s, params) if k in replaced else run
                    for k, (s, run) in enumerate(zip(segments, runs, strict=True))]
        parts = []
        for seg, (current, lift, _) in zip(segments, runs, strict=True):
            used = seg.current_used
            parts.append((current[used] - seg.current_a[used]) / seg.current_sigma_a[used])
            if seg.lift_m is not None:
                used = seg.lift_used
                parts.append((lift[used] - seg.lift_m[used]) / seg.lift_sigma_m[used])
        return np.concatenate(parts)

    def rows(self, params: InjectorParams) -> list[dict[str, Any]]:
        rows = []
        for seg, (current, lift, report) in zip(self.segments, self.simulate(params),
                                                strict=True):
            res = (current - seg.current_a)[seg.current_used]
            raw = seg.raw
            found = detect_opening(seg.trace.t_s[raw], seg.trace.current_a[raw],
                                   pulse=(seg.t0_s + seg.start_s,
                                          seg.t0_s + seg.start_s + seg.width_s))
            row = {
                'segment': seg.label, 'trace': seg.trace.name, 'pulse': seg.index + 1,
                'pulse_start_s': seg.t0_s + seg.start_s, 'pulse_width_s': seg.width_s,
                'conditions': seg.conditions, 'bins': int(np.count_nonzero(seg.current_used)),
                'current_noise_a': float(seg.current_sigma_a[0]),
                'current_rms_residual_a': float(np.sqrt(np.mean(res ** 2))),
                'current_max_residual_a': float(np.max(np.abs(res))),
                'model_opening_delay_s': getattr(report, 'opening_delay_s', None),
                'model_full_open_s': getattr(report, 'full_open_s', None),
                'model_full_close_s': getattr(report, 'full_close_s', None),
                'detected_full_open_s': found.full_open_s if found else None,
                'detected_motion_start_s': found.motion_start_s if found else None,
            }
            if seg.lift_m is not None:
                lift_res = (lift - seg.lift_m)[seg.lift_used]
                row['lift_noise_m'] = float(seg.lift_sigma_m[0])
                row['lift_rms_residual_m'] = float(np.sqrt(np.mean(lift_res ** 2)))
                row['lift_max_residual_m'] = float(np.max(np.abs(lift_res)))
            rows.append(row)
        return rows


def plot_trace_fit(problem: TraceProblem, params: InjectorParams, path: Path,
                   title: str = '', max_segments: int = 4) -> Path:
    """Per pulse: measured (binned) current and lift against the fitted model with the
    residual below (left), and a zoom on the opening with the detected and modelled
    full-open instants (right)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    segments = problem.segments[:max_segments]
    results = problem.simulate(params)[:max_segments]
    rows = problem.rows(params)[:max_segments]
    fig = plt.figure(figsize=(13, 4.4 * len(segments)))
    grid = fig.add_gridspec(2 * len(segments), 2, height_ratios=[3, 1] * len(segments),
                            width_ratios=[3, 2])
    for k, (seg, (current, lift, _), row) in enumerate(zip(segments, results, rows,
                                                            strict=True)):
        used = seg.current_used
        t_ms = (seg.times_s + seg.t0_s) * 1e3
        start_ms = (seg.t0_s + seg.start_s) * 1e3
        marks = [(row[key], style, label) for key, style, label in (
            ('detected_full_open_s', '--', 'full open detected (kink)'),
            ('model_full_open_s', ':', 'full open, fitted model')) if row[key] is not None]
        for column in (0, 1):
            ax = fig.add_subplot(grid[2 * k, column])
            ax.plot(t_ms[used], seg.current_a[used], '.', ms=2, color='0.5',
                    label='measured I (bins)')
            ax.plot(t_ms[used], current[used], '-', lw=1.2, color='tab:orange',
                    label='fitted model I')
            for instant, style, label in marks:
                ax.axvline(start_ms + instant * 1e3, color='k', ls=style, lw=1, label=label)
            ax.set_ylabel('I [A]')
            ax.grid(alpha=0.3)
            if seg.lift_m is not None:
                twin = ax.twinx()
                twin.plot(t_ms, seg.lift_m * 1e3, '.', ms=2, color='tab:olive', alpha=0.5)
                twin.plot(t_ms, lift * 1e3, '-', lw=1.2, color='tab:green')
                twin.set_ylabel('x [mm] (green)')
            if column == 0:
                ax.set_title(seg.label, fontsize=9)
                ax.legend(fontsize=7, loc='lower right')
                window = (t_ms[used][0], t_ms[used][-1])
            else:
                centre = start_ms + (marks[0][0] * 1e3 if marks else seg.width_s * 500)
                window = (centre - 0.8, centre + 0.8)
                inside = used & (t_ms >= window[0]) & (t_ms <= window[1])
                if np.any(inside):
                    low = min(seg.current_a[inside].min(), current[inside].min())
                    high = max(seg.current_a[inside].max(), current[inside].max())
                    ax.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
                ax.set_title('opening: the current kink at the stop', fontsize=9)
            ax.set_xlim(*window)
            res_ax = fig.add_subplot(grid[2 * k + 1, column], sharex=ax)
            res_ax.plot(t_ms[used], (current - seg.current_a)[used] * 1e3, '.', ms=2,
                        color='tab:red')
            res_ax.axhline(0.0, color='k', lw=0.6)
            res_ax.set_ylabel('model - meas. [mA]', fontsize=8)
            res_ax.set_xlabel('t [ms]')
            res_ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def describe_conditions(conditions: Mapping[str, Any], params: InjectorParams) -> str:
    fields = numeric_fields(params)
    parts = []
    for key, value in conditions.items():
        unit = fields[key].metadata.get('unit', '') if key in fields else ''
        parts.append(f'{key} {format_si(value, unit) if unit else value}')
    return ', '.join(parts)
