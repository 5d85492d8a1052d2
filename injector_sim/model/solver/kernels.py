"""The MOVING phase's hot path: the right-hand side, guard location and the knot extension
loop, as functions of plain numbers that :func:`~injector_sim.model.solver.jit.kernel` compiles.

Everything here calls the one implementation of the equations (:mod:`physics`, the drive
voltage, the flow curve) and of the integrator (:mod:`integrator`); nothing is restated. The
stepper (:class:`~injector_sim.model.automaton.stepper.InjectorModel`) calls only the three kernels
:func:`extend_knots`, :func:`step` and :func:`derivative`; the compiled automaton's paper
segments (:mod:`~injector_sim.model.solver.paper_segments`,
:mod:`~injector_sim.model.automaton.paper_modes`) call them too, and the hold formulas
:func:`hold_current_a` and :func:`exp_crossing_s`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import blocks_at_zero, coil_voltage_v
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.integrator import hermite, hermite_root, try_step
from injector_sim.model.solver.jit import jitable, kernel
from injector_sim.model.solver.trajectory import step_mass_kg


class MovingParams(NamedTuple):
    """The parameters the MOVING equations read, under the names :mod:`physics`, the drive
    circuit and the flow curve use (so those functions take this in place of theirs)."""

    inductance_gradient_curvature_h_per_m3: float
    inductance_gradient_slope_h_per_m2: float
    inductance_gradient_h_per_m: float
    inductance_at_seat_h: float
    coil_resistance_ohm: float
    spring_stiffness_n_per_m: float
    spring_preload_m: float
    viscous_friction_n_s_per_m: float
    frontal_area_m2: float
    drag_coefficient: float
    air_density_kg_per_m3: float
    kinetic_friction_n: float
    plunger_mass_kg: float
    stroke_m: float
    supply_voltage_v: float
    clamp_voltage_v: float
    clamps_off: bool
    per_lift_kg_per_s_m: float
    max_kg_per_s: float


def moving_params(p: InjectorParams, drive, curve) -> MovingParams:
    """The kernels' parameter tuple for ``p`` with its drive circuit and flow curve."""
    own = {name: float(getattr(p, name)) for name in MovingParams._fields[:14]}
    return MovingParams(**own, supply_voltage_v=float(drive.supply_voltage_v),
                        clamp_voltage_v=float(drive.clamp_voltage_v),
                        clamps_off=bool(drive.clamps_off),
                        per_lift_kg_per_s_m=float(curve.per_lift_kg_per_s_m),
                        max_kg_per_s=float(curve.max_kg_per_s))


def kernel_config(p: MovingParams, tolerance: float, atol: tuple[float, float, float],
                  max_step_s: float) -> np.ndarray:
    """``p`` and the error control as one float array: what the kernels take (a compiled
    function's dispatch on one array is cheap, on a 19-field named tuple it is not)."""
    return np.array([*p, tolerance, *atol, max_step_s], dtype=np.float64)


_N = len(MovingParams._fields)


@jitable
def unpack(c):
    """(MovingParams, tolerance, atol, max step) from :func:`kernel_config`'s array."""
    p = MovingParams(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11],
                     c[12], c[13], c[14], c[15], c[16] != 0.0, c[17], c[18])
    return p, c[_N], (c[_N + 1], c[_N + 2], c[_N + 3]), c[_N + 4]


@jitable
def hold_current_a(i_inf_a: float, entry_current_a: float, since_entry_s: float,
                   time_constant_s: float) -> float:
    """Coil current in a hold (SEATED or OPEN: constant L): the exponential from the entry
    current towards ``i_inf_a`` = U / R."""
    return i_inf_a + (entry_current_a - i_inf_a) * math.exp(-since_entry_s / time_constant_s)


@jitable
def exp_crossing_s(i0: float, i_inf: float, level: float, tau_s: float) -> float:
    """Time for I(t) = i_inf + (i0 - i_inf) exp(-t/tau) to reach ``level``; inf if never."""
    if i0 == level:
        return 0.0
    if (i0 - level) * (i_inf - level) >= 0.0:
        return math.inf
    return tau_s * math.log((i0 - i_inf) / (level - i_inf))


EXIT_KINDS = ('current_zero', 'reverse', 'seat', 'stop')
"""Guard names by code; in name order, so ties between codes break as they would by name."""
_CURRENT_ZERO, _REVERSE, _SEAT, _STOP = 0, 1, 2, 3


@jitable
def moving_rhs(level: int, current_a: float, x_m: float, v_m_per_s: float, p: MovingParams
               ) -> tuple[float, float]:
    """(dI/dt, dv/dt) of Eq. 7 and Eq. 8 while MOVING."""
    voltage_v = coil_voltage_v(level, current_a, p.supply_voltage_v, p.clamp_voltage_v,
                               p.clamps_off)
    return (physics.current_derivative_a_per_s(voltage_v, current_a, x_m, v_m_per_s, p),
            physics.moving_acceleration_m_per_s2(current_a, x_m, v_m_per_s, p))


@jitable
def _rhs(context, current_a, x_m, v_m_per_s):
    """:func:`moving_rhs` in :func:`try_step`'s form; its ``level`` slot carries the context
    (level, parameters), which it passes through unchanged."""
    return moving_rhs(context[0], current_a, x_m, v_m_per_s, context[1])


