"""One fit over everything a user has: traces, datasheet and flow-bench targets, and priors.

:class:`JointProblem` stacks the weighted residuals of any number of per-source problems (a
:class:`~injector_sim.analysis.trace_fit.TraceProblem` over all traces, each pulse with its own
conditions; a :class:`~injector_sim.analysis.datasheet.DatasheetProblem` of targets with their
tolerances) and one prior residual per free parameter (:mod:`injector_sim.analysis.priors`), so
the engine's least squares (:func:`~injector_sim.analysis.identify.fit_problem`) finds the
maximum a posteriori estimate.

Without an explicit free set the data choose it (:func:`choose_by_information`): from the
Jacobian of the data at the prior, in prior-scaled coordinates, the parameters are freed greedily
by how much they would shrink the posterior (Bayesian D-optimal), while one still halves its
prior variance given those already chosen; the rest stay at their priors.

After the fit each source's weights are corrected by its own residual variance (a trace's noise
is estimated, so chi^2 / m; a datasheet's tolerances are one sigma, so max(1, chi^2 / m)), the
traces' drive edges (each pulse's start and end, fitted with the parameters in the joint MAP)
are marginalised, and the covariance is that of the posterior over the
free parameters and the held ones the data see, together (a Laplace approximation: the
Gauss-Newton Hessian of data and priors over all of them, the held ones at their prior
precision), so a measured quantity keeps its measured spread and a parameter the data do not
touch keeps its prior's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from injector_sim.analysis.identify import (
    Analysis,
    FitResult,
    FreeParameter,
    IdentificationError,
    Problem,
    analyse,
    fit_problem,
    free_parameters,
    numeric_fields,
    resolve_field,
)
from injector_sim.analysis.priors import Prior, priors_of
from injector_sim.model.params import InjectorParams, ParameterError

INFORMATION_THRESHOLD = 1.0
"""A parameter is freed when the data's information on it, in prior units and given the ones
already freed, is at least this: its posterior variance is then at most half its prior's."""
WIDENED = 1.5
"""An interval this many times the conditional one (held parameters exact) is reported as
widened by the held parameters' priors."""
MAX_AUTO_FREE = 8
"""At most this many parameters are freed by the data's choice (each costs an evaluation per
Jacobian)."""
SENSITIVITY_STEP = 1e-2
"""Finite-difference step in the engine's z (1 % relative) of the Jacobians: at the prior (what
the data see) and at the estimate (the covariance). Smaller steps see the breakaway and stop
events of the model's pulses move by less than their resolution: at 0.01 % the seat area's
column came out 4 times too small (its interval 4 times too wide)."""
JOINT_TRIALS = 16
"""At most this many evaluations of the joint objective on the way to the joint MAP
(:func:`_joint_map_step`)."""
DAMPING_START = 1e-3
"""The first step's Levenberg-Marquardt damping, relative to diag(J^T J): nearly Gauss-Newton."""
BOUND_MARGIN = 0.01
"""The steps stay this far (in z: 1 % relative) inside every bound, the schema's included, so
a prediction's gradient step (0.1 %) from the estimate is never refused."""
STEP_GAIN = 1e-3
"""No more steps once one lowers the joint objective (chi^2 with priors) by less than this."""
DATA_DETERMINED = 0.5
"""Posterior / prior sigma below this: the data determined the parameter."""
PRIOR_DETERMINED = 0.9
"""... above this: only the prior did (between: data and prior together)."""


class JointProblem:
    """Residuals of every source, then (model - prior) / sigma_prior of every free parameter."""

    scale_mode = 'none'
    kind = 'joint'

    def __init__(self, parts: Sequence[Problem], priors: Mapping[str, Prior],
                 free: Sequence[str] = ()) -> None:
        if not parts:
            raise IdentificationError('no data: give at least one --trace or --datasheet')
        self.parts = list(parts)
        self.priors = dict(priors)
        self.free = list(free)
        self.weights = [1.0] * len(self.parts)
        """Per source, 1 / sqrt(its residual variance) once the fit has set it."""

    def data_residuals(self, params: InjectorParams) -> list[np.ndarray]:
        return [np.asarray(p.residuals(params), dtype=float) for p in self.parts]

    def prior_residuals(self, params: InjectorParams) -> np.ndarray:
        return np.array([self.priors[n].residual(float(getattr(params, n))) for n in self.free])

    def residuals(self, params: InjectorParams) -> np.ndarray:
        parts = [w * r for w, r in zip(self.weights, self.data_residuals(params), strict=True)]
        return np.concatenate([*parts, self.prior_residuals(params)])

    def part_slices(self, params: InjectorParams) -> list[slice]:
        slices, start = [], 0
        for r in self.data_residuals(params):
            slices.append(slice(start, start + r.size))
            start += r.size
        return slices


