"""The paper's MOVING segment solved over arrays, for the compiled automaton: a trajectory's
knot rows in the segment's own time ``tau`` (t since entry, I, x, v, dI/dt, dv/dt, proposed
h, injected mass since entry), read as :class:`~injector_sim.model.solver.trajectory.
Trajectory` and :class:`~injector_sim.model.automaton.stepper.InjectorModel` read theirs, and
the memo of whole trajectories by entry (:class:`~injector_sim.model.solver.trajectory.
TrajectoryCache` over arrays).

The knots come from :func:`~injector_sim.model.solver.kernels.extend_knots` and the edge
re-integration from :func:`~injector_sim.model.solver.kernels.step`: the same floating-point
operations as the stepper's (test/model/test_compiled_automaton.py). The holds (SEATED, OPEN)
are closed forms: :func:`~injector_sim.model.solver.kernels.hold_current_a` and
:func:`~injector_sim.model.solver.kernels.exp_crossing_s`.
"""

from __future__ import annotations

import numpy as np

from injector_sim.model.solver import kernels
from injector_sim.model.solver.integrator import hermite
from injector_sim.model.solver.jit import jitable
from injector_sim.model.solver.trajectory import step_mass_kg

KNOT_WIDTH = 8
"""Columns of a knot row: tau, I, x, v, dI/dt, dv/dt, proposed h, mass since entry."""
CHUNK = 256
"""Rows per :func:`~injector_sim.model.solver.kernels.extend_knots` call."""
MAX_KNOTS = 200000
"""A phase longer than this many steps is an error (the stepper's limit too)."""
EXIT_LEN = 6
"""A memo entry's exit: found (1.0) or not, tau, kind code, I, x, v."""


@jitable
def knot_after(kn, lo, nk, t):
    """``bisect.bisect_right`` of ``t`` in the knot times ``kn[lo:nk, 0]`` (the search of
    every segment's knots, paper or integrated)."""
    hi = nk
    while lo < hi:
        mid = (lo + hi) // 2
        if t < kn[mid, 0]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@jitable
def knot_index(kn, nk, tau):
    """:func:`~injector_sim.model.solver.trajectory.knot_index` on the first ``nk`` rows."""
    k = knot_after(kn, 0, nk, tau) - 1
    return k if k > 0 else 0


@jitable
def mass_to_kg(p, kn, nk, tau):
    """:meth:`InjectorModel.mass_to_kg`: injected mass from the entry to ``tau``."""
    k = knot_index(kn, nk, tau)
    if k + 1 >= nk:
        return kn[k, 7]
    t0, x0, v0 = kn[k, 0], kn[k, 2], kn[k, 3]
    t1, x1, v1 = kn[k + 1, 0], kn[k + 1, 2], kn[k + 1, 3]
    h = t1 - t0
    return kn[k, 7] + step_mass_kg(p, x0, v0, x1, v1, h, (tau - t0) / h)


@jitable
def peaks(kn, nk, tau):
    """:meth:`Trajectory.peaks_until`: highest knot current and lift at or before ``tau``."""
    k = knot_index(kn, nk, tau)
    current, lift = kn[0, 1], kn[0, 2]
    for j in range(1, k + 1):
        if kn[j, 1] > current:
            current = kn[j, 1]
        if kn[j, 2] > lift:
            lift = kn[j, 2]
    return current, lift


@jitable
def interpolate(kn, nk, tau, stroke):
    """:meth:`InjectorStepper._state_at` off the dense output (not at an edge): I, x, v."""
    k = knot_index(kn, nk, tau)
    t0, i0, x0, v0, di0, a0 = kn[k, 0], kn[k, 1], kn[k, 2], kn[k, 3], kn[k, 4], kn[k, 5]
    if k + 1 >= nk:
        return i0, x0, v0
    t1, i1, x1, v1, di1, a1 = (kn[k + 1, 0], kn[k + 1, 1], kn[k + 1, 2], kn[k + 1, 3],
                               kn[k + 1, 4], kn[k + 1, 5])
    h = t1 - t0
    s = (tau - t0) / h
    return (hermite(i0, di0, i1, di1, h, s),
            min(max(hermite(x0, v0, x1, v1, h, s), 0.0), stroke),
            hermite(v0, a0, v1, a1, h, s))


@jitable
def at_edge(config, level, kn, nk, tau, stroke):
    """:meth:`InjectorStepper._state_at` at a drive edge: the step the edge cuts re-integrated
    exactly up to it. Returns I, x, v and the RHS evaluations spent."""
    evaluations = 0
    k = knot_index(kn, nk, tau)
    t0, i0, x0, v0, di0, a0 = kn[k, 0], kn[k, 1], kn[k, 2], kn[k, 3], kn[k, 4], kn[k, 5]
    if k + 1 < nk and tau < kn[k + 1, 0]:
        h = tau - t0
        if h <= 0.0:
            return i0, x0, v0, evaluations
        while True:
            evaluations += 6
            step = kernels.step(level, config, i0, x0, v0, di0, a0, h)
            if step is not None:
                break
            h *= 0.5
            while True:  # InjectorStepper._advance_within
                evaluations += 6
                inner = kernels.step(level, config, i0, x0, v0, di0, a0, h)
                if inner is not None:
                    i0, x0, v0, di0, a0, _ = inner
                    t0 = t0 + h
                    break
                h *= 0.5
            h = tau - t0
        i1, x1, v1, _, _, _ = step
        return i1, min(max(x1, 0.0), stroke), v1, evaluations
    if k + 1 >= nk:
        return i0, x0, v0, evaluations
    i, x, v = interpolate(kn, nk, tau, stroke)
    return i, x, v, evaluations


