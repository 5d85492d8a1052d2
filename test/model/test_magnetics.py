"""Reluctance network: the preset's circuit, force, saturation, energy, dynamics (its
identification on the paper's L(x): test_magnetic_fit.py)."""

import dataclasses
import math

import pytest
from scipy.integrate import quad

from injector_sim.model.elements import magnetics as mg
from injector_sim.model.elements import physics
from injector_sim.model.params import InjectorParams

P = InjectorParams()
SATURATING = mg.MagneticCircuit.from_params(P)
LINEAR = mg.MagneticCircuit.from_params(
    dataclasses.replace(P, iron_characteristic='linear', eddy_current_model='none'))
LIFTS = [P.stroke_m * k / 8 for k in range(9)]
CURRENTS = [0.05, 0.5, 1.0, 1.86, 2.5, 3.0, 4.0]


def test_identified_values_are_physical():
    c = SATURATING
    assert 100 < c.turns < 150
    assert 0.0 < c.constant_gap_m < P.stroke_m
    assert 0.0 < c.leakage_inductance_h < P.inductance_at_seat_h
    assert c.eddy_conductance_s == pytest.approx(20e-3 / (8 * math.pi * 0.6e-6))
    assert 20e-6 < c.eddy_conductance_s / c.air_reluctance_per_h(0.0) < 1e-3  # tau_eddy


def test_linear_iron_reproduces_the_paper_breakaway_force_on_the_seat():
    for current in CURRENTS:
        assert LINEAR.force_at_current_n(current, 0.0) == pytest.approx(
            physics.electromagnetic_force_n(current, 0.0, P), rel=1e-12)


@pytest.mark.parametrize('circuit', [SATURATING, LINEAR], ids=['roschke', 'linear'])
def test_force_at_fixed_current_rises_as_the_gap_closes(circuit):
    for current in CURRENTS:
        forces = [circuit.force_at_current_n(current, x) for x in LIFTS]
        assert all(b > a for a, b in zip(forces, forces[1:], strict=False)), (current, forces)


def test_the_paper_force_falls_towards_the_stop_the_network_force_does_not():
    paper = [physics.electromagnetic_force_n(2.0, x, P) for x in (0.25e-3, 0.4e-3)]
    assert paper[1] < 0.8 * paper[0]
    assert SATURATING.force_at_current_n(2.0, 0.4e-3) > SATURATING.force_at_current_n(
        2.0, 0.25e-3)


def test_inductance_falls_with_current_in_saturation():
    x = P.stroke_m
    above_knee = [SATURATING.differential_inductance_h(i, x) for i in (2.0, 2.5, 3.0, 3.5, 4.0)]
    assert all(b < a for a, b in zip(above_knee, above_knee[1:], strict=False))
    assert above_knee[-1] < 0.95 * SATURATING.small_signal_inductance_h(x)
    flux_density = SATURATING.flux_wb(4.0, x) / SATURATING.iron.area_m2
    assert 1.2 < flux_density < 1.6  # in the knee of 1.4016 at 4 A on the stop
    for current in CURRENTS:  # linear iron: no current dependence at all
        assert LINEAR.differential_inductance_h(current, x) == pytest.approx(
            LINEAR.small_signal_inductance_h(x), rel=1e-12)


def test_roschke_curve_starts_at_mu_i_is_monotone_and_saturates():
    m = mg.X6CR17
    assert m.relative_permeability(0.0) == m.initial_relative_permeability
    densities = [0.01 * k for k in range(301)]
    fields = [m.field_strength_a_per_m(b) for b in densities]
    assert all(b > a for a, b in zip(fields, fields[1:], strict=False))
    assert all(m.field_strength_slope_a_per_m_t(b) > 0.0 for b in densities)
    assert m.relative_permeability(3.0) < 10
    assert m.field_strength_a_per_m(-0.7) == -m.field_strength_a_per_m(0.7)


@pytest.mark.parametrize('b_t', [0.0, 0.3, 1.05, 1.4, 2.2])
def test_roschke_slope_is_the_derivative_of_the_field(b_t):
    m, h = mg.X6CR17, 1e-6
    numeric = (m.field_strength_a_per_m(b_t + h) - m.field_strength_a_per_m(b_t - h)) / (2 * h)
    # At B = 0 the difference is O(h): mu_r has a |B| cusp there (H stays odd and smooth).
    assert m.field_strength_slope_a_per_m_t(b_t) == pytest.approx(numeric, rel=1e-5)


@pytest.mark.parametrize('b_t', [0.2, 1.0, 1.3, 2.5])
def test_iron_energy_density_is_the_integral_of_h(b_t):
    m = mg.X6CR17
    exact, _ = quad(m.field_strength_a_per_m, 0.0, b_t, epsabs=0.0, epsrel=1e-13, limit=200)
    assert m.energy_density_j_per_m3(b_t) == pytest.approx(exact, rel=1e-10)
    assert m.energy_density_j_per_m3(-b_t) == m.energy_density_j_per_m3(b_t)


@pytest.mark.parametrize('circuit', [SATURATING, LINEAR], ids=['roschke', 'linear'])
def test_static_relations_invert_each_other(circuit):
    for x in (0.0, 0.2e-3, 0.4e-3):
        for current in (-2.0, *CURRENTS):
            flux = circuit.flux_wb(current, x)
            assert circuit.current_a(flux, x) == pytest.approx(current, rel=1e-12)
            psi = circuit.flux_linkage_wb(current, x)
            back_current, back_flux = circuit.split_flux_linkage(psi, x)
            assert back_current == pytest.approx(current, rel=1e-10)
            assert back_flux == pytest.approx(flux, rel=1e-10)


