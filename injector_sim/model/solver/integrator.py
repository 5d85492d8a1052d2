"""Dormand-Prince 5(4) step, cubic Hermite dense output and the one root location.

The state is (I, x, v) with dx/dt = v, so the right-hand side returns only (dI/dt, dv/dt) and
the lift's stage derivatives are the stage velocities. Nothing here knows about modes or guards:
the caller decides what a crossing means. Everything is written out in scalars, without arrays
or loops over stages: this is the inner loop of every uncached MOVING phase, in pure Python.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from injector_sim.model.solver.jit import jitable

Derivative = Callable[[int, float, float, float], tuple[float, float]]
"""``f(level, current_a, lift_m, velocity_m_per_s) -> (dI/dt, dv/dt)``; ``level`` is passed
through unchanged (the caller's switch level)."""

Step = tuple[float, float, float, float, float, float]
"""An accepted step: (I, x, v, dI/dt, dv/dt) at its end, and the proposed next step size."""

# Dormand-Prince 5(4) tableau.
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
_E1, _E3, _E4, _E5, _E6, _E7 = (71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525,
                                -1 / 40)


@jitable
def try_step(f: Derivative, level: int, i0: float, x0: float, v0: float, di0: float, a0: float,
             h: float, tolerance: float, atol: tuple[float, float, float], max_step_s: float
             ) -> Step | None:
    """One Dormand-Prince step of size ``h`` from (i0, x0, v0) with derivatives (di0, a0).

    Six RHS evaluations: the seventh stage is the end point's derivative, returned for reuse
    as the next step's first (FSAL). The error is the RMS over the three components of the
    4th/5th-order difference, each scaled by ``atol + tolerance * |y|`` (``tolerance``
    relative, ``atol`` in A, m, m/s); the step is rejected (None: retry with a smaller h) if
    that exceeds 1 or is not finite. The norm is inline rather than a function of its own to
    save a call per step.
    """
    k1i, k1x, k1v = di0, v0, a0
    i2 = i0 + h * _A21 * k1i
    x2 = x0 + h * _A21 * k1x
    v2 = v0 + h * _A21 * k1v
    k2i, k2v = f(level, i2, x2, v2)
    k2x = v2
    i3 = i0 + h * (_A31 * k1i + _A32 * k2i)
    x3 = x0 + h * (_A31 * k1x + _A32 * k2x)
    v3 = v0 + h * (_A31 * k1v + _A32 * k2v)
    k3i, k3v = f(level, i3, x3, v3)
    k3x = v3
    i4 = i0 + h * (_A41 * k1i + _A42 * k2i + _A43 * k3i)
    x4 = x0 + h * (_A41 * k1x + _A42 * k2x + _A43 * k3x)
    v4 = v0 + h * (_A41 * k1v + _A42 * k2v + _A43 * k3v)
    k4i, k4v = f(level, i4, x4, v4)
    k4x = v4
    i5 = i0 + h * (_A51 * k1i + _A52 * k2i + _A53 * k3i + _A54 * k4i)
    x5 = x0 + h * (_A51 * k1x + _A52 * k2x + _A53 * k3x + _A54 * k4x)
    v5 = v0 + h * (_A51 * k1v + _A52 * k2v + _A53 * k3v + _A54 * k4v)
    k5i, k5v = f(level, i5, x5, v5)
    k5x = v5
    i6 = i0 + h * (_A61 * k1i + _A62 * k2i + _A63 * k3i + _A64 * k4i + _A65 * k5i)
    x6 = x0 + h * (_A61 * k1x + _A62 * k2x + _A63 * k3x + _A64 * k4x + _A65 * k5x)
    v6 = v0 + h * (_A61 * k1v + _A62 * k2v + _A63 * k3v + _A64 * k4v + _A65 * k5v)
    k6i, k6v = f(level, i6, x6, v6)
    k6x = v6
    i1 = i0 + h * (_B1 * k1i + _B3 * k3i + _B4 * k4i + _B5 * k5i + _B6 * k6i)
    x1 = x0 + h * (_B1 * k1x + _B3 * k3x + _B4 * k4x + _B5 * k5x + _B6 * k6x)
    v1 = v0 + h * (_B1 * k1v + _B3 * k3v + _B4 * k4v + _B5 * k5v + _B6 * k6v)
    k7i, k7v = f(level, i1, x1, v1)
    k7x = v1
    ai, ax, av = atol
    ei = h * (_E1 * k1i + _E3 * k3i + _E4 * k4i + _E5 * k5i + _E6 * k6i + _E7 * k7i)
    ex = h * (_E1 * k1x + _E3 * k3x + _E4 * k4x + _E5 * k5x + _E6 * k6x + _E7 * k7x)
    ev = h * (_E1 * k1v + _E3 * k3v + _E4 * k4v + _E5 * k5v + _E6 * k6v + _E7 * k7v)
    error = math.sqrt(((ei / (ai + tolerance * max(abs(i0), abs(i1)))) ** 2
                       + (ex / (ax + tolerance * max(abs(x0), abs(x1)))) ** 2
                       + (ev / (av + tolerance * max(abs(v0), abs(v1)))) ** 2) / 3)
    if error > 1.0 or not math.isfinite(error):
        return None
    factor = 5.0 if error == 0.0 else min(5.0, max(0.2, 0.9 * error ** -0.2))
    return i1, x1, v1, k7i, k7v, min(h * factor, max_step_s)


@jitable
def hermite(y0: float, f0: float, y1: float, f1: float, h: float, s: float) -> float:
    """Cubic Hermite interpolant through (y0, f0) and (y1, f1) over a step ``h``, at the
    fraction ``s`` of the step."""
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * f0
            + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * h * f1)


