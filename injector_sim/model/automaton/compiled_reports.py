"""The compiled automata's transitions and pulse reports:
:class:`~injector_sim.model.automaton.reports.
ReportTracker`'s bookkeeping restated over arrays, for the compiled automaton loop
(:mod:`~injector_sim.model.automaton.compiled_extended`, the paper's segments in
:mod:`~injector_sim.model.automaton.paper_modes`), and :class:`CompiledRun`, the arrays turned
back into the steppers' objects.

A report row holds :data:`~injector_sim.model.automaton.reports.REPORT_NUMBER_FIELDS` in that
order (NaN:
None), then the warnings' bit set (:data:`WARNINGS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from injector_sim.model.automaton.base import Mode, Transition
from injector_sim.model.automaton.reports import REPORT_NUMBER_FIELDS, PulseReport
from injector_sim.model.elements.contacts import CAPTURED_WARNING
from injector_sim.model.solver import kernels
from injector_sim.model.solver.jit import jitable

_MOVING, _OPEN, _SEATED = int(Mode.MOVING), int(Mode.OPEN), int(Mode.SEATED)

REASONS = (*kernels.EXIT_KINDS, 'breakaway', 'release', 'edge', 'start', 'bounce',
           'reconduct')
"""Transition reasons by code; a paper MOVING exit's kernel code is its reason code."""
EDGE = REASONS.index('edge')

WARNINGS = ('pulse started with the plunger off the seat',
            CAPTURED_WARNING,
            'plunger seated again before the pulse ended',
            'next pulse started before the plunger seated',
            'pulse too short to open',
            'plunger did not open: held on the seat beyond the full coil force',
            'pulse too short to reach the stop')
""":class:`ReportTracker`'s warnings by bit, in the order the trackers append them."""
W_OFF_SEAT, W_CAPTURED, W_SEATED_EARLY, W_NEXT, W_TOO_SHORT, W_HELD, W_NO_STOP = (
    1 << k for k in range(len(WARNINGS)))

# The report tracker's state array: flags, then the open report's row.
R_OPEN, R_IN_PULSE, R_LIFTED, R_MASS_START, R_CAN_OPEN = 0, 1, 2, 3, 4
ROW = 5
(START, WIDTH, DELAY, OPENING, FULL_OPEN, FULL_CLOSE, MAX_LIFT, PEAK, MASS, STOP_BOUNCES,
 SEAT_BOUNCES) = (ROW + REPORT_NUMBER_FIELDS.index(name) for name in (
     'start_s', 'width_s', 'opening_delay_s', 'opening_time_s', 'full_open_s', 'full_close_s',
     'max_lift_m', 'peak_current_a', 'injected_mass_kg', 'stop_bounces', 'seat_bounces'))
ROW_LEN = len(REPORT_NUMBER_FIELDS) + 1
FLAGS = ROW + ROW_LEN - 1
STATE_LEN = ROW + ROW_LEN
_COUNTED = tuple(ROW + k for k, name in enumerate(REPORT_NUMBER_FIELDS)
                 if name in ('max_lift_m', 'peak_current_a', 'injected_mass_kg', 'stop_bounces',
                             'seat_bounces'))
"""Fields that start at 0 in a new report (the others at None)."""

# The counters array: transitions written, reports written, RHS evaluations, cache hits,
# cache misses, status (0 ok, 1 a buffer was full, 2 a phase did not end, 3 reconduction).
N_TRANS, N_REPORTS, N_RHS, N_HITS, N_MISSES, STATUS, COUNTS_LEN = range(7)
STATUS_FULL, STATUS_COLLAPSED, STATUS_RECONDUCT = 1, 2, 3


@jitable
def flag(rs, bit):
    rs[FLAGS] = float(int(rs[FLAGS]) | bit)


@jitable
def finalize(rs, reports, counts, mass_kg):
    """:meth:`ReportTracker.finalize`."""
    rs[MASS] = mass_kg - rs[R_MASS_START]
    if rs[R_LIFTED] == 0.0:
        flag(rs, W_TOO_SHORT if rs[R_CAN_OPEN] != 0.0 else W_HELD)
    elif math.isnan(rs[FULL_OPEN]):
        flag(rs, W_NO_STOP)
    n = counts[N_REPORTS]
    if n < reports.shape[0]:
        reports[n, :] = rs[ROW:ROW + ROW_LEN]
        counts[N_REPORTS] = n + 1
    else:
        counts[STATUS] = STATUS_FULL
    rs[R_OPEN] = 0.0


