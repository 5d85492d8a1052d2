"""The extended model's hot path: right-hand side, Dormand-Prince step and the knot extension
loop with its guards, as functions of plain numbers that
:func:`~injector_sim.model.solver.jit.kernel`
compiles (as :mod:`~injector_sim.model.solver.kernels` does for the paper's MOVING phase).

Every equation is the elements' own jitable function (:mod:`electrical`, :mod:`magnetics`,
:mod:`flow`, :mod:`seat_force`, :mod:`physics`, :mod:`drivers`); nothing is restated. The
parameters are one float array (:func:`extended_config`, layout in the ``_*`` indices below);
the supply voltage is its entry :data:`SUPPLY_VOLTAGE`, read at every evaluation, so a stepper
changes it by writing that entry (nothing is compiled in).

The state is :mod:`~injector_sim.model.automaton.extended_stepper`'s vector ``(q..., x, v, m,
E...)``.
The pressure force F_p(x) is a function argument of the RHS: None for the tabulated seat
force (what the kernels pass; it is then called directly), or a Python override
(``ExtendedModel(seat_force=...)``) that runs the same loop uncompiled in its place.
``INJECTOR_SIM_JIT=0`` runs the same source in Python, bit for bit.

Squares in the error norm are ``r ** c[_TWO]`` (2.0 read from the config): CPython evaluates
``r ** 2`` as ``pow(r, 2.0)``, which differs from ``r * r`` in the last bit for about one
argument in a thousand, and LLVM rewrites a literal ``** 2`` into ``r * r``.
"""

from __future__ import annotations

import math

import numpy as np

from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import blocks_at_zero, coil_voltage_v
from injector_sim.model.elements.electrical import (
    EDDY,
    electrical_current,
    electrical_derivative,
    electrical_eddy_power_w,
    electrical_force,
)
from injector_sim.model.elements.flow import (
    flow_at,
    tabulated_face_pressure_and_flow,
    tabulated_face_pressure_pa,
    tabulated_mass_flow_kg_per_s,
)
from injector_sim.model.elements.magnetics import CircuitParams, MaterialParams
from injector_sim.model.elements.seat_force import face_force_n
from injector_sim.model.solver.integrator import (
    _A21,
    _A31,
    _A32,
    _A41,
    _A42,
    _A43,
    _A51,
    _A52,
    _A53,
    _A54,
    _A61,
    _A62,
    _A63,
    _A64,
    _A65,
    _B1,
    _B3,
    _B4,
    _B5,
    _B6,
    _E1,
    _E3,
    _E4,
    _E5,
    _E6,
    _E7,
    hermite,
    hermite_root,
    illinois_root,
)
from injector_sim.model.solver.jit import jitable, kernel
from injector_sim.model.solver.kernels import MovingParams

_SEATED, _MOVING, _OPEN = 0, 1, 2
"""Mode codes (:class:`~injector_sim.model.automaton.stepper.Mode`)."""
_OFF, _ON = 0, 1
"""Switch level codes (:class:`~injector_sim.model.elements.drivers.SwitchLevel`)."""

EXIT_KINDS = ('breakaway', 'current_zero', 'reconduct', 'release', 'reverse', 'seat', 'stop')
"""Exit names by code, in name order: ties between guards break as ``min`` over (s, name)."""
_BREAKAWAY, _CURRENT_ZERO, _RECONDUCT, _RELEASE, _REVERSE, _SEAT, _STOP = range(7)

_SETTLED_FLUX_WB = 1e-15
"""Below this the open coil's decaying flux is zeroed in a hold
(docs/physics_integration_notes.md Sec. 2)."""

# Config layout: MovingParams' fields, then the extended model's own entries.
_P = len(MovingParams._fields)
SUPPLY_VOLTAGE = MovingParams._fields.index('supply_voltage_v')
"""Index of the supply voltage in the config array (writable between steps)."""
_CLAMP_VOLTAGE = MovingParams._fields.index('clamp_voltage_v')
_CLAMPS_OFF = MovingParams._fields.index('clamps_off')
_STROKE = MovingParams._fields.index('stroke_m')
(_KIND, _DRAIN_CLAMP, _RESISTANCE, _PRESSURE_TABLE, _SEATED_FORCE, _SEAT_AREA, _INLET_PRESSURE,
 _FLOW_TABLE, _TOLERANCE, _ATOL, _MAX_STEP, _MAX_HOLD_STEP, _SEAT_LOAD, _STOP_PULL, _TWO,
 _CIRCUIT) = (_P + k for k in (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 14, 15, 16, 17, 18))
