"""The real-time stepper of every configuration with its automaton compiled: one numba call
per ``advance_to`` takes every segment exit and input instant up to the target.

:class:`CompiledStepper` has the inputs, samples and reports of the configuration's Python
stepper (:class:`~injector_sim.model.automaton.stepper.InjectorStepper` for the paper preset,
:class:`~injector_sim.model.automaton.extended_stepper.ExtendedStepper` with any extension
on); its segment entries, exits, drive edges and supply changes run in
:func:`~injector_sim.model.automaton.compiled_extended.advance_to`, the one loop the
events-only kernel runs too, over the automaton's state kept in arrays between calls (the
paper preset's trajectory memo too). The supply voltage is the kernel's config entry, so a
change builds no model in Python. Python keeps the inputs (the :class:`DriveSchedule` and the
:class:`SupplySchedule`, handed to the kernel as the instants due), builds the samples and
turns report rows into :class:`PulseReport`\\ s. The Python steppers stay the reference
(``INJECTOR_SIM_JIT=0``, a Python seat force override, recorded transitions, the energy
terms): test/model/test_compiled_paper_stepper.py and test_compiled_stepper.py hold this one
to them bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from injector_sim.model.automaton import compiled_extended as ce
from injector_sim.model.automaton import compiled_reports as cr
from injector_sim.model.automaton import paper_modes as pm
from injector_sim.model.automaton.base import (
    MODES,
    Mode,
    Sample,
    SteppedAutomaton,
    SupplySchedule,
    Transition,
    check_supply_voltage,
    sample_columns,
)
from injector_sim.model.automaton.extended_stepper import ExtendedModel
from injector_sim.model.automaton.reports import PulseReport
from injector_sim.model.automaton.stepper import InjectorModel
from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import DriveSchedule, SwitchLevel
from injector_sim.model.elements.electrical import electrical_current, electrical_force
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import extended_kernels as ek
from injector_sim.model.solver import jit, paper_segments
from injector_sim.model.solver.jit import jitable, kernel

_SEATED, _MOVING = int(Mode.SEATED), int(Mode.MOVING)

_TOO_SHORT, _HELD, _OFF_SEAT = (cr.WARNINGS[bit.bit_length() - 1]
                                 for bit in (cr.W_TOO_SHORT, cr.W_HELD, cr.W_OFF_SEAT))
_MERGED = 'command merged with the active pulse'
""":meth:`ReportTracker.merged_command`'s warning (no bit: counted per report here)."""


@kernel
def _enter(c, aux, kn, st, y, t_s, mode, memo, exit_row, counts, trans, rs, reports):
    """:func:`compiled_extended.enter`, compiled."""
    return ce.enter(c, aux, kn, st, y, t_s, mode, memo, exit_row, counts, trans, rs, reports)


@jitable
def _sample_values(c, static_friction_n, y, mode, level, open_coil, out):
    """:meth:`ExtendedStepper._sample_at` into ``out``: the :class:`Sample`'s fields after its
    mode, from the same functions on the config."""
    p, circuit = ek._moving(c), ek._circuit(c)
    code, n = int(c[ek._KIND]), ek._size(c)
    x = min(max(y[n], 0.0), p.stroke_m)
    v = y[n + 1]
    current = electrical_current(code, y[0], x, circuit)
    e_force = electrical_force(code, y[0], y[n - 1], x, p, circuit)
    spring = physics.spring_force_n(x, p)
    pressure = c[ek._SEATED_FORCE] if mode == _SEATED else ek.table_pressure_force_n(c, x)
    driving = e_force - spring - pressure
    if mode == _MOVING:
        friction = physics.coulomb_friction_n(v, driving, p)
    else:
        holding = static_friction_n
        friction = holding if driving > holding else (
            -holding if driving < -holding else driving)
    out[0] = 0.0 if open_coil else ek.drive_voltage_v(level, current, c)
    out[1], out[2], out[3], out[4], out[5], out[6], out[7] = \
        current, x, v, e_force, spring, pressure, friction
    out[8] = physics.viscous_friction_n(v, p)
    out[9] = physics.aerodynamic_drag_n(v, p)
    out[10] = ek.mass_flow_kg_per_s(c, x) if mode != _SEATED else 0.0