@jitable
def locate_event(level: int, h: float, i0: float, x0: float, v0: float, di0: float, a0: float,
                 i1: float, x1: float, v1: float, di1: float, a1: float, p: MovingParams
                 ) -> tuple[int, float, float, float, float]:
    """Earliest guard crossing in the step as (kind code, fraction, I, x, v at the crossing);
    kind -1 if none. Ties go to the lower code (the lower name)."""
    stroke = p.stroke_m
    kind, s = -1, 2.0
    if x0 > 0.0 >= x1:
        s, kind = hermite_root(x0, v0, x1, v1, h, 0.0), _SEAT
    if x0 < stroke <= x1:
        r = hermite_root(x0, v0, x1, v1, h, stroke)
        if kind < 0 or r < s or (r == s and _STOP < kind):
            s, kind = r, _STOP
    if v0 * v1 < 0.0:
        r = hermite_root(v0, a0, v1, a1, h, 0.0)
        if kind < 0 or r < s or (r == s and _REVERSE < kind):
            s, kind = r, _REVERSE
    if i0 > 0.0 >= i1 and blocks_at_zero(level, p.clamps_off):
        r = hermite_root(i0, di0, i1, di1, h, 0.0)
        if kind < 0 or r < s or (r == s and _CURRENT_ZERO < kind):
            s, kind = r, _CURRENT_ZERO
    if kind < 0:
        return -1, 0.0, 0.0, 0.0, 0.0
    current = hermite(i0, di0, i1, di1, h, s)
    lift = hermite(x0, v0, x1, v1, h, s)
    velocity = hermite(v0, a0, v1, a1, h, s)
    if kind == _SEAT:
        lift, velocity = 0.0, 0.0
    elif kind == _STOP:
        lift, velocity = stroke, 0.0
    elif kind == _REVERSE:
        velocity = 0.0
    else:
        current = 0.0
    return kind, s, current, min(max(lift, 0.0), stroke), velocity


@kernel
def extend_knots(level, config, tau, i0, x0, v0, di0, a0, h, mass_kg, tau_needed, out):
    """Integrate from the knot (tau, I, x, v, dI/dt, dv/dt, proposed h) with the injected mass
    ``mass_kg`` there (``config``: :func:`kernel_config`), writing each accepted step's knot
    and mass as a row of ``out`` (n x 8), until a knot reaches ``tau_needed``, a guard is
    crossed or ``out`` is full.

    Returns (rows written, exit kind code or -1, exit tau, I, x, v, RHS evaluations)."""
    p, tolerance, atol, max_step_s = unpack(config)
    context = (level, p)
    evaluations = 0
    n = 0
    while n < out.shape[0]:
        while True:
            evaluations += 6
            step = try_step(_rhs, context, i0, x0, v0, di0, a0, h, tolerance, atol,
                            max_step_s)
            if step is not None:
                break
            h *= 0.25
        i1, x1, v1, di1, a1, h_next = step
        tau1 = tau + h
        mass_kg = mass_kg + step_mass_kg(p, x0, v0, x1, v1, h, 1.0)
        row = out[n]
        row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7] = \
            tau1, i1, x1, v1, di1, a1, h_next, mass_kg
        n += 1
        kind, s, current, lift, velocity = locate_event(level, h, i0, x0, v0, di0, a0, i1, x1,
                                                        v1, di1, a1, p)
        if kind >= 0:
            return n, kind, tau + s * (tau1 - tau), current, lift, velocity, evaluations
        if tau1 >= tau_needed:
            break
        tau, i0, x0, v0, di0, a0, h = tau1, i1, x1, v1, di1, a1, h_next
    return n, -1, 0.0, 0.0, 0.0, 0.0, evaluations


@kernel
def step(level, config, i0, x0, v0, di0, a0, h):
    """One Dormand-Prince step of the MOVING equations; None if rejected."""
    p, tolerance, atol, max_step_s = unpack(config)
    return try_step(_rhs, (level, p), i0, x0, v0, di0, a0, h, tolerance, atol,
                    max_step_s)


@kernel
def derivative(level, config, current_a, x_m, v_m_per_s):
    """(dI/dt, dv/dt) of Eq. 7 and Eq. 8 while MOVING."""
    return moving_rhs(level, current_a, x_m, v_m_per_s, unpack(config)[0])


def knot_buffer(rows: int = 256) -> np.ndarray:
    """Scratch rows for :func:`extend_knots`."""
    return np.empty((rows, 8))


_warm = False


def warm_up() -> None:
    """Compile the kernels, or load them from numba's disk cache, now rather than inside the
    first MOVING phase (a cold compile takes seconds, a cache load a few tenths); once per
    process."""
    global _warm
    if _warm:
        return
    _warm = True
    config = kernel_config(moving_params(InjectorParams(), _Drive(), _Drive()), 1e-8,
                           (1e-8, 1e-11, 1e-8), 1e-4)
    i, di, a = 1.0, 0.0, 0.0
    derivative(1, config, i, 0.0, 0.0)
    step(1, config, i, 0.0, 0.0, di, a, 1e-7)
    extend_knots(1, config, 0.0, i, 0.0, 0.0, di, a, 1e-7, 0.0, 0.0, knot_buffer(1))


class _Drive:
    """Stand-in drive circuit and flow curve for :func:`warm_up` (only the types matter)."""

    supply_voltage_v = clamp_voltage_v = per_lift_kg_per_s_m = max_kg_per_s = 1.0
    clamps_off = True
