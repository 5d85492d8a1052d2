"""Magnetic circuit as a reluctance network (extension, docs/physics_extensions.md Sec. 3).

The paper's Eq. 9 is a cubic fit of a small-signal inductance measurement: its dL/dx peaks at
0.247 mm and falls 22 % towards the stop (the force would weaken as the gap closes), and it
has no saturation and no eddy currents. Here, in the style of Modelica.Magnetic.FluxTubes:

    coil (N turns, resistance R)                     psi = L_sigma i + N Phi
      |- leakage permeance across the coil MMF        (linear, independent of the lift)
      '- main path, in series:                        N i = V_m(Phi, x) + G dPhi/dt
           working air gap      (g_c + s - x) / (mu_0 A_g)       V_m = R_air(x) Phi
           iron path            l_fe H(Phi / A_fe)                     + l_fe H(Phi / A_fe)
           eddy-current element G dPhi/dt      (FluxTubes Basic.EddyCurrent)

Lift ``x`` closes the working gap (s - x is the gap left above the stop); ``g_c`` lumps every
other non-iron reluctance (residual gap at the stop, radial gap) as an air length on A_g.
Only R_air depends on x, so at fixed flux the force is the Maxwell pull on the gap,

    F = -dW/dx|_Phi = Phi^2 / (2 mu_0 A_g),

which rises as the gap closes at any fixed current, with or without saturation. The stored
energy W = L_sigma i^2 / 2 + R_air Phi^2 / 2 + A_fe l_fe int_0^B H db, and the coil power splits
exactly as u i = R i^2 + dW/dt + F v + G (dPhi/dt)^2.

The circuit is geometry: turns, leakage and gaps are parameters (``coil_turns``,
``leakage_inductance_h``, ``constant_gap_m``), fitted once to the paper's L(x) by an explicit
identification step (:mod:`injector_sim.analysis.magnetic_fit`), never when parameters load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple, Protocol

from injector_sim.model.elements import physics
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable

MU_0_H_PER_M = 1.25663706212e-6
"""Vacuum permeability, CODATA 2018."""

_GAUSS5_NODES = (-0.906179845938664, -0.5384693101056831, 0.0, 0.5384693101056831,
                 0.906179845938664)
_GAUSS5_WEIGHTS = (0.23692688505618908, 0.47862867049936647, 0.5688888888888889,
                   0.47862867049936647, 0.23692688505618908)
_ENERGY_PANELS = 24


class Material(Protocol):
    """An anhysteretic, odd B-H characteristic."""

    initial_relative_permeability: float

    @property
    def jit_params(self) -> MaterialParams: ...

    def field_strength_a_per_m(self, b_t: float) -> float: ...

    def field_strength_slope_a_per_m_t(self, b_t: float) -> float: ...

    def energy_density_j_per_m3(self, b_t: float) -> float: ...


class MaterialParams(NamedTuple):
    """A material as plain numbers (what the compiled extended model reads): Roschke's
    constants, or (``roschke`` False) the linear material's permeability alone."""

    roschke: bool
    initial_relative_permeability: float
    max_permeability_flux_density_t: float
    c_a: float
    c_b: float
    exponent: float


@jitable
def linear_field_strength_a_per_m(b_t: float, relative_permeability: float) -> float:
    """H = B / (mu_0 mu_r)."""
    return b_t / (MU_0_H_PER_M * relative_permeability)


@jitable
def linear_field_strength_slope_a_per_m_t(relative_permeability: float) -> float:
    return 1.0 / (MU_0_H_PER_M * relative_permeability)


@jitable
def roschke_terms(b_t: float, m: MaterialParams) -> tuple[float, float, float]:
    """(B_N, numerator, denominator) of Roschke's mu_r(B)."""
    bn = abs(b_t) / m.max_permeability_flux_density_t
    numerator = m.initial_relative_permeability - 1.0 + m.c_a * bn
    denominator = 1.0 + m.c_b * bn + bn ** m.exponent
    return bn, numerator, denominator


@jitable
def roschke_relative_permeability(b_t: float, m: MaterialParams) -> float:
    _, numerator, denominator = roschke_terms(b_t, m)
    return 1.0 + numerator / denominator


