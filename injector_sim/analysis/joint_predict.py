"""What a joint fit predicts, with intervals, and which measurement would determine the rest.

:func:`predict_with_intervals` carries the posterior of a
:class:`~injector_sim.analysis.joint_fit.JointOutcome` (linearised: the covariance over every
fittable parameter, the held ones at their priors) to the opening delay, full open, full close
and mass per pulse of one pulse from rest at any condition: sigma_q^2 = g^T C g with g the
forward-difference gradient of q in the priors' coordinates (ln value, or value).

:func:`suggest_measurements` says, for each parameter the data did not determine, which of a
menu of measurements (:func:`probe_menu`) would: the one whose value it moves most, in units of
that measurement's usual tolerance, over the parameter's prior spread.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from injector_sim.analysis.datasheet import DEFAULT_PULSE_WIDTH_S, PulseCache, Target, predict
from injector_sim.analysis.identify import CI_Z
from injector_sim.analysis.joint_fit import JointOutcome
from injector_sim.analysis.posterior import Posterior, posterior_of
from injector_sim.analysis.priors import Prior
from injector_sim.model.params import InjectorParams, ParameterError

PREDICTED = {'opening_delay_s': 's', 'full_open_s': 's', 'full_close_s': 's',
             'injected_mass_kg': 'kg'}
"""Pulse report fields predicted with intervals."""
NEED_REL = 0.03
"""A prediction whose 95 % half-width exceeds this (relative) is flagged as wider than needed."""
UNDETERMINED_REL = 0.5
"""... beyond this it is reported as not determined by the data."""
GRADIENT_STEP = 1e-3
"""Forward-difference step in the priors' coordinates (0.1 % of a value, or of |value|)."""
SUGGESTION_INFORMATION = 1.0
"""A measurement is suggested for a parameter when it would at least halve its prior variance."""


@dataclass(frozen=True)
class Prediction:
    quantity: str
    unit: str
    conditions: dict[str, float]
    pulse_width_s: float
    value: float | None
    sigma: float | None
    ci95: tuple[float, float] | None
    flag: str
    """'' (within the need), 'wider than the need', 'not determined' or 'does not happen'."""
    decided_by: str = ''
    """For a prediction wider than the need: the measurement of :func:`probe_menu` that would
    narrow it most, and the 95 % half-width it would leave (``measurements=True`` only)."""


def _step(prior: Prior, params: InjectorParams) -> tuple[InjectorParams, float]:
    value = float(getattr(params, prior.name))
    if prior.log:
        return params.replace(**{prior.name: value * math.exp(GRADIENT_STEP)}), GRADIENT_STEP
    step = GRADIENT_STEP * abs(prior.value)
    return params.replace(**{prior.name: value + step}), step


def gradients(params: InjectorParams, names: Sequence[str], priors: Mapping[str, Prior],
              targets: Sequence[Target], cache: PulseCache | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(values of ``targets`` at ``params``, their gradient over ``names`` in the priors'
    coordinates; NaN where an event does not happen or a step is refused)."""
    cache = cache or PulseCache()
    values = np.array([_value(params, t, cache) for t in targets])
    grad = np.full((len(targets), len(names)), np.nan)
    for j, name in enumerate(names):
        try:
            moved, step = _step(priors[name], params)
        except ParameterError:
            continue
        grad[:, j] = (np.array([_value(moved, t, cache) for t in targets]) - values) / step
    return values, grad


def _value(params: InjectorParams, target: Target, cache: PulseCache) -> float:
    value, notes = predict(params, target, cache)
    return math.nan if notes else value


def report_target(quantity: str, conditions: Mapping[str, float],
                  width_s: float = DEFAULT_PULSE_WIDTH_S, tolerance: float = 1.0) -> Target:
    """A pulse-report target (one pulse from rest of ``width_s`` at ``conditions``)."""
    unit = PREDICTED.get(quantity, 's')
    return Target(quantity, 'report', 0.0, tolerance, unit, unit,
                  tuple(sorted(conditions.items())), width_s)


def default_conditions(base: InjectorParams) -> list[dict[str, float]]:
    """9, 12 and 16 V at the start parameters' rail pressure and at 1 bar more (where the
    schema allows it)."""
    out = []
    for rail in (base.inlet_pressure_pa, base.inlet_pressure_pa + 1e5):
        for volts in (9.0, 12.0, 16.0):
            conditions = {'supply_voltage_v': volts, 'inlet_pressure_pa': rail}
            try:
                base.replace(**conditions)
            except ParameterError:
                continue
            out.append(conditions)
    return out


CONDITION_UNITS = {'V': 'supply_voltage_v', 'Pa': 'inlet_pressure_pa', 's': 'pulse_width_s'}
"""What a value of ``--predict`` sets, by its unit's kind."""


