"""The hybrid automaton, events only, as one compiled function over a whole schedule:
:class:`CompiledAutomaton` for every configuration; the paper's kernel here, the extended
model's in :mod:`~injector_sim.model.automaton.compiled_extended`.

:class:`~injector_sim.model.automaton.stepper.InjectorStepper` is the reference implementation: it
is
driven call by call (pulses commanded on arrival, any instant sampled) and spends ~90 us of
Python per pulse on its segments. :func:`run_schedule` runs the same automaton for a schedule
known up front (pulses on a fixed supply voltage, from rest at t = 0) to the end, in one numba
call, and returns the transitions and the pulse reports as arrays. Same segments in the same
order, same floating-point operations: the MOVING phase is the kernels'
(:func:`~injector_sim.model.solver.kernels.extend_knots`,
:func:`~injector_sim.model.solver.kernels.step`,
:func:`~injector_sim.model.solver.kernels.derivative`), the guards :func:`kernels.locate_event`,
the
holds :func:`kernels.hold_current_a` and :func:`kernels.exp_crossing_s`; what is here is the
automaton's control flow and the report bookkeeping of
:class:`~injector_sim.model.automaton.reports.
ReportTracker`, restated over arrays. test/model/test_compiled_automaton.py holds it to the
stepper: same transitions, every instant and report quantity to the bit.

Every driver is supported (collapse, freewheel, flyback; peak_hold with its PWM edges listed in
Python from :class:`~injector_sim.model.elements.drivers.DriveSchedule`). Not supported: gate
(open-ended) inputs, commands merged on arrival, a supply voltage that changes.

"With the cache": MOVING trajectories are memoised by their entry (switch level, I, x, v), as
in :class:`~injector_sim.model.solver.trajectory.TrajectoryCache`, in arrays that persist across
runs
of one :class:`CompiledAutomaton`; a trajectory depends only on its entry, so replaying it gives
the very numbers integrating it does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from injector_sim.model.automaton import compiled_extended as ce
from injector_sim.model.automaton import compiled_reports as cr
from injector_sim.model.automaton.compiled_reports import REASONS, CompiledRun
from injector_sim.model.automaton.extended_stepper import ExtendedModel, serves_extended
from injector_sim.model.automaton.reports import PulseReport
from injector_sim.model.automaton.stepper import InjectorModel, Mode
from injector_sim.model.elements.drivers import (
    DriveSchedule,
    SwitchLevel,
    blocks_at_zero,
    coil_voltage_v,
)
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import kernels
from injector_sim.model.solver.integrator import hermite
from injector_sim.model.solver.jit import jitable, kernel
from injector_sim.model.solver.trajectory import step_mass_kg

_SEATED, _MOVING, _OPEN = int(Mode.SEATED), int(Mode.MOVING), int(Mode.OPEN)
_OFF = int(SwitchLevel.OFF)

_SEAT, _STOP = REASONS.index('seat'), REASONS.index('stop')
_CURRENT_ZERO = REASONS.index('current_zero')
_BREAKAWAY, _RELEASE = REASONS.index('breakaway'), REASONS.index('release')

# The hold constants array (:meth:`CompiledAutomaton.hold_config`).
_H_BREAKAWAY, _H_RELEASE, _H_TAU_SEAT, _H_TAU_STOP, _H_OPEN_FLOW, _H_H0, _H_COLLAPSE = range(7)

MAX_KNOTS = 200000
"""A phase longer than this many steps is an error (the steppers' limit too)."""


@jitable
def _note(rs, reports, counts, trans, t_s, previous, mode, reason, mass_kg):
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
def _knot_index(kn, nk, tau):
    """:func:`~injector_sim.model.solver.trajectory.knot_index` on the first ``nk`` rows."""
    lo, hi = 0, nk
    while lo < hi:
        mid = (lo + hi) // 2
        if tau < kn[mid, 0]:
            hi = mid
        else:
            lo = mid + 1
    k = lo - 1
    return k if k > 0 else 0


@jitable
def _mass_to_kg(p, kn, nk, tau):
    """:meth:`InjectorModel.mass_to_kg`: injected mass from the entry to ``tau``."""
    k = _knot_index(kn, nk, tau)
    if k + 1 >= nk:
        return kn[k, 7]
    t0, x0, v0 = kn[k, 0], kn[k, 2], kn[k, 3]
    t1, x1, v1 = kn[k + 1, 0], kn[k + 1, 2], kn[k + 1, 3]
    h = t1 - t0
    return kn[k, 7] + step_mass_kg(p, x0, v0, x1, v1, h, (tau - t0) / h)


@jitable
def _peaks(kn, nk, tau):
    """:meth:`Trajectory.peaks_until`: highest knot current and lift at or before ``tau``."""
    k = _knot_index(kn, nk, tau)
    current, lift = kn[0, 1], kn[0, 2]
    for j in range(1, k + 1):
        if kn[j, 1] > current:
            current = kn[j, 1]
        if kn[j, 2] > lift:
            lift = kn[j, 2]
    return current, lift


@jitable
def _interpolate(kn, nk, tau, stroke):
    """:meth:`InjectorStepper._state_at` off the dense output (not at an edge)."""
    k = _knot_index(kn, nk, tau)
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
def _at_edge(config, level, kn, nk, tau, stroke, counts):
    """:meth:`InjectorStepper._state_at` at a drive edge: the step the edge cuts re-integrated
    exactly up to it."""
    k = _knot_index(kn, nk, tau)
    t0, i0, x0, v0, di0, a0 = kn[k, 0], kn[k, 1], kn[k, 2], kn[k, 3], kn[k, 4], kn[k, 5]
    if k + 1 < nk and tau < kn[k + 1, 0]:
        h = tau - t0
        if h <= 0.0:
            return i0, x0, v0
        while True:
            counts[cr.N_RHS] += 6
            step = kernels.step(level, config, i0, x0, v0, di0, a0, h)
            if step is not None:
                break
            h *= 0.5
            while True:  # InjectorStepper._advance_within
                counts[cr.N_RHS] += 6
                inner = kernels.step(level, config, i0, x0, v0, di0, a0, h)
                if inner is not None:
                    i0, x0, v0, di0, a0, _ = inner
                    t0 = t0 + h
                    break
                h *= 0.5
            h = tau - t0
        i1, x1, v1, _, _, _ = step
        return i1, min(max(x1, 0.0), stroke), v1
    if k + 1 >= nk:
        return i0, x0, v0
    return _interpolate(kn, nk, tau, stroke)


@kernel
def run_schedule(config, hold, edge_t, edge_level, targets, cache_key, cache_knots, cache_n,
                 cache_exit, cache_stamp, knots, trans, reports, rs, counts):
    """Run the automaton from rest (SEATED, no current, switch OFF) at t = 0 through the drive
    edges (``edge_t``, ``edge_level``: each edge the stepper takes, with the level after it),
    advancing to each of ``targets`` in turn as :meth:`InjectorStepper.advance_to` does (the
    state there counts towards the report's peaks, like a sample), then closing the open report
    at the last target as :meth:`InjectorStepper.finish` does.

    ``config``: :func:`kernels.kernel_config`; ``hold``: :meth:`CompiledAutomaton.hold_config`;
    ``cache_*``: the trajectory memo (no rows: none); ``knots``: scratch rows (grown as needed);
    ``trans`` (n x 4: t, from, to, reason code) and ``reports`` (rows of
    :mod:`~injector_sim.model.automaton.compiled_reports`) are filled, ``rs`` (the report tracker's
    state) and ``counts`` (transitions and reports written, RHS evaluations, cache hits and
    misses, status) updated.
    """
    p = kernels.unpack(config)[0]
    stroke = p.stroke_m
    resistance = p.coil_resistance_ohm
    breakaway, release = hold[_H_BREAKAWAY], hold[_H_RELEASE]
    h0 = hold[_H_H0]
    collapse = hold[_H_COLLAPSE] != 0.0
    slots, capacity = cache_knots.shape[0], cache_knots.shape[1]
    n_edges = edge_t.shape[0]
    kn = knots
    nk = 0
    slot = -1
    stored = 0
    exit_found = False
    exit_tau = exit_current = exit_lift = exit_velocity = 0.0
    exit_kind = -1
    # The segment: SEATED at rest from t = 0 (the stepper's 'start', not a transition).
    mode = _SEATED
    level = _OFF
    t0 = 0.0
    entry_i, entry_x = 0.0, 0.0
    mass_before = 0.0
    segment_flow = 0.0
    tau_s = hold[_H_TAU_SEAT]
    i_inf = 0.0
    hold_exit_t, hold_kind, hold_threshold = math.inf, _BREAKAWAY, breakaway
    e = 0
    next_edge = edge_t[0] if n_edges > 0 else math.inf
    stamp = 0
    cache_key_level = 0.0
    for target in targets:
        while True:
            # When the segment ends by itself, looking no further than target.
            if mode == _MOVING:
                tau_needed = min(next_edge, target) - t0
                while not exit_found and kn[nk - 1, 0] < tau_needed:
                    if nk >= MAX_KNOTS:
                        counts[cr.STATUS] = cr.STATUS_COLLAPSED
                        return
                    if nk + 256 > kn.shape[0]:
                        grown = np.empty((2 * kn.shape[0], 8))
                        grown[:nk] = kn[:nk]
                        kn = grown
                    last = kn[nk - 1]
                    n, kind, tau_x, i_x, x_x, v_x, evaluations = kernels.extend_knots(
                        level, config, last[0], last[1], last[2], last[3], last[4], last[5],
                        last[6], last[7], tau_needed, kn[nk:nk + 256])
                    counts[cr.N_RHS] += evaluations
                    nk += n
                    if kind >= 0:
                        exit_found = True
                        exit_tau, exit_kind = tau_x, kind
                        exit_current, exit_lift, exit_velocity = i_x, x_x, v_x
                t_exit = t0 + exit_tau if exit_found else math.inf
            else:
                t_exit = hold_exit_t
            take_exit = t_exit <= target and t_exit <= next_edge
            if not take_exit and not next_edge <= target:
                break
            # Leave the segment: the state, report peaks and mass at its end.
            if take_exit:
                t_new = t_exit
                if mode == _MOVING:
                    if rs[cr.R_OPEN] != 0.0:
                        peak_i, peak_x = _peaks(kn, nk, exit_tau)
                        cr.track(rs, peak_i, peak_x)
                    mass_before = mass_before + _mass_to_kg(p, kn, nk, t_new - t0)
                    current, lift, velocity = exit_current, exit_lift, exit_velocity
                    new_mode = _SEATED if exit_kind == _SEAT else (
                        _OPEN if exit_kind == _STOP else _MOVING)
                    reason = exit_kind
                else:
                    cr.track(rs, kernels.hold_current_a(i_inf, entry_i, t_new - t0, tau_s),
                           entry_x)
                    mass_before = mass_before + segment_flow * (t_new - t0)
                    current, lift, velocity = hold_threshold, entry_x, 0.0
                    new_mode = mode if hold_kind == _CURRENT_ZERO else _MOVING
                    reason = hold_kind
            else:
                t_new = next_edge
                if mode == _MOVING:
                    tau = t_new - t0
                    current, lift, velocity = _at_edge(config, level, kn, nk, tau, stroke,
                                                       counts)
                    if rs[cr.R_OPEN] != 0.0:
                        peak_i, peak_x = _peaks(kn, nk, tau)
                        cr.track(rs, peak_i, peak_x)
                    cr.track(rs, current, lift)
                    mass_before = mass_before + _mass_to_kg(p, kn, nk, tau)
                else:
                    current = kernels.hold_current_a(i_inf, entry_i, t_new - t0, tau_s)
                    lift, velocity = entry_x, 0.0
                    cr.track(rs, current, lift)
                    mass_before = mass_before + segment_flow * (t_new - t0)
                old_level = level
                level = int(edge_level[e])
                e += 1
                next_edge = edge_t[e] if e < n_edges else math.inf
                if old_level == _OFF and level != _OFF:
                    cr.report_start(rs, reports, counts, t_new, mass_before, mode != _SEATED)
                elif level == _OFF and old_level != _OFF:
                    cr.report_end(rs, reports, counts, t_new, mass_before, mode == _SEATED)
                if level == _OFF and collapse:
                    current = 0.0
                new_mode = mode
                reason = cr.EDGE
            if mode == _MOVING and slots > 0 and nk <= capacity and (slot < 0 or nk > stored):
                # Keep the trajectory (InjectorModel.trajectory's cache).
                if slot < 0:
                    slot = 0
                    for j in range(slots):
                        if cache_n[j] == 0:
                            slot = j
                            break
                        if cache_stamp[j] < cache_stamp[slot]:
                            slot = j
                    cache_key[slot, 0] = cache_key_level
                    cache_key[slot, 1], cache_key[slot, 2], cache_key[slot, 3] = \
                        kn[0, 1], kn[0, 2], kn[0, 3]
                    stored = 0
                cache_knots[slot, stored:nk] = kn[stored:nk]
                cache_n[slot] = nk
                cache_exit[slot, 0] = 1.0 if exit_found else 0.0
                cache_exit[slot, 1], cache_exit[slot, 2] = exit_tau, exit_kind
                cache_exit[slot, 3], cache_exit[slot, 4], cache_exit[slot, 5] = \
                    exit_current, exit_lift, exit_velocity
                stamp += 1
                cache_stamp[slot] = stamp
            # Enter the next segment (InjectorStepper._enter).
            previous = mode
            if new_mode == _MOVING:
                if lift >= stroke and velocity > 0.0:
                    new_mode, lift, velocity, reason = _OPEN, stroke, 0.0, _STOP
                elif lift <= 0.0 and velocity < 0.0:
                    new_mode, lift, velocity, reason = _SEATED, 0.0, 0.0, _SEAT
            if new_mode == _SEATED and current > breakaway:
                _note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass_before)
                previous, new_mode, reason = new_mode, _MOVING, _BREAKAWAY
            elif new_mode == _OPEN and current < release:
                _note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass_before)
                previous, new_mode, reason = new_mode, _MOVING, _RELEASE
            _note(rs, reports, counts, trans, t_new, previous, new_mode, reason, mass_before)
            mode = new_mode
            t0 = t_new
            segment_flow = hold[_H_OPEN_FLOW] if mode == _OPEN else 0.0
            entry_i, entry_x = current, lift
            if mode == _MOVING:
                # InjectorModel.trajectory: from the memo, or a new one with its entry knot.
                cache_key_level = float(level)
                slot = -1
                for j in range(slots):
                    if (cache_n[j] > 0 and cache_key[j, 0] == cache_key_level
                            and cache_key[j, 1] == current and cache_key[j, 2] == lift
                            and cache_key[j, 3] == velocity):
                        slot = j
                        break
                if slot >= 0:
                    counts[cr.N_HITS] += 1
                    nk = cache_n[slot]
                    if nk + 256 > kn.shape[0]:
                        kn = np.empty((2 * (nk + 256), 8))
                    kn[:nk] = cache_knots[slot, :nk]
                    stored = nk
                    exit_found = cache_exit[slot, 0] != 0.0
                    exit_tau, exit_kind = cache_exit[slot, 1], int(cache_exit[slot, 2])
                    exit_current, exit_lift, exit_velocity = (
                        cache_exit[slot, 3], cache_exit[slot, 4], cache_exit[slot, 5])
                    stamp += 1
                    cache_stamp[slot] = stamp
                else:
                    counts[cr.N_MISSES] += 1
                    counts[cr.N_RHS] += 1
                    di, a = kernels.derivative(level, config, current, lift, velocity)
                    row = kn[0]
                    row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7] = \
                        0.0, current, lift, velocity, di, a, h0, 0.0
                    nk = 1
                    stored = 0
                    exit_found = False
                    exit_kind = -1
                    exit_tau = exit_current = exit_lift = exit_velocity = 0.0
                continue
            tau_s = hold[_H_TAU_SEAT] if mode == _SEATED else hold[_H_TAU_STOP]
            i_inf = coil_voltage_v(level, current, p.supply_voltage_v, p.clamp_voltage_v,
                                   p.clamps_off) / resistance
            if mode == _SEATED:
                threshold, hold_kind = breakaway, _BREAKAWAY
            else:
                threshold, hold_kind = release, _RELEASE
            t_cross = kernels.exp_crossing_s(current, i_inf, threshold, tau_s) \
                if 0.0 < threshold < math.inf else math.inf
            if blocks_at_zero(level, p.clamps_off) and current > 0.0:
                t_zero = kernels.exp_crossing_s(current, i_inf, 0.0, tau_s)
                if t_zero < t_cross:
                    t_cross, threshold, hold_kind = t_zero, 0.0, _CURRENT_ZERO
            hold_exit_t, hold_threshold = t_new + t_cross, threshold
        # The state at the target (a sample): its current and lift count towards the peaks.
        if mode == _MOVING:
            current, lift, velocity = _interpolate(kn, nk, target - t0, stroke)
            cr.track(rs, current, lift)
        else:
            current = kernels.hold_current_a(i_inf, entry_i, target - t0, tau_s)
            if rs[cr.R_OPEN] != 0.0 and current > rs[cr.PEAK]:
                rs[cr.PEAK] = current
    # InjectorStepper.finish at the last target.
    if rs[cr.R_OPEN] != 0.0:
        end = targets[targets.shape[0] - 1]
        if mode == _MOVING:
            mass = mass_before + _mass_to_kg(p, kn, nk, end - t0)
        else:
            mass = mass_before + segment_flow * (end - t0)
        cr.finalize(rs, reports, counts, mass)