def relative_step_z(f: FreeParameter, z: float) -> float:
    """The step in z that moves ``f`` by :data:`SENSITIVITY_STEP` of its value: z itself is
    relative for a positive parameter, but a signed one's z is value / scale with the scale
    the bounds' largest magnitude (4 times the start), so a unit-z step of 1 % moved the Eq. 9
    coefficients by 4 % of their value, far into their nonlinear response."""
    if f.log or z == 0.0:
        return SENSITIVITY_STEP
    return SENSITIVITY_STEP * abs(z)


def _data_jacobian(problem: JointProblem, base: InjectorParams,
                   free: Sequence[FreeParameter], *, central: bool = False
                   ) -> tuple[np.ndarray, list[str]]:
    """Jacobian of the data residuals in z at ``base``, by forward differences (what the data
    see, and the joint MAP's steps) or ``central`` ones (the posterior's: a forward difference
    of :data:`SENSITIVITY_STEP` errs by half a step's curvature in every column, which breaks
    the near-cancellation of parameters that trade against each other, so a direction the data
    hardly see comes out seen; on a round trip the truth sat at a Mahalanobis distance^2 of 26
    by forward and 7 by central columns, its chi^2 3.4 above the estimate's). A step the schema
    refuses gives a zero column (named in the second value); one past a bound is taken one-sided
    on the other side."""
    r0 = np.concatenate(problem.data_residuals(base))

    def residuals_at(f: FreeParameter, z: float) -> np.ndarray:
        return np.concatenate(problem.data_residuals(base.replace(**{f.name: f.from_z(z)})))

    columns, refused = [], []
    for f in free:
        z0 = f.to_z(float(getattr(base, f.name)))
        size = relative_step_z(f, z0)
        up_ok = z0 + size <= f.z_bounds[1]
        down_ok = z0 - size >= f.z_bounds[0]
        try:
            if central and up_ok and down_ok:
                column = (residuals_at(f, z0 + size)
                          - residuals_at(f, z0 - size)) / (2.0 * size)
            else:
                step = size if up_ok else -size
                column = (residuals_at(f, z0 + step) - r0) / step
        except ParameterError:
            refused.append(f.name)
            columns.append(np.zeros(r0.size))
            continue
        columns.append(np.where(np.isfinite(column), column, 0.0))
    return np.column_stack(columns), refused


@dataclass
class Choice:
    free: list[str]
    information: dict[str, float]
    """Per candidate: the data's information on it, in prior units, given those freed before it
    (when it was freed, or at the end for those left at their priors)."""


def choose_by_information(jacobian: np.ndarray, names: Sequence[str], prior_sigma_z: np.ndarray,
                          *, threshold: float = INFORMATION_THRESHOLD,
                          max_free: int = MAX_AUTO_FREE) -> Choice:
    """Greedy Bayesian D-optimal choice: scaled A = J diag(sigma_prior); repeatedly free the
    candidate j with the largest a_j^T (I + A_S A_S^T)^-1 a_j (the factor by which it would
    multiply det of the posterior precision, minus 1), while that is at least ``threshold``."""
    scaled = jacobian * prior_sigma_z
    chosen: list[int] = []
    information = {}
    while True:
        if chosen:
            a_s = scaled[:, chosen]
            inner = np.linalg.inv(np.eye(len(chosen)) + a_s.T @ a_s)
            projected = scaled - a_s @ (inner @ (a_s.T @ scaled))
        else:
            projected = scaled
        gains = np.einsum('ij,ij->j', scaled, projected)
        for j, name in enumerate(names):
            if j not in chosen:
                information[name] = float(gains[j])
        candidates = [j for j in range(len(names)) if j not in chosen]
        if not candidates or len(chosen) >= max_free:
            break
        best = max(candidates, key=lambda j: gains[j])
        if gains[best] < threshold:
            break
        chosen.append(best)
    return Choice([names[j] for j in chosen], information)


