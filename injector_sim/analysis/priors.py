"""Priors of the model's parameters: a value and a spread for every numeric field, from its source.

A fit with priors (:mod:`injector_sim.analysis.joint_fit`) adds one residual per free parameter,
(z - z_prior) / sigma_prior, to the data's weighted residuals, so its least-squares solution is
the maximum a posteriori estimate: a parameter the data do not determine stays at its prior value
with the prior's spread instead of wherever an optimiser stopped.

The value is the start parameters' (the params file's); the spread follows the field's cited
source (the ``source`` of its schema metadata, which every params file repeats as a comment):

* ``assumed`` anywhere in the source: :data:`ASSUMED_SPREAD` (a guess: wide);
* ``identified`` (fitted to the paper's own numbers under its assumptions):
  :data:`IDENTIFIED_SPREAD`;
* a standard (IEC, EN, ISO): :data:`STANDARD_SPREAD`;
* anything else (the paper's tables, figures and equations, cited literature): measured on one
  injector of the type, :data:`CITED_SPREAD` for another one of its kind.

Positive parameters get a log-normal prior (spread relative, in ln(value)), signed ones a normal
prior (spread relative to |value|). Operating conditions (:data:`OPERATING_CONDITIONS`) are set
by each measurement, and constants and definitions (:data:`CONSTANTS`) are known: neither is
fitted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from injector_sim.analysis.identify import FreeParameter, numeric_fields
from injector_sim.model.params import InjectorParams

ASSUMED_SPREAD = 0.5
"""One-sigma spread (relative, in ln) of an assumed value: its 95 % range is a factor 2.7."""
IDENTIFIED_SPREAD = 0.3
"""... of a value identified from the paper's numbers (it inherits the paper's assumptions)."""
CITED_SPREAD = 0.1
"""... of a value the paper or the literature measured on one injector of the type."""
STANDARD_SPREAD = 0.02
"""... of a material constant from a standard."""
OPERATING_CONDITIONS = frozenset({
    'supply_voltage_v', 'inlet_pressure_pa', 'manifold_pressure_pa', 'gas_temperature_k',
    'coil_temperature_k', 'lpg_propane_fraction'})
"""Fields a measurement sets (its conditions), never fitted."""
CONSTANTS = frozenset({'gravity_m_per_s2', 'coil_reference_temperature_k'})
"""Fields that are physical constants or definitions (the temperature the coil resistance is
quoted at), never fitted."""


@dataclass(frozen=True)
class Prior:
    name: str
    value: float
    spread: float
    """One sigma: relative in ln(value) (``log``), else relative to |value|."""
    log: bool
    source: str
    kind: str
    """'assumed', 'identified', 'standard' or 'cited'."""

    @property
    def sigma_abs(self) -> float:
        """One sigma in the field's unit (of a normal prior; of ln for a log-normal one)."""
        return self.spread if self.log else self.spread * abs(self.value)

    def residual(self, value: float) -> float:
        """(value - prior) in prior sigmas."""
        if self.log:
            return math.log(value / self.value) / self.spread
        return (value - self.value) / self.sigma_abs

    def sigma_z(self, free: FreeParameter) -> float:
        """The prior's sigma in the engine's scaled coordinate z of ``free``."""
        return self.spread if free.log else self.sigma_abs / free.scale

    def ci95(self) -> tuple[float, float]:
        from injector_sim.analysis.identify import CI_Z

        if self.log:
            return (self.value * math.exp(-CI_Z * self.spread),
                    self.value * math.exp(CI_Z * self.spread))
        return self.value - CI_Z * self.sigma_abs, self.value + CI_Z * self.sigma_abs


def source_kind(source: str) -> str:
    """The class of a cited source (see the module docstring)."""
    text = source.lower()
    if 'assumed' in text:
        return 'assumed'
    if text.startswith('identified'):
        return 'identified'
    if any(token in source for token in ('IEC', 'EN ', 'ISO')):
        return 'standard'
    return 'cited'


SPREADS = {'assumed': ASSUMED_SPREAD, 'identified': IDENTIFIED_SPREAD,
           'standard': STANDARD_SPREAD, 'cited': CITED_SPREAD}


def priors_of(params: InjectorParams) -> dict[str, Prior]:
    """The prior of every numeric field of ``params`` that can be fitted (not a condition, not a
    constant, not zero: a zero value has no scale to spread around)."""
    priors = {}
    for name, f in numeric_fields(params).items():
        value = float(getattr(params, name))
        if name in OPERATING_CONDITIONS or name in CONSTANTS or value == 0.0:
            continue
        source = f.metadata.get('source', '')
        kind = source_kind(source)
        minimum = f.metadata.get('minimum')
        log = value > 0.0 and minimum is not None and minimum >= 0.0
        priors[name] = Prior(name, value, SPREADS[kind], log, source, kind)
    return priors
