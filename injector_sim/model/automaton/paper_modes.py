"""The paper preset's segments in the one compiled automaton loop
(:func:`~injector_sim.model.automaton.compiled_extended.advance_to`): how a segment of the
paper's model is entered, left at its exit or at an input instant, and read at a target, as
:class:`~injector_sim.model.automaton.stepper.InjectorStepper` does it.

SEATED and OPEN are the closed-form holds (the current's exponential, its breakaway, release
and current-zero crossings solved at entry), MOVING the trajectory of
:mod:`~injector_sim.model.solver.paper_segments` in the segment's own time ``tau``, from the
memo when its entry was met before. The segment's numbers live in the loop's state array at
the ``S_*`` indices here, after the loop's own.
"""

from __future__ import annotations

import math

import numpy as np

from injector_sim.model.automaton import compiled_reports as cr
from injector_sim.model.automaton.base import Mode
from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import SwitchLevel, blocks_at_zero, coil_voltage_v
from injector_sim.model.elements.flow import flow_at
from injector_sim.model.solver import kernels
from injector_sim.model.solver import paper_segments as ps
from injector_sim.model.solver.jit import jitable

_SEATED, _MOVING, _OPEN = int(Mode.SEATED), int(Mode.MOVING), int(Mode.OPEN)
_OFF = int(SwitchLevel.OFF)
_SEAT, _STOP = cr.REASONS.index('seat'), cr.REASONS.index('stop')
_CURRENT_ZERO = cr.REASONS.index('current_zero')
_BREAKAWAY, _RELEASE = cr.REASONS.index('breakaway'), cr.REASONS.index('release')

# The paper's constants in the loop's constants array, after the extended model's (``FIRST``
# of them): a flag that the paper's segments run, the breakaway and release currents, the
# hold time constants seated and open, the open mass flow, the seat's pressure force.
A_PAPER, A_BREAKAWAY, A_RELEASE, A_TAU_SEAT, A_TAU_STOP, A_OPEN_FLOW, A_SEAT_FORCE = range(7)
CONSTANTS_LEN = 7

# The segment's numbers in the loop's state array, from its ``first`` index: entry time,
# entry current and lift, mass injected before it, its mass flow, the hold's time constant,
# asymptotic current, exit time and exit threshold; the memo slot it came from, knots stored
# there, its key level and supply voltage, the memo's use stamp.
(S_T0, S_ENTRY_I, S_ENTRY_X, S_MASS, S_FLOW, S_TAU, S_I_INF, S_HOLD_EXIT, S_THRESHOLD, S_SLOT,
 S_STORED, S_KEY_LEVEL, S_KEY_SUPPLY, S_STAMP) = range(14)
STATE_LEN = 14


def constants(model) -> np.ndarray:
    """The ``A_*`` array of an :class:`~injector_sim.model.automaton.stepper.InjectorModel`."""
    return np.array([1.0, model.breakaway_current_a, model.release_current_a,
                     model.hold_time_constant_s[Mode.SEATED],
                     model.hold_time_constant_s[Mode.OPEN], model.open_mass_flow_kg_per_s,
                     model.hold_forces[Mode.SEATED][3]], dtype=np.float64)


@jitable
def note(rs, reports, counts, trans, t_s, previous, mode, reason, mass_kg):
    """:meth:`InjectorStepper._note_transition`: record, and tell the report tracker."""
    if not cr.record(counts, trans, t_s, previous, mode, reason):
        return
    if previous == _SEATED and mode == _MOVING:
        cr.lifted_off(rs, t_s)
    elif mode == _OPEN:
        cr.reached_stop(rs, t_s)
    elif mode == _SEATED and previous == _MOVING:
        if rs[cr.R_OPEN] != 0.0 and rs[cr.R_IN_PULSE] == 0.0:  # seated after the pulse
            rs[cr.FULL_CLOSE] = t_s - (rs[cr.START] + rs[cr.WIDTH])
            cr.finalize(rs, reports, counts, mass_kg)


@jitable
def rest(a, s, t_s):
    """At rest, SEATED without current and the switch OFF, from ``t_s`` (the stepper's start,
    not a transition): the segment's numbers ``s`` and its exit code."""
    s[S_T0], s[S_ENTRY_I], s[S_ENTRY_X], s[S_MASS], s[S_FLOW] = t_s, 0.0, 0.0, 0.0, 0.0
    s[S_TAU], s[S_I_INF], s[S_HOLD_EXIT], s[S_THRESHOLD] = a[A_TAU_SEAT], 0.0, math.inf, \
        a[A_BREAKAWAY]
    s[S_SLOT], s[S_STORED], s[S_KEY_LEVEL], s[S_KEY_SUPPLY], s[S_STAMP] = -1, 0, 0.0, 0.0, 0
    return _BREAKAWAY