@dataclass
class JointOutcome:
    inputs: list[str]
    problem: JointProblem
    fit: FitResult
    analysis: Analysis
    priors: dict[str, Prior]
    """Of every fittable parameter (the free ones and those held at their priors)."""
    information: dict[str, float]
    """The data's information per candidate at the prior (prior units, see :class:`Choice`)."""
    chosen_by: str
    """'data' (the free set chosen by :func:`choose_by_information`) or 'user'."""
    notes: list[str] = field(default_factory=list)
    coupled: list[str] = field(default_factory=list)
    """Held parameters the data see: in the posterior with the free ones (:attr:`joint`)."""
    joint: Analysis | None = None
    """The posterior over the free parameters, then the coupled ones, in z (None: none coupled,
    it is :attr:`analysis`)."""
    joint_scale: np.ndarray | None = None
    """du/dz of each of :attr:`joint`'s parameters (1 for log-normal priors, else its z scale)."""
    conditional: Analysis | None = None
    """The analysis with the held parameters taken as exact: what the data and the priors of the
    free parameters alone determine."""

    @property
    def held(self) -> list[str]:
        """Parameters held at their priors (not free)."""
        free = {f.name for f in self.fit.free}
        return [n for n in self.priors if n not in free]

    def determined_by(self) -> dict[str, tuple[float, str]]:
        """Per free parameter: (posterior / prior sigma, 'data', 'data and prior' or 'prior'),
        from the posterior with the held parameters exact; ', widened by held parameters' when
        their priors make its interval more than 1.5 times as wide."""
        out = {}
        conditional = self.conditional or self.analysis
        for f, e, c in zip(self.fit.free, self.analysis.estimates, conditional.estimates,
                           strict=True):
            ratio = c.sigma_rel / self.priors[f.name].sigma_z(f)
            label = ('data' if ratio < DATA_DETERMINED else 'prior' if ratio > PRIOR_DETERMINED
                     else 'data and prior')
            if e.sigma_rel > WIDENED * c.sigma_rel:
                label += ', widened by held parameters'
            out[f.name] = (ratio, label)
        return out

    def covariance_u(self) -> tuple[list[str], np.ndarray]:
        """Posterior covariance over every fittable parameter in the priors' own coordinates
        (ln value for log-normal priors, value otherwise): the block of the free and coupled
        parameters from the joint posterior (:attr:`joint`), every other held parameter at its
        prior variance, uncorrelated."""
        names = list(self.priors)
        index = {n: k for k, n in enumerate(names)}
        cov = np.diag([self.priors[n].sigma_abs ** 2 for n in names])
        est = self.joint or self.analysis
        sigma = np.array([e.sigma_rel for e in est.estimates])
        corr = np.nan_to_num(est.correlation, nan=0.0)
        factor = (self.joint_scale if self.joint_scale is not None
                  else np.array([1.0 if f.log else f.scale for f in self.fit.free]))
        picks = [index[e.name] for e in est.estimates]
        cov[np.ix_(picks, picks)] = corr * np.outer(sigma * factor, sigma * factor)
        return names, cov


