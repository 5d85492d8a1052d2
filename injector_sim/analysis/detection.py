"""Opening detection from the coil current, as an ECU would do it from its current sense.

While the plunger moves, the back-EMF dL/dx v I (Eq. 7) takes voltage from the coil: the
current rises more slowly than the seated RL exponential, and at low voltage it even dips. When
the plunger hits the stop, v drops to zero at once and the current's slope jumps back up. Two
instants are read off a sampled current:

* **full open** (the primary "opening instant", end of the dip): the slope jump at the stop.
  The statistic D(t) = (slope of a least-squares line over [t, t + w]) - (slope over
  [t - w, t]) is largest at the kink (a jump of dI/dt; everywhere else D ~ w d2I/dt2 <= 0 for
  a rising RL current); its maximum, refined by a parabola through the three samples around
  it, is the instant. w = 100 us by default, at least 40 samples (up to 300 us: 200 us at
  200 kHz, 300 us at 100 kHz): the lines average the noise (at 5 mA rms and 1 MHz, D has
  ~20 A/s of noise against a jump of 100-600 A/s for this injector). Nothing is reported when
  the jump is below 5 times the noise of D (estimated where the plunger is surely seated).
* **motion start** (~ the opening delay): where the current departs from the seated RL
  exponential. I(t) = a - b exp(-t / tau) is fitted to the early rise (from 5 % to 35 % of the
  time to the stop: the eddy-current transient of the extended model's core is over by 5 %;
  then iterated up to the detected start), and its deficit model(t) - I(t) is fitted with
  beta (t - t_b)_+^2 + gamma (t - t_b)_+^3 + delta (t - t_b)_+^4 (all >= 0; a scan over t_b) up
  to where the deficit clearly exceeds the noise. The powers are those of a back-EMF whose
  plunger starts under a force step (the paper's seat force, released at lift-off: ^2), a force
  ramp (the face-pressure seat force, continuous in lift: ^3) and a ramp seen through the
  core's eddy-current lag (^4). The deficit starts small (the plunger starts slowly), so under
  noise the estimate is late: by up to a few hundred us on the paper's model at low rail
  pressure, by 0.2-0.8 ms on the extended one, whose deficit stays below 5 mA for the first
  ~0.9 ms of the motion (see :func:`detection_error_table` and docs/identification.md).

The "local maximum before the dip" rule often quoted for injectors does not work here: above
~9 V this injector's current never dips, only its slope falls (docs/identification.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar, nnls

from injector_sim.model.params import InjectorParams

DEFAULT_WINDOW_S = 100e-6
MIN_WINDOW_SAMPLES = 40
MAX_WINDOW_S = 300e-6
SEATED_FRACTION = 0.35
"""Share of the pulse start to full open time first taken as surely seated."""
SEATED_START_FRACTION = 0.05
"""Share of the pulse start to full open time skipped by the seated fit: the eddy-current
transient of a solid core (~75 us on the extended preset) is not an RL exponential."""
ONSET_POWERS = (2.0, 3.0, 4.0)
"""Powers of (t - t_b) in the deficit a starting plunger leaves: a force step, a force ramp,
a force ramp behind an eddy-current lag."""


@dataclass(frozen=True)
class OpeningDetection:
    pulse_start_s: float
    """Absolute instant the pulse started (voltage edge, or inferred from the current)."""
    pulse_end_s: float
    full_open_s: float | None
    """Detected stop arrival, from the pulse start (None: no kink found)."""
    motion_start_s: float | None
    """Detected start of motion, from the pulse start (None: not found)."""
    kink_a_per_s: float
    """Size of the slope jump at the stop (D at its maximum)."""
    kink_snr: float
    """Kink size over the noise of D: below 5 nothing is reported."""


EDGE_SEARCH_SAMPLES = 8
"""How far (samples) from the crossing of the trace's half level an edge's own crossing is
sought: a drive edge rises within a few samples."""


def pulse_edges(t: np.ndarray, voltage: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of each pulse: where the voltage crosses half of that pulse's own on level
    (the median over the pulse), linearly interpolated between the samples either side, each
    read as at most the on level and at least zero (a clamp's undershoot is not the switch).

    Pulses are told from the gaps by half the trace's on level. Each edge is then placed by its
    own pulse's level: a drive that switches within a sample interval leaves one sample off and
    the next on, so the crossing of half the trace's level sat at the fraction (that level /
    the pulse's level) of the interval, not at its middle; a 10 V pulse among 14 V ones was
    found 0.2 sample late at its start and 0.2 early at its end (the width 0.4 sample short).
    """
    high = float(np.percentile(voltage, 99.5))
    if not high > 0.5:
        return []
    on = voltage > high / 2.0
    changes = np.flatnonzero(on[1:] != on[:-1])
    pairs: list[tuple[int | None, int | None]] = []
    start_k = None if not on[0] else -1
    for k in changes:
        if on[k + 1]:
            start_k = int(k)
        elif start_k is not None:
            pairs.append((start_k, int(k)))
            start_k = None
    if start_k is not None:
        pairs.append((start_k, None))
    pulses = []
    for rise_k, fall_k in pairs:
        first, last = rise_k + 1, (voltage.size - 1 if fall_k is None else fall_k)
        level = float(np.median(voltage[first:last + 1]))
        start = float(t[0]) if rise_k < 0 else _crossing(t, voltage, rise_k, level, True)
        end = float(t[-1]) if fall_k is None else _crossing(t, voltage, fall_k, level, False)
        pulses.append((start, end))
    return pulses