@pytest.mark.parametrize('circuit', [SATURATING, LINEAR], ids=['roschke', 'linear'])
@pytest.mark.parametrize('current', [0.5, 1.86, 4.0])
@pytest.mark.parametrize('x_m', [0.05e-3, 0.2e-3, 0.35e-3])
def test_force_is_minus_energy_gradient_at_fixed_flux_and_coenergy_gradient_at_fixed_current(
        circuit, current, x_m):
    force = circuit.force_at_current_n(current, x_m)
    h = 1e-7
    # Fixed flux linkage psi: the static split moves between leakage and main path.
    psi = circuit.flux_linkage_wb(current, x_m)

    def energy_at(x):
        i, flux = circuit.split_flux_linkage(psi, x)
        return circuit.stored_energy_j(i, flux, x)

    assert -(energy_at(x_m + h) - energy_at(x_m - h)) / (2 * h) == pytest.approx(force, rel=1e-5)
    # Fixed main flux (eddy currents hold it): only the gap energy changes.
    flux = circuit.flux_wb(current, x_m)
    assert -(circuit.main_path_energy_j(flux, x_m + h) - circuit.main_path_energy_j(
        flux, x_m - h)) / (2 * h) == pytest.approx(force, rel=1e-7)
    # Fixed current: co-energy.
    assert (circuit.coenergy_j(current, x_m + h) - circuit.coenergy_j(current, x_m - h)) / (
        2 * h) == pytest.approx(force, rel=1e-5)


def _power_residual(circuit, u, r, i, flux, x, v, di, dflux):
    """u i - (R i^2 + dW/dt + F v + G dPhi^2), dW/dt by the chain rule (finite differences)."""
    h = 1e-9

    def w(i_, f_, x_):
        return circuit.stored_energy_j(i_, f_, x_)

    dw = ((w(i + h * di, flux + h * dflux, x + h * v) - w(i - h * di, flux - h * dflux, x - h * v))
          / (2 * h))
    losses = r * i * i + circuit.eddy_loss_w(dflux) + circuit.force_n(flux) * v
    return (u * i - losses - dw) / (u * i)


@pytest.mark.parametrize(('u', 'i', 'scale', 'x', 'v'), [
    (12.0, 1.5, 0.6, 0.1e-3, 0.4), (12.0, 3.8, 1.1, 0.39e-3, 0.8),
    (-33.0, 2.0, 1.3, 0.3e-3, -0.3)])
def test_eddy_dynamics_conserve_energy(u, i, scale, x, v):
    """Power into the coil = copper loss + dW/dt + mechanical power + eddy loss."""
    c = SATURATING
    flux = scale * c.flux_wb(i, x)  # off the static curve: eddy currents are flowing
    di, dflux = c.eddy_derivatives(u, 3.0, i, flux, x)
    assert _power_residual(c, u, 3.0, i, flux, x, v, di, dflux) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(('u', 'i', 'x', 'v'), [
    (12.0, 1.5, 0.1e-3, 0.4), (12.0, 3.8, 0.39e-3, 0.8), (-33.0, 2.0, 0.3e-3, -0.3)])
def test_static_dynamics_conserve_energy(u, i, x, v):
    c = dataclasses.replace(SATURATING, eddy_conductance_s=0.0)
    flux = c.flux_wb(i, x)
    current, di, dflux = c.static_derivatives(u, 3.0, flux, x, v)
    assert current == pytest.approx(i, rel=1e-12)
    assert _power_residual(c, u, 3.0, i, flux, x, v, di, dflux) == pytest.approx(0.0, abs=1e-6)


def test_static_dynamics_are_eq7_for_linear_iron():
    """Without saturation and eddy currents, di/dt is Eq. 7 with the network's L(x)."""
    c, u, i, x, v = LINEAR, 12.0, 2.0, 0.2e-3, 0.5
    _, di, _ = c.static_derivatives(u, 3.0, c.flux_wb(i, x), x, v)
    expected = (u - 3.0 * i - c.small_signal_inductance_gradient_h_per_m(x) * v * i) / (
        c.small_signal_inductance_h(x))
    assert di == pytest.approx(expected, rel=1e-10)


def test_eddy_currents_lag_the_flux_behind_the_current():
    """A step of voltage: the current jumps in slope only through the leakage inductance."""
    c = SATURATING
    di, dflux = c.eddy_derivatives(12.0, 3.0, 0.0, 0.0, 0.0)
    assert dflux == 0.0 and di == pytest.approx(12.0 / c.leakage_inductance_h)
    # With the flux below its static value, it rises towards it.
    i = 2.0
    _, dflux = c.eddy_derivatives(0.0, 3.0, i, 0.5 * c.flux_wb(i, 0.0), 0.0)
    assert dflux > 0.0


def test_flux_threshold_of_a_force():
    c = SATURATING
    for force in (0.3, 1.7, 12.0):
        assert c.force_n(c.flux_for_force_wb(force)) == pytest.approx(force, rel=1e-14)


def test_disabled_magnetics_are_the_paper_bit_for_bit():
    m = mg.magnetics_for(P)
    assert isinstance(m, mg.PaperMagnetics)
    assert isinstance(mg.magnetics_for(P, True), mg.MagneticCircuit)
    for x in LIFTS:
        for current in CURRENTS:
            assert m.force_at_current_n(current, x) == physics.electromagnetic_force_n(
                current, x, P)
            assert m.differential_inductance_h(current, x) == physics.inductance_h(x, P)
            assert m.flux_linkage_wb(current, x) == physics.inductance_h(x, P) * current
            assert m.coenergy_j(current, x) == physics.magnetic_energy_j(current, x, P)
        assert m.small_signal_inductance_gradient_h_per_m(x) == \
            physics.inductance_gradient_h_per_m(x, P)