_N_CIRCUIT = 14
_TABLE_SIZE = _CIRCUIT + _N_CIRCUIT
_TABLES = _TABLE_SIZE + 1
"""Then :attr:`~injector_sim.model.elements.flow.SeriesFlowCurve.table` (``c[_TABLE_SIZE]``
knots)."""


def extended_config(*, moving: MovingParams, kind: int, drain_clamp: bool,
                    resistance_ohm: float, seat_force_enabled: bool, seated_force_n: float,
                    seat_area_m2: float, inlet_pressure_pa: float, series_flow: bool,
                    tolerance: float, atol: tuple[float, ...], max_step_s: float,
                    max_hold_step_s: float, seat_load_n: float, stop_pull_n: float,
                    circuit: CircuitParams | None, curve) -> np.ndarray:
    """The kernels' float array (``curve``: the :class:`~flow.SeriesFlowCurve` of F_p and
    the flow when either extension is on, else None)."""
    material = circuit.material if circuit is not None else MaterialParams(
        False, 1.0, 1.0, 0.0, 0.0, 1.0)
    circuit_values = [1.0] * (_N_CIRCUIT - 6) if circuit is None else [
        circuit.turns, circuit.pole_area_m2, circuit.constant_gap_m, circuit.stroke_m,
        circuit.leakage_inductance_h, circuit.iron_length_m, circuit.iron_area_m2,
        circuit.eddy_conductance_s]
    table = () if curve is None else curve.table
    padded = (*atol, *([0.0] * (4 - len(atol))))
    return np.array([
        *moving, kind, drain_clamp, resistance_ohm, seat_force_enabled, seated_force_n,
        seat_area_m2, inlet_pressure_pa, series_flow and curve is not None, tolerance,
        *padded, max_step_s, max_hold_step_s, seat_load_n, stop_pull_n, 2.0,
        *circuit_values, *material, len(table) // 5, *table],
        dtype=np.float64)


@jitable
def _moving(c) -> MovingParams:
    return MovingParams(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10],
                        c[11], c[12], c[13], c[14], c[15], c[16] != 0.0, c[17], c[18])


@jitable
def _circuit(c) -> CircuitParams:
    k = _CIRCUIT
    return CircuitParams(c[k], c[k + 1], c[k + 2], c[k + 3], c[k + 4], c[k + 5], c[k + 6],
                         MaterialParams(c[k + 8] != 0.0, c[k + 9], c[k + 10], c[k + 11],
                                        c[k + 12], c[k + 13]), c[k + 7])


@jitable
def _size(c) -> int:
    return 2 if int(c[_KIND]) == EDDY else 1


@jitable
def drive_voltage_v(level: int, current_a: float, c) -> float:
    """Coil voltage of the drive circuit (:class:`~drivers.DriveCircuit`, or the drain clamp
    of :class:`~drivers.DrainClampCircuit`, which sees U_supply - U_clamp while clamping)."""
    supply = c[SUPPLY_VOLTAGE]
    if c[_DRAIN_CLAMP] != 0.0:
        if level == _ON:
            return supply
        if level == _OFF and current_a > 0.0:
            return supply - c[_CLAMP_VOLTAGE]
        return 0.0
    return coil_voltage_v(level, current_a, supply, c[_CLAMP_VOLTAGE], c[_CLAMPS_OFF] != 0.0)


@jitable
def table_pressure_force_n(c, x_m: float) -> float:
    """F_p(x) while MOVING: 0 (the paper's), or A_seat (p1 - p_m(x)) from the table."""
    if c[_PRESSURE_TABLE] == 0.0:
        return 0.0
    if x_m <= 0.0:
        return c[_SEATED_FORCE]
    return face_force_n(c[_SEAT_AREA], c[_INLET_PRESSURE], tabulated_face_pressure_pa(
        c, _TABLES, int(c[_TABLE_SIZE]), x_m))