@jitable
def roschke_field_strength_a_per_m(b_t: float, m: MaterialParams) -> float:
    return b_t / (MU_0_H_PER_M * roschke_relative_permeability(b_t, m))


@jitable
def roschke_field_strength_slope_a_per_m_t(b_t: float, m: MaterialParams) -> float:
    """dH/dB = (mu_r - |B| dmu_r/d|B|) / (mu_0 mu_r^2)."""
    bn, numerator, denominator = roschke_terms(b_t, m)
    mu_r = 1.0 + numerator / denominator
    n = m.exponent
    d_den = m.c_b + (n * bn ** (n - 1.0) if bn > 0.0 else (1.0 if n == 1.0 else 0.0))
    dmu_dbn = (m.c_a * denominator - numerator * d_den) / (denominator * denominator)
    return (mu_r - bn * dmu_dbn) / (MU_0_H_PER_M * mu_r * mu_r)


@jitable
def field_strength_a_per_m(b_t: float, m: MaterialParams) -> float:
    if m.roschke:
        return roschke_field_strength_a_per_m(b_t, m)
    return linear_field_strength_a_per_m(b_t, m.initial_relative_permeability)


@jitable
def field_strength_slope_a_per_m_t(b_t: float, m: MaterialParams) -> float:
    if m.roschke:
        return roschke_field_strength_slope_a_per_m_t(b_t, m)
    return linear_field_strength_slope_a_per_m_t(m.initial_relative_permeability)


@dataclass(frozen=True)
class LinearMaterial:
    """Constant permeability: H = B / (mu_0 mu_r)."""

    initial_relative_permeability: float

    def relative_permeability(self, b_t: float) -> float:
        return self.initial_relative_permeability

    @cached_property
    def jit_params(self) -> MaterialParams:
        return MaterialParams(False, float(self.initial_relative_permeability), 1.0, 0.0, 0.0,
                              1.0)

    def field_strength_a_per_m(self, b_t: float) -> float:
        return linear_field_strength_a_per_m(b_t, self.initial_relative_permeability)

    def field_strength_slope_a_per_m_t(self, b_t: float) -> float:
        return linear_field_strength_slope_a_per_m_t(self.initial_relative_permeability)

    def energy_density_j_per_m3(self, b_t: float) -> float:
        return 0.5 * b_t * b_t / (MU_0_H_PER_M * self.initial_relative_permeability)


@dataclass(frozen=True)
class RoschkeMaterial:
    """Soft iron after Roschke (2000), as Modelica.Magnetic.FluxTubes.Material.SoftMagnetic:

        mu_r(B) = 1 + (mu_i - 1 + c_a B_N) / (1 + c_b B_N + B_N^n),  B_N = |B| / B_myMax

    mu_r(0) = mu_i; it rises to its maximum near B_myMax and falls to 1 in saturation.
    """

    initial_relative_permeability: float
    max_permeability_flux_density_t: float
    c_a: float
    c_b: float
    exponent: float

    @cached_property
    def jit_params(self) -> MaterialParams:
        return MaterialParams(True, float(self.initial_relative_permeability),
                              float(self.max_permeability_flux_density_t), float(self.c_a),
                              float(self.c_b), float(self.exponent))

    def relative_permeability(self, b_t: float) -> float:
        return roschke_relative_permeability(b_t, self.jit_params)

    def field_strength_a_per_m(self, b_t: float) -> float:
        return roschke_field_strength_a_per_m(b_t, self.jit_params)

    def field_strength_slope_a_per_m_t(self, b_t: float) -> float:
        """dH/dB = (mu_r - |B| dmu_r/d|B|) / (mu_0 mu_r^2)."""
        return roschke_field_strength_slope_a_per_m_t(b_t, self.jit_params)

    def energy_density_j_per_m3(self, b_t: float) -> float:
        """int_0^|B| H db, by composite 5-point Gauss-Legendre (24 panels)."""
        top = abs(b_t)
        if top == 0.0:
            return 0.0
        width = top / _ENERGY_PANELS
        total = 0.0
        for k in range(_ENERGY_PANELS):
            mid = (k + 0.5) * width
            total += sum(w * self.field_strength_a_per_m(mid + 0.5 * width * u)
                         for u, w in zip(_GAUSS5_NODES, _GAUSS5_WEIGHTS, strict=True))
        return total * 0.5 * width