def parse_conditions(text: str, base: InjectorParams) -> list[dict[str, float]]:
    """``'9V/2bar,14V/3bar/3ms'``: per comma-separated point, a supply voltage, an absolute
    rail pressure and a pulse width, each optional (default: ``base``'s, 5 ms)."""
    from injector_sim.analysis.units import UnitError, to_si

    points = []
    for item in (part.strip() for part in text.split(',')):
        if not item:
            continue
        point: dict[str, float] = {'supply_voltage_v': base.supply_voltage_v,
                                   'inlet_pressure_pa': base.inlet_pressure_pa}
        for token in (t.strip() for t in item.split('/')):
            for unit, name in CONDITION_UNITS.items():
                try:
                    point[name] = to_si(token, unit, f'--predict {item}')
                    break
                except UnitError:
                    continue
            else:
                raise ValueError(f'--predict {item}: {token!r} is not a voltage, a pressure or a '
                                 "pulse width (e.g. '9V/2.5bar/3ms')")
        try:
            base.replace(**{k: v for k, v in point.items() if k != 'pulse_width_s'})
        except ParameterError as error:
            raise ValueError(f'--predict {item}: {error}') from None
        points.append(point)
    if not points:
        raise ValueError(f'--predict {text!r}: no condition given')
    return points


def flag_of(value: float, half_width: float, need_rel: float = NEED_REL) -> str:
    """'' (within the need), 'wider than the need' or 'not determined' (beyond
    :data:`UNDETERMINED_REL`) for a 95 % half-width around a non-zero value."""
    rel = half_width / abs(value)
    return ('not determined' if rel > UNDETERMINED_REL else 'wider than the need'
            if rel > need_rel else '')


def sigma_of(gradient: np.ndarray, covariance: np.ndarray) -> float:
    """sqrt(g^T C g); infinite when a gradient entry is unknown (a refused step)."""
    usable = np.isfinite(gradient)
    if not usable.all():
        return math.inf
    return math.sqrt(max(float(gradient @ covariance @ gradient), 0.0))


def predict_with_intervals(fitted: JointOutcome | Posterior,
                           conditions: Sequence[Mapping[str, float]],
                           width_s: float = DEFAULT_PULSE_WIDTH_S, need_rel: float = NEED_REL,
                           measurements: bool = False) -> list[Prediction]:
    """Every :data:`PREDICTED` quantity at each of ``conditions`` (a ``pulse_width_s`` entry
    overrides ``width_s``), with its 95 % interval, from a fit or a posterior read back; with
    ``measurements``, each flagged one says which measurement would narrow it most
    (:func:`deciding_measurement`)."""
    posterior = fitted if isinstance(fitted, Posterior) else posterior_of(fitted)
    names, cov, params = posterior.names, posterior.covariance, posterior.params
    targets = [report_target(q, {k: v for k, v in c.items() if k != 'pulse_width_s'},
                             c.get('pulse_width_s', width_s))
               for c in conditions for q in PREDICTED]
    values, grad = gradients(params, names, posterior.priors, targets)
    out = []
    for target, value, g in zip(targets, values, grad, strict=True):
        conditions_dict = dict(target.conditions)
        if not math.isfinite(value):
            out.append(Prediction(target.quantity, target.unit, conditions_dict,
                                  target.pulse_width_s, None, None, None, 'does not happen'))
            continue
        sigma = sigma_of(g, cov)
        half = CI_Z * sigma
        if value == 0.0:
            out.append(Prediction(target.quantity, target.unit, conditions_dict,
                                  target.pulse_width_s, 0.0, sigma, (-half, half),
                                  'does not happen'))
            continue
        out.append(Prediction(target.quantity, target.unit, conditions_dict,
                              target.pulse_width_s, float(value), sigma,
                              (value - half, value + half), flag_of(value, half, need_rel)))
    if measurements and any(p.flag in ('wider than the need', 'not determined') for p in out):
        probes = probe_menu(params)
        _, probe_grad = gradients(params, names, posterior.priors, [p.target for p in probes])
        out = [dataclasses.replace(p, decided_by=deciding_measurement(
            p, g, cov, probes, probe_grad, need_rel)) if p.flag in (
            'wider than the need', 'not determined') else p
            for p, g in zip(out, grad, strict=True)]
    return out