@jitable
def extend(config, level, kn, nk, tau_needed, exit_row):
    """:meth:`InjectorModel.extend`: knots until the last reaches ``tau_needed`` or a guard
    is crossed (its tau, I, x, v into ``exit_row[:4]``). Returns (knots, count, exit kind
    code, -1 none, -2 too many steps, RHS evaluations)."""
    evaluations = 0
    while kn[nk - 1, 0] < tau_needed:
        if nk >= MAX_KNOTS:
            return kn, nk, -2, evaluations
        if nk + CHUNK > kn.shape[0]:
            grown = np.empty((2 * kn.shape[0], KNOT_WIDTH))
            grown[:nk] = kn[:nk]
            kn = grown
        last = kn[nk - 1]
        n, kind, tau_x, i_x, x_x, v_x, spent = kernels.extend_knots(
            level, config, last[0], last[1], last[2], last[3], last[4], last[5], last[6],
            last[7], tau_needed, kn[nk:nk + CHUNK])
        evaluations += spent
        nk += n
        if kind >= 0:
            exit_row[0], exit_row[1], exit_row[2], exit_row[3] = tau_x, i_x, x_x, v_x
            return kn, nk, kind, evaluations
    return kn, nk, -1, evaluations


@jitable
def entry_knot(config, level, kn, current, lift, velocity, h0):
    """A new trajectory's first knot (tau 0, no mass yet) as ``kn[0]``."""
    di, a = kernels.derivative(level, config, current, lift, velocity)
    row = kn[0]
    row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7] = \
        0.0, current, lift, velocity, di, a, h0, 0.0


def memo_arrays(slots: int, capacity: int) -> tuple[np.ndarray, ...]:
    """An empty memo of ``slots`` trajectories of up to ``capacity`` knots: their keys (level,
    supply voltage, I, x, v), knots, knot counts, exits and use stamps."""
    return (np.zeros((slots, 5)), np.zeros((slots, capacity if slots else 0, KNOT_WIDTH)),
            np.zeros(slots, dtype=np.int64), np.zeros((slots, EXIT_LEN)),
            np.zeros(slots, dtype=np.int64))


@jitable
def memo_find(memo, level, supply_voltage_v, current, lift, velocity):
    """The slot whose trajectory starts at (``level``, supply, I, x, v); -1 none."""
    keys, n = memo[0], memo[2]
    for j in range(keys.shape[0]):
        if (n[j] > 0 and keys[j, 0] == level and keys[j, 1] == supply_voltage_v
                and keys[j, 2] == current and keys[j, 3] == lift and keys[j, 4] == velocity):
            return j
    return -1


@jitable
def memo_store(memo, slot, stored, level, supply_voltage_v, kn, nk, exit_code, exit_row,
               stamp):
    """Keep the trajectory ``kn[:nk]`` (read from ``slot`` with ``stored`` knots, -1: new)
    with its exit, replacing the least recently used when new; returns (slot, stamp)."""
    keys, knots, n, exits, stamps = memo
    slots = keys.shape[0]
    if slots == 0 or nk > knots.shape[1] or (slot >= 0 and nk <= stored):
        return slot, stamp
    if slot < 0:
        slot = 0
        for j in range(slots):
            if n[j] == 0:
                slot = j
                break
            if stamps[j] < stamps[slot]:
                slot = j
        keys[slot, 0], keys[slot, 1] = level, supply_voltage_v
        keys[slot, 2], keys[slot, 3], keys[slot, 4] = kn[0, 1], kn[0, 2], kn[0, 3]
        stored = 0
    knots[slot, stored:nk] = kn[stored:nk]
    n[slot] = nk
    exits[slot, 0] = 1.0 if exit_code >= 0 else 0.0
    if exit_code >= 0:
        exits[slot, 1], exits[slot, 2] = exit_row[0], exit_code
        exits[slot, 3], exits[slot, 4], exits[slot, 5] = exit_row[1], exit_row[2], exit_row[3]
    else:
        exits[slot, 1], exits[slot, 2] = 0.0, -1.0
        exits[slot, 3], exits[slot, 4], exits[slot, 5] = 0.0, 0.0, 0.0
    stamp += 1
    stamps[slot] = stamp
    return slot, stamp


@jitable
def memo_load(memo, slot, kn, exit_row, stamp):
    """The trajectory in ``slot`` into ``kn`` (grown as needed), its exit into ``exit_row``.
    Returns (knots, count, exit kind code or -1, stamp)."""
    _, knots, n, exits, stamps = memo
    nk = n[slot]
    if nk + CHUNK > kn.shape[0]:
        kn = np.empty((2 * (nk + CHUNK), KNOT_WIDTH))
    kn[:nk] = knots[slot, :nk]
    code = int(exits[slot, 2]) if exits[slot, 0] != 0.0 else -1
    exit_row[0], exit_row[1], exit_row[2], exit_row[3] = \
        exits[slot, 1], exits[slot, 3], exits[slot, 4], exits[slot, 5]
    stamp += 1
    stamps[slot] = stamp
    return kn, nk, code, stamp