X6CR17 = RoschkeMaterial(274.0, 1.1, 970.0, 1.2, 8.3)
"""Ferritic stainless steel 1.4016: Modelica FluxTubes Material.SoftMagnetic.Steel.X6Cr17."""


@dataclass(frozen=True)
class IronPath:
    """A flux tube of soft iron: magnetic voltage l H(Phi / A)."""

    length_m: float
    area_m2: float
    material: Material

    def mmf_a(self, flux_wb: float) -> float:
        return iron_mmf_a(flux_wb, self.length_m, self.area_m2, self.material.jit_params)

    def mmf_slope_a_per_wb(self, flux_wb: float) -> float:
        return iron_mmf_slope_a_per_wb(flux_wb, self.length_m, self.area_m2,
                                       self.material.jit_params)

    def energy_j(self, flux_wb: float) -> float:
        return self.length_m * self.area_m2 * self.material.energy_density_j_per_m3(
            flux_wb / self.area_m2)

    @property
    def small_signal_reluctance_per_h(self) -> float:
        return self.length_m / (MU_0_H_PER_M * self.material.initial_relative_permeability
                                * self.area_m2)


@jitable
def iron_mmf_a(flux_wb: float, length_m: float, area_m2: float, m: MaterialParams) -> float:
    """Magnetic voltage l H(Phi / A) of an iron flux tube."""
    return length_m * field_strength_a_per_m(flux_wb / area_m2, m)


@jitable
def iron_mmf_slope_a_per_wb(flux_wb: float, length_m: float, area_m2: float,
                            m: MaterialParams) -> float:
    return length_m / area_m2 * field_strength_slope_a_per_m_t(flux_wb / area_m2, m)


@jitable
def air_gap_reluctance_per_h(length_m: float, area_m2: float) -> float:
    """A homogeneous air gap (no fringing): length / (mu_0 area)."""
    return length_m / (MU_0_H_PER_M * area_m2)


def solid_core_eddy_conductance_s(length_m: float, resistivity_ohm_m: float) -> float:
    """FluxTubes EddyCurrent conductance G (V_m = G dPhi/dt) of a solid round core.

    A uniform axial dB/dt in a cylinder of radius a drives E = r/2 dB/dt (Faraday), dissipating
    pi a^4 l (dB/dt)^2 / (8 rho) = (dPhi/dt)^2 l / (8 pi rho), so G = l / (8 pi rho): the
    radius cancels. (Low-frequency limit, skin depth larger than the radius.)
    """
    return length_m / (8.0 * math.pi * resistivity_ohm_m)


def _solve_increasing(f, slope, target: float, upper: float) -> float:
    """x in [0, upper] with f(x) = target for an increasing f with f(0) = 0 (Newton, bisection
    when Newton leaves the bracket)."""
    if target == 0.0:
        return 0.0
    lo, hi = 0.0, upper
    x = upper * 0.5
    for _ in range(200):
        residual = f(x) - target
        if residual == 0.0:
            return x
        if residual > 0.0:
            hi = x
        else:
            lo = x
        step = residual / slope(x)
        candidate = x - step
        if not lo < candidate < hi:
            candidate = 0.5 * (lo + hi)
        if abs(candidate - x) <= 4e-16 * abs(x) or hi - lo <= 4e-16 * hi:
            return candidate
        x = candidate
    return x


class CircuitParams(NamedTuple):
    """:class:`MagneticCircuit` as plain numbers, under its field names."""

    turns: float
    pole_area_m2: float
    constant_gap_m: float
    stroke_m: float
    leakage_inductance_h: float
    iron_length_m: float
    iron_area_m2: float
    material: MaterialParams
    eddy_conductance_s: float


@jitable
def circuit_air_reluctance_per_h(x_m: float, c: CircuitParams) -> float:
    return air_gap_reluctance_per_h(c.constant_gap_m + c.stroke_m - x_m, c.pole_area_m2)


@jitable
def circuit_air_reluctance_slope_per_h_m(c: CircuitParams) -> float:
    return -1.0 / (MU_0_H_PER_M * c.pole_area_m2)


