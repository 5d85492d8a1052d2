"""Identification: fit model parameters to what is known of an injector.

Two layers:

* The paper's own identification of what it leaves open, L(0) and the seat pressure force
  (:func:`identify`). The paper gives dL/dx (Eq. 9) but not L itself (Fig. 3 is not in the
  text), and read literally its Eq. 5 seat force (A1 p1 + A2 p2 = 7.77 N) plus the spring preload
  exceeds the largest electromagnetic force on the seat (1/2 (U/R)^2 dL/dx(0) = 7.92 N at 12 V,
  3 ohm): the injector would never open. Both are fitted to the paper's reported opening delay
  (2.17 ms) and opening time (1.30 ms), with the seat force written as
  ``seat_area_m2 * (p1 - p2)``. The opening delay has a closed form in L(0) for a given seat
  force (RL current rise to the breakaway current), so the fit is a one-dimensional root search
  over the seat area.
* The generic engine behind ``python -m injector_sim identify`` (:func:`fit_problem`,
  :func:`analyse`): bounded least squares (``scipy.optimize.least_squares``, trust region
  reflective) over the model's own simulation, in scaled parameters, from several starts;
  uncertainty from the Jacobian at the solution (covariance (J^T J)^-1 of the weighted
  residuals, scaled by the residual variance), correlations and the flat directions of its SVD.
  A problem (a datasheet, :mod:`injector_sim.analysis.datasheet`, or measured traces,
  :mod:`injector_sim.analysis.trace_fit`) supplies weighted residuals for a parameter set; the
  engine knows nothing else of it, and any numeric ``InjectorParams`` field can be freed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.optimize import brentq, least_squares

from injector_sim.errors import InputError
from injector_sim.model.automaton.compiled_automaton import pulse_report
from injector_sim.model.elements import physics
from injector_sim.model.params import InjectorParams, ParameterError

PAPER_OPENING_DELAY_S = 2.17e-3
"""Sec. 5, t_ro."""
PAPER_OPENING_TIME_S = 1.30e-3
"""Sec. 5, t_o."""
PAPER_FULL_OPEN_S = 3.47e-3
"""Sec. 5 and Table 3, t_fo."""
PAPER_FULL_CLOSE_S = 2.15e-3
"""Sec. 5 and Table 3, t_fc (from the end of the 5 ms pulse)."""
MANUFACTURER_OPENING_S = 3.4e-3
"""Table 1 and Table 3."""
MANUFACTURER_CLOSING_S = 2.2e-3
"""Table 1 and Table 3."""
PAPER_PULSE_WIDTH_S = 5e-3
"""Table 2, t_inj."""


@dataclass(frozen=True)
class Identification:
    inductance_at_seat_h: float
    seat_area_m2: float
    seat_pressure_force_n: float
    opening_delay_s: float
    opening_time_s: float
    full_close_s: float


def inductance_for_delay(p: InjectorParams, delay_s: float) -> float:
    """L(0) that makes the seated RL current reach the breakaway current after ``delay_s``."""
    final_a = p.supply_voltage_v / p.coil_resistance_ohm
    breakaway_a = physics.breakaway_current_a(p)
    if breakaway_a >= final_a:
        raise ValueError(f'breakaway current {breakaway_a:.3f} A >= U/R = {final_a:.3f} A: '
                         'the injector cannot open')
    return p.coil_resistance_ohm * delay_s / math.log(final_a / (final_a - breakaway_a))


def pulse_times(p: InjectorParams, width_s: float = PAPER_PULSE_WIDTH_S):
    """The report of one pulse from rest (the compiled automaton's, the stepper's numbers)."""
    return pulse_report(p, width_s, width_s + 0.02)


def identify(base: InjectorParams | None = None, delay_s: float = PAPER_OPENING_DELAY_S,
             opening_s: float = PAPER_OPENING_TIME_S) -> Identification:
    """Fit seat area and L(0) so that the 5 ms pulse opens after ``delay_s`` in ``opening_s``."""
    base = base or InjectorParams()
    dp = base.inlet_pressure_pa - base.manifold_pressure_pa

    def with_area(area_m2: float) -> InjectorParams:
        p = base.replace(seat_area_m2=area_m2)
        return p.replace(inductance_at_seat_h=inductance_for_delay(p, delay_s))

    def residual(area_m2: float) -> float:
        return pulse_times(with_area(area_m2)).opening_time_s - opening_s

    area = brentq(residual, 0.0, 3.0 / dp, xtol=1e-13)
    p = with_area(area)
    report = pulse_times(p)
    return Identification(p.inductance_at_seat_h, area, p.seat_pressure_force_n,
                          report.opening_delay_s, report.opening_time_s, report.full_close_s)


# ---------------------------------------------------------------------------------------------
# The generic engine: free parameters, multistart bounded least squares, uncertainty.

DEFAULT_RANGE_FACTOR = 4.0
"""Default bounds of a positive parameter: start value / 4 to start value x 4 (within the
schema's range); of a signed one: start value +- 3 |start value|."""
CI_Z = 1.959963984540054
"""Two-sided 95 % quantile of the normal distribution."""
DETERMINED_HALF_WIDTH = 0.10
"""A parameter is *determined* when its 95 % interval is within +-10 % (relative)."""
WEAK_HALF_WIDTH = 0.50
"""... *weakly determined* within +-50 %, else *not determined*."""
FLAT_SIGMA = 0.05
"""A parameter combination (right singular vector) is reported as flat when the data let it
move by more than 5 % (one standard deviation, relative units)."""
NULL_RCOND = 1e-10
"""Singular values below this fraction of the largest: the data do not depend on that
combination at all."""
_LARGEST_EXP_ARGUMENT = 700.0
"""A log-scaled interval half-width beyond which exp overflows: the interval is then the
parameter's bounds, as for a direction the data do not see at all."""
SCREENING = 8
"""Random start candidates drawn per random start; the best by chi^2 are used."""
_PENALTY = 1e3
"""Residual of a parameter set the schema refuses (a start or step outside what is allowed)."""


class IdentificationError(InputError):
    """Data that cannot be identified from, or a free set the data cannot determine."""


def numeric_fields(params: InjectorParams) -> dict[str, dataclasses.Field]:
    """The fields of ``params`` (any InjectorParams, extended or not) that hold numbers."""
    return {f.name: f for f in dataclasses.fields(params) if 'choices' not in f.metadata
            and isinstance(getattr(params, f.name), int | float)
            and not isinstance(getattr(params, f.name), bool)}


def resolve_field(key: str, names: Iterable[str], what: str) -> str:
    """The field ``key`` names: itself, or the one field it is the unit-less start of
    (``coil_resistance`` -> ``coil_resistance_ohm``)."""
    names = list(names)
    if key in names:
        return key
    candidates = [n for n in names if n.startswith(key + '_')]
    if len(candidates) == 1:
        return candidates[0]
    if candidates:
        raise IdentificationError(f'{what}: {key!r} is ambiguous: ' + ', '.join(candidates))
    close = difflib.get_close_matches(key, names, n=3)
    hint = f' (did you mean {" or ".join(map(repr, close))}?)' if close else ''
    raise IdentificationError(f'{what}: unknown parameter {key!r}{hint}')


@dataclass(frozen=True)
class FreeParameter:
    """A fitted parameter and its scaling: ``z = ln(value / scale)`` (positive parameters) or
    ``z = value / scale``, so that a unit step in z is a relative change."""

    name: str
    unit: str
    lower: float
    upper: float
    scale: float
    log: bool

    def to_z(self, value: float) -> float:
        return math.log(value / self.scale) if self.log else value / self.scale

    def from_z(self, z: float) -> float:
        return self.scale * math.exp(z) if self.log else z * self.scale

    @property
    def z_bounds(self) -> tuple[float, float]:
        return self.to_z(self.lower), self.to_z(self.upper)


def free_parameters(base: InjectorParams, names: Sequence[str],
                    bounds: Mapping[str, tuple[float, float]] | None = None
                    ) -> list[FreeParameter]:
    """Free parameters ``names`` (field names or their unit-less starts) with ``bounds``
    (field -> (lower, upper) in SI units) or the default bounds around ``base``."""
    fields = numeric_fields(base)
    chosen: dict[str, tuple[float, float] | None] = {}
    for raw in names:
        name = resolve_field(raw, fields, '--free')
        if name in chosen:
            raise IdentificationError(f'--free: {name} is given twice')
        chosen[name] = None
    for raw, pair in (bounds or {}).items():
        name = resolve_field(raw, fields, '--bounds')
        if name not in chosen:
            raise IdentificationError(f'--bounds: {name} is not a free parameter (--free)')
        chosen[name] = pair
    if not chosen:
        raise IdentificationError('no free parameters')
    free = []
    for name, pair in chosen.items():
        meta = fields[name].metadata
        start = float(getattr(base, name))
        low_meta, high_meta = meta.get('minimum'), meta.get('maximum')
        if pair is None:
            if start > 0.0 and low_meta is not None and low_meta >= 0.0:
                lower, upper = start / DEFAULT_RANGE_FACTOR, start * DEFAULT_RANGE_FACTOR
            else:
                span = 3.0 * abs(start) or 1.0
                lower, upper = start - span, start + span
            if low_meta is not None:
                lower = max(lower, low_meta)
            if high_meta is not None:
                upper = min(upper, high_meta)
        else:
            lower, upper = (float(v) for v in pair)
            if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
                raise IdentificationError(f'--bounds {name}: expected lower < upper, got '
                                          f'{lower!r}:{upper!r}')
            if low_meta is not None and (lower < low_meta or (
                    lower == low_meta and meta.get('exclusive_minimum', True))):
                raise IdentificationError(
                    f'--bounds {name}: lower bound {lower!r} is not allowed (the parameter must '
                    f'be {">" if meta.get("exclusive_minimum", True) else ">="} {low_meta:g})')
            if high_meta is not None and upper > high_meta:
                raise IdentificationError(f'--bounds {name}: upper bound {upper!r} exceeds the '
                                          f'allowed maximum {high_meta:g}')
        log = lower > 0.0
        if log:
            scale = start if lower <= start <= upper else math.sqrt(lower * upper)
        else:
            scale = max(abs(start), abs(lower), abs(upper)) or 1.0
        free.append(FreeParameter(name, meta.get('unit', ''), lower, upper, scale, log))
    return free


def parse_bounds(text: str, base: InjectorParams) -> dict[str, tuple[float, float]]:
    """``'name=lo:hi,name=lo:hi'`` with numbers in SI or with units (``'1mH:30mH'``)."""
    from injector_sim.analysis.units import UnitError, to_si

    fields = numeric_fields(base)
    result: dict[str, tuple[float, float]] = {}
    for item in (part.strip() for part in text.split(',')):
        if not item:
            continue
        key, sep, span = item.partition('=')
        low_text, sep2, high_text = span.partition(':')
        if not sep or not sep2:
            raise IdentificationError(f'--bounds: {item!r}: expected NAME=LOWER:UPPER')
        name = resolve_field(key.strip(), fields, '--bounds')
        unit = fields[name].metadata.get('unit', '')
        try:
            result[name] = tuple(to_si(v.strip(), unit, f'--bounds {name}', default_unit=unit)
                                 for v in (low_text, high_text))
        except UnitError as error:
            raise IdentificationError(str(error)) from None
    return result


class Problem(Protocol):
    """What the engine fits: weighted residuals (residual / tolerance or / noise) of a
    parameter set. ``scale_mode`` is ``'always'`` (noise estimated from the data: scale the
    covariance by the residual variance), ``'inflate'`` (tolerances given: scale only when
    the residuals exceed them) or ``'none'`` (see :func:`analyse`)."""

    scale_mode: str

    def residuals(self, params: InjectorParams) -> np.ndarray: ...


@dataclass
class StartResult:
    start: dict[str, float]
    estimate: dict[str, float]
    cost: float
    evaluations: int
    message: str


@dataclass
class FitResult:
    base: InjectorParams
    params: InjectorParams
    free: list[FreeParameter]
    z: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    cost: float
    """Sum of squared weighted residuals (chi-square)."""
    starts: list[StartResult]
    evaluations: int
    seconds: float


def _apply(base: InjectorParams, free: Sequence[FreeParameter], z: Sequence[float]
           ) -> InjectorParams:
    return base.replace(**{f.name: f.from_z(float(v)) for f, v in zip(free, z, strict=True)})


def _inside(free: Sequence[FreeParameter], z: np.ndarray) -> np.ndarray:
    low = np.array([f.z_bounds[0] for f in free])
    high = np.array([f.z_bounds[1] for f in free])
    margin = 1e-6 * (high - low)
    return np.clip(z, low + margin, high - margin)


class _Objective:
    """Residuals of z, counted; a parameter set the schema refuses gets a large residual."""

    def __init__(self, problem: Problem, base: InjectorParams, free: Sequence[FreeParameter]):
        self.problem, self.base, self.free = problem, base, list(free)
        self.evaluations = 0
        self.size: int | None = None

    def __call__(self, z: np.ndarray) -> np.ndarray:
        self.evaluations += 1
        try:
            r = np.asarray(self.problem.residuals(_apply(self.base, self.free, z)), dtype=float)
        except ParameterError:
            if self.size is None:
                raise
            return np.full(self.size, _PENALTY)
        if self.size is None:
            self.size = r.size
        return np.where(np.isfinite(r), r, _PENALTY)

    def jacobian(self, z: np.ndarray, step: float, central: bool = True) -> np.ndarray:
        low = np.array([f.z_bounds[0] for f in self.free])
        high = np.array([f.z_bounds[1] for f in self.free])
        r0 = None
        columns = []
        for j in range(len(self.free)):
            up, down = z.copy(), z.copy()
            up[j] += step
            down[j] -= step
            if central and up[j] <= high[j] and down[j] >= low[j]:
                columns.append((self(up) - self(down)) / (2 * step))
                continue
            if r0 is None:
                r0 = self(z)
            if up[j] <= high[j]:
                columns.append((self(up) - r0) / step)
            else:
                columns.append((r0 - self(down)) / step)
        return np.column_stack(columns)


def start_points(free: Sequence[FreeParameter], base: InjectorParams, starts: int,
                 seed: int) -> list[np.ndarray]:
    """The base values first, then ``starts - 1`` points drawn (seeded) uniformly in z over
    the inner 80 % of the bounds."""
    first = _inside(free, np.array([f.to_z(float(getattr(base, f.name))) for f in free]))
    rng = np.random.default_rng(seed)
    points = [first]
    for _ in range(max(0, starts - 1)):
        low = np.array([f.z_bounds[0] for f in free])
        high = np.array([f.z_bounds[1] for f in free])
        points.append(low + (high - low) * rng.uniform(0.1, 0.9, len(free)))
    return points


def independent_parameters(problem: Problem, base: InjectorParams,
                           free: Sequence[FreeParameter], *, seed: int = 0,
                           step: float = 1e-3) -> list[str]:
    """Free parameters no residual depends on, at the start point and at a second (seeded)
    point: nothing in the data can determine them."""
    objective = _Objective(problem, base, free)
    points = start_points(free, base, 2, seed)
    suspects = None
    for z in points:
        try:
            jac = objective.jacobian(z, step, central=False)
        except ParameterError:
            continue
        zero = {f.name for f, col in zip(free, jac.T, strict=True)
                if not np.any(np.abs(col) > 1e-12)}
        suspects = zero if suspects is None else suspects & zero
        if not suspects:
            break
    return [f.name for f in free if suspects and f.name in suspects]


def fit_problem(problem: Problem, base: InjectorParams, free: Sequence[FreeParameter], *,
                starts: int = 4, seed: int = 0, diff_step: float = 1e-4,
                max_nfev: int = 40, jacobian_step: float = 1e-4,
                progress: Callable[[int, int, float], None] | None = None) -> FitResult:
    """Bounded least squares of ``problem``'s residuals over ``free``, from ``starts`` starts
    (the base values and the best of seeded random points, screened); the best is kept and its
    Jacobian is taken by central differences (step ``jacobian_step`` in z, i.e. 0.01 %
    relative)."""
    started = time.perf_counter()
    free = list(free)
    objective = _Objective(problem, base, free)
    candidates = start_points(free, base, 1 + SCREENING * (starts - 1), seed)
    try:
        objective(candidates[0])
    except ParameterError as error:
        raise IdentificationError(f'the start parameters are not valid: {error}') from None
    # Screened random starts: of SCREENING times as many random points as needed, the ones
    # the data like best (one evaluation each), so no start is wasted where, say, the model
    # injector cannot open at all.
    screened = sorted(candidates[1:], key=lambda z: float(np.sum(objective(z) ** 2)))
    points = [candidates[0], *screened[:starts - 1]]
    low = np.array([f.z_bounds[0] for f in free])
    high = np.array([f.z_bounds[1] for f in free])
    results: list[StartResult] = []
    best = None
    for k, z0 in enumerate(points):
        solution = least_squares(objective, z0, bounds=(low, high), method='trf',
                                 diff_step=diff_step, x_scale=1.0, xtol=1e-10, ftol=1e-10,
                                 gtol=1e-10, max_nfev=max_nfev)
        cost = float(2.0 * solution.cost)
        results.append(StartResult(
            {f.name: f.from_z(v) for f, v in zip(free, z0, strict=True)},
            {f.name: f.from_z(v) for f, v in zip(free, solution.x, strict=True)},
            cost, int(solution.nfev), str(solution.message)))
        if best is None or cost < best[0]:
            best = (cost, solution.x.copy())
        if progress is not None:
            progress(k + 1, len(points), best[0])
    z = best[1]
    jacobian = objective.jacobian(z, jacobian_step)
    residuals = objective(z)
    return FitResult(base, _apply(base, free, z), free, z, residuals, jacobian,
                     float(residuals @ residuals), results, objective.evaluations,
                     time.perf_counter() - started)


@dataclass
class Estimate:
    name: str
    unit: str
    start: float
    value: float
    sigma_rel: float
    """One standard deviation in z: relative for positive parameters (inf: not determined)."""
    ci95: tuple[float, float]
    at_bound: str | None
    verdict: str


@dataclass
class FlatDirection:
    sigma_rel: float
    """How far (one standard deviation, relative units) the data let this combination move."""
    components: dict[str, float]
    """Unit vector in z: raising the first by 1 % and the others by their weight % at once."""


@dataclass
class Analysis:
    estimates: list[Estimate]
    correlation: np.ndarray
    singular_values: np.ndarray
    flat_directions: list[FlatDirection]
    residual_scale: float
    """sqrt of the factor the covariance was scaled by (residual variance or 1)."""
    dof: int


def analyse(result: FitResult, scale_mode: str = 'always',
            nuisance: tuple[np.ndarray, np.ndarray] | None = None) -> Analysis:
    """Covariance, 95 % intervals, correlations and flat directions at the solution.

    cov_z = s^2 (J^T J)^-1 with J the Jacobian of the weighted residuals in z, computed from
    the SVD J = U S V^T (so directions with S ~ 0 are infinite, not numerical noise); s^2 is
    the residual variance chi^2 / (m - p) (``scale_mode='always'``) or max(1, that)
    (``'inflate'``: tolerances are one standard deviation, and only a worse fit widens them) or
    1 (``'none'``: the residuals are already weighted by what is known of them, e.g. priors).
    ``nuisance`` = (J_e, sigma_e): quantities held fixed in the fit but known only to sigma_e
    (e.g. drive-edge instants), with J_e the Jacobian of the residuals with respect to them;
    their uncertainty is propagated: cov_z += A diag(sigma_e^2) A^T, A = J^+ J_e.
    """
    jac, r = result.jacobian, result.residuals
    m, p = jac.shape
    dof = m - p
    variance = float(r @ r) / dof if dof > 0 else 1.0
    if scale_mode == 'inflate':
        variance = max(variance, 1.0)
    elif scale_mode == 'none':
        variance = 1.0
    elif scale_mode != 'always':
        raise ValueError(f'scale_mode {scale_mode!r}')
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    s_full = np.zeros(p)
    s_full[:s.size] = s
    vt_full = vt if vt.shape[0] == p else np.linalg.svd(jac, full_matrices=True)[2]
    largest = s_full[0] if s_full.size and s_full[0] > 0 else 0.0
    null = s_full <= NULL_RCOND * largest if largest > 0 else np.ones(p, bool)
    inv = np.where(null, 0.0, 1.0 / np.where(null, 1.0, s_full) ** 2)
    cov = variance * (vt_full.T * inv) @ vt_full
    if nuisance is not None:
        jac_e, sigma_e = nuisance
        mapped = (vt_full.T * inv) @ vt_full @ jac.T @ np.asarray(jac_e)
        cov = cov + (mapped * np.asarray(sigma_e) ** 2) @ mapped.T
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    in_null = np.any(np.abs(vt_full[null]) > 1e-6, axis=0) if np.any(null) else np.zeros(p, bool)
    sigma = np.where(in_null, math.inf, sigma)
    with np.errstate(invalid='ignore', divide='ignore'):
        correlation = cov / np.outer(sigma, sigma)
    correlation = np.where(np.isfinite(correlation), correlation, np.nan)
    np.fill_diagonal(correlation, 1.0)
    flats = []
    for k in range(p):
        along = math.inf if null[k] else math.sqrt(variance) / s_full[k]
        if along > FLAT_SIGMA:
            vec = vt_full[k] * (1 if vt_full[k][np.argmax(np.abs(vt_full[k]))] > 0 else -1)
            flats.append(FlatDirection(along, {f.name: float(w) for f, w in zip(
                result.free, vec, strict=True) if abs(w) >= 0.1}))
    estimates = []
    for j, f in enumerate(result.free):
        value = f.from_z(result.z[j])
        half = CI_Z * sigma[j]
        if math.isinf(half) or (f.log and half > _LARGEST_EXP_ARGUMENT):
            ci = (f.lower, f.upper)
        elif f.log:
            ci = (value * math.exp(-half), value * math.exp(half))
        else:
            ci = (value - half * f.scale, value + half * f.scale)
        low, high = f.z_bounds
        at_bound = None
        if result.z[j] - low <= 1e-4 * (high - low):
            at_bound = 'lower'
        elif high - result.z[j] <= 1e-4 * (high - low):
            at_bound = 'upper'
        if half <= DETERMINED_HALF_WIDTH:
            verdict = 'determined'
        elif half <= WEAK_HALF_WIDTH:
            verdict = 'weak'
        else:
            verdict = 'not determined'
        if at_bound:
            verdict += f', at {at_bound} bound'
        estimates.append(Estimate(f.name, f.unit, float(getattr(result.base, f.name)), value,
                                  float(sigma[j]), ci, at_bound, verdict))
    return Analysis(estimates, correlation, s_full, flats, math.sqrt(variance), dof)


def write_outputs_atomically(out_dir: str | Path, texts: Mapping[str, str],
                             figures: Mapping[str, Callable[[Path], object]] | None = None
                             ) -> list[Path]:
    """Write ``texts`` (file name -> content) and ``figures`` (file name -> function drawing
    into the path it is given) into ``out_dir``: each to a temporary file first, renamed into
    place only once all are written, so a failure leaves nothing half-written."""
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staged: list[tuple[Path, Path]] = []
    try:
        for name, text in texts.items():
            tmp = out_dir / f'.{name}.{os.getpid()}.tmp'
            staged.append((tmp, out_dir / name))
            tmp.write_text(text)
        for name, draw in (figures or {}).items():
            path = Path(name)
            tmp = out_dir / f'.{path.stem}.{os.getpid()}.tmp{path.suffix}'
            staged.append((tmp, out_dir / name))
            draw(tmp)
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):
                out_dir.rmdir()
        raise
    for tmp, final in staged:
        os.replace(tmp, final)
    return [final for _, final in staged]