@jitable
def hermite_integral(y0: float, f0: float, y1: float, f1: float, h: float, s: float) -> float:
    """Exact integral of the cubic Hermite interpolant over the first fraction ``s`` of a step."""
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    return h * ((s4 / 2 - s3 + s) * y0 + (s4 / 4 - 2 * s3 / 3 + s2 / 2) * h * f0
                + (s3 - s4 / 2) * y1 + (s4 / 4 - s3 / 3) * h * f1)


@jitable
def illinois_root(value, args, g_lo: float, g_hi: float, scale: float, resolution: float,
                  rounds: int) -> float:
    """Fraction s in (0, 1] where ``value(args, s)`` changes sign, given its values ``g_lo``
    at 0 and ``g_hi`` at 1 (Illinois regula falsi): the one root location of every guard,
    on a single interpolated component (:func:`hermite_root`) or on a function of the whole
    interpolated state (the extended model's force and current guards).

    Stops at a zero, when the bracket times ``scale`` is narrower than ``resolution``, or
    after ``rounds`` rounds (then the bracket's upper end)."""
    lo, hi = 0.0, 1.0
    if g_hi == 0.0:
        return 1.0
    side = 0
    for _ in range(rounds):
        s = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        g = value(args, s)
        if g == 0.0 or (hi - lo) * scale < resolution:
            return s
        if (g > 0.0) == (g_hi > 0.0):
            hi, g_hi = s, g
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = s, g
            if side == -1:
                g_hi *= 0.5
            side = -1
    return hi


@jitable
def _hermite_offset(args, s: float) -> float:
    """The interpolant minus the target, ``args`` = (y0, f0, y1, f1, h, target)."""
    y0, f0, y1, f1, h, target = args
    return hermite(y0, f0, y1, f1, h, s) - target


@jitable
def hermite_root(y0: float, f0: float, y1: float, f1: float, h: float, target: float) -> float:
    """Fraction s in (0, 1] where the interpolant crosses ``target`` (:func:`illinois_root`).

    The caller guarantees a sign change of ``y - target`` between the step's ends; iteration
    stops when the bracket is narrower than 1e-14 s or after 100 rounds."""
    return illinois_root(_hermite_offset, (y0, f0, y1, f1, h, target), y0 - target,
                         y1 - target, h, 1e-14, 100)
