"""Gas flow through the injector: beyond the paper, which stops at plunger motion.

Compressible isentropic flow of an ideal gas through the smaller of the seat curtain area
(pi * seat diameter * lift) and the outlet nozzle area, with a discharge coefficient; choked
when the manifold-to-rail pressure ratio is below the critical ratio. The seat diameter is the
one of the identified seat area (docs/model.md), so force and flow use one seat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from injector_sim.model.params import InjectorParams

UNIVERSAL_GAS_CONSTANT_J_PER_MOL_K = 8.314462618
"""CODATA 2018."""


@dataclass(frozen=True)
class Species:
    molar_mass_kg_per_mol: float
    molar_heat_capacity_j_per_mol_k: float
    """Ideal-gas c_p near 300 K (NIST Chemistry WebBook, gas phase thermochemistry)."""


SPECIES = {
    'propane': Species(44.097e-3, 73.6),
    'butane': Species(58.123e-3, 98.5),
    'methane': Species(16.043e-3, 35.7),
}


@dataclass(frozen=True)
class GasProperties:
    gas_constant_j_per_kg_k: float
    heat_capacity_ratio: float


def mixture(mole_fractions: dict[str, float]) -> GasProperties:
    """Ideal mixture: molar mass and molar c_p are mole-fraction averages."""
    total = sum(mole_fractions.values())
    molar_mass = sum(y * SPECIES[n].molar_mass_kg_per_mol for n, y in mole_fractions.items())
    cp = sum(y * SPECIES[n].molar_heat_capacity_j_per_mol_k
             for n, y in mole_fractions.items()) / total
    molar_mass /= total
    cv = cp - UNIVERSAL_GAS_CONSTANT_J_PER_MOL_K
    return GasProperties(UNIVERSAL_GAS_CONSTANT_J_PER_MOL_K / molar_mass, cp / cv)


@lru_cache(maxsize=64)
def gas_properties(gas: str, lpg_propane_fraction: float = 0.6) -> GasProperties:
    if gas == 'lpg':
        return mixture({'propane': lpg_propane_fraction, 'butane': 1.0 - lpg_propane_fraction})
    return mixture({gas: 1.0})


def critical_pressure_ratio(heat_capacity_ratio: float) -> float:
    """p2/p1 below which the flow is choked: (2 / (g + 1))^(g / (g - 1))."""
    g = heat_capacity_ratio
    return (2.0 / (g + 1.0)) ** (g / (g - 1.0))


def flow_function(pressure_ratio: float, heat_capacity_ratio: float) -> float:
    """Dimensionless psi with mass flow = C_d A p1 psi / sqrt(R T)."""
    g = heat_capacity_ratio
    if pressure_ratio >= 1.0:
        return 0.0
    if pressure_ratio <= critical_pressure_ratio(g):
        return math.sqrt(g) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    r = max(pressure_ratio, 0.0)
    return math.sqrt(2.0 * g / (g - 1.0) * (r ** (2.0 / g) - r ** ((g + 1.0) / g)))


def seat_diameter_m(p: InjectorParams) -> float:
    return math.sqrt(4.0 * p.seat_area_m2 / math.pi)


def nozzle_area_m2(p: InjectorParams) -> float:
    return math.pi * p.nozzle_diameter_m ** 2 / 4.0


def flow_area_m2(x_m: float, p: InjectorParams) -> float:
    """The smaller of the seat curtain (pi d_seat x) and the nozzle area."""
    return min(math.pi * seat_diameter_m(p) * max(x_m, 0.0), nozzle_area_m2(p))


def mass_flow_per_area_kg_per_s_m2(p: InjectorParams) -> float:
    """C_d p1 psi / sqrt(R T): multiply by the flow area to get the mass flow."""
    gas = gas_properties(p.gas, p.lpg_propane_fraction)
    ratio = p.manifold_pressure_pa / p.inlet_pressure_pa
    return (p.discharge_coefficient * p.inlet_pressure_pa
            * flow_function(ratio, gas.heat_capacity_ratio)
            / math.sqrt(gas.gas_constant_j_per_kg_k * p.gas_temperature_k))


@dataclass(frozen=True)
class FlowCurve:
    """Mass flow versus lift for fixed pressures and gas: linear in the curtain, capped by the
    nozzle. Built once per parameter set; :meth:`at` is the hot-path evaluation."""

    per_lift_kg_per_s_m: float
    max_kg_per_s: float

    def at(self, x_m: float) -> float:
        return min(self.per_lift_kg_per_s_m * max(x_m, 0.0), self.max_kg_per_s)


def flow_curve(p: InjectorParams) -> FlowCurve:
    per_area = mass_flow_per_area_kg_per_s_m2(p)
    return FlowCurve(per_area * math.pi * seat_diameter_m(p), per_area * nozzle_area_m2(p))


def mass_flow_kg_per_s(x_m: float, p: InjectorParams) -> float:
    """Mass flow at lift ``x_m`` (zero on the seat): flow area times C_d p1 psi / sqrt(R T)."""
    return flow_curve(p).at(x_m)


def static_flow_kg_per_s(p: InjectorParams) -> float:
    """Mass flow with the plunger at the stop: the slope of mass versus pulse width."""
    return mass_flow_kg_per_s(p.stroke_m, p)