def identify_joint(base: InjectorParams, *, traces: Sequence[Any] = (),
                   datasheet: Any = None, free: Sequence[str] | None = None,
                   bounds: Mapping[str, tuple[float, float]] | None = None,
                   overrides: Mapping[str, Any] | None = None, starts: int = 1,
                   seed: int = 0, max_nfev: int = 40, max_free: int = MAX_AUTO_FREE,
                   progress: Callable[[int, int, float], None] | None = None) -> JointOutcome:
    """Fit ``traces`` (paths or :class:`~injector_sim.analysis.trace_csv.Trace`) and a
    ``datasheet`` (path or :class:`~injector_sim.analysis.datasheet.Datasheet`) together with
    the priors of ``base``; ``free`` names the free parameters, else the data choose them."""
    from injector_sim.analysis.datasheet import Datasheet, DatasheetProblem, load_datasheet
    from injector_sim.analysis.trace_csv import Trace, read_trace_csv
    from injector_sim.analysis.trace_fit import TraceProblem

    parts: list[Problem] = []
    inputs: list[str] = []
    notes: list[str] = []
    loaded = [t if isinstance(t, Trace) else read_trace_csv(t, base=base) for t in traces]
    if loaded:
        parts.append(TraceProblem(loaded, base, overrides))
        inputs += [str(t.path) if t.path else t.name for t in loaded]
        notes += [f'{t.name}: {n}' for t in loaded for n in t.notes]
    if datasheet is not None:
        sheet = datasheet if isinstance(datasheet, Datasheet) else load_datasheet(
            datasheet, base=base)
        parts.append(DatasheetProblem(sheet))
        inputs.append(str(sheet.path) if sheet.path else sheet.name)
    priors = priors_of(base)
    problem = JointProblem(parts, priors)
    fields = numeric_fields(base)
    names = list(priors)
    if free is not None:
        wanted = [resolve_field(n, fields, '--free') for n in free]
        without = [n for n in wanted if n not in priors]
        if without:
            raise IdentificationError(f'--free: {", ".join(without)} has no prior (an operating '
                                      'condition, a constant or zero): it cannot be fitted')
        for key in bounds or {}:
            if resolve_field(key, fields, '--bounds') not in wanted:
                raise IdentificationError(f'--bounds: {key} is not a free parameter (--free)')
    # Every fittable parameter is a candidate: with --free, the others are held, and those the
    # data see at the estimate enter the posterior with the free ones.
    candidates = free_parameters(base, names, {k: v for k, v in (bounds or {}).items()})
    jacobian, refused = _data_jacobian(problem, base, candidates)
    sigma_z = np.array([priors[f.name].sigma_z(f) for f in candidates])
    if free is not None:
        choice = choose_by_information(jacobian, names, sigma_z, threshold=math.inf)
        chosen_by = 'user'
        by_name = {f.name: f for f in candidates}
        chosen = [by_name[n] for n in wanted]
    else:
        choice = choose_by_information(jacobian, names, sigma_z, max_free=max_free)
        chosen_by = 'data'
        if not choice.free:
            raise IdentificationError(
                'the data cannot determine anything better than the priors: no parameter '
                'would halve its prior variance. Add data (a trace, a datasheet)')
        chosen = [f for f in candidates if f.name in choice.free]
        chosen.sort(key=lambda f: choice.free.index(f.name))
    notes += [f'{n}: a step of 1 % is not allowed by the schema here: taken as not '
              'seen by the data' for n in refused]
    problem.free = [f.name for f in chosen]
    result = fit_problem(problem, base, chosen, starts=starts, seed=seed, max_nfev=max_nfev,
                         jacobian_step=SENSITIVITY_STEP, progress=progress)
    held = [f for f in candidates if f.name not in problem.free]
    # The held parameters' data columns, once, at the free MAP: for the joint MAP steps (at unit
    # weights, before the sources' residual scales are known) and the posterior.
    held_columns = _data_jacobian(problem, result.params, held)[0] if held else None
    _, _, stacked = _joint_posterior(problem, result, held, None, held_columns)
    result, moved_by = _joint_map_step(problem, result, stacked if stacked is not None
                                       else result)
    if moved_by:
        notes.append(moved_by)
    # The fit's own Jacobian was taken at the free MAP, in unit-z steps: again at the centre
    # when the joint MAP moved it or a free parameter is signed (relative_step_z).
    result, held_columns = _posterior_jacobian(
        problem, result, held, held_columns,
        free_too=bool(moved_by) or any(not f.log for f in result.free))
    result, edges = _reweighted(problem, result)
    conditional = analyse(result, 'none', nuisance=_edge_marginal(result.jacobian, edges))
    joint, coupled, _ = _joint_posterior(problem, result, held, edges, held_columns)
    analysis = conditional if joint is None else dataclasses.replace(
        joint, estimates=joint.estimates[:len(chosen)],
        correlation=joint.correlation[:len(chosen), :len(chosen)])
    scale = np.array([1.0 if f.log else f.scale for f in [*chosen, *coupled]])
    return JointOutcome(inputs, problem, result, analysis, priors, choice.information,
                        chosen_by, notes, [f.name for f in coupled], joint, scale, conditional)


