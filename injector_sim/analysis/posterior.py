"""The posterior of a joint fit, as a sidecar file of the params file it belongs to.

A joint fit (:mod:`injector_sim.analysis.joint_fit`) writes ``params.yaml`` (the estimate, a
ROS params file the node loads as is) and next to it ``posterior.json``: the linearised posterior
over every fittable parameter (the estimate, each parameter's prior, the covariance in the
priors' coordinates: ln value for log-normal priors, value otherwise). The params file's header
names the sidecar (:data:`HEADER_PREFIX`), so a tool given only the params file
(``characterize --params params.yaml``) finds it; :func:`read_posterior` refuses a sidecar whose
estimate is not the params file's (a params file edited or copied over after the fit).

JSON keeps every float exact (``repr``), so what is read back predicts exactly what the fit
predicted.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from injector_sim.analysis.priors import Prior
from injector_sim.errors import InputError
from injector_sim.model.params import InjectorParams, load_params_file

if TYPE_CHECKING:
    from injector_sim.analysis.joint_fit import JointOutcome

POSTERIOR_FILE = 'posterior.json'
"""The sidecar's name as ``identify`` writes it, next to ``params.yaml``."""
HEADER_PREFIX = '# Posterior: '
"""The params file's header line naming its sidecar (relative to the params file's folder)."""
FORMAT = 'injector_sim posterior 1'
MATCH_REL = 1e-12
"""The sidecar's estimate and the params file's values agree to this (relative)."""


@dataclass(frozen=True)
class Posterior:
    """A Gaussian posterior over ``names`` around ``params`` (linearised)."""

    params: InjectorParams
    priors: dict[str, Prior]
    names: list[str]
    covariance: np.ndarray
    """Over ``names``, in the priors' coordinates (ln value, or value)."""
    free: list[str] = field(default_factory=list)
    determined_by: dict[str, str] = field(default_factory=dict)
    """Per free parameter: 'data', 'data and prior' or 'prior' (and whether widened)."""

    def sigma(self, name: str) -> float:
        """One sigma of ``name`` (relative for a log-normal prior, else in its unit)."""
        k = self.names.index(name)
        return math.sqrt(float(self.covariance[k, k]))


def posterior_of(outcome: JointOutcome) -> Posterior:
    """The posterior of a joint fit (:meth:`JointOutcome.covariance_u`)."""
    names, cov = outcome.covariance_u()
    return Posterior(outcome.fit.params, dict(outcome.priors), list(names), np.asarray(cov),
                     [f.name for f in outcome.fit.free],
                     {n: label for n, (_, label) in outcome.determined_by().items()})


def posterior_text(posterior: Posterior, params_file: str = 'params.yaml') -> str:
    """The sidecar's JSON (every float by ``repr``: exact on reading back)."""
    document: dict[str, Any] = {
        'format': FORMAT,
        'params_file': params_file,
        'coordinates': 'ln(value) for parameters with log: true, value otherwise',
        'free': posterior.free,
        'determined_by': posterior.determined_by,
        'parameters': [{
            'name': n, 'estimate': float(getattr(posterior.params, n)),
            'prior': posterior.priors[n].value, 'prior_spread': posterior.priors[n].spread,
            'log': posterior.priors[n].log, 'prior_kind': posterior.priors[n].kind,
            'prior_source': posterior.priors[n].source} for n in posterior.names],
        'covariance': [[float(v) for v in row] for row in posterior.covariance],
    }
    return json.dumps(document, indent=1) + '\n'


def header_line(sidecar: str = POSTERIOR_FILE) -> str:
    return (f'{HEADER_PREFIX}{sidecar} (the covariance of the parameters, read by '
            '`characterize --params` for intervals; keep it next to this file)')


def sidecar_of(params_path: str | Path) -> Path | None:
    """The sidecar a params file's header names, or None (a params file without a posterior)."""
    params_path = Path(params_path)
    for line in params_path.read_text().splitlines():
        if not line.startswith('#'):
            break
        if line.startswith(HEADER_PREFIX):
            name = line[len(HEADER_PREFIX):].split(' (', 1)[0].strip()
            return params_path.parent / name
    return None


def read_posterior(params_path: str | Path) -> Posterior | None:
    """The posterior of the params file at ``params_path`` (None when its header names none).

    Raises :class:`InputError` when the named sidecar is missing, unreadable, or not of this
    params file's estimate."""
    sidecar = sidecar_of(params_path)
    if sidecar is None:
        return None
    if not sidecar.is_file():
        raise InputError(f'{params_path}: its header names the posterior {sidecar.name}, which '
                         f'is not in {sidecar.parent} (copy it along with the params file)')
    try:
        document = json.loads(sidecar.read_text())
        if document.get('format') != FORMAT:
            raise ValueError(f'format {document.get("format")!r}, expected {FORMAT!r}')
        rows = document['parameters']
        names = [r['name'] for r in rows]
        covariance = np.array(document['covariance'], dtype=float)
        if covariance.shape != (len(names), len(names)):
            raise ValueError(f'covariance of shape {covariance.shape} for {len(names)} '
                             'parameters')
        priors = {r['name']: Prior(r['name'], float(r['prior']), float(r['prior_spread']),
                                   bool(r['log']), r.get('prior_source', ''),
                                   r.get('prior_kind', '')) for r in rows}
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(f'{sidecar}: not a posterior file: {error}') from None
    params = load_params_file(params_path)
    _check_estimate(params, {r['name']: r['estimate'] for r in rows}, params_path, sidecar)
    return Posterior(params, priors, names, covariance, list(document.get('free', [])),
                     dict(document.get('determined_by', {})))


def _check_estimate(params: InjectorParams, estimate: Mapping[str, float],
                    params_path: str | Path, sidecar: Path) -> None:
    for name, value in estimate.items():
        have = float(getattr(params, name))
        if not math.isclose(have, float(value), rel_tol=MATCH_REL, abs_tol=0.0):
            raise InputError(f'{sidecar}: its estimate of {name} is {value!r}, the params file '
                             f'{params_path} has {have!r}: the posterior is not of this params '
                             'file (edited after the fit?)')