@jitable
def circuit_mmf_a(flux_wb: float, x_m: float, c: CircuitParams) -> float:
    return circuit_air_reluctance_per_h(x_m, c) * flux_wb + iron_mmf_a(
        flux_wb, c.iron_length_m, c.iron_area_m2, c.material)


@jitable
def circuit_mmf_slope_a_per_wb(flux_wb: float, x_m: float, c: CircuitParams) -> float:
    return circuit_air_reluctance_per_h(x_m, c) + iron_mmf_slope_a_per_wb(
        flux_wb, c.iron_length_m, c.iron_area_m2, c.material)


@jitable
def circuit_current_a(flux_wb: float, x_m: float, c: CircuitParams) -> float:
    return circuit_mmf_a(flux_wb, x_m, c) / c.turns


@jitable
def circuit_force_n(flux_wb: float, pole_area_m2: float) -> float:
    return flux_wb * flux_wb / (2.0 * MU_0_H_PER_M * pole_area_m2)


@jitable
def circuit_eddy_derivatives(voltage_v: float, resistance_ohm: float, current_a: float,
                             flux_wb: float, x_m: float, c: CircuitParams
                             ) -> tuple[float, float]:
    """:meth:`MagneticCircuit.eddy_derivatives` on plain numbers."""
    dflux = (c.turns * current_a - circuit_mmf_a(flux_wb, x_m, c)) / c.eddy_conductance_s
    dcurrent = (voltage_v - resistance_ohm * current_a - c.turns * dflux
                ) / c.leakage_inductance_h
    return dcurrent, dflux


@jitable
def circuit_static_derivatives(voltage_v: float, resistance_ohm: float, flux_wb: float,
                               x_m: float, v_m_per_s: float, c: CircuitParams
                               ) -> tuple[float, float, float]:
    """:meth:`MagneticCircuit.static_derivatives` on plain numbers."""
    n, leak = c.turns, c.leakage_inductance_h
    current = circuit_mmf_a(flux_wb, x_m, c) / n
    di_dflux = circuit_mmf_slope_a_per_wb(flux_wb, x_m, c) / n
    di_dx = circuit_air_reluctance_slope_per_h_m(c) * flux_wb / n
    dflux = (voltage_v - resistance_ohm * current - leak * di_dx * v_m_per_s
             ) / (n + leak * di_dflux)
    return current, di_dflux * dflux + di_dx * v_m_per_s, dflux


@jitable
def circuit_eddy_loss_w(flux_rate_wb_per_s: float, eddy_conductance_s: float) -> float:
    return eddy_conductance_s * flux_rate_wb_per_s * flux_rate_wb_per_s


