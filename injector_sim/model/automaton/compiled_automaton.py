"""The hybrid automaton, events only, as one compiled call over a whole schedule:
:class:`CompiledAutomaton` for every configuration, over the one loop
:func:`~injector_sim.model.automaton.compiled_extended.run_schedule` runs.

:class:`~injector_sim.model.automaton.stepper.InjectorStepper` and :class:`~injector_sim.model.
automaton.extended_stepper.ExtendedStepper` are the reference implementations: they are driven
call by call (pulses commanded on arrival, any instant sampled) and spend tens of us of Python
per pulse on their segments. A schedule known up front (pulses on a fixed supply voltage, from
rest at t = 0) runs to the end in one numba call that returns the transitions and the pulse
reports as arrays: same segments in the same order, same floating-point operations.
test/model/test_compiled_automaton.py and test_compiled_extended.py hold it to the steppers:
same transitions, every instant and report quantity to the bit.

Every driver is supported (collapse, freewheel, flyback; peak_hold with its PWM edges listed in
Python from :class:`~injector_sim.model.elements.drivers.DriveSchedule`). Not supported: gate
(open-ended) inputs, commands merged on arrival, a supply voltage that changes.

"With the cache" (the paper preset): MOVING trajectories are memoised by their entry (switch
level, I, x, v), as in :class:`~injector_sim.model.solver.trajectory.TrajectoryCache`, in
arrays that persist across runs of one :class:`CompiledAutomaton`
(:mod:`~injector_sim.model.solver.paper_segments`); a trajectory depends only on its entry, so
replaying it gives the very numbers integrating it does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from injector_sim.model.automaton import compiled_extended as ce
from injector_sim.model.automaton import compiled_reports as cr
from injector_sim.model.automaton.compiled_reports import CompiledRun
from injector_sim.model.automaton.extended_stepper import ExtendedModel, serves_extended
from injector_sim.model.automaton.reports import PulseReport
from injector_sim.model.automaton.stepper import InjectorModel
from injector_sim.model.elements.drivers import DriveSchedule, SwitchLevel
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import paper_segments

_OFF = int(SwitchLevel.OFF)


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
    """The automaton of one parameter set, run over whole schedules in one compiled call of
    :func:`~injector_sim.model.automaton.compiled_extended.run_schedule`: the paper preset's
    segments (``cache_size`` MOVING trajectories of up to ``cache_knots`` steps memoised
    across runs; 0: none), or the extended model's (``model: extended`` with any extension
    on; no memo); ``tolerance``: the step's error tolerance (None: the model's own default).
    One run at a time: the memo and the scratch rows are the object's own (use one per thread
    or process)."""

    def __init__(self, params: InjectorParams, *, cache_size: int = 64,
                 cache_knots: int = 1024, tolerance: float | None = None,
                 max_step_s: float = 1e-4) -> None:
        self.params = params
        self.extended = serves_extended(params)
        """Whether the extended model's segments run (else the paper's)."""
        options = {} if tolerance is None else {'tolerance': tolerance}
        if self.extended:
            model = ExtendedModel(params, max_step_s=max_step_s, warm_up=False, **options)
            self.config = model.config
            self.hold = ce.constants(model)
            self._memo = paper_segments.memo_arrays(0, 0)
            self._knots = np.empty((4096, 2 + 2 * (model.size + 9)))
        else:
            model = InjectorModel(params, max_step_s=max_step_s, cache_size=0, **options)
            self.config = model._kernel_config
            self.hold = ce.paper_constants(model)
            self._memo = paper_segments.memo_arrays(cache_size, cache_knots)
            self._knots = np.empty((4096, paper_segments.KNOT_WIDTH))
        self.model = model
        """The constants of the loop's segments (:mod:`compiled_extended`)."""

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
            stopped_at = np.zeros(1)
            ce.run_schedule(self.config, self.hold, edge_t, edge_level, targets, self._memo,
                            self._knots, trans, rows, rs, counts, stopped_at)
            if counts[cr.STATUS] == cr.STATUS_RECONDUCT:
                raise NotImplementedError(
                    f'at t = {stopped_at[0]!r} s the eddy-current decay would make the '
                    'clamp conduct again (not modelled)')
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