@jitable
def report_start(rs, reports, counts, t_s, mass_kg, lifted):
    """:meth:`ReportTracker.start`."""
    if rs[R_OPEN] != 0.0:
        flag(rs, W_NEXT)
        finalize(rs, reports, counts, mass_kg)
    rs[ROW:ROW + ROW_LEN] = math.nan
    rs[START] = t_s
    for k in _COUNTED:
        rs[k] = 0.0
    rs[FLAGS] = 0.0
    rs[R_OPEN] = 1.0
    rs[R_MASS_START] = mass_kg
    rs[R_IN_PULSE] = 1.0
    rs[R_LIFTED] = 1.0 if lifted else 0.0
    if lifted:
        flag(rs, W_OFF_SEAT)


@jitable
def report_end(rs, reports, counts, t_s, mass_kg, seated):
    """:meth:`ReportTracker.end`."""
    if rs[R_OPEN] == 0.0:
        return
    rs[WIDTH] = t_s - rs[START]
    rs[R_IN_PULSE] = 0.0
    if seated:
        if rs[R_LIFTED] != 0.0:
            flag(rs, W_SEATED_EARLY)
        finalize(rs, reports, counts, mass_kg)


@jitable
def track(rs, current_a, lift_m):
    """:meth:`ReportTracker.track`."""
    if rs[R_OPEN] != 0.0:
        if current_a > rs[PEAK]:
            rs[PEAK] = current_a
        if lift_m > rs[MAX_LIFT]:
            rs[MAX_LIFT] = lift_m


@jitable
def lifted_off(rs, t_s):
    """:meth:`ReportTracker.lifted_off`."""
    if rs[R_OPEN] != 0.0:
        rs[R_LIFTED] = 1.0
        if rs[R_IN_PULSE] != 0.0 and math.isnan(rs[DELAY]) and math.isnan(rs[FULL_OPEN]):
            rs[DELAY] = t_s - rs[START]


@jitable
def reached_stop(rs, t_s):
    """:meth:`ReportTracker.reached_stop`."""
    if rs[R_OPEN] != 0.0 and math.isnan(rs[FULL_OPEN]) and rs[R_LIFTED] != 0.0:
        rs[FULL_OPEN] = t_s - rs[START]
        if not math.isnan(rs[DELAY]):
            rs[OPENING] = rs[FULL_OPEN] - rs[DELAY]


@jitable
def record(counts, trans, t_s, previous, mode, reason) -> bool:
    """Write the transition (if it is one the steppers record); whether it was one."""
    if previous < 0 or (previous == mode and reason == EDGE):
        return False
    if previous == mode and mode != _MOVING:
        return False
    n = counts[N_TRANS]
    if n < trans.shape[0]:
        trans[n, 0], trans[n, 1], trans[n, 2], trans[n, 3] = t_s, previous, mode, reason
        counts[N_TRANS] = n + 1
    else:
        counts[STATUS] = STATUS_FULL
    return True


@dataclass
class CompiledRun:
    """What a compiled run returns: arrays, turned into the stepper's objects on demand."""

    transition_rows: np.ndarray
    """n x 4: t in s, from mode, to mode, reason code (:data:`REASONS`)."""
    report_rows: np.ndarray
    """n x :data:`ROW_LEN`: the report's numbers (NaN: None), then the warning bits."""
    rhs_evaluations: int
    cache_hits: int
    cache_misses: int

    @property
    def transitions(self) -> list[Transition]:
        return [Transition(float(t), Mode(int(a)), Mode(int(b)), REASONS[int(r)])
                for t, a, b, r in self.transition_rows]

    @property
    def reports(self) -> list[PulseReport]:
        return [report_of(row) for row in self.report_rows]


def report_of(row: np.ndarray) -> PulseReport:
    """The :class:`PulseReport` of a report row."""
    fields = {name: None if math.isnan(v) else float(v)
              for name, v in zip(REPORT_NUMBER_FIELDS, row[:-1], strict=True)}
    for name in ('stop_bounces', 'seat_bounces'):
        fields[name] = int(fields[name])
    bits = int(row[-1])
    return PulseReport(**fields, warnings=[w for k, w in enumerate(WARNINGS)
                                           if bits & (1 << k)])