@dataclass(frozen=True)
class MagneticCircuit:
    """Leakage inductance in parallel with gap + iron (+ eddy element); see the module doc."""

    turns: float
    pole_area_m2: float
    constant_gap_m: float
    stroke_m: float
    leakage_inductance_h: float
    iron: IronPath
    eddy_conductance_s: float = 0.0

    @classmethod
    def from_params(cls, p: InjectorParams) -> MagneticCircuit:
        """The circuit of ``p`` as it stands: its coil (turns, leakage), gaps, iron and stroke.

        Nothing is fitted here: a change of stroke moves the seat away from the stop with the
        same coil and gap at the stop. Fitting the network to a measured L(x) is
        :func:`injector_sim.analysis.magnetic_fit.fit_magnetic_network`."""
        if p.iron_characteristic == 'roschke':
            material: Material = RoschkeMaterial(
                p.iron_initial_relative_permeability, p.iron_max_permeability_flux_density_t,
                p.iron_roschke_c_a, p.iron_roschke_c_b, p.iron_roschke_exponent)
        else:
            material = LinearMaterial(p.iron_initial_relative_permeability)
        eddy = (solid_core_eddy_conductance_s(p.eddy_core_length_m, p.iron_resistivity_ohm_m)
                if p.eddy_current_model == 'lumped' else 0.0)
        return cls(p.coil_turns, p.pole_area_m2, p.constant_gap_m, p.stroke_m,
                   p.leakage_inductance_h,
                   IronPath(p.iron_path_length_m, p.iron_area_m2, material), eddy)

    @property
    def has_eddy_currents(self) -> bool:
        return self.eddy_conductance_s > 0.0

    # Static relations (eddy-free): the flux a current sustains at a lift.
    @cached_property
    def jit_params(self) -> CircuitParams:
        """The circuit as plain numbers (what the compiled extended model reads)."""
        return CircuitParams(
            float(self.turns), float(self.pole_area_m2), float(self.constant_gap_m),
            float(self.stroke_m), float(self.leakage_inductance_h), float(self.iron.length_m),
            float(self.iron.area_m2), self.iron.material.jit_params,
            float(self.eddy_conductance_s))

    def air_reluctance_per_h(self, x_m: float) -> float:
        return circuit_air_reluctance_per_h(x_m, self.jit_params)

    def air_reluctance_slope_per_h_m(self) -> float:
        """dR_air/dx (negative: lifting closes the gap)."""
        return circuit_air_reluctance_slope_per_h_m(self.jit_params)

    def mmf_a(self, flux_wb: float, x_m: float) -> float:
        """Static magnetic voltage of the main path, V_m = R_air Phi + l_fe H(Phi / A_fe)."""
        return circuit_mmf_a(flux_wb, x_m, self.jit_params)

    def mmf_slope_a_per_wb(self, flux_wb: float, x_m: float) -> float:
        return circuit_mmf_slope_a_per_wb(flux_wb, x_m, self.jit_params)

    def current_a(self, flux_wb: float, x_m: float) -> float:
        """Coil current that holds main flux ``flux_wb`` at lift ``x_m`` without eddy currents."""
        return circuit_current_a(flux_wb, x_m, self.jit_params)

    def flux_wb(self, current_a: float, x_m: float) -> float:
        """Main-path flux at ``current_a`` (static: eddy currents settled)."""
        mmf = self.turns * abs(current_a)
        flux = _solve_increasing(lambda f: self.mmf_a(f, x_m),
                                 lambda f: self.mmf_slope_a_per_wb(f, x_m),
                                 mmf, mmf / self.air_reluctance_per_h(x_m))
        return math.copysign(flux, current_a)

    def flux_linkage_wb(self, current_a: float, x_m: float) -> float:
        return self.leakage_inductance_h * current_a + self.turns * self.flux_wb(current_a, x_m)

    def split_flux_linkage(self, flux_linkage_wb: float, x_m: float) -> tuple[float, float]:
        """(current, main flux) that carry ``flux_linkage_wb`` at ``x_m`` (static)."""
        n, leak = self.turns, self.leakage_inductance_h
        top = abs(flux_linkage_wb)
        flux = _solve_increasing(
            lambda f: leak * self.mmf_a(f, x_m) / n + n * f,
            lambda f: leak * self.mmf_slope_a_per_wb(f, x_m) / n + n, top, top / n)
        flux = math.copysign(flux, flux_linkage_wb)
        return self.current_a(flux, x_m), flux

    def differential_inductance_h(self, current_a: float, x_m: float) -> float:
        """dpsi/di at fixed lift: L_sigma + N^2 / (dV_m/dPhi); falls with current in saturation."""
        flux = self.flux_wb(current_a, x_m)
        return self.leakage_inductance_h + self.turns ** 2 / self.mmf_slope_a_per_wb(flux, x_m)

    def small_signal_inductance_h(self, x_m: float) -> float:
        """L at vanishing current (iron at mu_i): what Eq. 9 integrates."""
        return self.leakage_inductance_h + self.turns ** 2 / (
            self.air_reluctance_per_h(x_m) + self.iron.small_signal_reluctance_per_h)

    def small_signal_inductance_gradient_h_per_m(self, x_m: float) -> float:
        reluctance = self.air_reluctance_per_h(x_m) + self.iron.small_signal_reluctance_per_h
        return -self.turns ** 2 * self.air_reluctance_slope_per_h_m() / reluctance ** 2

    # Force and energy.
    def force_n(self, flux_wb: float) -> float:
        """Pull on the plunger (opening) of main flux ``flux_wb``: Phi^2 / (2 mu_0 A_g)."""
        return circuit_force_n(flux_wb, self.pole_area_m2)

    def force_at_current_n(self, current_a: float, x_m: float) -> float:
        return self.force_n(self.flux_wb(current_a, x_m))

    def main_path_energy_j(self, flux_wb: float, x_m: float) -> float:
        return (0.5 * self.air_reluctance_per_h(x_m) * flux_wb * flux_wb
                + self.iron.energy_j(flux_wb))

    def stored_energy_j(self, current_a: float, flux_wb: float, x_m: float) -> float:
        """W = L_sigma i^2 / 2 + main-path energy; i and Phi independent (eddy currents)."""
        return (0.5 * self.leakage_inductance_h * current_a * current_a
                + self.main_path_energy_j(flux_wb, x_m))

    def coenergy_j(self, current_a: float, x_m: float) -> float:
        """W'(i, x) = psi i - W (static); F = dW'/dx at fixed current."""
        flux = self.flux_wb(current_a, x_m)
        psi = self.leakage_inductance_h * current_a + self.turns * flux
        return psi * current_a - self.stored_energy_j(current_a, flux, x_m)

    # Dynamics.
    def eddy_derivatives(self, voltage_v: float, resistance_ohm: float, current_a: float,
                         flux_wb: float, x_m: float) -> tuple[float, float]:
        """(di/dt, dPhi/dt) with eddy currents: states i and Phi.

        G dPhi/dt = N i - V_m(Phi, x);  L_sigma di/dt = u - R i - N dPhi/dt. Motion enters
        through V_m (the gap reluctance), so no separate back-EMF term.
        """
        return circuit_eddy_derivatives(voltage_v, resistance_ohm, current_a, flux_wb, x_m,
                                        self.jit_params)

    def static_derivatives(self, voltage_v: float, resistance_ohm: float, flux_wb: float,
                           x_m: float, v_m_per_s: float) -> tuple[float, float, float]:
        """(i, di/dt, dPhi/dt) without eddy currents: state Phi, i = V_m(Phi, x) / N.

        d(L_sigma i + N Phi)/dt = u - R i with di = (V_m' dPhi + R_air' Phi dx) / N gives
        dPhi/dt = (u - R i - L_sigma R_air' Phi v / N) / (N + L_sigma V_m' / N).
        """
        return circuit_static_derivatives(voltage_v, resistance_ohm, flux_wb, x_m, v_m_per_s,
                                          self.jit_params)

    def eddy_loss_w(self, flux_rate_wb_per_s: float) -> float:
        """Power dissipated by eddy currents, G (dPhi/dt)^2."""
        return circuit_eddy_loss_w(flux_rate_wb_per_s, self.eddy_conductance_s)

    def flux_for_force_wb(self, force_n: float) -> float:
        """Main flux at which the pull equals ``force_n``: guards become flux thresholds."""
        return math.sqrt(2.0 * MU_0_H_PER_M * self.pole_area_m2 * max(force_n, 0.0))


