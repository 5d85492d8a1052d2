"""Identification of the reluctance network on a measured small-signal inductance L(x).

The network (:class:`~injector_sim.model.elements.magnetics.MagneticCircuit`) is geometry: its coil
turns, leakage inductance and the gap at the stop are parameters of the injector, so a change
of stroke, seat area, spring or mass changes only that part of the same injector. Fitting them
to a measured L(x) (the paper's L(0) and Eq. 9, Fig. 3) is this explicit step:
:func:`fit_magnetic_network` returns the parameters with the three fitted, and
``python -m injector_sim identify --magnetics`` writes them into a params file with their
source (docs/physics_extensions.md Sec. 3).

With the iron at its initial permeability (the small-signal state an LCR meter measures),
L(x) = L_sigma + K / (G0 - x) with K = N^2 mu_0 A_g. Its three constants are fixed by three
properties of the paper's L(x) where the paper is valid: L(0) (the seated current rise),
dL/dx(0) = 0.990 H/m (the breakaway force) and L(s) - L(0) = int Eq. 9 (the magnetic work over
the stroke at constant current).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from injector_sim.model.elements import physics
from injector_sim.model.elements.magnetics import (
    MU_0_H_PER_M,
    IronPath,
    MagneticCircuit,
    magnetics_for,
)
from injector_sim.model.params import InjectorParams, ParameterError

FITTED_FIELDS = ('coil_turns', 'constant_gap_m', 'leakage_inductance_h')
"""The parameters :func:`fit_magnetic_network` sets."""


@dataclass(frozen=True)
class InductanceTargets:
    """What the reluctance network must reproduce at small current: L(0), dL/dx(0), and the
    rise L(s) - L(0) over the stroke (the integral of Eq. 9)."""

    inductance_at_seat_h: float
    gradient_at_seat_h_per_m: float
    rise_over_stroke_h: float
    stroke_m: float

    @classmethod
    def from_params(cls, p: InjectorParams) -> InductanceTargets:
        seat = physics.inductance_h(0.0, p)
        return cls(seat, physics.inductance_gradient_h_per_m(0.0, p),
                   physics.inductance_h(p.stroke_m, p) - seat, p.stroke_m)


def identify_circuit(targets: InductanceTargets, pole_area_m2: float, iron: IronPath,
                     eddy_conductance_s: float = 0.0) -> MagneticCircuit:
    """The circuit whose small-signal L(x) = L_sigma + K / (G0 - x) meets ``targets`` exactly.

    dL/dx(0) = K / G0^2 and L(s) - L(0) = K s / (G0 (G0 - s)) give
    G0 = s dL / (dL - s L'(0)), K = L'(0) G0^2, L_sigma = L(0) - K / G0; then
    N = sqrt(K / (mu_0 A_g)) and the constant gap g_c = G0 - s - (iron's air-equivalent length).
    """
    s, slope, rise = targets.stroke_m, targets.gradient_at_seat_h_per_m, targets.rise_over_stroke_h
    if not (slope > 0.0 and rise > s * slope):
        raise ParameterError(
            f'the inductance over the stroke (rise {rise:.4g} H, dL/dx(0) {slope:.4g} H/m) '
            'cannot come from a closing gap: a reluctance network needs dL/dx(0) > 0 and a mean '
            'gradient above dL/dx(0)')
    total_gap = s * rise / (rise - s * slope)
    k = slope * total_gap * total_gap
    leakage = targets.inductance_at_seat_h - k / total_gap
    iron_gap = iron.small_signal_reluctance_per_h * MU_0_H_PER_M * pole_area_m2
    constant_gap = total_gap - s - iron_gap
    if leakage <= 0.0:
        raise ParameterError(f'identified leakage inductance {leakage:.4g} H <= 0: L(0) is too '
                             'small for the Eq. 9 gradient')
    if constant_gap < 0.0:
        raise ParameterError(
            f'the iron path alone ({iron_gap * 1e3:.4g} mm air-equivalent) exceeds the '
            f'identified reluctance ({(total_gap - s) * 1e3:.4g} mm at the stop): shorten '
            'iron_path_length_m or raise its area or permeability')
    turns = math.sqrt(k / (MU_0_H_PER_M * pole_area_m2))
    return MagneticCircuit(turns, pole_area_m2, constant_gap, s, leakage, iron,
                           eddy_conductance_s)


@dataclass(frozen=True)
class InductanceMatch:
    """How the identified circuit's small-signal L(x) compares with the paper's."""

    valid_lift_m: float
    """Lift up to which Eq. 9's dL/dx rises as the gap closes (its maximum, or the stroke)."""
    max_inductance_error: float
    """max |L_circuit - L_paper| / L_paper over the stroke."""
    inductance_error_at_stop: float
    gradient_error_at_seat: float
    max_gradient_error_valid: float
    """max |dL/dx_circuit - Eq. 9| / Eq. 9 over [0, valid_lift_m]."""
    gradient_at_stop_h_per_m: float
    paper_gradient_at_stop_h_per_m: float


def inductance_match(circuit: MagneticCircuit, p: InjectorParams,
                     samples: int = 401) -> InductanceMatch:
    s = p.stroke_m
    curvature = p.inductance_gradient_curvature_h_per_m3
    slope = p.inductance_gradient_slope_h_per_m2
    peak = -slope / (2.0 * curvature) if curvature < 0.0 else s
    valid = min(max(peak, 0.0), s)
    lifts = [s * k / (samples - 1) for k in range(samples)]
    l_error = max(abs(circuit.small_signal_inductance_h(x) - physics.inductance_h(x, p))
                  / physics.inductance_h(x, p) for x in lifts)
    g_error = max(abs(circuit.small_signal_inductance_gradient_h_per_m(x)
                      - physics.inductance_gradient_h_per_m(x, p))
                  / physics.inductance_gradient_h_per_m(x, p)
                  for x in (valid * k / (samples - 1) for k in range(samples)))
    seat_paper = physics.inductance_gradient_h_per_m(0.0, p)
    return InductanceMatch(
        valid, l_error,
        abs(circuit.small_signal_inductance_h(s) - physics.inductance_h(s, p))
        / physics.inductance_h(s, p),
        abs(circuit.small_signal_inductance_gradient_h_per_m(0.0) - seat_paper) / seat_paper,
        g_error, circuit.small_signal_inductance_gradient_h_per_m(s),
        physics.inductance_gradient_h_per_m(s, p))


def fit_magnetic_network(p: InjectorParams) -> InjectorParams:
    """``p`` with the network's turns, constant gap and leakage fitted to its L(0) and Eq. 9
    over its stroke (:func:`identify_circuit` on ``p``'s pole area and iron path)."""
    circuit = identify_circuit(InductanceTargets.from_params(p), p.pole_area_m2,
                               MagneticCircuit.from_params(p).iron)
    return p.replace(coil_turns=circuit.turns, constant_gap_m=circuit.constant_gap_m,
                     leakage_inductance_h=circuit.leakage_inductance_h)


def fitted_sources(p: InjectorParams, command: str) -> dict[str, str]:
    """The source of each fitted field of ``p`` for its params file: what it was fitted to,
    and the ``command`` that fitted it."""
    text = (f'identified: the reluctance network fitted to L(0) = {p.inductance_at_seat_h:g} H '
            f'and Eq. 9 over the {p.stroke_m * 1e3:g} mm stroke by `{command}`')
    return dict.fromkeys(FITTED_FIELDS, text)


def seated_inductance_field(p: InjectorParams) -> str:
    """The parameter that moves L(0) at a fixed dL/dx for ``p``'s magnetics (what a fit of the
    opening delay frees): Eq. 9's L(0) itself, or the network's leakage inductance."""
    if isinstance(magnetics_for(p), MagneticCircuit):
        return 'leakage_inductance_h'
    return 'inductance_at_seat_h'


def free_for_magnetics(p: InjectorParams, names: Sequence[str] | None
                       ) -> tuple[list[str] | None, list[str]]:
    """Free parameters ``names`` with L(0) freed as :func:`seated_inductance_field` says for
    ``p`` (the network's L(0) follows from its coil and gaps), and a note for each swap."""
    field_name = seated_inductance_field(p)
    if names is None or field_name == 'inductance_at_seat_h':
        return (None if names is None else list(names)), []
    swapped = [field_name if name in ('inductance_at_seat_h', 'inductance_at_seat') else name
               for name in names]
    notes = [f'inductance_at_seat_h: freed as {field_name} (the reluctance network sets L(0) '
             'from its coil and gaps; the leakage moves L(0) at a fixed dL/dx)'] \
        if swapped != list(names) else []
    return swapped, notes