def _crossing(t: np.ndarray, voltage: np.ndarray, k: int, level: float, rising: bool
              ) -> float:
    """The crossing of level / 2 nearest sample ``k`` (where the trace's half level was
    crossed), interpolated with both samples read within [0, level]."""
    half = level / 2.0
    lo, hi = max(0, k - EDGE_SEARCH_SAMPLES), min(voltage.size - 2, k + EDGE_SEARCH_SAMPLES)
    clipped = np.clip(voltage[lo:hi + 2], 0.0, level)
    above = clipped > half
    flips = np.flatnonzero((above[1:] != above[:-1]) & (above[1:] == rising))
    j = lo + (int(flips[np.argmin(np.abs(lo + flips - k))]) if flips.size else k - lo)
    v0, v1 = clipped[j - lo], clipped[j - lo + 1]
    frac = (half - v0) / (v1 - v0) if v1 != v0 else 0.5
    return float(t[j] + frac * (t[j + 1] - t[j]))


def _line_slopes(current: np.ndarray, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Slopes of least-squares lines over the n + 1 samples ending at / starting at each k."""
    j = np.arange(n + 1) - n / 2.0
    kernel = j / np.sum(j * j) / dt
    full = np.convolve(current, kernel[::-1], mode='valid')  # slope over current[m:m + n + 1]
    left = np.full(current.size, np.nan)
    right = np.full(current.size, np.nan)
    left[n:] = full
    right[:current.size - n] = full
    return left, right


def _seated_fit(t_rel: np.ndarray, current: np.ndarray) -> tuple[float, float, float]:
    """(a, b, tau) of a - b exp(-t / tau), least squares (tau by a bounded scalar search)."""

    def solve(tau: float):
        design = np.column_stack([np.ones_like(t_rel), -np.exp(-t_rel / tau)])
        coef, *_ = np.linalg.lstsq(design, current, rcond=None)
        return float(np.sum((design @ coef - current) ** 2)), coef

    found = minimize_scalar(lambda log_tau: solve(math.exp(log_tau))[0],
                            bounds=(math.log(1e-5), math.log(1.0)), method='bounded',
                            options={'xatol': 1e-4})
    tau = math.exp(found.x)
    coef = solve(tau)[1]
    return float(coef[0]), float(coef[1]), tau


def _motion_start(t_rel: np.ndarray, current: np.ndarray, stop_rel: float) -> float | None:
    guard = 20e-6
    seated_start = max(guard, SEATED_START_FRACTION * stop_rel)
    seated_end = SEATED_FRACTION * stop_rel
    estimate = None
    for _ in range(3):
        sel = (t_rel > seated_start) & (t_rel < seated_end)
        if np.count_nonzero(sel) < 8:
            return estimate
        a, b, tau = _seated_fit(t_rel[sel], current[sel])
        model = a - b * np.exp(-t_rel / tau)
        sigma = float(np.std(current[sel] - model[sel]))
        deficit = model - current
        window = (t_rel > guard) & (t_rel < stop_rel - guard)
        limit = max(30.0 * sigma, 0.01 * float(np.max(current[window])))
        beyond = np.flatnonzero(window & (deficit > limit))
        upper = float(t_rel[beyond[0]]) if beyond.size else stop_rel - guard
        sel = window & (t_rel <= upper)
        ts, ds = t_rel[sel], deficit[sel]
        step = max(1, ts.size // 2000)
        ts, ds = ts[::step], ds[::step]
        if ts.size < 8:
            return estimate
        best = None
        for candidate in np.linspace(seated_start, upper, 200):
            h = np.clip(ts - candidate, 0.0, None)
            _, norm = nnls(np.column_stack([h ** p for p in ONSET_POWERS]), ds)
            if best is None or norm < best[0]:
                best = (norm, candidate)
        estimate = float(best[1])
        seated_end = max(0.1 * stop_rel, estimate - 0.1 * stop_rel)
    return estimate


def detect_opening(t_s: Sequence[float], current_a: Sequence[float],
                   voltage_v: Sequence[float] | None = None, *,
                   pulse: tuple[float, float] | None = None,
                   window_s: float | None = None) -> OpeningDetection | None:
    """Detect the opening of the (first) pulse in a sampled coil current.

    ``pulse`` (start, end) [s] if known; else from the voltage edges, else from the current
    (start: a line through its rise from 2 % to 10 % of its peak, extrapolated to zero; end:
    its peak).
    ``window_s`` is w of the kink statistic; by default 100 us, widened to 40 samples (up to
    300 us) at low sample rates. Returns None when there is no pulse. Samples should be about
    uniform, >= 100 kHz.
    """
    t = np.asarray(t_s, dtype=float)
    current = np.asarray(current_a, dtype=float)
    if t.size < 16:
        return None
    dt = float(np.median(np.diff(t)))
    if pulse is None and voltage_v is not None:
        pulses = pulse_edges(t, np.asarray(voltage_v, dtype=float))
        if not pulses:
            return None
        pulse = pulses[0]
    if pulse is None:
        peak_k = int(np.argmax(current))
        peak = current[peak_k]
        if not peak > 0.0:
            return None
        rising = np.flatnonzero(current[:peak_k + 1] > 0.02 * peak)
        if rising.size == 0:
            return None
        # The early rise is nearly a straight line (U / L(0) t): fit it between 2 % and 10 %
        # of the peak and extrapolate to zero current.
        low = int(rising[0])
        high = max(low + 8, int(np.flatnonzero(current[:peak_k + 1] > 0.1 * peak)[0]))
        slope, intercept = np.polyfit(t[low:high + 1], current[low:high + 1], 1)
        start = float(-intercept / slope) if slope > 0 else float(t[low])
        pulse = (start, float(t[peak_k]))
    start, end = pulse
    if window_s is None:
        window_s = min(MAX_WINDOW_S, max(DEFAULT_WINDOW_S, MIN_WINDOW_SAMPLES * dt))
    n = max(4, int(round(window_s / dt)))
    left, right = _line_slopes(current, dt, n)
    kink = right - left
    w = n * dt
    search = (t > start + 1.5 * w) & (t < end - 1.5 * w)
    idx = np.flatnonzero(search & np.isfinite(kink))
    if idx.size < 3:
        return OpeningDetection(start, end, None, None, 0.0, 0.0)
    k = int(idx[np.argmax(kink[idx])])
    # The noise of D, from its spread where the plunger is surely seated (robust).
    seated = idx[t[idx] < start + SEATED_FRACTION * (t[k] - start)]
    spread = kink[seated] - np.median(kink[seated]) if seated.size > 8 else kink[idx]
    noise = 1.4826 * float(np.median(np.abs(spread - np.median(spread)))) or 1e-12
    snr = float(kink[k] / noise)
    if snr < 5.0 or k <= 0 or k >= t.size - 1:
        return OpeningDetection(start, end, None, None, float(kink[k]), snr)
    y0, y1, y2 = kink[k - 1], kink[k], kink[k + 1]
    curvature = y0 - 2.0 * y1 + y2
    offset = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
    stop = float(t[k] + np.clip(offset, -1.0, 1.0) * dt)
    sel = (t >= start) & (t <= stop)
    motion = _motion_start(t[sel] - start, current[sel], stop - start)
    return OpeningDetection(start, end, stop - start, motion, float(kink[k]), snr)


# --- error of the detection against the model's true instants -----------------------------------
@dataclass(frozen=True)
class DetectionRow:
    supply_voltage_v: float
    inlet_pressure_pa: float
    pulse_width_s: float
    true_opening_delay_s: float | None
    true_full_open_s: float | None
    detected_motion_start_s: float | None
    detected_full_open_s: float | None
    motion_error_s: float | None
    """Mean over the noise realisations (detected - true)."""
    full_open_error_s: float | None
    full_open_error_spread_s: float | None
    """Largest |detected - true| over the realisations."""
    true_full_close_s: float | None = None
    """From the pulse end (the report's)."""
    current_at_full_close_a: float | None = None
    """The clean coil current when the plunger seats: zero, and the current cannot show the
    full close (the drive has cut or clamped it to zero before)."""


CLOSE_RECORD_S = 6e-3
"""Record kept after the pulse end: past both presets' full close (2.1-3.6 ms after the
pulse end at 9-16 V, 5-10 ms)."""


def quantize(values: np.ndarray, full_scale: float, bits: int = 12,
             minimum: float = 0.0) -> np.ndarray:
    """An ADC of ``bits`` over [minimum, full_scale]: rounded to its step and clipped."""
    step = (full_scale - minimum) / (2 ** bits - 1)
    return np.clip(np.round((values - minimum) / step), 0, 2 ** bits - 1) * step + minimum


def detection_error_table(base: InjectorParams | None = None,
                          voltages_v: Sequence[float] = (9.0, 10.0, 12.0, 14.0, 16.0),
                          inlet_pressures_pa: Sequence[float] = (1.5e5, 2e5, 3e5, 4e5), *,
                          sample_rate_hz: float = 1e6, noise_a: float = 5e-3,
                          current_full_scale_a: float = 5.0, bits: int = 12,
                          realisations: int = 3, seed: int = 0,
                          pulse_widths_s: Sequence[float] = (10e-3,)) -> list[DetectionRow]:
    """Detect the opening of one pulse per (width, voltage, rail pressure) in the model's current,
    sampled at ``sample_rate_hz`` with Gaussian noise ``noise_a`` and a ``bits`` ADC over
    0..``current_full_scale_a`` (``realisations`` seeded draws; noise_a = 0: one clean run),
    against the pulse report's opening delay and full open."""
    from injector_sim.model.automaton.factory import stepper_for

    base = base or InjectorParams()
    rng = np.random.default_rng(seed)
    rows = []
    start = 1e-3
    conditions = [(width, pressure, voltage) for width in pulse_widths_s
                  for pressure in inlet_pressures_pa for voltage in voltages_v]
    for pulse_width_s, pressure, voltage in conditions:
        params = base.replace(supply_voltage_v=float(voltage),
                              inlet_pressure_pa=float(pressure))
        t = np.arange(0.0, start + pulse_width_s + CLOSE_RECORD_S, 1.0 / sample_rate_hz)
        stepper = stepper_for(params)
        stepper.command_pulse(start, pulse_width_s)
        clean = np.array([s.current_a for s in stepper.sample(t)])
        (report,) = stepper.finish()
        close_current = None
        if report.full_close_s is not None:
            seated_s = start + pulse_width_s + report.full_close_s
            if seated_s <= t[-1]:
                close_current = float(np.interp(seated_s, t, clean))
        motions, opens = [], []
        draws = realisations if noise_a > 0 else 1
        for _ in range(draws):
            noisy = clean + (rng.normal(0.0, noise_a, clean.size) if noise_a > 0 else 0.0)
            measured = quantize(noisy, current_full_scale_a, bits)
            found = detect_opening(t, measured, pulse=(start, start + pulse_width_s))
            motions.append(found.motion_start_s if found else None)
            opens.append(found.full_open_s if found else None)
        rows.append(_row(voltage, pressure, pulse_width_s, report, motions, opens,
                         close_current))
    return rows


def _row(voltage, pressure, width, report, motions, opens, close_current) -> DetectionRow:
    true_delay, true_open = report.opening_delay_s, report.full_open_s
    motion_err = open_err = spread = None
    detected_motion = detected_open = None
    if true_open is not None and all(v is not None for v in opens):
        errors = [v - true_open for v in opens]
        open_err = float(np.mean(errors))
        spread = float(np.max(np.abs(errors)))
        detected_open = float(np.mean(opens))
    if true_delay is not None and all(v is not None for v in motions) and motions:
        motion_err = float(np.mean([v - true_delay for v in motions]))
        detected_motion = float(np.mean(motions))
    return DetectionRow(float(voltage), float(pressure), float(width), true_delay, true_open,
                        detected_motion, detected_open, motion_err, open_err, spread,
                        report.full_close_s, close_current)


def format_detection_table(rows: Sequence[DetectionRow]) -> str:
    """Markdown table of :func:`detection_error_table` rows (times in ms, errors in us, the
    current when the plunger seats in mA)."""

    def ms(v):
        return '' if v is None else f'{v * 1e3:.3f}'

    def us(v):
        return '' if v is None else f'{v * 1e6:+.1f}'

    def ma(v):
        return '' if v is None else f'{v * 1e3:.1f}'

    lines = ['| width [ms] | U [V] | p1 [bar abs] | true delay [ms] | detected motion start [ms] '
             '| error [us] | true full open [ms] | detected full open [ms] | error [us] '
             '| worst [us] | true full close [ms] | current then [mA] |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        head = (f'| {r.pulse_width_s * 1e3:g} | {r.supply_voltage_v:g} | '
                f'{r.inlet_pressure_pa / 1e5:g} | ')
        close = f' | {ms(r.true_full_close_s)} | {ma(r.current_at_full_close_a)} |'
        if r.true_full_open_s is None:
            delay = 'does not open' if r.true_opening_delay_s is None else ms(
                r.true_opening_delay_s)
            lines.append(head + f'{delay} |  |  | stop not reached |  |  |  | ' + close[3:])
            continue
        worst = r.full_open_error_spread_s
        lines.append(
            head + f'{ms(r.true_opening_delay_s)} | {ms(r.detected_motion_start_s)} | '
            f'{us(r.motion_error_s)} | {ms(r.true_full_open_s)} | '
            f'{ms(r.detected_full_open_s)} | {us(r.full_open_error_s)} | '
            f'{"" if worst is None else f"{worst * 1e6:.1f}"}' + close)
    return '\n'.join(lines)


# --- detection beside the true instants of a simulated train -------------------------------------
DETECTION_RATE_HZ = 200e3
"""Current-sense sample rate of ``simulate --detect-opening``: a typical ECU ADC rate."""


def detect_train(params: InjectorParams, pulses: Sequence[tuple[float, float]], *,
                 sample_rate_hz: float = DETECTION_RATE_HZ, noise_a: float = 0.0,
                 current_full_scale_a: float = 5.0, bits: int = 12,
                 seed: int = 0) -> list[OpeningDetection | None]:
    """For each pulse of the train, the opening an ECU would detect from the coil current
    sampled at ``sample_rate_hz`` (with Gaussian noise ``noise_a`` and a ``bits`` ADC; 0: the
    clean current), each pulse's stretch up to the next pulse's start."""
    from injector_sim.analysis.simulate import simulate

    run = simulate(params, pulses, sample_period_s=1.0 / sample_rate_hz)
    t, current = run.trace['t_s'], run.trace['current_a']
    if noise_a > 0.0:
        current = current + np.random.default_rng(seed).normal(0.0, noise_a, current.size)
        current = quantize(current, current_full_scale_a, bits)
    ordered = sorted(pulses)
    found = []
    for k, (start, width) in enumerate(ordered):
        stop = ordered[k + 1][0] if k + 1 < len(ordered) else t[-1]
        inside = (t >= start - 0.5e-3) & (t < stop)
        found.append(detect_opening(t[inside], current[inside], pulse=(start, start + width)))
    return found