# The paper's magnetics behind the same interface.

@dataclass(frozen=True)
class PaperMagnetics:
    """Eq. 6, 7 and 9 with the names of :class:`MagneticCircuit` (the extension disabled)."""

    params: InjectorParams

    def force_at_current_n(self, current_a: float, x_m: float) -> float:
        return physics.electromagnetic_force_n(current_a, x_m, self.params)

    def flux_linkage_wb(self, current_a: float, x_m: float) -> float:
        return physics.inductance_h(x_m, self.params) * current_a

    def differential_inductance_h(self, current_a: float, x_m: float) -> float:
        return physics.inductance_h(x_m, self.params)

    def small_signal_inductance_h(self, x_m: float) -> float:
        return physics.inductance_h(x_m, self.params)

    def small_signal_inductance_gradient_h_per_m(self, x_m: float) -> float:
        return physics.inductance_gradient_h_per_m(x_m, self.params)

    def coenergy_j(self, current_a: float, x_m: float) -> float:
        return physics.magnetic_energy_j(current_a, x_m, self.params)


def magnetics_for(p: InjectorParams, enabled: bool | None = None
                  ) -> PaperMagnetics | MagneticCircuit:
    """The magnetic model of a parameter set: the paper's, or the identified network."""
    if enabled is None:
        enabled = p.model == 'extended' and p.magnetic_model != 'paper'
    return MagneticCircuit.from_params(p) if enabled else PaperMagnetics(p)