def _posterior_jacobian(problem: JointProblem, result: FitResult,
                        held: Sequence[FreeParameter], held_columns: np.ndarray | None,
                        *, free_too: bool) -> tuple[FitResult, np.ndarray | None]:
    """The posterior's data Jacobian at its centre, by central differences
    (:func:`_data_jacobian`): the columns of the held parameters the data see (those with a
    column at the free MAP), and with ``free_too`` (the joint MAP moved the centre away from
    the free MAP, where the fit's own central Jacobian was taken) the free parameters' too.
    Unweighted, as the fit's: :func:`_reweighted` weights them."""
    seen = ([k for k in range(len(held)) if np.any(held_columns[:, k] != 0.0)]
            if held and held_columns is not None else [])
    names = [*(result.free if free_too else []), *(held[k] for k in seen)]
    if not names:
        return result, held_columns
    columns, _ = _data_jacobian(problem, result.params, names, central=True)
    if free_too:
        p = len(result.free)
        jacobian = result.jacobian.copy()
        jacobian[:columns.shape[0], :] = columns[:, :p]
        result = dataclasses.replace(result, jacobian=jacobian)
        columns = columns[:, p:]
    if seen:
        held_columns = held_columns.copy()
        held_columns[:, seen] = columns
    return result, held_columns


def _joint_posterior(problem: JointProblem, result: FitResult, held: Sequence[FreeParameter],
                     edges: tuple[np.ndarray, np.ndarray] | None,
                     held_columns: np.ndarray | None
                     ) -> tuple[Analysis | None, list[FreeParameter], FitResult | None]:
    """The Laplace approximation over the free parameters and the held ones the data see, with
    those held ones: the fit's weighted Jacobian (data and free priors), the held parameters'
    data columns (``held_columns``, unweighted, from the free MAP) weighted as the sources are,
    and one prior row each (1 / sigma_prior in z), the drive edges propagated as in the fit.
    None when the data see no held parameter (the fit's analysis is the posterior). The third
    value is the stacked problem (free then coupled parameters) the posterior is taken of."""
    if not held or held_columns is None:
        return None, [], None
    priors = problem.priors
    weights = np.concatenate([np.full(r.size, w) for w, r in zip(
        problem.weights, problem.data_residuals(result.params), strict=True)])
    jac_all = held_columns * weights[:, None]
    seen = np.flatnonzero(np.any(jac_all != 0.0, axis=0))
    coupled = [held[k] for k in seen]
    if not coupled:
        return None, [], None
    m, p, h = result.residuals.size, len(result.free), len(coupled)
    jacobian = np.zeros((m + h, p + h))
    jacobian[:m, :p] = result.jacobian
    jacobian[:weights.size, p:] = jac_all[:, seen]
    jacobian[m:, p:] = np.diag([1.0 / priors[f.name].sigma_z(f) for f in coupled])
    z_held = [f.to_z(float(getattr(result.params, f.name))) for f in coupled]
    prior_held = [priors[f.name].residual(float(getattr(result.params, f.name)))
                  for f in coupled]
    stacked = dataclasses.replace(
        result, free=[*result.free, *coupled], z=np.concatenate([result.z, z_held]),
        residuals=np.concatenate([result.residuals, prior_held]), jacobian=jacobian)
    nuisance = _edge_marginal(jacobian, _stacked_nuisance(edges, h))
    return analyse(stacked, 'none', nuisance=nuisance), coupled, stacked


