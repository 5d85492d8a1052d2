"""Gas flow through the injector: beyond the paper, which stops at plunger motion.

Compressible isentropic flow of an ideal gas through the smaller of the seat curtain area
(pi * seat diameter * lift) and the outlet nozzle area, with a discharge coefficient; choked
when the manifold-to-rail pressure ratio is below the critical ratio. The seat diameter is the
one of the identified seat area (docs/model.md), so force and flow use one seat.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable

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
        return flow_at(self.per_lift_kg_per_s_m, self.max_kg_per_s, x_m)


@jitable
def flow_at(per_lift_kg_per_s_m: float, max_kg_per_s: float, x_m: float) -> float:
    """:meth:`FlowCurve.at` on plain numbers (also compiled into the kernels)."""
    return min(per_lift_kg_per_s_m * max(x_m, 0.0), max_kg_per_s)


def flow_curve(p: InjectorParams) -> FlowCurve:
    per_area = mass_flow_per_area_kg_per_s_m2(p)
    return FlowCurve(per_area * math.pi * seat_diameter_m(p), per_area * nozzle_area_m2(p))


def mass_flow_kg_per_s(x_m: float, p: InjectorParams) -> float:
    """Mass flow at lift ``x_m`` (zero on the seat): flow area times C_d p1 psi / sqrt(R T)."""
    return flow_curve(p).at(x_m)


def static_flow_kg_per_s(p: InjectorParams) -> float:
    """Mass flow with the plunger at the stop: the slope of mass versus pulse width."""
    return mass_flow_kg_per_s(p.stroke_m, p)


# Extension (docs/physics_extensions.md Sec. 6): seat curtain and nozzle in series.

SERIES_PRESSURE_RESOLUTION = 1e-14
"""Relative bracket width at which the intermediate-pressure root search stops."""


@dataclass(frozen=True)
class SeriesFlow:
    """Seat curtain and outlet nozzle as two restrictions in series.

    Between them the jet from the seat is dissipated at constant stagnation enthalpy (an
    adiabatic plenum at the rail temperature), so both restrictions see stagnation conditions
    upstream and mass conservation fixes the intermediate pressure p_m:

        C_s A_c(x) p1 psi(p_m / p1) = C_n A_n p_m psi(p2 / p_m)

    The left side falls and the right side rises with p_m, so the root in [p2, p1] is unique;
    it is p2 on the seat (x <= 0). ``sqrt(R T)`` cancels: p_m depends on the gas only through
    gamma. In the incompressible limit (p1 - p2 << p1) the series area is
    1 / sqrt(1 / (C_s A_c)^2 + 1 / (C_n A_n)^2).
    """

    seat_diameter_m: float
    nozzle_area_m2: float
    seat_discharge_coefficient: float
    nozzle_discharge_coefficient: float
    inlet_pressure_pa: float
    outlet_pressure_pa: float
    heat_capacity_ratio: float
    gas_constant_j_per_kg_k: float
    temperature_k: float

    @classmethod
    def from_params(cls, p: InjectorParams) -> SeriesFlow:
        gas = gas_properties(p.gas, p.lpg_propane_fraction)
        return cls(seat_diameter_m(p), nozzle_area_m2(p), p.seat_discharge_coefficient,
                   p.nozzle_discharge_coefficient, p.inlet_pressure_pa, p.manifold_pressure_pa,
                   gas.heat_capacity_ratio, gas.gas_constant_j_per_kg_k, p.gas_temperature_k)

    def curtain_area_m2(self, x_m: float) -> float:
        return math.pi * self.seat_diameter_m * max(x_m, 0.0)

    def _imbalance(self, pm: float, seat: float, nozzle: float) -> float:
        g = self.heat_capacity_ratio
        p1, p2 = self.inlet_pressure_pa, self.outlet_pressure_pa
        return seat * p1 * flow_function(pm / p1, g) - nozzle * pm * flow_function(p2 / pm, g)

    def intermediate_pressure_pa(self, x_m: float) -> float:
        """p_m between seat and nozzle at lift ``x_m``: p2 on the seat, rising with lift."""
        p1, p2 = self.inlet_pressure_pa, self.outlet_pressure_pa
        seat = self.seat_discharge_coefficient * self.curtain_area_m2(x_m)
        nozzle = self.nozzle_discharge_coefficient * self.nozzle_area_m2
        if seat <= 0.0 or p1 <= p2:
            return p2
        if nozzle <= 0.0:
            return p1
        # Illinois regula falsi on [p2, p1], started at the incompressible estimate.
        lo, hi = p2, p1
        f_lo, f_hi = self._imbalance(lo, seat, nozzle), self._imbalance(hi, seat, nozzle)
        guess = p2 + (p1 - p2) * seat * seat / (seat * seat + nozzle * nozzle)
        f_guess = self._imbalance(guess, seat, nozzle)
        if f_guess == 0.0:
            return guess
        if f_guess > 0.0:
            lo, f_lo = guess, f_guess
        else:
            hi, f_hi = guess, f_guess
        side = 0
        for _ in range(200):
            if hi - lo <= SERIES_PRESSURE_RESOLUTION * p1:
                break
            pm = hi - f_hi * (hi - lo) / (f_hi - f_lo)
            if not lo < pm < hi:
                pm = 0.5 * (lo + hi)
            f = self._imbalance(pm, seat, nozzle)
            if f == 0.0:
                return pm
            if f > 0.0:
                lo, f_lo = pm, f
                if side == 1:
                    f_hi *= 0.5
                side = 1
            else:
                hi, f_hi = pm, f
                if side == -1:
                    f_lo *= 0.5
                side = -1
        return 0.5 * (lo + hi)

    def mass_flow_kg_per_s(self, x_m: float) -> float:
        """Mass flow through both restrictions (zero on the seat)."""
        return self.mass_flow_at_kg_per_s(x_m, self.intermediate_pressure_pa(x_m))

    def mass_flow_at_kg_per_s(self, x_m: float, pm: float) -> float:
        """:meth:`mass_flow_kg_per_s` given p_m at ``x_m`` (solved once by the caller)."""
        p1, p2 = self.inlet_pressure_pa, self.outlet_pressure_pa
        if pm <= p2 or p1 <= p2:
            return 0.0
        g = self.heat_capacity_ratio
        root_rt = math.sqrt(self.gas_constant_j_per_kg_k * self.temperature_k)
        # Evaluate on the side whose pressure ratio is far from 1 (well conditioned).
        if pm - p2 < p1 - pm:
            return (self.seat_discharge_coefficient * self.curtain_area_m2(x_m) * p1
                    * flow_function(pm / p1, g) / root_rt)
        return (self.nozzle_discharge_coefficient * self.nozzle_area_m2 * pm
                * flow_function(p2 / pm, g) / root_rt)

    def effective_area_m2(self, x_m: float) -> float:
        """Area of one ideal (C_d = 1) orifice passing the same flow at the overall ratio."""
        p1, p2 = self.inlet_pressure_pa, self.outlet_pressure_pa
        if p1 <= p2:
            return 0.0
        per_area = p1 * flow_function(p2 / p1, self.heat_capacity_ratio) / math.sqrt(
            self.gas_constant_j_per_kg_k * self.temperature_k)
        return self.mass_flow_kg_per_s(x_m) / per_area


def incompressible_series_area_m2(first_m2: float, second_m2: float) -> float:
    """1 / sqrt(1/A1^2 + 1/A2^2): two restrictions in series for a small pressure drop."""
    if first_m2 <= 0.0 or second_m2 <= 0.0:
        return 0.0
    return 1.0 / math.sqrt(1.0 / (first_m2 * first_m2) + 1.0 / (second_m2 * second_m2))


def flow_function_slope(pressure_ratio: float, heat_capacity_ratio: float) -> float:
    """d psi / d r: zero while choked, -inf at r = 1 (psi ~ sqrt(2 (1 - r)) there)."""
    g = heat_capacity_ratio
    if pressure_ratio <= critical_pressure_ratio(g):
        return 0.0
    if pressure_ratio >= 1.0:
        return -math.inf
    r = pressure_ratio
    psi = flow_function(r, g)
    return g / (g - 1.0) * (2.0 / g * r ** (2.0 / g - 1.0) - (g + 1.0) / g * r ** (1.0 / g)) / psi


@jitable
def _hermite_cubic(y0: float, f0: float, y1: float, f1: float, h: float, s: float) -> float:
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * f0
            + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * h * f1)


@dataclass(frozen=True)
class SeriesFlowCurve:
    """:class:`SeriesFlow` tabulated over the stroke for the hot path (built once per
    parameter set, like :class:`FlowCurve`): piecewise cubic Hermite interpolation of p_m(x)
    and of the mass flow, with exact slopes at the knots (implicit differentiation of the
    mass balance). Knots include the lifts where the curtain or the nozzle chokes, where p_m
    is only once differentiable, so each piece is smooth."""

    lifts_m: tuple[float, ...]
    pressures_pa: tuple[float, ...]
    pressure_slopes_pa_per_m: tuple[float, ...]
    flows_kg_per_s: tuple[float, ...]
    flow_slopes_kg_per_s_m: tuple[float, ...]

    @classmethod
    def build(cls, series: SeriesFlow, stroke_m: float, intervals: int = 128
              ) -> SeriesFlowCurve:
        """The table of ``series`` over the stroke (~5 ms of root finding): built once per
        (series, stroke, intervals) in a process, then shared, since a curve is immutable (a
        model, its seat force and its supply variants, and the sweeps' repeated points)."""
        return _built_curve(cls, series, stroke_m, intervals)

    @classmethod
    def _build(cls, series: SeriesFlow, stroke_m: float, intervals: int) -> SeriesFlowCurve:
        lifts = {stroke_m * k / intervals for k in range(intervals + 1)}
        lifts.update(x for x in _choking_lifts_m(series) if 0.0 < x < stroke_m)
        lifts = sorted(lifts)
        pressures, slopes, flows, flow_slopes = [], [], [], []
        for x in lifts:
            pm, dpm, flow, dflow = _series_point(series, x)
            pressures.append(pm)
            slopes.append(dpm)
            flows.append(flow)
            flow_slopes.append(dflow)
        return cls(tuple(lifts), tuple(pressures), tuple(slopes), tuple(flows),
                   tuple(flow_slopes))

    @cached_property
    def table(self) -> tuple[float, ...]:
        """The five columns end to end (lifts, p_m, dp_m/dx, flow, dflow/dx): the form the
        tabulated functions read (from any offset of a longer sequence, such as the compiled
        extended model's config)."""
        return (*self.lifts_m, *self.pressures_pa, *self.pressure_slopes_pa_per_m,
                *self.flows_kg_per_s, *self.flow_slopes_kg_per_s_m)

    def face_pressure_pa(self, x_m: float) -> float:
        """p_m at lift ``x_m`` (p2 on the seat, the stop's value beyond the stroke)."""
        lifts = self.lifts_m
        if not 0.0 < x_m < lifts[-1]:
            return tabulated_face_pressure_pa(self.table, 0, len(lifts), x_m)
        return self._inside(self.pressures_pa, self.pressure_slopes_pa_per_m, x_m)

    def mass_flow_kg_per_s(self, x_m: float) -> float:
        lifts = self.lifts_m
        if not 0.0 < x_m < lifts[-1]:
            return tabulated_mass_flow_kg_per_s(self.table, 0, len(lifts), x_m)
        return self._inside(self.flows_kg_per_s, self.flow_slopes_kg_per_s_m, x_m)

    def _inside(self, values: tuple[float, ...], slopes: tuple[float, ...], x_m: float
                ) -> float:
        """The tabulated functions' piece and interpolant inside the table, its piece found by
        ``bisect`` (Python's fast way to :func:`_piece`'s index): the same bits, ~4x faster
        for the stepper's samples."""
        lifts = self.lifts_m
        k = min(bisect.bisect_right(lifts, x_m) - 1, len(lifts) - 2)
        h = lifts[k + 1] - lifts[k]
        return _hermite_cubic(values[k], slopes[k], values[k + 1], slopes[k + 1], h,
                              (x_m - lifts[k]) / h)


@functools.lru_cache(maxsize=64)
def _built_curve(cls, series: SeriesFlow, stroke_m: float, intervals: int) -> SeriesFlowCurve:
    return cls._build(series, stroke_m, intervals)


@jitable
def _piece(table, start: int, n: int, x_m: float) -> tuple[int, float, float]:
    """(knot index, knot spacing, fraction) of the piece holding ``x_m`` among the ``n``
    sorted lifts at ``table[start:]``. The index is ``bisect.bisect_right``'s minus one
    (clamped to a piece): the last knot at or below ``x_m``, found from the uniform grid's
    guess (the lifts are a uniform grid with at most a few knots inserted) by walking."""
    first, last = table[start], table[start + n - 1]
    if first <= x_m <= last:
        k = min(int((x_m - first) / (last - first) * (n - 1)), n - 1)
        while k > 0 and table[start + k] > x_m:
            k -= 1
        while k < n - 1 and table[start + k + 1] <= x_m:
            k += 1
    else:
        k = 0 if x_m < first else n - 1  # beyond the table, or NaN (as bisect_right)
    k = min(max(k, 0), n - 2)
    h = table[start + k + 1] - table[start + k]
    return k, h, (x_m - table[start + k]) / h


@jitable
def tabulated_face_pressure_pa(table, start: int, n: int, x_m: float) -> float:
    """:meth:`SeriesFlowCurve.face_pressure_pa` on :attr:`SeriesFlowCurve.table` placed at
    ``table[start:]`` (``n`` knots)."""
    p, d = start + n, start + 2 * n
    if x_m <= 0.0:
        return table[p]
    if x_m >= table[start + n - 1]:
        return table[p + n - 1]
    k, h, s = _piece(table, start, n, x_m)
    return _hermite_cubic(table[p + k], table[d + k], table[p + k + 1], table[d + k + 1], h, s)


@jitable
def tabulated_mass_flow_kg_per_s(table, start: int, n: int, x_m: float) -> float:
    """:meth:`SeriesFlowCurve.mass_flow_kg_per_s` on :attr:`SeriesFlowCurve.table` placed at
    ``table[start:]`` (``n`` knots)."""
    f, d = start + 3 * n, start + 4 * n
    if x_m <= 0.0:
        return 0.0
    if x_m >= table[start + n - 1]:
        return table[f + n - 1]
    k, h, s = _piece(table, start, n, x_m)
    return _hermite_cubic(table[f + k], table[d + k], table[f + k + 1], table[d + k + 1], h, s)


@jitable
def tabulated_face_pressure_and_flow(table, start: int, n: int, x_m: float
                                     ) -> tuple[float, float]:
    """(:func:`tabulated_face_pressure_pa`, :func:`tabulated_mass_flow_kg_per_s`) at one lift
    from one piece lookup: the same numbers, for a right-hand side that needs both."""
    p, d = start + n, start + 2 * n
    f, e = start + 3 * n, start + 4 * n
    if x_m <= 0.0:
        return table[p], 0.0
    if x_m >= table[start + n - 1]:
        return table[p + n - 1], table[f + n - 1]
    k, h, s = _piece(table, start, n, x_m)
    return (_hermite_cubic(table[p + k], table[d + k], table[p + k + 1], table[d + k + 1], h, s),
            _hermite_cubic(table[f + k], table[e + k], table[f + k + 1], table[e + k + 1], h, s))


def _series_point(series: SeriesFlow, x_m: float) -> tuple[float, float, float, float]:
    """(p_m, dp_m/dx, mass flow, d mass flow/dx) at ``x_m``, exactly."""
    s = series
    g = s.heat_capacity_ratio
    p1, p2 = s.inlet_pressure_pa, s.outlet_pressure_pa
    root_rt = math.sqrt(s.gas_constant_j_per_kg_k * s.temperature_k)
    per_lift = s.seat_discharge_coefficient * math.pi * s.seat_diameter_m
    pm = s.intermediate_pressure_pa(x_m)
    flow = s.mass_flow_at_kg_per_s(x_m, pm)
    if x_m <= 0.0 or p1 <= p2:
        # p_m - p2 grows as x^2 at lift-off; the flow is the choked (or subsonic) curtain's.
        return pm, 0.0, flow, per_lift * p1 * flow_function(p2 / p1, g) / root_rt
    seat = per_lift * x_m
    nozzle = s.nozzle_discharge_coefficient * s.nozzle_area_m2
    # g(pm, x) = seat(x) p1 psi(pm/p1) - nozzle pm psi(p2/pm) = 0
    dg_dx = per_lift * p1 * flow_function(pm / p1, g)
    dg_dpm = (seat * flow_function_slope(pm / p1, g)
              - nozzle * (flow_function(p2 / pm, g)
                          - p2 / pm * flow_function_slope(p2 / pm, g)))
    dpm = -dg_dx / dg_dpm if dg_dpm != 0.0 else 0.0
    # Mass flow through the seat: d/dx [seat(x) p1 psi(pm/p1)] / sqrt(R T).
    dflow = (dg_dx + seat * flow_function_slope(pm / p1, g) * dpm) / root_rt
    return pm, dpm, flow, dflow


def _choking_lifts_m(series: SeriesFlow) -> list[float]:
    """Lifts at which p_m crosses a critical ratio (curtain: p_m = r* p1; nozzle:
    p_m = p2 / r*): the mass balance is explicit in the lift for a given p_m."""
    s = series
    g = s.heat_capacity_ratio
    p1, p2 = s.inlet_pressure_pa, s.outlet_pressure_pa
    critical = critical_pressure_ratio(g)
    per_lift = s.seat_discharge_coefficient * math.pi * s.seat_diameter_m
    nozzle = s.nozzle_discharge_coefficient * s.nozzle_area_m2
    lifts = []
    for pm in (critical * p1, p2 / critical):
        if p2 < pm < p1:
            lifts.append(nozzle * pm * flow_function(p2 / pm, g)
                         / (per_lift * p1 * flow_function(pm / p1, g)))
    return lifts