@jitable
def extend(c, kn, nk, s, tau_needed_end, level, exit_row, counts):
    """A MOVING segment's knots until the instant ``tau_needed_end`` (or its exit); the
    holds' exits are known at entry. Returns (knots, count, exit code, -2: too many steps)."""
    kn, nk, code, evaluations = ps.extend(c, level, kn, nk, tau_needed_end - s[S_T0],
                                          exit_row)
    counts[cr.N_RHS] += evaluations
    if code == -2:
        counts[cr.STATUS] = cr.STATUS_COLLAPSED
    return kn, nk, code


@jitable
def exit_time(s, mode, exit_code, exit_row):
    """When the segment ends by itself (inf: not within what is known)."""
    if mode != _MOVING:
        return s[S_HOLD_EXIT]
    return s[S_T0] + exit_row[0] if exit_code >= 0 else math.inf


@jitable
def leave_at_exit(c, kn, nk, s, mode, exit_code, exit_row, t_new, rs):
    """The segment's exit at ``t_new``: its end state (I, x, v), the next mode and reason;
    the report's peaks over it and the mass."""
    t0 = s[S_T0]
    if mode == _MOVING:
        if rs[cr.R_OPEN] != 0.0:
            peak_i, peak_x = ps.peaks(kn, nk, exit_row[0])
            cr.track(rs, peak_i, peak_x)
        s[S_MASS] = s[S_MASS] + ps.mass_to_kg(kernels.unpack(c)[0], kn, nk, t_new - t0)
        new_mode = _SEATED if exit_code == _SEAT else (_OPEN if exit_code == _STOP
                                                        else _MOVING)
        return exit_row[1], exit_row[2], exit_row[3], new_mode, exit_code
    cr.track(rs, kernels.hold_current_a(s[S_I_INF], s[S_ENTRY_I], t_new - t0, s[S_TAU]),
             s[S_ENTRY_X])
    s[S_MASS] = s[S_MASS] + s[S_FLOW] * (t_new - t0)
    new_mode = mode if exit_code == _CURRENT_ZERO else _MOVING
    return s[S_THRESHOLD], s[S_ENTRY_X], 0.0, new_mode, exit_code


@jitable
def state_at_input(c, kn, nk, s, mode, level, t_new, rs, counts):
    """The state (I, x, v) at an input instant ``t_new`` inside the segment; the report's
    peaks to there and the mass."""
    t0 = s[S_T0]
    if mode == _MOVING:
        p = kernels.unpack(c)[0]
        tau = t_new - t0
        current, lift, velocity, evaluations = ps.at_edge(c, level, kn, nk, tau, p.stroke_m)
        counts[cr.N_RHS] += evaluations
        if rs[cr.R_OPEN] != 0.0:
            peak_i, peak_x = ps.peaks(kn, nk, tau)
            cr.track(rs, peak_i, peak_x)
        cr.track(rs, current, lift)
        s[S_MASS] = s[S_MASS] + ps.mass_to_kg(p, kn, nk, tau)
        return current, lift, velocity
    current = kernels.hold_current_a(s[S_I_INF], s[S_ENTRY_I], t_new - t0, s[S_TAU])
    cr.track(rs, current, s[S_ENTRY_X])
    s[S_MASS] = s[S_MASS] + s[S_FLOW] * (t_new - t0)
    return current, s[S_ENTRY_X], 0.0


