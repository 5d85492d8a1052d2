"""The hybrid automaton, compiled, for every configuration: :func:`advance_to`, the one loop
of modes, guards, input instants and report tracking that the events-only runs
(:func:`run_schedule`, :class:`~injector_sim.model.automaton.compiled_automaton.
CompiledAutomaton`) and the real-time stepper (:mod:`~injector_sim.model.automaton.
compiled_stepper`) run, restated over arrays from the Python steppers.

The segments are solved by the element combination's solvers. The extended model's: every
mode integrated by :func:`~injector_sim.model.solver.extended_kernels.extend_with` with its
guards, entered and left as :meth:`ExtendedStepper._start`, :meth:`~ExtendedStepper.
_take_exit` and :meth:`~ExtendedStepper._take_edge` do (breakaway and release thresholds,
bounces with the contacts' restitution and capture, the current cut at a collapse edge, the
switch blocking at current zero, the open coil's flux decay). The paper preset's (``aux``'s
paper flag): the closed-form holds and the MOVING trajectory in the segment's own time, as
:class:`~injector_sim.model.automaton.stepper.InjectorStepper` enters and leaves them
(:mod:`~injector_sim.model.automaton.paper_modes`). Same segments in the same order, same
floating-point operations: test/model/test_compiled_automaton.py, test_compiled_extended.py
and test_compiled_stepper.py hold it to the steppers bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from injector_sim.model.automaton import compiled_reports as cr
from injector_sim.model.automaton import paper_modes as pm
from injector_sim.model.automaton.base import Mode
from injector_sim.model.elements import physics
from injector_sim.model.elements.contacts import MAX_BOUNCES_PER_CONTACT, impact_outcome
from injector_sim.model.elements.drivers import SwitchLevel, blocks_at_zero
from injector_sim.model.elements.electrical import electrical_current, electrical_force
from injector_sim.model.solver import extended_kernels as ek
from injector_sim.model.solver.jit import jitable, kernel
from injector_sim.model.solver.paper_segments import knot_after

_SEATED, _MOVING, _OPEN = int(Mode.SEATED), int(Mode.MOVING), int(Mode.OPEN)
_OFF = 0

_REASON_OF_EXIT = tuple(cr.REASONS.index(kind) for kind in ek.EXIT_KINDS)
""":data:`compiled_reports.REASONS` code of each extended exit code."""
_BREAKAWAY, _RELEASE, _BOUNCE, _START = (cr.REASONS.index(k) for k in (
    'breakaway', 'release', 'bounce', 'start'))
_X_BREAKAWAY, _X_CURRENT_ZERO, _X_RECONDUCT, _X_RELEASE, _X_REVERSE, _X_SEAT, _X_STOP = (
    ek.EXIT_KINDS.index(k) for k in ('breakaway', 'current_zero', 'reconduct', 'release',
                                     'reverse', 'seat', 'stop'))

# The constants array (:class:`~compiled_automaton.CompiledAutomaton`): the drive's collapse
# at the OFF edge, the contacts, the first step, the static friction the real-time stepper's
# samples read; then the paper's (:mod:`paper_modes`, from ``A_PAPER``).
A_COLLAPSE, A_CONTACTS, A_SEAT_E, A_STOP_E, A_CAPTURE, A_H0, A_STATIC_FRICTION = range(7)
A_PAPER = 7
AUX_LEN = A_PAPER + pm.CONSTANTS_LEN


def constants(model) -> np.ndarray:
    """The ``A_*`` array of an :class:`~injector_sim.model.automaton.extended_stepper.
    ExtendedModel`: its drive's collapse at the OFF edge, its contacts, the first step, the
    static friction."""
    contacts = model.ext.contacts
    aux = np.zeros(AUX_LEN)
    aux[A_COLLAPSE] = 1.0 if model.drive.current_after_edge_a(SwitchLevel.OFF, 1.0) == 0.0 \
        else 0.0
    aux[A_CONTACTS] = 1.0 if contacts.enabled else 0.0
    aux[A_SEAT_E] = contacts.seat.restitution_coefficient
    aux[A_STOP_E] = contacts.stop.restitution_coefficient
    aux[A_CAPTURE] = contacts.seat.capture_height_m
    aux[A_H0] = min(1e-6, model.max_step_s)
    aux[A_STATIC_FRICTION] = model.params.static_friction_n
    return aux


def paper_constants(model) -> np.ndarray:
    """The ``A_*`` array of an :class:`~injector_sim.model.automaton.stepper.InjectorModel`
    (the paper's segments: no contacts)."""
    aux = np.zeros(AUX_LEN)
    aux[A_COLLAPSE] = 1.0 if model.drive.kind == 'collapse' else 0.0
    aux[A_H0] = min(1e-6, model.max_step_s)
    aux[A_STATIC_FRICTION] = model.params.static_friction_n
    aux[A_PAPER:] = pm.constants(model)
    return aux


MAX_KNOTS = 200000
"""A segment longer than this many steps is an error (the stepper's limit too)."""
_CHUNK = 257
"""Rows per :func:`extend_with` call: 256 knots and the exit row."""


@jitable
def _extend(c, kn, nk, t_needed, t_edge, mode, level, open_coil, exit_row, counts):
    """:meth:`ExtendedStepper._extend`: knots until the last reaches ``t_needed`` or a guard
    is crossed. Returns (knots, count, exit code, -1 none, -2 too many steps); an exit's
    (time, 0, state) row is copied to ``exit_row``."""
    size = (kn.shape[1] - 2) // 2
    start = np.empty(4 + 2 * size)
    while kn[nk - 1, 0] < t_needed:
        if nk > MAX_KNOTS:
            counts[cr.STATUS] = cr.STATUS_COLLAPSED
            return kn, nk, -2
        if nk + _CHUNK > kn.shape[0]:
            grown = np.empty((2 * kn.shape[0] + _CHUNK, kn.shape[1]))
            grown[:nk] = kn[:nk]
            kn = grown
        last = kn[nk - 1]
        start[0], start[1], start[2], start[3] = last[0], last[1], t_edge, t_needed
        start[4:] = last[2:]
        rows, code, evaluations = ek.extend_with(None, c, start, mode,
                                                 level, open_coil, kn[nk:nk + _CHUNK])
        counts[cr.N_RHS] += evaluations
        nk += rows
        if code >= 0:
            exit_row[:] = kn[nk]
            return kn, nk, code
    return kn, nk, -1


@jitable
def _state_at(kn, nk, t_s, size):
    """:meth:`ExtendedStepper.state_at` on knots that reach ``t_s``."""
    k = knot_after(kn, 0, nk, t_s) - 1
    if k < 0:
        k = 0
    if k + 1 >= nk:
        return kn[k, 2:2 + size].copy()
    t0, t1 = kn[k, 0], kn[k + 1, 0]
    return ek.hermite_state(kn[k, 2:2 + size], kn[k, 2 + size:], kn[k + 1, 2:2 + size],
                            kn[k + 1, 2 + size:], t1 - t0, (t_s - t0) / (t1 - t0))


@jitable
def _track_until(rs, kn, tracked, nk, t_s, c):
    """:meth:`ExtendedStepper._track_until`: peaks over the knots passed; the new mark."""
    if rs[cr.R_OPEN] == 0.0:
        return nk
    end = knot_after(kn, tracked, nk, t_s)
    if end > tracked:
        n = ek._size(c)
        peak = _coil_current(c, kn[tracked, 2], kn[tracked, 2 + n])
        lift = kn[tracked, 2 + n]
        for k in range(tracked + 1, end):
            peak = max(peak, _coil_current(c, kn[k, 2], kn[k, 2 + n]))
            lift = max(lift, kn[k, 2 + n])
        cr.track(rs, peak, lift)
        return end
    return tracked


@jitable
def _coil_current(c, flux_or_current, x_m):
    """The coil current of the extended state's first component at lift ``x_m``."""
    return electrical_current(int(c[ek._KIND]), flux_or_current, x_m, ek._circuit(c))


@jitable
def _note(counts, trans, rs, t_s, previous, mode, reason):
    """:meth:`ExtendedStepper._note`."""
    if cr.record(counts, trans, t_s, previous, mode, reason) and previous == _SEATED \
            and mode == _MOVING:
        cr.lifted_off(rs, t_s)


@jitable
def _start(c, kn, y, t_s, mode, previous, reason, level, open_coil, h0, counts, trans, rs):
    """:meth:`ExtendedStepper._start`: the segment's entry knot as ``kn[0]``. Returns (mode,
    open coil, whether the bounce count restarts)."""
    p, circuit = ek._moving(c), ek._circuit(c)
    code, n = int(c[ek._KIND]), ek._size(c)
    size = len(y)
    restart = False
    if mode == _SEATED and electrical_force(code, y[0], y[n - 1], 0.0, p, circuit) \
            - c[ek._SEAT_LOAD] > 0.0:
        _note(counts, trans, rs, t_s, previous, mode, reason)
        previous, mode, reason = mode, _MOVING, _BREAKAWAY
        y[n + 1] = 0.0
        restart = True
    elif mode == _OPEN and c[ek._STOP_PULL] > 0.0 and c[ek._STOP_PULL] - electrical_force(
            code, y[0], y[n - 1], p.stroke_m, p, circuit) > 0.0:
        _note(counts, trans, rs, t_s, previous, mode, reason)
        previous, mode, reason = mode, _MOVING, _RELEASE
        y[n + 1] = 0.0
        restart = True
    _note(counts, trans, rs, t_s, previous, mode, reason)
    if not open_coil and blocks_at_zero(level, p.clamps_off) and \
            electrical_current(code, y[0], y[n], circuit) <= 0.0:
        open_coil = True
    row = kn[0]
    row[0], row[1] = t_s, h0
    row[2:2 + size] = y
    ek.derivative_into(None, c, y, mode, level, open_coil,
                       row[2 + size:])
    counts[cr.N_RHS] += 1
    return mode, open_coil, restart


# The automaton's state between calls of :func:`advance_to` (one float array): mode, switch
# level, open coil, bounce count, first seat contact after the pulse (NaN none), knots of the
# segment, knots tracked, pending exit code (-1 none; its row in ``exit_row``), next input,
# where a reconduction stopped the run; then the paper's segment (:mod:`paper_modes`).
S_MODE, S_LEVEL, S_OPEN_COIL, S_BOUNCES, S_FIRST_SEAT, S_NK, S_TRACKED, S_EXIT, S_INPUT, \
    S_STOPPED_AT = range(10)
S_PAPER = 10
STATE_LEN = S_PAPER + pm.STATE_LEN
RUNNING, COLLAPSED, RECONDUCTED = 0, -2, -3
"""What :func:`advance_to` returns besides the knots and the state."""


@jitable
def enter(c, aux, kn, st, y, t_s, mode, memo, exit_row, counts, trans, rs, reports):
    """The automaton at rest at ``t_s`` in ``mode`` with state ``y`` (the run's start, as
    :meth:`ExtendedStepper.__init__` and :class:`InjectorStepper` enter it; the paper's
    segments: SEATED without current, or OPEN): ``st`` filled in. Returns the knots."""
    st[S_LEVEL] = _OFF
    st[S_BOUNCES], st[S_FIRST_SEAT] = 0, math.nan
    st[S_TRACKED], st[S_INPUT], st[S_STOPPED_AT] = 0, 0, math.nan
    if aux[A_PAPER + pm.A_PAPER] != 0.0:
        seg = st[S_PAPER:]
        st[S_MODE], st[S_OPEN_COIL], st[S_NK] = _SEATED, 0.0, 0
        st[S_EXIT] = pm.rest(aux[A_PAPER:], seg, t_s)
        if mode == _OPEN:
            kn, mode, nk, exit_code = pm.start(
                c, aux[A_PAPER:], aux[A_H0], kn, 0, seg, memo, -1, -1, exit_row, t_s, _OPEN,
                _START, 0.0, ek._moving(c).stroke_m, 0.0, _OFF, counts, trans, rs, reports)
            st[S_MODE], st[S_NK], st[S_EXIT] = mode, nk, exit_code
        return kn
    mode, open_coil, _ = _start(c, kn, y, t_s, mode, -1, 0, _OFF, False, aux[A_H0], counts,
                                trans, rs)
    st[S_MODE], st[S_OPEN_COIL] = mode, 1.0 if open_coil else 0.0
    st[S_NK], st[S_EXIT] = 1, -1
    return kn


@jitable
def _contact(c, aux, y, exit_code, t_exit, bounces, first_seat_s, rs):
    """:meth:`ExtendedStepper._take_exit` at the seat or the stop: the bounce or the capture.
    Returns (captured mode or MOVING, whether it bounced, bounces, first seat contact)."""
    p, n = ek._moving(c), ek._size(c)
    code, circuit = int(c[ek._KIND]), ek._circuit(c)
    at_seat = exit_code == _X_SEAT
    x_contact = 0.0 if at_seat else p.stroke_m
    y[n] = x_contact
    pressure = c[ek._SEATED_FORCE] if at_seat else ek.table_pressure_force_n(c, x_contact)
    driving = electrical_force(code, y[0], y[n - 1], x_contact, p, circuit) \
        - physics.spring_force_n(x_contact, p) - pressure
    into = (-driving if at_seat else driving) / p.plunger_mass_kg
    velocity, rests, _ = impact_outcome(
        aux[A_CONTACTS] != 0.0, aux[A_SEAT_E] if at_seat else aux[A_STOP_E], aux[A_CAPTURE],
        at_seat, y[n + 1], into, p.plunger_mass_kg)
    captured = rests or bounces >= MAX_BOUNCES_PER_CONTACT
    if captured and not rests and rs[cr.R_OPEN] != 0.0:
        cr.flag(rs, cr.W_CAPTURED)
    y[n + 1] = 0.0 if captured else velocity
    if not at_seat:  # ExtendedStepper._contact
        cr.reached_stop(rs, t_exit)
        if rs[cr.R_OPEN] != 0.0 and not captured:
            rs[cr.STOP_BOUNCES] += 1.0
    elif rs[cr.R_OPEN] != 0.0 and rs[cr.R_IN_PULSE] == 0.0:
        if math.isnan(first_seat_s):
            first_seat_s = t_exit
        if not captured:
            rs[cr.SEAT_BOUNCES] += 1.0
    if captured:
        return (_SEATED if at_seat else _OPEN), False, 0, first_seat_s
    return _MOVING, True, bounces + 1, first_seat_s


@jitable
def advance_to(c, aux, kn, st, exit_row, memo, in_t, in_level, in_volts, n_inputs, after_s,
               target, counts, trans, rs, reports, report_volts):
    """:meth:`SteppedAutomaton.advance_to` ``target``, for every configuration: the segment
    exits and the inputs ``in_t[st[S_INPUT]:n_inputs]`` (the drive level after each,
    ``in_level``; the supply voltage from then on, ``in_volts``, NaN: unchanged, written to
    ``c``) in time order, the next input after them at ``after_s``; then the state at
    ``target`` counts towards the report's peaks, like a sample. Each report written gets
    the supply in force then in ``report_volts``. The segments are the extended model's
    (every mode integrated by :mod:`extended_kernels`) or, with ``aux``'s paper flag, the
    paper's (:mod:`paper_modes`; ``memo``: its trajectories,
    :func:`~injector_sim.model.solver.paper_segments.memo_arrays`). Returns (knots, state at
    ``target``: the extended state vector or the paper's I, x, v, :data:`RUNNING` or why it
    stopped); the automaton's state is in ``st``."""
    paper = aux[A_PAPER + pm.A_PAPER] != 0.0
    pa, seg = aux[A_PAPER:], st[S_PAPER:]
    stroke = ek._moving(c).stroke_m
    n = 1 if paper else ek._size(c)
    size = n + 9
    collapse = aux[A_COLLAPSE] != 0.0
    h0 = aux[A_H0]
    mode, level, open_coil = int(st[S_MODE]), int(st[S_LEVEL]), st[S_OPEN_COIL] != 0.0
    bounces, first_seat_s = int(st[S_BOUNCES]), st[S_FIRST_SEAT]
    nk, tracked, exit_code, e = int(st[S_NK]), int(st[S_TRACKED]), int(st[S_EXIT]), \
        int(st[S_INPUT])
    written = counts[cr.N_REPORTS]
    next_edge = in_t[e] if e < n_inputs else after_s
    y = np.empty(0)
    current = lift = velocity = 0.0
    status = RUNNING
    while True:
        if exit_code < 0:
            if paper:
                kn, nk, exit_code = pm.extend(c, kn, nk, seg, min(target, next_edge), level,
                                              exit_row, counts)
            else:
                kn, nk, exit_code = _extend(c, kn, nk, min(target, next_edge), next_edge,
                                            mode, level, open_coil, exit_row, counts)
            if exit_code == -2:
                status = COLLAPSED
                break
        if paper:
            t_exit = pm.exit_time(seg, mode, exit_code, exit_row)
        else:
            t_exit = exit_row[0] if exit_code >= 0 else math.inf
        if t_exit <= target and t_exit <= next_edge:
            t_new, previous = t_exit, mode
            if paper:
                current, lift, velocity, new_mode, reason = pm.leave_at_exit(
                    c, kn, nk, seg, mode, exit_code, exit_row, t_new, rs)
            else:
                y = exit_row[2:2 + size].copy()
                tracked = _track_until(rs, kn, tracked, nk, t_exit, c)
                cr.track(rs, _coil_current(c, y[0], y[n]), y[n])
                new_mode, reason = mode, _REASON_OF_EXIT[exit_code]
                if exit_code == _X_SEAT or exit_code == _X_STOP:
                    new_mode, bounced, bounces, first_seat_s = _contact(
                        c, aux, y, exit_code, t_exit, bounces, first_seat_s, rs)
                    if bounced:
                        reason = _BOUNCE
                elif exit_code == _X_REVERSE:
                    y[n + 1] = 0.0
                elif exit_code == _X_RECONDUCT:
                    st[S_STOPPED_AT] = t_exit
                    status = RECONDUCTED
                    break
                elif exit_code == _X_BREAKAWAY or exit_code == _X_RELEASE:
                    new_mode = _MOVING
                    y[n + 1] = 0.0
                    bounces = 0
                else:  # current zero: the switch blocks (Electrical.cut)
                    y[0] = 0.0
                    open_coil = True
                if new_mode == _SEATED and mode == _MOVING:  # ExtendedStepper._seated
                    first, first_seat_s = first_seat_s, math.nan
                    if rs[cr.R_OPEN] != 0.0 and rs[cr.R_IN_PULSE] == 0.0:
                        rs[cr.FULL_CLOSE] = (t_exit if math.isnan(first) else first) \
                            - (rs[cr.START] + rs[cr.WIDTH])
                        cr.finalize(rs, reports, counts, y[n + 2])
        elif next_edge <= target:
            t_new, previous, new_mode, reason = next_edge, mode, mode, cr.EDGE
            if paper:
                current, lift, velocity = pm.state_at_input(c, kn, nk, seg, mode, level,
                                                            t_new, rs, counts)
                mass = seg[pm.S_MASS]
            else:
                if kn[nk - 1, 0] == t_new:
                    y = kn[nk - 1, 2:2 + size].copy()
                else:
                    y = _state_at(kn, nk, t_new, size)
                tracked = _track_until(rs, kn, tracked, nk, t_new, c)
                current = _coil_current(c, y[0], y[n])
                cr.track(rs, current, y[n])
                mass = y[n + 2]
            old_level = level
            level = int(in_level[e])
            if not math.isnan(in_volts[e]):
                c[ek.SUPPLY_VOLTAGE] = in_volts[e]
            e += 1
            next_edge = in_t[e] if e < n_inputs else after_s
            if old_level == _OFF and level != _OFF:
                cr.report_start(rs, reports, counts, t_new, mass, mode != _SEATED)
                first_seat_s = math.nan
            elif level == _OFF and old_level != _OFF:
                cr.report_end(rs, reports, counts, t_new, mass, mode == _SEATED)
            if level != _OFF:
                open_coil = False
            if level == _OFF and collapse:
                if paper:
                    current = 0.0
                elif current != 0.0:
                    y[0] = 0.0  # Electrical.cut: the coil current, not the eddy flux
                    open_coil = True
        else:
            break
        if paper:
            kn, mode, nk, exit_code = pm.start(
                c, pa, h0, kn, nk, seg, memo, mode, exit_code, exit_row, t_new, new_mode,
                reason, current, lift, velocity, level, counts, trans, rs, reports)
        else:
            mode, open_coil, restart = _start(c, kn, y, t_new, new_mode, previous, reason,
                                              level, open_coil, h0, counts, trans, rs)
            if restart:
                bounces = 0
            nk, tracked, exit_code = 1, 0, -1
        while written < counts[cr.N_REPORTS]:
            report_volts[written] = c[ek.SUPPLY_VOLTAGE]
            written += 1
    if status == RUNNING:
        if paper:
            current, lift, velocity = pm.sample(c, kn, nk, seg, mode, target, rs)
            y = np.array([current, lift, velocity])
        else:
            # The state at the target (a sample): its current and clamped lift count.
            tracked = _track_until(rs, kn, tracked, nk, target, c)
            if exit_code < 0 and kn[nk - 1, 0] < target:
                kn, nk, exit_code = _extend(c, kn, nk, target, next_edge, mode, level,
                                            open_coil, exit_row, counts)
                if exit_code == -2:
                    status = COLLAPSED
            if status == RUNNING:
                y = _state_at(kn, nk, target, size)
                lift = min(max(y[n], 0.0), stroke)
                cr.track(rs, _coil_current(c, y[0], lift), lift)
    st[S_MODE], st[S_LEVEL], st[S_OPEN_COIL] = mode, level, 1.0 if open_coil else 0.0
    st[S_BOUNCES], st[S_FIRST_SEAT] = bounces, first_seat_s
    st[S_NK], st[S_TRACKED], st[S_EXIT], st[S_INPUT] = nk, tracked, exit_code, e
    return kn, y, status


@jitable
def mass_kg(c, aux, kn, st, y, t_s):
    """The mass injected from the start to ``t_s`` (the last target, ``y`` the state there)."""
    if aux[A_PAPER + pm.A_PAPER] != 0.0:
        return pm.mass_kg(c, kn, int(st[S_NK]), st[S_PAPER:], int(st[S_MODE]), t_s)
    return y[ek._size(c) + 2]


@kernel
def run_schedule(c, aux, edge_t, edge_level, targets, memo, knots, trans, reports, rs,
                 counts, stopped_at):
    """Run the automaton of any configuration from rest (SEATED, no current, switch OFF) at
    t = 0 through the drive edges (``edge_t``, ``edge_level``: each edge the stepper takes,
    with the level after it), advancing to each of ``targets`` in turn as
    :meth:`SteppedAutomaton.advance_to` does (:func:`advance_to`), then closing the open
    report at the last target as the steppers' ``finish`` does.

    ``c``: :func:`extended_kernels.extended_config` or :func:`kernels.kernel_config`;
    ``aux``: the ``A_*`` constants; ``memo``: the paper's trajectory memo (no rows: none);
    ``knots``: scratch rows (grown as needed); ``trans`` (n x 4: t, from, to, reason code)
    and ``reports`` (rows of :mod:`compiled_reports`) are filled, ``rs`` (the report
    tracker's state) and ``counts`` (transitions and reports written, RHS evaluations, memo
    hits and misses, status) updated. A reconduction (not modelled) stops the run:
    ``counts[STATUS]`` is ``STATUS_RECONDUCT``, its instant ``stopped_at[0]``."""
    n_edges = edge_t.shape[0]
    volts = np.full(n_edges, math.nan)
    report_volts = np.empty(reports.shape[0])
    kn = knots
    st = np.empty(STATE_LEN)
    exit_row = np.empty(kn.shape[1])
    y = np.zeros(kn.shape[1] // 2 - 1)
    kn = enter(c, aux, kn, st, y, 0.0, _SEATED, memo, exit_row, counts, trans, rs, reports)
    for target in targets:
        kn, y, status = advance_to(c, aux, kn, st, exit_row, memo, edge_t, edge_level, volts,
                                   n_edges, math.inf, target, counts, trans, rs, reports,
                                   report_volts)
        if status == RECONDUCTED:
            counts[cr.STATUS] = cr.STATUS_RECONDUCT
            stopped_at[0] = st[S_STOPPED_AT]
            return
        if status == COLLAPSED:
            return
    if rs[cr.R_OPEN] != 0.0:
        cr.finalize(rs, reports, counts, mass_kg(c, aux, kn, st, y, targets[-1]))