@jitable
def mass_flow_kg_per_s(c, x_m: float) -> float:
    """Mass flow: the series restrictions' table, or the paper's curve."""
    if c[_FLOW_TABLE] != 0.0:
        return tabulated_mass_flow_kg_per_s(c, _TABLES, int(c[_TABLE_SIZE]), x_m)
    p = _moving(c)
    return flow_at(p.per_lift_kg_per_s_m, p.max_kg_per_s, x_m)


@jitable
def moving_pressure_force_and_flow(c, x_m: float) -> tuple[float, float]:
    """(:func:`table_pressure_force_n`, :func:`mass_flow_kg_per_s`) while MOVING: one table
    lookup for both when both are tabulated (the same numbers)."""
    if c[_PRESSURE_TABLE] != 0.0 and c[_FLOW_TABLE] != 0.0 and x_m > 0.0:
        face_pa, flow = tabulated_face_pressure_and_flow(c, _TABLES, int(c[_TABLE_SIZE]), x_m)
        return face_force_n(c[_SEAT_AREA], c[_INLET_PRESSURE], face_pa), flow
    return table_pressure_force_n(c, x_m), mass_flow_kg_per_s(c, x_m)


@jitable
def derivative_with(pressure, c, y, mode: int, level: int, open_coil: bool):
    """dy/dt in ``mode`` at switch ``level`` (``open_coil``: switch blocked, I = 0), with
    ``pressure(c, x)`` the pressure force F_p while MOVING (None: :func:`table_pressure_force_n`,
    called directly: a function passed as an argument costs a compiled RHS ~200 ns)."""
    out = np.empty(len(y))
    derivative_into(pressure, c, y, mode, level, open_coil, out)
    return out


@jitable
def derivative_into(pressure, c, y, mode: int, level: int, open_coil: bool, out,
                    direction: float = 0.0) -> None:
    """:func:`derivative_with` written into ``out``; ``direction`` (+1 or -1, 0: the sign of
    v) the sense of sliding that sets the kinetic friction's sign (:func:`extend_with`)."""
    p = _moving(c)
    circuit = _circuit(c)
    kind = int(c[_KIND])
    n = _size(c)
    q0, q1 = y[0], (y[1] if n == 2 else 0.0)
    x, v = y[n], y[n + 1]
    current = electrical_current(kind, q0, x, circuit)
    if open_coil:
        u = 0.0
    elif blocks_at_zero(level, p.clamps_off):
        # The clamping voltage continued through I = 0 (the current-zero guard ends the
        # segment there): the interpolant of I stays smooth up to the root.
        u = drive_voltage_v(level, 1.0, c)
    else:
        u = drive_voltage_v(level, current, c)
    moving = mode == _MOVING
    d0, d1 = electrical_derivative(kind, q0, q1, u, x, v if moving else 0.0, open_coil,
                                   c[_RESISTANCE], p, circuit)
    if moving:
        if pressure is None:
            f_p, flow = moving_pressure_force_and_flow(c, x)
        else:
            f_p, flow = pressure(c, x), mass_flow_kg_per_s(c, x)
        driving = electrical_force(kind, q0, y[n - 1], x, p, circuit) \
            - physics.spring_force_n(x, p) - f_p
        resisting = (physics.coulomb_friction_n(v if direction == 0.0 else direction,
                                                driving, p)
                     + physics.viscous_friction_n(v, p) + physics.aerodynamic_drag_n(v, p))
        accel = (driving - resisting) / p.plunger_mass_kg
        friction_power, pressure_power, dx = resisting * v, f_p * v, v
    else:
        accel = friction_power = pressure_power = dx = 0.0
        flow = mass_flow_kg_per_s(c, x)
    clamp = c[_CLAMP_VOLTAGE] * current if c[_DRAIN_CLAMP] != 0.0 and level == _OFF \
        and not open_coil else 0.0
    out[0] = d0
    if n == 2:
        out[1] = d1
    out[n] = dx
    out[n + 1] = accel
    out[n + 2] = flow
    out[n + 3] = u * current + clamp
    out[n + 4] = c[_RESISTANCE] * current * current
    out[n + 5] = electrical_eddy_power_w(kind, d1, circuit)
    out[n + 6] = friction_power
    out[n + 7] = pressure_power
    out[n + 8] = clamp