def _edge_marginal(jacobian: np.ndarray, edges: tuple[np.ndarray, np.ndarray] | None
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """The drive edges as fitted nuisance parameters, marginalised: with J the parameters'
    Jacobian, J_e the edges' and Sigma their prior, the edges' posterior covariance given the
    data is S = (J_e^T (I - P) J_e + Sigma^-1)^-1 (P the projection on J's columns), and the
    parameters' covariance gains J^+ J_e (S + Sigma / 12) J_e^T J^+T: passed to
    :func:`~injector_sim.analysis.identify.analyse` as (J_e L, 1) with L L^T = S + Sigma / 12.
    The Sigma / 12 (an edge's spread inside its sample interval, what was propagated before
    the edges were fitted) stays because S alone, linearised at the free MAP's Jacobian, was
    overconfident: on the extended round trip (``rarely_freed_moved``, trace + flow sheet) it
    left the full open at 9.5 V -0.79 % off against +-0.65 %."""
    if edges is None:
        return None
    jac_e, sigma_e = edges
    prior = np.asarray(sigma_e) ** 2
    u, s, _ = np.linalg.svd(jacobian, full_matrices=False)
    basis = u[:, s > 1e-10 * (s[0] if s.size else 0.0)]
    rest = jac_e - basis @ (basis.T @ jac_e)
    information = rest.T @ rest + np.diag(1.0 / prior)
    lower = np.linalg.cholesky(np.linalg.inv(information) + np.diag(prior / 12.0))
    return jac_e @ lower, np.ones(lower.shape[1])


def _stacked_nuisance(edges: tuple[np.ndarray, np.ndarray] | None, held: int
                      ) -> tuple[np.ndarray, np.ndarray] | None:
    """The drive-edge nuisance Jacobian with zero rows for the held parameters' prior rows."""
    return None if edges is None else (
        np.vstack([edges[0], np.zeros((held, edges[0].shape[1]))]), edges[1])


def _joint_cost(problem: JointProblem, params: InjectorParams, names: Sequence[str]
                ) -> tuple[float, np.ndarray]:
    """The joint objective at ``params``: the sources' weighted residuals and the prior
    residual of every one of ``names`` (free and coupled); and the data residuals."""
    data = np.concatenate([w * r for w, r in zip(
        problem.weights, problem.data_residuals(params), strict=True)])
    prior = np.array([problem.priors[n].residual(float(getattr(params, n))) for n in names])
    return float(data @ data + prior @ prior), data


def _joint_map_step(problem: JointProblem, result: FitResult, stacked: FitResult
                    ) -> tuple[FitResult, str]:
    """Levenberg-Marquardt steps of the joint objective over the free and the coupled held
    parameters together, from the free parameters' MAP (the held ones at their priors), towards
    the joint MAP (the mean of the Laplace posterior). The free MAP alone leaves the data's pull
    on the held parameters out of the centre: a quantity carried by both (the closing time: a
    freed mass and a held spring) comes out biased by what the held ones' priors had to give.
    Every step uses the Jacobian at the free MAP (the posterior's), so a trial costs one
    evaluation (at most :data:`JOINT_TRIALS`); the damping starts near Gauss-Newton
    (:data:`DAMPING_START`) and grows eightfold on a trial that does not lower the objective,
    which keeps moves along directions the linearisation gets wrong short; no more steps once
    one gains less than :data:`STEP_GAIN`. Taken at unit source weights (before the sources'
    residual scales are estimated, so a source the free MAP alone fits badly is not
    down-weighted for it). Returns the fit at the new centre (with the free MAP's Jacobian: a
    Laplace approximation) and a note ('' when no step was taken)."""
    free = stacked.free
    names = [f.name for f in free]
    p, q = len(result.free), len(free)
    traces = _edge_parts(problem)
    edge_jac, edge_sigma = _edge_columns(problem, result.params, traces)
    edges0 = np.concatenate([t.edge_shifts_s for _, t in traces]) if traces else np.zeros(0)
    # Inside the bounds by BOUND_MARGIN, so the posterior's gradient steps stay allowed.
    low = np.array([f.z_bounds[0] for f in free]) + BOUND_MARGIN
    high = np.array([f.z_bounds[1] for f in free]) - BOUND_MARGIN
    rows = stacked.residuals.size
    jac = np.zeros((rows + edge_sigma.size, q + edge_sigma.size))
    jac[:rows, :q] = stacked.jacobian
    jac[:edge_jac.shape[0], q:] = edge_jac
    jac[rows:, q:] = np.diag(1.0 / edge_sigma)
    normal = jac.T @ jac
    scale = np.diag(normal)
    diagonal = np.diag(np.where(scale > 0.0, scale, 1.0))
    residuals = np.concatenate([stacked.residuals, edges0 / edge_sigma])
    cost0 = cost = float(residuals @ residuals)
    z, params, taken = np.concatenate([stacked.z, edges0]), result.params, 0
    damping = DAMPING_START
    for _ in range(JOINT_TRIALS):
        try:
            step = -np.linalg.solve(normal + damping * diagonal, jac.T @ residuals)
        except np.linalg.LinAlgError:
            break
        trial_z = z + step
        trial_z[:q] = np.clip(trial_z[:q], np.minimum(low, stacked.z),
                              np.maximum(high, stacked.z))
        try:
            trial = result.base.replace(**{f.name: f.from_z(float(v))
                                           for f, v in zip(free, trial_z[:q], strict=True)})
            trial_z[q:] = _set_edges(traces, trial_z[q:])
            trial_cost, data = _joint_cost(problem, trial, names)
        except ParameterError:
            trial_cost = math.inf
        edge_rows = trial_z[q:] / edge_sigma
        trial_cost += float(edge_rows @ edge_rows)
        if not (math.isfinite(trial_cost) and trial_cost < cost):
            _set_edges(traces, z[q:])
            damping *= 8.0
            continue
        gain = cost - trial_cost
        prior = np.array([problem.priors[n].residual(float(getattr(trial, n))) for n in names])
        z, params, cost, taken = trial_z, trial, trial_cost, taken + 1
        residuals = np.concatenate([data, prior, edge_rows])
        damping = max(damping / 4.0, 1e-6)
        if gain < STEP_GAIN:
            break
    if not taken:
        return result, ''
    free_rows = residuals[:result.residuals.size]
    moved = dataclasses.replace(result, params=params, z=z[:p], residuals=free_rows,
                                cost=float(free_rows @ free_rows))
    shifted = sorted(((abs(z[k] - stacked.z[k]) / problem.priors[n].sigma_z(free[k]), n)
                      for k, n in enumerate(names[p:], start=p)), reverse=True)[:3]
    note = (f'joint MAP: {taken} step(s) over the free and {len(names) - p} '
            f'coupled held parameters and {edge_sigma.size} drive edges, objective '
            f'{cost0:.6g} -> {cost:.6g}; held moved most: '
            + (', '.join(f'{n} by {s:.2f} prior sigma' for s, n in shifted) or 'none'))
    if edge_sigma.size:
        note += ('; drive edges moved by ' + ', '.join(
            f'{v * 1e6:+.2f}' for v in z[q:]) + ' us (start, end of each pulse)')
    return moved, note


def _edge_parts(problem: JointProblem) -> list[tuple[int, Any]]:
    """(index, part) of the sources with drive edges to fit (the traces)."""
    return [(k, part) for k, part in enumerate(problem.parts) if hasattr(part, 'shift_edges')]


def _edge_columns(problem: JointProblem, params: InjectorParams,
                  traces: Sequence[tuple[int, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """The weighted data rows' Jacobian with respect to every trace's drive-edge shifts, and
    the shifts' prior spreads."""
    if not traces:
        return np.zeros((0, 0)), np.zeros(0)
    slices = problem.part_slices(params)
    blocks = [(k, part.nuisance(params)[0]) for k, part in traces]
    columns = np.zeros((slices[-1].stop, sum(b.shape[1] for _, b in blocks)))
    at = 0
    for k, block in blocks:
        columns[slices[k], at:at + block.shape[1]] = problem.weights[k] * block
        at += block.shape[1]
    return columns, np.concatenate([part.edge_prior_sigma_s() for _, part in traces])


def _set_edges(traces: Sequence[tuple[int, Any]], shifts: np.ndarray) -> np.ndarray:
    """Set the traces' drive-edge shifts (in the order of :func:`_edge_columns`); returns them
    as set (within the traces' bounds)."""
    out, at = [], 0
    for _, part in traces:
        count = part.edge_shifts_s.size
        part.shift_edges(shifts[at:at + count])
        out.append(part.edge_shifts_s)
        at += count
    return np.concatenate(out) if out else np.zeros(0)


def _reweighted(problem: JointProblem, result: FitResult
                ) -> tuple[FitResult, tuple[np.ndarray, np.ndarray] | None]:
    """Each source's rows of the residuals and Jacobian weighted by 1 / its residual scale
    (the weights also stay on the problem, for its tables), and the traces' drive-edge nuisance
    Jacobian on the same rows."""
    slices = problem.part_slices(result.params)
    total = result.residuals.size
    weights = np.ones(total)
    for k, (part, rows) in enumerate(zip(problem.parts, slices, strict=True)):
        r = result.residuals[rows]
        variance = float(r @ r) / max(r.size, 1)
        if part.scale_mode == 'inflate':
            variance = max(variance, 1.0)
        scale = 1.0 / math.sqrt(variance) if variance > 0 else 1.0
        weights[rows] = scale
        problem.weights[k] = scale
    scaled = dataclasses.replace(result, residuals=result.residuals * weights,
                                 jacobian=result.jacobian * weights[:, None])
    scaled.cost = float(scaled.residuals @ scaled.residuals)
    columns, sigmas = [], []
    for part, rows in zip(problem.parts, slices, strict=True):
        nuisance = getattr(part, 'nuisance', None)
        if nuisance is None:
            continue
        jac_e, _ = nuisance(result.params)
        block = np.zeros((total, jac_e.shape[1]))
        block[rows] = jac_e * weights[rows][:, None]
        columns.append(block)
        sigmas.append(part.edge_prior_sigma_s())
    if not columns:
        return scaled, None
    return scaled, (np.hstack(columns), np.concatenate(sigmas))