@kernel
def _advance(c, aux, kn, st, exit_row, memo, inputs, n_inputs, after_s, target, counts, trans,
             rs, reports, report_volts, values):
    """:func:`compiled_extended.advance_to` and the sample there into ``values``."""
    kn, y, status = ce.advance_to(c, aux, kn, st, exit_row, memo, inputs[0], inputs[1],
                                  inputs[2], n_inputs, after_s, target, counts, trans, rs,
                                  reports, report_volts)
    if status != ce.RUNNING:
        return kn, status
    if aux[ce.A_PAPER + pm.A_PAPER] != 0.0:
        pm.sample_values(c, aux[ce.A_PAPER:], st[ce.S_PAPER:], int(st[ce.S_MODE]),
                         int(st[ce.S_LEVEL]), y[0], y[1], y[2], aux[ce.A_STATIC_FRICTION],
                         values)
    else:
        _sample_values(c, aux[ce.A_STATIC_FRICTION], y, int(st[ce.S_MODE]),
                       int(st[ce.S_LEVEL]), st[ce.S_OPEN_COIL] != 0.0, values)
    return kn, status


@kernel
def _advance_through(c, aux, kn, st, exit_row, memo, inputs, n_inputs, after_s, times, counts,
                     trans, rs, reports, report_volts, values, modes):
    """:func:`_advance` to each of ``times`` in turn, the samples into the rows of ``values``
    (their modes into ``modes``), the inputs up to the last instant given at once (each
    taken when its instant comes, as :func:`compiled_extended.run_schedule` takes its
    edges). Returns (knots, status of the last instant run)."""
    status = ce.RUNNING
    paper = aux[ce.A_PAPER + pm.A_PAPER] != 0.0
    for i in range(times.size):
        kn, y, status = ce.advance_to(c, aux, kn, st, exit_row, memo, inputs[0], inputs[1],
                                      inputs[2], n_inputs, after_s, times[i], counts, trans,
                                      rs, reports, report_volts)
        if status != ce.RUNNING:
            break
        modes[i] = st[ce.S_MODE]
        if paper:
            pm.sample_values(c, aux[ce.A_PAPER:], st[ce.S_PAPER:], int(st[ce.S_MODE]),
                             int(st[ce.S_LEVEL]), y[0], y[1], y[2],
                             aux[ce.A_STATIC_FRICTION], values[i])
        else:
            _sample_values(c, aux[ce.A_STATIC_FRICTION], y, int(st[ce.S_MODE]),
                           int(st[ce.S_LEVEL]), st[ce.S_OPEN_COIL] != 0.0, values[i])
    return kn, status


@kernel
def _extend_to(c, kn, st, exit_row, t_needed, t_edge, counts):
    """The segment's knots until the last reaches ``t_needed`` (or it exits)."""
    nk, exit_code = int(st[ce.S_NK]), int(st[ce.S_EXIT])
    if exit_code < 0:
        kn, nk, exit_code = ce._extend(c, kn, nk, t_needed, t_edge, int(st[ce.S_MODE]),
                                       int(st[ce.S_LEVEL]), st[ce.S_OPEN_COIL] != 0.0,
                                       exit_row, counts)
    st[ce.S_NK], st[ce.S_EXIT] = nk, exit_code
    return kn


class KernelCalls(NamedTuple):
    """The stepper's kernel calls: compiled (:data:`COMPILED_CALLS`), or their Python
    functions (:data:`PYTHON_CALLS`, numba's ``py_func``: the same source, which calls no
    compiled code), so a stepper serves before numba has loaded anything, bit for bit the same
    and switchable at any instant (its state is in arrays both read)."""

    enter: Callable
    advance: Callable
    advance_through: Callable
    extend_to: Callable


COMPILED_CALLS = KernelCalls(_enter, _advance, _advance_through, _extend_to)
PYTHON_CALLS = KernelCalls(*(getattr(f, 'py_func', f) for f in COMPILED_CALLS))


def serves_compiled(model: ExtendedModel | InjectorModel, record_transitions: bool) -> bool:
    """Whether :class:`CompiledStepper` runs ``model``: compiled kernels on, no Python seat
    force override, no transitions to record (the Python steppers do those)."""
    return jit.ENABLED and getattr(model, '_pressure', None) is None \
        and not record_transitions