@jitable
def try_step_with(pressure, c, y0, k1, h: float, mode: int, level: int, open_coil: bool,
                  work, direction: float = 0.0) -> tuple[bool, float]:
    """One Dormand-Prince step: (accepted, next step size); the end state and its derivative
    are left in ``work[6]`` and ``work[5]`` (``work``: :func:`step_work`). The error is the RMS
    over (q, x, v) (mass and energies ride along), scaled by atol + tolerance |y|."""
    k2, k3, k4, k5, k6, k7, y1, stage = work[0], work[1], work[2], work[3], work[4], work[5], \
        work[6], work[7]
    size = len(y0)
    for j in range(size):
        stage[j] = y0[j] + h * _A21 * k1[j]
    derivative_into(pressure, c, stage, mode, level, open_coil, k2, direction)
    for j in range(size):
        stage[j] = y0[j] + h * (_A31 * k1[j] + _A32 * k2[j])
    derivative_into(pressure, c, stage, mode, level, open_coil, k3, direction)
    for j in range(size):
        stage[j] = y0[j] + h * (_A41 * k1[j] + _A42 * k2[j] + _A43 * k3[j])
    derivative_into(pressure, c, stage, mode, level, open_coil, k4, direction)
    for j in range(size):
        stage[j] = y0[j] + h * (_A51 * k1[j] + _A52 * k2[j] + _A53 * k3[j] + _A54 * k4[j])
    derivative_into(pressure, c, stage, mode, level, open_coil, k5, direction)
    for j in range(size):
        stage[j] = y0[j] + h * (_A61 * k1[j] + _A62 * k2[j] + _A63 * k3[j] + _A64 * k4[j]
                                + _A65 * k5[j])
    derivative_into(pressure, c, stage, mode, level, open_coil, k6, direction)
    for j in range(size):
        y1[j] = y0[j] + h * (_B1 * k1[j] + _B3 * k3[j] + _B4 * k4[j] + _B5 * k5[j]
                             + _B6 * k6[j])
    derivative_into(pressure, c, y1, mode, level, open_coil, k7, direction)
    tolerance = c[_TOLERANCE]
    n_error = _size(c) + 2
    total = 0.0
    for j in range(n_error):
        e = h * (_E1 * k1[j] + _E3 * k3[j] + _E4 * k4[j] + _E5 * k5[j] + _E6 * k6[j]
                 + _E7 * k7[j])
        scale = c[_ATOL + j] + tolerance * max(abs(y0[j]), abs(y1[j]))
        total += (e / scale) ** c[_TWO]
    error = math.sqrt(total / n_error)
    if error > 1.0 or not math.isfinite(error):
        return False, 0.0
    factor = 5.0 if error == 0.0 else min(5.0, max(0.2, 0.9 * error ** -0.2))
    return True, min(h * factor, c[_MAX_STEP] if mode == _MOVING else c[_MAX_HOLD_STEP])


def step_work(state_size: int) -> np.ndarray:
    """Scratch rows for :func:`try_step_with`: k2 ... k7, the end state, a stage state."""
    return np.empty((8, state_size))


@jitable
def hermite_state(y0, f0, y1, f1, h: float, s: float):
    """The state on the step's cubic Hermite interpolant at fraction ``s``."""
    out = np.empty(len(y0))
    for j in range(len(y0)):
        out[j] = hermite(y0[j], f0[j], y1[j], f1[j], h, s)
    return out


@jitable
def guard_value(kind: int, c, y, level: int) -> float:
    """The guard of exit ``kind`` on state ``y``, rising through 0 at the event."""
    p = _moving(c)
    circuit = _circuit(c)
    code = int(c[_KIND])
    n = _size(c)
    q1 = y[1] if n == 2 else 0.0
    if kind == _CURRENT_ZERO:
        return -electrical_current(code, y[0], y[n], circuit)
    if kind == _RECONDUCT:
        return drive_voltage_v(level, 1.0, c) - circuit.turns * electrical_derivative(
            code, y[0], q1, 0.0, y[n], 0.0, True, c[_RESISTANCE], p, circuit)[1]
    if kind == _BREAKAWAY:
        return electrical_force(code, y[0], y[n - 1], 0.0, p, circuit) - c[_SEAT_LOAD]
    return c[_STOP_PULL] - electrical_force(code, y[0], y[n - 1], p.stroke_m, p, circuit)