@jitable
def start(c, a, h0, kn, nk, s, memo, mode, exit_code, exit_row, t_new, new_mode, reason,
          current, lift, velocity, level, counts, trans, rs, reports):
    """Leave ``mode`` (a MOVING trajectory kept in the memo) and enter ``new_mode`` at
    ``t_new`` from (I, x, v), as :meth:`InjectorStepper._enter`. Returns (knots, mode, knot
    count, exit code: a hold's, or -1 while a MOVING one is not found)."""
    p = kernels.unpack(c)[0]
    stroke = p.stroke_m
    stamp = int(s[S_STAMP])
    if mode == _MOVING:
        _, stamp = ps.memo_store(memo, int(s[S_SLOT]), int(s[S_STORED]), s[S_KEY_LEVEL],
                                 s[S_KEY_SUPPLY], kn, nk, exit_code, exit_row, stamp)
    previous = mode
    if new_mode == _MOVING:
        if lift >= stroke and velocity > 0.0:
            new_mode, lift, velocity, reason = _OPEN, stroke, 0.0, _STOP
        elif lift <= 0.0 and velocity < 0.0:
            new_mode, lift, velocity, reason = _SEATED, 0.0, 0.0, _SEAT
    mass = s[S_MASS]
    if new_mode == _SEATED and current > a[A_BREAKAWAY]:
        note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass)
        previous, new_mode, reason = new_mode, _MOVING, _BREAKAWAY
    elif new_mode == _OPEN and current < a[A_RELEASE]:
        note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass)
        previous, new_mode, reason = new_mode, _MOVING, _RELEASE
    note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass)
    s[S_T0] = t_new
    s[S_FLOW] = a[A_OPEN_FLOW] if new_mode == _OPEN else 0.0
    s[S_ENTRY_I], s[S_ENTRY_X] = current, lift
    if new_mode == _MOVING:
        # InjectorModel.trajectory: from the memo, or a new one with its entry knot.
        s[S_KEY_LEVEL], s[S_KEY_SUPPLY] = float(level), p.supply_voltage_v
        slot = ps.memo_find(memo, float(level), p.supply_voltage_v, current, lift, velocity)
        s[S_SLOT] = slot
        if slot >= 0:
            counts[cr.N_HITS] += 1
            kn, nk, exit_code, stamp = ps.memo_load(memo, slot, kn, exit_row, stamp)
            s[S_STORED] = nk
        else:
            counts[cr.N_MISSES] += 1
            counts[cr.N_RHS] += 1
            ps.entry_knot(c, level, kn, current, lift, velocity, h0)
            nk, exit_code = 1, -1
            s[S_STORED] = 0
        s[S_STAMP] = stamp
        return kn, new_mode, nk, exit_code
    s[S_STAMP] = stamp
    tau_s = a[A_TAU_SEAT] if new_mode == _SEATED else a[A_TAU_STOP]
    i_inf = coil_voltage_v(level, current, p.supply_voltage_v, p.clamp_voltage_v,
                           p.clamps_off) / p.coil_resistance_ohm
    if new_mode == _SEATED:
        threshold, hold_kind = a[A_BREAKAWAY], _BREAKAWAY
    else:
        threshold, hold_kind = a[A_RELEASE], _RELEASE
    t_cross = kernels.exp_crossing_s(current, i_inf, threshold, tau_s) \
        if 0.0 < threshold < math.inf else math.inf
    if blocks_at_zero(level, p.clamps_off) and current > 0.0:
        t_zero = kernels.exp_crossing_s(current, i_inf, 0.0, tau_s)
        if t_zero < t_cross:
            t_cross, threshold, hold_kind = t_zero, 0.0, _CURRENT_ZERO
    s[S_TAU], s[S_I_INF] = tau_s, i_inf
    s[S_HOLD_EXIT], s[S_THRESHOLD] = t_new + t_cross, threshold
    return kn, new_mode, nk, hold_kind


@jitable
def sample(c, kn, nk, s, mode, target, rs):
    """The state (I, x, v) at ``target`` (a sample): its current, and while MOVING its lift,
    count towards the report's peaks."""
    t0 = s[S_T0]
    if mode == _MOVING:
        current, lift, velocity = ps.interpolate(kn, nk, target - t0,
                                                 kernels.unpack(c)[0].stroke_m)
        cr.track(rs, current, lift)
        return current, lift, velocity
    current = kernels.hold_current_a(s[S_I_INF], s[S_ENTRY_I], target - t0, s[S_TAU])
    if rs[cr.R_OPEN] != 0.0 and current > rs[cr.PEAK]:
        rs[cr.PEAK] = current
    return current, s[S_ENTRY_X], 0.0


@jitable
def mass_kg(c, kn, nk, s, mode, t_s):
    """The mass injected from the start to ``t_s`` (in the segment)."""
    if mode == _MOVING:
        return s[S_MASS] + ps.mass_to_kg(kernels.unpack(c)[0], kn, nk, t_s - s[S_T0])
    return s[S_MASS] + s[S_FLOW] * (t_s - s[S_T0])


@jitable
def sample_values(c, a, s, mode, level, current, lift, velocity, static_friction_n, out):
    """:meth:`InjectorStepper._sample_at` into ``out``: the :class:`Sample`'s fields after its
    mode, from the same functions (the holds' lift, spring and seat force are constants)."""
    p = kernels.unpack(c)[0]
    e_force = physics.electromagnetic_force_n(current, lift, p)
    spring = physics.spring_force_n(lift, p)
    out[0] = coil_voltage_v(level, current, p.supply_voltage_v, p.clamp_voltage_v,
                            p.clamps_off)
    out[1], out[2], out[3], out[4], out[5] = current, lift, velocity, e_force, spring
    if mode == _MOVING:
        out[6] = 0.0
        out[7] = physics.coulomb_friction_n(velocity, e_force - spring, p)
        out[8] = physics.viscous_friction_n(velocity, p)
        out[9] = physics.aerodynamic_drag_n(velocity, p)
        out[10] = flow_at(p.per_lift_kg_per_s_m, p.max_kg_per_s, lift)
        return
    pressure = a[A_SEAT_FORCE] if mode == _SEATED else 0.0
    driving = e_force - spring - pressure
    holding = static_friction_n
    out[6] = pressure
    out[7] = holding if driving > holding else (-holding if driving < -holding else driving)
    out[8], out[9], out[10] = 0.0, 0.0, s[S_FLOW]