def drive_edges(schedule: DriveSchedule, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The drive edges the stepper takes up to ``t_end_s`` from rest at t = 0, with the level
    after each (the stepper's ``_next_edge_s`` sequence over ``schedule``)."""
    times, levels = [], []
    t = schedule.next_edge_after(0.0) if schedule.level_at(0.0) == SwitchLevel.OFF else 0.0
    while t <= t_end_s:
        times.append(t)
        levels.append(int(schedule.level_at(t)))
        t = schedule.next_edge_after(t)
    return np.array(times, dtype=np.float64), np.array(levels, dtype=np.int64)


def _rectangle_edges(pulses: Sequence[tuple[float, float]], t_end_s: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`drive_edges` of single-rectangle pulses that are in order and apart (nothing to
    merge), without building a schedule: each start (ON), each end (OFF). None otherwise."""
    starts = np.array([s for s, _ in pulses], dtype=np.float64)
    ends = np.array([s + w for s, w in pulses], dtype=np.float64)
    if len(starts) > 1 and not np.all(ends[:-1] < starts[1:]):
        return None
    times = np.empty(2 * len(starts))
    times[0::2], times[1::2] = starts, ends
    levels = np.empty(2 * len(starts), dtype=np.int64)
    levels[0::2], levels[1::2] = int(SwitchLevel.ON), _OFF
    keep = times <= t_end_s
    return times[keep], levels[keep]


class CompiledAutomaton:
    """The automaton of one parameter set, run over whole schedules in one compiled call: the
    paper's model by :func:`run_schedule` (``cache_size`` MOVING trajectories of up to
    ``cache_knots`` steps memoised across runs; 0: none), the extended model (``model:
    extended`` with any extension on) by :func:`~injector_sim.model.automaton.compiled_extended.
    run_extended_schedule` (no memo); ``tolerance``: the step's error tolerance (None: the
    model's own default). One run at a time: the memo and the scratch rows are the object's
    own (use one per thread or process)."""

    def __init__(self, params: InjectorParams, *, cache_size: int = 64,
                 cache_knots: int = 1024, tolerance: float | None = None,
                 max_step_s: float = 1e-4) -> None:
        self.params = params
        self.extended = serves_extended(params)
        """Whether the extended model's kernel runs (else the paper's)."""
        options = {} if tolerance is None else {'tolerance': tolerance}
        if self.extended:
            self._init_extended(params, options, max_step_s)
            return
        model = InjectorModel(params, max_step_s=max_step_s, cache_size=0, **options)
        self.model = model
        self.config = model._kernel_config
        self.hold = np.array([model.breakaway_current_a, model.release_current_a,
                              model.hold_time_constant_s[Mode.SEATED],
                              model.hold_time_constant_s[Mode.OPEN],
                              model.open_mass_flow_kg_per_s, min(1e-6, max_step_s),
                              1.0 if model.drive.kind == 'collapse' else 0.0], dtype=np.float64)
        """The hold modes' constants, as the stepper's model computes them."""
        self._cache_key = np.zeros((cache_size, 4))
        self._cache_knots = np.zeros((cache_size, cache_knots if cache_size else 0, 8))
        self._cache_n = np.zeros(cache_size, dtype=np.int64)
        self._cache_exit = np.zeros((cache_size, 6))
        self._cache_stamp = np.zeros(cache_size, dtype=np.int64)
        self._knots = np.empty((4096, 8))

    def _init_extended(self, params: InjectorParams, options: dict, max_step_s: float
                       ) -> None:
        model = ExtendedModel(params, max_step_s=max_step_s, warm_up=False, **options)
        self.model = model
        self.config = model.config
        aux = ce.constants(model)
        self.hold = aux
        """The contacts' and the drive edges' constants (:mod:`compiled_extended`)."""
        self._knots = np.empty((4096, 2 + 2 * (model.size + 9)))

    def edges(self, pulses: Sequence[tuple[float, float]], t_end_s: float
              ) -> tuple[np.ndarray, np.ndarray]:
        """The drive edges of ``pulses`` (validated as :meth:`InjectorStepper.command_pulse`
        does, from t = 0) up to ``t_end_s``."""
        for start, width in pulses:
            if not (math.isfinite(start) and math.isfinite(width)) or width <= 0.0:
                raise ValueError(f'pulse start {start!r} s, width {width!r} s: expected finite '
                                 'values and a width > 0')
            if start < 0.0:
                raise ValueError(f'pulse start {start!r} s is before the model time 0.0 s')
        if self.model.pwm is None and len(pulses) > 0:
            rectangles = _rectangle_edges(pulses, t_end_s)
            if rectangles is not None:
                return rectangles
        schedule = DriveSchedule(self.model.pwm)
        for start, width in pulses:
            schedule.add_interval(start, start + width)
        return drive_edges(schedule, t_end_s)

    def run(self, pulses: Sequence[tuple[float, float]], targets_s: Sequence[float]
            ) -> CompiledRun:
        """From rest at t = 0, ``pulses`` (start, width) all commanded before the run, advanced
        to each of the ascending ``targets_s`` in turn and finished at the last one: what an
        :class:`InjectorStepper` given the same commands, ``advance_to`` each target and
        ``finish`` reports."""
        targets = np.asarray(targets_s, dtype=np.float64)
        if targets.ndim != 1 or len(targets) == 0 or targets[0] < 0.0 \
                or np.any(np.diff(targets) < 0.0):
            raise ValueError('targets: expected ascending instants >= 0 s, at least one')
        edge_t, edge_level = self.edges(pulses, float(targets[-1]))
        transitions, reports = 16 * len(edge_t) + 64, len(edge_t) + 2
        while True:
            trans = np.empty((transitions, 4))
            rows = np.empty((reports, cr.ROW_LEN))
            rs = np.zeros(cr.STATE_LEN)
            rs[cr.R_CAN_OPEN] = 1.0 if self.model.can_open else 0.0
            counts = np.zeros(cr.COUNTS_LEN, dtype=np.int64)
            if self.extended:
                stopped_at = np.zeros(1)
                ce.run_extended_schedule(self.config, self.hold, edge_t, edge_level, targets,
                                         self._knots, trans, rows, rs, counts, stopped_at)
                if counts[cr.STATUS] == cr.STATUS_RECONDUCT:
                    raise NotImplementedError(
                        f'at t = {stopped_at[0]!r} s the eddy-current decay would make the '
                        'clamp conduct again (not modelled)')
            else:
                run_schedule(self.config, self.hold, edge_t, edge_level, targets,
                             self._cache_key, self._cache_knots, self._cache_n,
                             self._cache_exit, self._cache_stamp, self._knots, trans, rows, rs,
                             counts)
            if counts[cr.STATUS] == cr.STATUS_COLLAPSED:
                raise RuntimeError('MOVING phase did not end: step size collapsed')
            if counts[cr.STATUS] == 0:
                break
            transitions, reports = 4 * transitions, 4 * reports
        return CompiledRun(trans[:counts[cr.N_TRANS]], rows[:counts[cr.N_REPORTS]],
                           int(counts[cr.N_RHS]), int(counts[cr.N_HITS]), int(counts[cr.N_MISSES]))


def pulse_report(params: InjectorParams, width_s: float, t_end_s: float) -> PulseReport:
    """The report of one pulse of ``width_s`` from rest at t = 0, run to ``t_end_s``: what an
    :class:`InjectorStepper` commanded so, advanced to ``t_end_s`` and finished reports."""
    (report,) = CompiledAutomaton(params, cache_size=0).run([(0.0, width_s)], [t_end_s]).reports
    return report