class _Merges:
    """The stepper's ``_reports`` for :meth:`SteppedAutomaton.command_pulse`: a command
    merged into the open pulse is counted against the report's start."""

    __slots__ = ('rs', 'by_start')

    def __init__(self, rs: np.ndarray) -> None:
        self.rs = rs
        self.by_start: dict[float, int] = {}

    def merged_command(self) -> None:
        rs = self.rs
        if rs[cr.R_OPEN] != 0.0 and rs[cr.R_IN_PULSE] != 0.0:
            start = float(rs[cr.START])
            self.by_start[start] = self.by_start.get(start, 0) + 1


class CompiledStepper(SteppedAutomaton):
    """The real-time stepper of every configuration, the automaton compiled: the interface
    and results of :class:`~injector_sim.model.automaton.stepper.InjectorStepper` (an
    :class:`InjectorModel`: the paper preset, its trajectory memo in the stepper) or of
    :class:`~injector_sim.model.automaton.extended_stepper.ExtendedStepper` (an
    :class:`ExtendedModel`), without ``transitions``, ``impacts`` or energy terms."""

    def __init__(self, params: InjectorParams | ExtendedModel | InjectorModel | None = None,
                 *, t0_s: float = 0.0, start_open: bool = False,
                 cache_knots: int = 1024, calls: KernelCalls = COMPILED_CALLS) -> None:
        """``params``: parameters of the extended model, or a model; an :class:`InjectorModel`
        gives its memo's size (its ``cache_size``), MOVING trajectories of up to
        ``cache_knots`` steps. ``calls``: :data:`PYTHON_CALLS` runs the same automaton in
        Python until :attr:`calls` is set to :data:`COMPILED_CALLS` (the node, while its
        kernels load)."""
        self.calls = calls
        if params is not None and not isinstance(params, ExtendedModel | InjectorModel
                                                 | InjectorParams):
            raise TypeError('CompiledStepper runs an ExtendedModel or an InjectorModel, not '
                            f'{type(params).__name__}')
        model = params if isinstance(params, ExtendedModel | InjectorModel) \
            else ExtendedModel(params)
        self._base = model.base
        self._volts = model.params.supply_voltage_v
        """The supply in force at the model time (the kernel's config has it too)."""
        self.schedule = DriveSchedule(model.pwm)
        self.t_s = t0_s
        self._level = SwitchLevel.OFF
        self._supply = SupplySchedule()
        self._next_edge_s = math.inf
        self._paper = isinstance(model, InjectorModel)
        if self._paper:
            self._config = model._kernel_config.copy()
            self._aux = ce.paper_constants(model)
            self._memo = paper_segments.memo_arrays(model.cache.size, cache_knots)
            n, width = 0, paper_segments.KNOT_WIDTH
        else:
            self._config = model.config.copy()
            self._aux = ce.constants(model)
            self._memo = paper_segments.memo_arrays(0, 0)
            n = model.size
            width = 2 + 2 * (n + 9)
        self._n = n
        self._knots = np.empty((512, width))
        self._exit_row = np.empty(width)
        self._st = np.empty(ce.STATE_LEN)
        self._rs = np.zeros(cr.STATE_LEN)
        self._rs[cr.R_CAN_OPEN] = 1.0  # settled per report at the supply then in force
        self._counts = np.zeros(cr.COUNTS_LEN, dtype=np.int64)
        self._trans = np.empty((0, 4))
        self._rows = np.empty((8, cr.ROW_LEN))
        self._row_volts = np.empty(8)
        self._inputs = np.empty((3, 16))
        self._reports = _Merges(self._rs)
        self._completed: list[PulseReport] = []
        self.transitions: list[Transition] = []
        """Always empty: the Python steppers record transitions (:func:`serves_compiled`)."""
        self._values = np.empty(len(Sample._fields) - 2)
        y = np.zeros(n + 9)
        if start_open:
            y[n] = model.params.stroke_m
        # The paper preset at rest calls no kernel (the node's first sample does not wait for
        # numba: serving/kernels.py): its entry, and its samples at rest until the loop is
        # loaded in the process, run the loop's Python source, the same operations.
        self._at_rest_in_python = self._paper
        enter = PYTHON_CALLS.enter if self._paper else calls.enter
        self._knots = enter(self._config, self._aux, self._knots, self._st, y, float(t0_s),
                             int(Mode.OPEN if start_open else Mode.SEATED), self._memo,
                             self._exit_row, self._counts, self._trans, self._rs, self._rows)

    @property
    def model(self) -> ExtendedModel | InjectorModel:
        """The model at the supply in force (from the base model's variants)."""
        return self._base.at_supply_voltage(self._volts)

    @property
    def mode(self) -> Mode:
        return MODES[int(self._st[ce.S_MODE])]

    def set_supply_voltage(self, t_s: float, volts: float) -> None:
        """:meth:`SteppedAutomaton.set_supply_voltage`."""
        check_supply_voltage(self.t_s, t_s, volts)
        if self._paper:
            self._base.at_supply_voltage(float(volts))  # validates the range; built once
        else:
            self._base.check_supply_voltage(float(volts))
        self._supply.add(t_s, float(volts))
        self._next_edge_s = min(self._next_edge_s, t_s)

    @property
    def rhs_evaluations(self) -> int:
        """Right-hand side evaluations of this stepper's integration so far."""
        return int(self._counts[cr.N_RHS])

    @property
    def cache_hits(self) -> int:
        """MOVING trajectories replayed from the memo (the paper preset's) so far."""
        return int(self._counts[cr.N_HITS])

    def _due_inputs(self, t_s: float) -> int:
        """The input instants up to ``t_s`` into ``_inputs`` (time, level after, supply from
        then on or NaN), as :meth:`SteppedAutomaton._take_inputs` takes them; their count."""
        t_edge = self._next_edge_s
        if t_edge > t_s:
            return 0
        schedule, supply, buffer = self.schedule, self._supply, self._inputs
        level = self._level
        k = 0
        while t_edge <= t_s:
            new_level = schedule.level_at(t_edge)
            volts = math.nan
            if supply.changes and supply.changes[0][0] <= t_edge:
                volts = self._volts = supply.pop_until(t_edge)
            if k == buffer.shape[1]:
                buffer = self._inputs = np.concatenate([buffer, np.empty_like(buffer)], axis=1)
            buffer[0, k], buffer[1, k], buffer[2, k] = t_edge, new_level, volts
            k += 1
            following = min(schedule.next_edge_after(t_edge), supply.next_s)
            if new_level == SwitchLevel.OFF and level != SwitchLevel.OFF:
                schedule.forget_before(t_edge)
            level, t_edge = new_level, following
        self._level, self._next_edge_s = level, t_edge
        return k

    def advance_to(self, t_s: float) -> Sample:
        """:meth:`SteppedAutomaton.advance_to`: one kernel call (the paper preset at rest
        before the loop is loaded: its Python source)."""
        if t_s < self.t_s:
            raise ValueError(f'cannot go back in time: {t_s!r} s < {self.t_s!r} s')
        n_inputs = self._due_inputs(t_s)
        if self._rows.shape[0] < n_inputs + 2:
            self._rows = np.empty((2 * n_inputs + 2, cr.ROW_LEN))
            self._row_volts = np.empty(2 * n_inputs + 2)
        st, counts = self._st, self._counts
        st[ce.S_INPUT] = 0
        advance = self.calls.advance
        if self._at_rest_in_python:
            if getattr(_advance, 'signatures', True):
                self._at_rest_in_python = False
            elif n_inputs == 0:
                advance = _advance.py_func
        self._knots, status = advance(
            self._config, self._aux, self._knots, st, self._exit_row, self._memo, self._inputs,
            n_inputs, self._next_edge_s, float(t_s), counts, self._trans, self._rs, self._rows,
            self._row_volts, self._values)
        if counts[cr.N_REPORTS]:
            self._collect_reports()
        if status != ce.RUNNING:
            self._stopped(status)
        self.t_s = t_s
        return Sample(t_s, MODES[int(st[ce.S_MODE])], *self._values.tolist())

    def sample_array(self, times_s: Sequence[float] | np.ndarray,
                     fields: Sequence[str] = Sample._fields) -> np.ndarray:
        """:meth:`SteppedAutomaton.sample_array` from one kernel call: the same numbers as
        :meth:`advance_to` one instant at a time."""
        columns = sample_columns(fields)
        times = np.asarray(times_s, dtype=float)
        if times.size and (times[0] < self.t_s or np.any(np.diff(times) < 0.0)):
            raise ValueError(f'sample_array takes ascending instants from {self.t_s!r} s on')
        out = np.empty((times.size, len(Sample._fields)))
        if not times.size:
            return out[:, columns]
        n_inputs = self._due_inputs(float(times[-1]))
        if self._rows.shape[0] < n_inputs + 2:
            self._rows = np.empty((2 * n_inputs + 2, cr.ROW_LEN))
            self._row_volts = np.empty(2 * n_inputs + 2)
        self._st[ce.S_INPUT] = 0
        out[:, 0] = times
        self._knots, status = self.calls.advance_through(
            self._config, self._aux, self._knots, self._st, self._exit_row, self._memo,
            self._inputs, n_inputs, self._next_edge_s, times, self._counts, self._trans,
            self._rs, self._rows, self._row_volts, out[:, 2:], out[:, 1])
        if self._counts[cr.N_REPORTS]:
            self._collect_reports()
        if status != ce.RUNNING:
            self._stopped(status)
        self.t_s = float(times[-1])
        return out[:, columns]

    def _stopped(self, status: int) -> None:
        if status == ce.RECONDUCTED:
            raise NotImplementedError(
                f'at t = {self._st[ce.S_STOPPED_AT]!r} s the eddy-current decay would make '
                'the clamp conduct again (not modelled)')
        raise RuntimeError('MOVING phase did not end: step size collapsed' if self._paper
                           else 'extended model: step size collapsed')

    def _collect_reports(self) -> None:
        """The report rows the kernel wrote, as the Python tracker would have made them."""
        counts = self._counts
        merges = self._reports.by_start
        for row, volts in zip(self._rows[:counts[cr.N_REPORTS]],
                              self._row_volts[:counts[cr.N_REPORTS]], strict=True):
            report = cr.report_of(row)
            warnings = report.warnings
            if _TOO_SHORT in warnings and not self._base.at_supply_voltage(
                    float(volts)).can_open:
                warnings[warnings.index(_TOO_SHORT)] = _HELD
            merged = merges.pop(report.start_s, 0)
            if merged:
                at = 1 if warnings and warnings[0] == _OFF_SEAT else 0
                warnings[at:at] = [_MERGED] * merged
            self._completed.append(report)
        counts[cr.N_REPORTS] = 0

    def state_at(self, t_s: float, size: int | None = None) -> list[float]:
        """:meth:`ExtendedStepper.state_at`: the state vector at ``t_s`` (>= the segment's
        entry), integrated that far; its first ``size`` components, all by default (the
        extended model's)."""
        if self._paper:
            raise TypeError('state_at: the paper preset has no state vector')
        kn, st = self._knots, self._st
        if t_s > kn[int(st[ce.S_NK]) - 1, 0]:
            self._knots = kn = self.calls.extend_to(self._config, kn, st, self._exit_row,
                                                    float(t_s), self._next_edge_s, self._counts)
        return ce._state_at(kn, int(st[ce.S_NK]), t_s, self._n + 9)[:size].tolist()

    def injected_mass_kg(self, t_s: float) -> float:
        """The mass injected from the start to ``t_s`` (in the current segment; the paper's
        trajectory integrated that far already)."""
        if self._paper:
            st = self._st
            return float(pm.mass_kg(self._config, self._knots, int(st[ce.S_NK]),
                                    st[ce.S_PAPER:], int(st[ce.S_MODE]), t_s))
        return self.state_at(t_s)[self._n + 2]

    def pop_reports(self) -> list[PulseReport]:
        completed, self._completed = self._completed, []
        return completed

    def finish(self) -> list[PulseReport]:
        if self._rs[cr.R_OPEN] != 0.0:
            self._row_volts[0] = self._volts
            cr.finalize(self._rs, self._rows, self._counts, self.injected_mass_kg(self.t_s))
            self._collect_reports()
        return self.pop_reports()
