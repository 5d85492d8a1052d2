"""Seat curtain and nozzle in series: intermediate pressure, area below each restriction."""

import dataclasses
import math

import pytest

from injector_sim.model.elements import flow
from injector_sim.model.params import InjectorParams

P = InjectorParams()
S = flow.SeriesFlow.from_params(P)
LIFTS = [P.stroke_m * k / 40 for k in range(1, 41)]


def _restriction_flows(s, x):
    pm = s.intermediate_pressure_pa(x)
    g = s.heat_capacity_ratio
    root_rt = math.sqrt(s.gas_constant_j_per_kg_k * s.temperature_k)
    seat = (s.seat_discharge_coefficient * s.curtain_area_m2(x) * s.inlet_pressure_pa
            * flow.flow_function(pm / s.inlet_pressure_pa, g) / root_rt)
    nozzle = (s.nozzle_discharge_coefficient * s.nozzle_area_m2 * pm
              * flow.flow_function(s.outlet_pressure_pa / pm, g) / root_rt)
    return pm, seat, nozzle


@pytest.mark.parametrize('inlet', [1.05e5, 2e5, 5.5e5])
def test_intermediate_pressure_conserves_mass(inlet):
    s = flow.SeriesFlow.from_params(dataclasses.replace(P, inlet_pressure_pa=inlet))
    for x in LIFTS:
        pm, seat, nozzle = _restriction_flows(s, x)
        assert s.outlet_pressure_pa < pm < s.inlet_pressure_pa
        assert seat == pytest.approx(nozzle, rel=1e-9)
        assert s.mass_flow_kg_per_s(x) == pytest.approx(seat, rel=1e-9)


def test_on_the_seat_no_flow_and_manifold_pressure():
    assert S.intermediate_pressure_pa(0.0) == P.manifold_pressure_pa
    assert S.mass_flow_kg_per_s(0.0) == 0.0 and S.mass_flow_kg_per_s(-1e-6) == 0.0


def test_series_area_is_less_than_each_restriction():
    """Never more than either; equal to the curtain while it is choked (p_m below the critical
    ratio: the nozzle then cannot throttle it), strictly less once it is not."""
    critical = flow.critical_pressure_ratio(S.heat_capacity_ratio)
    for x in LIFTS:
        area = S.effective_area_m2(x)
        curtain = S.seat_discharge_coefficient * S.curtain_area_m2(x)
        nozzle = S.nozzle_discharge_coefficient * S.nozzle_area_m2
        assert area <= curtain * (1 + 1e-12) and area < nozzle
        if S.intermediate_pressure_pa(x) / S.inlet_pressure_pa > critical:
            assert area < (1 - 1e-4) * min(curtain, nozzle)
        else:
            assert area == pytest.approx(curtain, rel=1e-12)
    full = S.effective_area_m2(P.stroke_m)
    assert full < 0.9 * S.seat_discharge_coefficient * S.curtain_area_m2(P.stroke_m)


def test_small_pressure_drop_tends_to_the_incompressible_series_formula():
    s = flow.SeriesFlow.from_params(dataclasses.replace(P, inlet_pressure_pa=1.001e5))
    x = P.stroke_m
    expected = flow.incompressible_series_area_m2(
        s.seat_discharge_coefficient * s.curtain_area_m2(x),
        s.nozzle_discharge_coefficient * s.nozzle_area_m2)
    assert s.effective_area_m2(x) == pytest.approx(expected, rel=1e-3)


def test_a_wide_nozzle_leaves_the_curtain_alone():
    s = flow.SeriesFlow.from_params(dataclasses.replace(P, nozzle_diameter_m=10e-3))
    x = 0.1e-3
    curtain = s.seat_discharge_coefficient * s.curtain_area_m2(x)
    assert s.effective_area_m2(x) == pytest.approx(curtain, rel=2e-3)


def test_static_flow_at_the_paper_case_is_below_the_min_rule():
    series = S.mass_flow_kg_per_s(P.stroke_m)
    paper = flow.static_flow_kg_per_s(P)
    assert paper / series == pytest.approx(1.15, abs=0.02)  # min() overstates by ~15 %


def test_the_paper_flow_functions_are_unchanged():
    assert flow.flow_area_m2(P.stroke_m, P) == pytest.approx(4.62047e-6, rel=1e-5)
    assert flow.static_flow_kg_per_s(P) == pytest.approx(2.03678e-3, rel=1e-5)


@pytest.mark.parametrize('inlet', [1.05e5, 2e5, 5.5e5])
def test_tabulated_curve_matches_the_exact_solution(inlet):
    """The hot-path table (cubic Hermite, exact slopes, knots at the choking lifts)."""
    p = dataclasses.replace(P, inlet_pressure_pa=inlet)
    s = flow.SeriesFlow.from_params(p)
    curve = flow.SeriesFlowCurve.build(s, p.stroke_m)
    static = s.mass_flow_kg_per_s(p.stroke_m)
    for k in range(1201):
        x = p.stroke_m * k / 1201
        assert curve.face_pressure_pa(x) == pytest.approx(
            s.intermediate_pressure_pa(x), abs=1e-8 * (inlet - P.manifold_pressure_pa))
        assert curve.mass_flow_kg_per_s(x) == pytest.approx(s.mass_flow_kg_per_s(x),
                                                            abs=1e-8 * static)
    assert curve.face_pressure_pa(0.0) == P.manifold_pressure_pa
    assert curve.mass_flow_kg_per_s(0.0) == 0.0


@pytest.mark.parametrize('inlet', [1.05e5, 2e5, 5.5e5])
def test_the_curves_python_lookup_is_the_kernels_bit_for_bit(inlet):
    """``SeriesFlowCurve``'s methods (bisect) give the compiled kernels' functions' bits,
    at knots, between them, at the ends, beyond them and at NaN."""
    p = dataclasses.replace(P, inlet_pressure_pa=inlet)
    curve = flow.SeriesFlowCurve.build(flow.SeriesFlow.from_params(p), p.stroke_m)
    n = len(curve.lifts_m)
    lifts = [p.stroke_m * k / 3001 for k in range(-3, 3005)] + list(curve.lifts_m) \
        + [math.nextafter(x, math.inf) for x in curve.lifts_m] + [math.nan, -0.0]
    for x in lifts:
        for ours, kernels in ((curve.face_pressure_pa, flow.tabulated_face_pressure_pa),
                              (curve.mass_flow_kg_per_s, flow.tabulated_mass_flow_kg_per_s)):
            assert ours(x).hex() == kernels(curve.table, 0, n, x).hex(), x


def test_choking_knots_are_where_the_pressure_ratios_are_critical():
    critical = flow.critical_pressure_ratio(S.heat_capacity_ratio)
    curtain, nozzle = flow._choking_lifts_m(S)
    assert S.intermediate_pressure_pa(curtain) == pytest.approx(critical * S.inlet_pressure_pa)
    assert S.intermediate_pressure_pa(nozzle) == pytest.approx(S.outlet_pressure_pa / critical)


def test_flow_function_slope_is_its_derivative():
    g, h = 1.11, 1e-7
    for r in (0.6, 0.8, 0.95):
        numeric = (flow.flow_function(r + h, g) - flow.flow_function(r - h, g)) / (2 * h)
        assert flow.flow_function_slope(r, g) == pytest.approx(numeric, rel=1e-6)
    assert flow.flow_function_slope(0.3, g) == 0.0