@jitable
def _guard_at(args, s: float) -> float:
    """The guard on the interpolated state at fraction ``s``, ``args`` = (kind, c, level,
    y0, f0, y1, f1, h)."""
    kind, c, level, y0, f0, y1, f1, h = args
    return guard_value(kind, c, hermite_state(y0, f0, y1, f1, h, s), level)


@jitable
def guard_root(kind: int, c, level: int, y0, f0, y1, f1, h: float, g0: float,
               g1: float) -> float:
    """Fraction in (0, 1] where the guard changes sign on the interpolant
    (:func:`~injector_sim.model.solver.integrator.illinois_root`, to ~1e-15 of the step)."""
    return illinois_root(_guard_at, (kind, c, level, y0, f0, y1, f1, h), g0, g1, 1.0, 1e-15,
                         200)


@jitable
def _is_static(dy) -> bool:
    """Whether every derivative of the state is zero (then it stays as it is)."""
    for value in dy:
        if value != 0.0:
            return False
    return True


@jitable
def extend_with(pressure, c, start, mode: int, level: int, open_coil: bool, out
                ) -> tuple[int, int, int]:
    """Integrate a segment from its last knot, ``start`` = (t0, proposed step h, drive edge
    t_edge, t_needed, y0..., dy/dt0...), steps clipped to t_edge, writing each knot as a row
    (t, h_next, y, dy/dt) of ``out``, until a knot reaches t_needed, a guard is crossed or
    ``out`` is full (one row is kept free). A hold of an open coil whose state no longer
    changes (every derivative zero) is one knot at t_edge (exact: no step is integrated).

    Returns (rows, exit code or -1, RHS evaluations); an exit's (time, 0, state) is the row
    after the knots."""
    n = _size(c)
    size = (len(start) - 4) // 2
    t0, h, t_edge, t_needed = start[0], start[1], start[2], start[3]
    y0, k0 = start[4:4 + size].copy(), start[4 + size:4 + 2 * size].copy()
    stroke = c[_STROKE]
    blocks = blocks_at_zero(level, c[_CLAMPS_OFF] != 0.0)
    guards = np.empty(2, dtype=np.int64)
    count = 0
    if blocks and not open_coil:
        guards[count] = _CURRENT_ZERO
        count += 1
    if open_coil and int(c[_KIND]) == EDDY and blocks:
        guards[count] = _RECONDUCT
        count += 1
    if mode == _SEATED:
        guards[count] = _BREAKAWAY
        count += 1
    elif mode == _OPEN and c[_STOP_PULL] > 0.0:
        guards[count] = _RELEASE
        count += 1
    settle = mode != _MOVING and open_coil
    # The sense of sliding of a MOVING segment (from v at the knot this call continues from,
    # the segment's sign since a reversal ends it; from the acceleration at v = 0): inside
    # the steps the kinetic friction keeps this sign, continued smoothly past the reversal's
    # root instead of jumping there (a step straddling the jump fails the error test until it
    # shrinks to ~1 us).
    v_start, a_start = y0[n + 1], k0[n + 1]
    direction = 0.0
    if mode == _MOVING:
        if v_start != 0.0:
            direction = 1.0 if v_start > 0.0 else -1.0
        elif a_start != 0.0:
            direction = 1.0 if a_start > 0.0 else -1.0
    work = np.empty((8, size))
    y1, k1 = work[6], work[5]
    before = np.empty(2)
    for g in range(count):
        before[g] = guard_value(guards[g], c, y0, level)
    evaluations = 0
    rows = 0
    while rows < out.shape[0] - 1:
        if settle and _is_static(k0):
            # Nothing changes until an input does (an open coil with no flux left, at rest):
            # the state is exact at any instant, so one knot reaches the drive edge (or
            # t_needed, with no edge ahead) and no guard can be crossed on the way.
            t1 = t_edge if math.isfinite(t_edge) else max(t_needed, t0)
            row = out[rows]
            row[0] = t1
            row[1] = h
            for j in range(size):
                row[2 + j] = y0[j]
                row[2 + size + j] = k0[j]
            return rows + 1, -1, evaluations
        while True:
            clipped = t0 + h >= t_edge
            if clipped:
                h = t_edge - t0
            evaluations += 6
            accepted, h_next = try_step_with(pressure, c, y0, k0, h, mode, level, open_coil,
                                             work, direction)
            if accepted:
                break
            h *= 0.25
        if settle:
            small, nonzero = True, False
            for j in range(n):
                small = small and abs(y1[j]) < _SETTLED_FLUX_WB
                nonzero = nonzero or y1[j] != 0.0
            if small and nonzero:
                # The open coil's flux has decayed to nothing (force ~1e-17 N): zero it, so
                # the hold is a static state and the steps grow (instead of running at the
                # stability limit of the eddy decay for the rest of the hold).
                for j in range(n):
                    y1[j] = 0.0
                derivative_into(pressure, c, y1, mode, level, open_coil, k1)
                evaluations += 1
        t1 = t_edge if clipped else t0 + h
        row = out[rows]
        row[0] = t1
        row[1] = h_next
        for j in range(size):
            row[2 + j] = y1[j]
            row[2 + size + j] = k1[j]
        rows += 1
        best, best_s = -1, 2.0
        if mode == _MOVING:
            x0, x1, v0, v1 = y0[n], y1[n], y0[n + 1], y1[n + 1]
            if x0 > 0.0 >= x1:
                best_s, best = hermite_root(x0, k0[n], x1, k1[n], h, 0.0), _SEAT
            if x0 < stroke <= x1:
                s = hermite_root(x0, k0[n], x1, k1[n], h, stroke)
                if best < 0 or s < best_s or (s == best_s and _STOP < best):
                    best_s, best = s, _STOP
            if v0 * v1 < 0.0:
                s = hermite_root(v0, k0[n + 1], v1, k1[n + 1], h, 0.0)
                if best < 0 or s < best_s or (s == best_s and _REVERSE < best):
                    best_s, best = s, _REVERSE
        span = t1 - t0
        for g in range(count):
            kind = guards[g]
            g0, g1 = before[g], guard_value(kind, c, y1, level)
            before[g] = g1
            if g0 < 0.0 <= g1:
                s = guard_root(kind, c, level, y0, k0, y1, k1, span, g0, g1)
                if best < 0 or s < best_s or (s == best_s and kind < best):
                    best_s, best = s, kind
        if best >= 0:
            row = out[rows]
            row[0] = t0 + best_s * span
            row[1] = 0.0
            row[2:2 + size] = hermite_state(y0, k0, y1, k1, span, best_s)
            return rows, best, evaluations
        if t1 >= t_needed:
            break
        t0, h = t1, h_next
        for j in range(size):
            y0[j] = y1[j]
            k0[j] = k1[j]
    return rows, -1, evaluations