def deciding_measurement(prediction: Prediction, gradient: np.ndarray, covariance: np.ndarray,
                         probes: Sequence[Probe], probe_gradients: np.ndarray,
                         need_rel: float = NEED_REL) -> str:
    """The probe that would narrow ``prediction`` most, as 'MEASUREMENT: +-X %' (its 95 %
    half-width with that measurement added, ' (within the need)' when it is), from the
    posterior updated by the probe's row a at its tolerance t:
    sigma'^2 = g^T C g - (g^T C a)^2 / (a^T C a + t^2). '' when no probe narrows it."""
    if prediction.value is None or not np.all(np.isfinite(gradient)):
        return ''
    prior_var = float(gradient @ covariance @ gradient)
    best: tuple[float, str] | None = None
    for probe, a in zip(probes, probe_gradients, strict=True):
        if not np.all(np.isfinite(a)):
            continue
        shared = float(gradient @ covariance @ a)
        variance = prior_var - shared ** 2 / (float(a @ covariance @ a)
                                              + probe.target.tolerance ** 2)
        if best is None or variance < best[0]:
            best = (variance, probe.measurement)
    if best is None or best[0] >= 0.99 * prior_var:
        return ''
    half = CI_Z * math.sqrt(max(best[0], 0.0)) / abs(prediction.value)
    return f'{best[1]}: +-{100 * half:.2g} %' + (' (within the need)' if half <= need_rel
                                                 else '')


@dataclass(frozen=True)
class Probe:
    measurement: str
    target: Target


def probe_menu(params: InjectorParams) -> list[Probe]:
    """Measurements a user can add, each as a target with its usual tolerance, at the start
    conditions: a second rail pressure and a second supply voltage (opening delay from a trace),
    a switch-off record (full close from a lift sensor or the clamp voltage's end), a short-pulse
    flow point (a pulse ending between the opening delay and full open), a flow-bench static
    flow."""
    cache = PulseCache()
    nominal = {'supply_voltage_v': params.supply_voltage_v,
               'inlet_pressure_pa': params.inlet_pressure_pa}
    report = cache.report(params, DEFAULT_PULSE_WIDTH_S)
    short = DEFAULT_PULSE_WIDTH_S
    if report.opening_delay_s is not None and report.full_open_s is not None:
        short = 0.5 * (report.opening_delay_s + report.full_open_s)
    probes = [
        Probe('a trace at a second rail pressure (opening delay at +1 bar)',
              report_target('opening_delay_s', {**nominal, 'inlet_pressure_pa':
                                                nominal['inlet_pressure_pa'] + 1e5},
                            tolerance=0.03e-3)),
        Probe('a trace at a second supply voltage (opening delay at 9 V)',
              report_target('opening_delay_s', {**nominal, 'supply_voltage_v': 9.0},
                            tolerance=0.03e-3)),
        Probe('a switch-off record (full close from a lift sensor or the clamp phase)',
              report_target('full_close_s', nominal, tolerance=0.05e-3)),
        Probe(f'a short-pulse flow point (mass of a {short * 1e3:.2g} ms pulse, 2 %)',
              report_target('injected_mass_kg', nominal, short, tolerance=0.0)),
        Probe('a flow-bench static flow (2 %)',
              Target('static_flow_kg_per_s', 'line', 0.0, 0.0, 'kg/s', 'g/s',
                     tuple(sorted(nominal.items())))),
    ]
    out = []
    for probe in probes:
        value = _value(params, probe.target, cache)
        if not math.isfinite(value) or value == 0.0:
            continue
        tolerance = probe.target.tolerance or 0.02 * abs(value)
        out.append(Probe(probe.measurement, Target(
            probe.target.quantity, probe.target.kind, value, tolerance, probe.target.unit,
            probe.target.display_unit, probe.target.conditions, probe.target.pulse_width_s,
            probe.target.line_widths_s)))
    return out


def suggest_measurements(outcome: JointOutcome, names: Sequence[str]) -> dict[str, str]:
    """For each of ``names``: the measurement of :func:`probe_menu` that would determine it
    best, with the factor by which it would shrink its sigma, or '' when none of them sees it
    (unused by this preset, or too small to matter for timing and flow)."""
    params = outcome.fit.params
    probes = probe_menu(params)
    if not probes or not names:
        return {}
    _, grad = gradients(params, list(names), outcome.priors, [p.target for p in probes])
    out = {}
    for j, name in enumerate(names):
        prior = outcome.priors[name]
        info = np.array([(g * prior.sigma_abs / p.target.tolerance) ** 2 if math.isfinite(g)
                         else 0.0 for g, p in zip(grad[:, j], probes, strict=True)])
        best = int(np.argmax(info))
        if info[best] >= SUGGESTION_INFORMATION:
            out[name] = (f'{probes[best].measurement}: would shrink its prior sigma '
                         f'{math.sqrt(1.0 + info[best]):.3g} times')
        else:
            out[name] = ''
    return out


def prediction_rows(predictions: Sequence[Prediction]) -> list[dict[str, Any]]:
    return [{'quantity': p.quantity, 'unit': p.unit, 'conditions': p.conditions,
             'pulse_width_s': p.pulse_width_s, 'value': p.value, 'sigma': p.sigma,
             'ci95': list(p.ci95) if p.ci95 else None, 'flag': p.flag,
             'decided_by': p.decided_by} for p in predictions]