@kernel
def derivative(c, y, mode, level, open_coil):
    """:func:`derivative_with` the tabulated pressure force."""
    return derivative_with(None, c, y, mode, level, open_coil)


@kernel
def try_step(c, y0, k0, h, mode, level, open_coil, work):
    """:func:`try_step_with` the tabulated pressure force."""
    return try_step_with(None, c, y0, k0, h, mode, level, open_coil, work)


@kernel
def extend(c, start, mode, level, open_coil, out):
    """:func:`extend_with` the tabulated pressure force."""
    return extend_with(None, c, start, mode, level, open_coil, out)


def knot_buffer(state_size: int, rows: int = 257) -> np.ndarray:
    """Scratch rows for :func:`extend` (``rows - 1`` knots and the exit)."""
    return np.empty((rows, 2 + 2 * state_size))


_warm = False


def warm_up(c: np.ndarray) -> None:
    """Compile the kernels, or load them from numba's disk cache, now (``c``: any model's
    config) rather than inside the first served segment; once per process."""
    global _warm
    if _warm:
        return
    _warm = True
    y = np.zeros(_size(c) + 9)
    k = derivative(c, y, _SEATED, _OFF, False)
    extend(c, np.array([0.0, 1e-9, 1.0, 0.0, *y, *k]), _SEATED, _OFF, False,
           knot_buffer(len(y), 2))
