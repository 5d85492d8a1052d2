"""Hybrid automaton of the injector and its real-time stepper.

Modes: SEATED (x = 0, held by the seat pressure force, spring and static friction), MOVING
(Eq. 8 integrated), OPEN (x = stroke, held by F_e against spring and static friction).

While SEATED or OPEN the lift is fixed, so Eq. 7 is linear with constant L and the current is a
closed-form exponential; breakaway, release and the diode's zero-current instant are solved for
in closed form. Only MOVING is integrated numerically (Dormand-Prince 5(4), adaptive), with its
guards (landing on the seat or the stop, velocity reversal, current reaching zero behind a
blocking diode) located by root-finding on each step's cubic Hermite interpolant.

MOVING trajectories are integrated in time relative to their entry and without regard to the
drive schedule; a drive edge inside a step re-integrates just that step up to the edge. So a
trajectory depends only on its entry state and switch level, and is memoised: the steady-state
segments of a pulse train (breakaway from the seat, release from the stop) are computed once and
replayed. The same code path runs with and without a cache hit, so results are bit-identical.

The integrator and its dense output are in :mod:`~injector_sim.model.solver.integrator`, the MOVING
knot loop that runs them (compiled by numba from the same source) in
:mod:`~injector_sim.model.solver.kernels`, the stored trajectories and their cache in
:mod:`~injector_sim.model.solver.trajectory`, and the pulse reports in
:mod:`~injector_sim.model.automaton.reports`; this module is the automaton that uses them.
"""

from __future__ import annotations

import math
from collections import OrderedDict

from injector_sim.model.automaton.base import (
    EXIT_CURRENT_ZERO,
    EXIT_REVERSE,
    EXIT_SEAT,
    EXIT_STOP,
    LEGAL_TRANSITIONS,
    MODES,
    SUPPLY_MODELS,
    Mode,
    Sample,
    SteppedAutomaton,
    SupplySchedule,
    Transition,
    check_supply_voltage,
    paper_only,
    supply_variant,
)
from injector_sim.model.automaton.reports import ReportTracker
from injector_sim.model.elements import flow, physics
from injector_sim.model.elements.drivers import DriveCircuit, DriveSchedule, PwmHold, SwitchLevel
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import kernels
from injector_sim.model.solver.integrator import Step, hermite
from injector_sim.model.solver.trajectory import (
    Knot,
    Trajectory,
    TrajectoryCache,
    TrajectoryExit,
    knot_index,
    step_mass_kg,
)

__all__ = ('EXIT_CURRENT_ZERO', 'EXIT_REVERSE', 'EXIT_SEAT', 'EXIT_STOP', 'LEGAL_TRANSITIONS',
           'SUPPLY_MODELS', 'InjectorModel', 'InjectorStepper', 'Mode', 'Sample',
           'SteppedAutomaton', 'SupplySchedule', 'Transition', 'check_supply_voltage',
           'supply_variant')
"""The shared names (:mod:`~injector_sim.model.automaton.base`) stay importable from here."""


class InjectorModel:
    """Parameters, drive circuit, equations of motion and the trajectory cache, shared by any
    number of steppers with the same parameters.

    The supply voltage is an input too: :meth:`at_supply_voltage` gives the model at another
    supply (the same parameters otherwise), each with its own trajectory cache, since a cached
    trajectory is valid only for the voltage it was integrated with."""

    def __init__(self, params: InjectorParams, *, tolerance: float = 1e-8,
                 max_step_s: float = 1e-4, cache_size: int = 64, warm_up: bool = True) -> None:
        """ValueError for parameters that select an extension (:func:`paper_only`);
        ``warm_up``: load the kernels now, not in the first MOVING phase (as the extended
        model's)."""
        self.params = paper_only(params)
        self.drive = DriveCircuit.from_params(params)
        self.pwm = PwmHold.from_params(params)
        self.tolerance = tolerance
        self.max_step_s = max_step_s
        self.breakaway_current_a = physics.breakaway_current_a(params)
        self.release_current_a = physics.release_current_a(params)
        self.can_open = self.breakaway_current_a < self.drive.coil_voltage_v(
            SwitchLevel.ON, 1.0) / params.coil_resistance_ohm
        """Whether the steady ON current exceeds the breakaway current (a seized plunger:
        not)."""
        self.flow = flow.flow_curve(params)
        self.open_mass_flow_kg_per_s = self.flow.at(params.stroke_m)
        self.seat_inductance_h = physics.inductance_h(0.0, params)
        self.stop_inductance_h = physics.inductance_h(params.stroke_m, params)
        self.hold_time_constant_s = {
            Mode.SEATED: self.seat_inductance_h / params.coil_resistance_ohm,
            Mode.OPEN: self.stop_inductance_h / params.coil_resistance_ohm}
        self.hold_forces = {
            mode: (lift, physics.inductance_gradient_h_per_m(lift, params),
                   physics.spring_force_n(lift, params),
                   physics.seat_pressure_force_n(params) if mode == Mode.SEATED else 0.0,
                   params.static_friction_n)
            for mode, lift in ((Mode.SEATED, 0.0), (Mode.OPEN, params.stroke_m))}
        """Per hold mode: lift, dL/dx, spring force, seat force, static friction limit."""
        self._atol = (tolerance * 1.0, tolerance * 1e-3, tolerance * 1.0)
        self.moving = kernels.moving_params(params, self.drive, self.flow)
        """The parameters of the MOVING equations as the kernels take them."""
        self._kernel_config = kernels.kernel_config(self.moving, tolerance, self._atol,
                                                    max_step_s)
        if warm_up:
            kernels.warm_up()
        self.cache = TrajectoryCache(cache_size)
        """MOVING trajectories by entry state, shared by the steppers on this model."""
        self.rhs_evaluations = 0
        self.base: InjectorModel = self
        """The model at the parameters' own supply voltage (itself, or the one this is a
        variant of)."""
        self._options = (tolerance, max_step_s, cache_size)
        self._at_supply: OrderedDict[float, InjectorModel] = OrderedDict()

    def at_supply_voltage(self, volts: float) -> InjectorModel:
        """This model with the supply at ``volts``: the base model at the parameters' own
        voltage, else a variant from the base's small LRU (:data:`SUPPLY_MODELS`), shared by
        every stepper on the base. ParameterError outside the parameter's range."""
        return supply_variant(self.base, volts, self.base._build_at_supply)

    def _build_at_supply(self, volts: float) -> InjectorModel:
        """Only the drive, ``can_open``, the kernels' parameters and the cache depend on the
        supply: the rest is the base's, copied (the constructor recomputes the flow curve, the
        thresholds and the holds' constants, ~4x the cost, and the supply input changes up to
        every millisecond). The same values as the constructor's, from the same functions."""
        tolerance, max_step_s, cache_size = self._options
        params = self.params.with_supply_voltage(volts)
        model = object.__new__(InjectorModel)
        model.__dict__.update(self.__dict__)
        model.params = params
        model.drive = drive = DriveCircuit.from_params(params)
        model.can_open = self.breakaway_current_a < drive.coil_voltage_v(
            SwitchLevel.ON, 1.0) / params.coil_resistance_ohm
        model.moving = kernels.moving_params(params, drive, self.flow)
        model._kernel_config = kernels.kernel_config(model.moving, tolerance, self._atol,
                                                     max_step_s)
        model.cache = TrajectoryCache(cache_size)
        model.rhs_evaluations = 0
        model._at_supply = OrderedDict()
        return model

    @property
    def cache_hits(self) -> int:
        return self.cache.hits

    @property
    def cache_misses(self) -> int:
        return self.cache.misses

    # Equations of motion off the seat.
    def derivative(self, level: int, current_a: float, x_m: float, v_m_per_s: float
                   ) -> tuple[float, float]:
        """(dI/dt, dv/dt) of Eq. 7 and Eq. 8 while MOVING."""
        self.rhs_evaluations += 1
        return kernels.derivative(int(level), self._kernel_config, current_a, x_m, v_m_per_s)

    def trajectory(self, level: int, entry: tuple[float, float, float]) -> Trajectory:
        """The MOVING trajectory from ``entry`` (I, x, v) at ``level``: from the cache, or new
        with only its entry knot (:meth:`extend` integrates it on demand)."""
        key = (level, *entry)
        cached = self.cache.get(key)
        if cached is not None:
            return cached
        trajectory = Trajectory(level, entry, min(1e-6, self.max_step_s),
                                self.derivative(level, *entry))
        self.cache.put(key, trajectory)
        return trajectory

    def extend(self, traj: Trajectory, tau_needed: float) -> None:
        """Integrate ``traj`` until its last knot reaches ``tau_needed`` or an exit is found."""
        knots = traj.knots
        if traj.exit is not None or knots[-1].tau_s >= tau_needed:
            return  # the common case on the sampling path: nothing to integrate
        mass_kg = traj.mass_kg
        level = traj.level
        rows, config = kernels.knot_buffer(), self._kernel_config  # per call: thread-safe
        new_knot = tuple.__new__  # Knot(...) is a Python-level __new__; the same tuple, in C
        while True:
            if len(knots) > 200000:
                raise RuntimeError('MOVING phase did not end: step size collapsed')
            n, kind, tau, current, lift, velocity, evaluations = kernels.extend_knots(
                int(level), config, *knots[-1], mass_kg[-1], tau_needed, rows)
            self.rhs_evaluations += evaluations
            written = rows[:n].tolist()
            knots.extend([new_knot(Knot, row[:7]) for row in written])
            mass_kg.extend([row[7] for row in written])
            if kind >= 0:
                traj.exit = TrajectoryExit(tau, kernels.EXIT_KINDS[kind], current, lift,
                                           velocity)
                return
            if knots[-1].tau_s >= tau_needed:
                return

    def mass_to_kg(self, traj: Trajectory, tau: float) -> float:
        """Injected mass along ``traj`` from its entry to ``tau`` (knots must reach ``tau``)."""
        knots = traj.knots
        k = knot_index(knots, tau)
        if k + 1 >= len(knots):
            return traj.mass_kg[k]
        t0, _, x0, v0, _, _, _ = knots[k]
        t1, _, x1, v1, _, _, _ = knots[k + 1]
        h = t1 - t0
        return traj.mass_kg[k] + step_mass_kg(self.flow, x0, v0, x1, v1, h, (tau - t0) / h)

    def step(self, level: int, i0: float, x0: float, v0: float, di0: float, a0: float,
             h: float) -> Step | None:
        """One Dormand-Prince step of the MOVING equations, without guard location; None if
        rejected. For the stepper's re-integration of a step up to a drive edge."""
        self.rhs_evaluations += 6
        return kernels.step(int(level), self._kernel_config, i0, x0, v0, di0, a0, h)


class InjectorStepper(SteppedAutomaton):
    """Real-time stepper: advance the hybrid model to any later instant and sample it there.

    Pulses and gate levels are scheduled with :meth:`command_pulse` and :meth:`set_gate`;
    :meth:`advance_to` and :meth:`sample` evaluate the state at the instants asked for, exactly
    (the trajectory does not depend on which instants are sampled).
    """

    def __init__(self, params: InjectorParams | InjectorModel | None = None, *,
                 t0_s: float = 0.0, record_transitions: bool = False,
                 start_open: bool = False) -> None:
        """``params``: the paper's preset (ValueError for an extended configuration,
        :func:`~injector_sim.model.automaton.factory.stepper_for` picks) or its model."""
        if isinstance(params, InjectorModel):
            self.model = params
        elif params is not None and not isinstance(params, InjectorParams):
            raise TypeError(f'InjectorStepper runs an InjectorModel, not {type(params).__name__}'
                            ' (stepper_for picks the stepper of a model)')
        else:
            self.model = InjectorModel(params if params is not None else InjectorParams())
        self.schedule = DriveSchedule(self.model.pwm)
        self.record_transitions = record_transitions
        self.transitions: list[Transition] = []
        self._reports = ReportTracker()
        self._reports.model = self.model
        self._track = self._reports.track
        """Bound once: the MOVING sample path calls it without looking the tracker up."""
        self.t_s = t0_s
        self._mass_before_segment_kg = 0.0
        self._mode: Mode | None = None
        self._level = SwitchLevel.OFF
        self._supply = SupplySchedule()
        self._next_edge_s = math.inf
        """The next drive edge or supply voltage change."""
        if start_open:
            self._enter(Mode.OPEN, t0_s, 0.0, self.params.stroke_m, 0.0, 'start')
        else:
            self._enter(Mode.SEATED, t0_s, 0.0, 0.0, 0.0, 'start')

    # Inputs (command_pulse, set_gate, set_supply_voltage: SteppedAutomaton); a supply
    # change re-enters a hold (its exponential and crossings recomputed) or restarts a MOVING
    # trajectory on the model at that voltage.

    # Evaluation (advance_to: SteppedAutomaton).
    @property
    def mode(self) -> Mode:
        return self._mode

    # Segments: a closed-form hold (SEATED, OPEN) or a MOVING trajectory.
    def _enter(self, mode: Mode, t_s: float, current_a: float, x_m: float, v_m_per_s: float,
               reason: str) -> None:
        model = self.model
        stroke = self.params.stroke_m
        previous = self._mode
        if mode == Mode.MOVING:
            if x_m >= stroke and v_m_per_s > 0.0:
                mode, x_m, v_m_per_s, reason = Mode.OPEN, stroke, 0.0, EXIT_STOP
            elif x_m <= 0.0 and v_m_per_s < 0.0:
                mode, x_m, v_m_per_s, reason = Mode.SEATED, 0.0, 0.0, EXIT_SEAT
        if mode == Mode.SEATED and current_a > model.breakaway_current_a:
            self._note_transition(t_s, previous, mode, reason)
            previous, mode, reason = mode, Mode.MOVING, 'breakaway'
        elif mode == Mode.OPEN and current_a < model.release_current_a:
            self._note_transition(t_s, previous, mode, reason)
            previous, mode, reason = mode, Mode.MOVING, 'release'
        self._note_transition(t_s, previous, mode, reason)
        self._mode = mode
        self._t0 = t_s
        self._segment_mass_flow_kg_per_s = self.model.open_mass_flow_kg_per_s \
            if mode == Mode.OPEN else 0.0
        self._entry = (current_a, x_m, v_m_per_s)
        if mode == Mode.MOVING:
            self._traj = model.trajectory(self._level, self._entry)
            return
        self._traj = None
        self._hold_constants = (
            *model.hold_forces[mode],
            None if model.drive.clamps_off and self._level == SwitchLevel.OFF
            else model.drive.coil_voltage_v(self._level, current_a))
        resistance = self.params.coil_resistance_ohm
        self._tau_s = tau_s = model.hold_time_constant_s[mode]
        self._i_inf = i_inf = model.drive.coil_voltage_v(self._level, current_a) / resistance
        if mode == Mode.SEATED:
            threshold, kind = model.breakaway_current_a, 'breakaway'
        else:
            threshold, kind = model.release_current_a, 'release'
        t_cross = kernels.exp_crossing_s(current_a, i_inf, threshold, tau_s) \
            if 0.0 < threshold < math.inf else math.inf
        if model.drive.blocks_at_zero(self._level) and current_a > 0.0:
            t_zero = kernels.exp_crossing_s(current_a, i_inf, 0.0, tau_s)
            if t_zero < t_cross:
                t_cross, threshold, kind = t_zero, 0.0, EXIT_CURRENT_ZERO
        self._hold_exit = (t_s + t_cross, kind, threshold)

    def _note_transition(self, t_s: float, previous: Mode | None, mode: Mode,
                         reason: str) -> None:
        if previous is None or (previous == mode and reason == 'edge'):
            return
        if previous == mode and mode != Mode.MOVING:
            return
        if self.record_transitions:
            self.transitions.append(Transition(t_s, MODES[previous], MODES[mode], reason))
        if previous == Mode.SEATED and mode == Mode.MOVING:
            self._reports.lifted_off(t_s)
        elif mode == Mode.OPEN:
            self._reports.reached_stop(t_s)
        elif mode == Mode.SEATED and previous == Mode.MOVING:
            self._reports.seated(t_s, self._mass_before_segment_kg)

    def _segment_exit_s(self, t_limit_s: float) -> float:
        """When the current segment ends by itself, looking no further than ``t_limit_s``."""
        if self._mode != Mode.MOVING:
            return self._hold_exit[0]
        traj = self._traj
        self.model.extend(traj, min(self._next_edge_s, t_limit_s) - self._t0)
        return self._t0 + traj.exit.tau_s if traj.exit is not None else math.inf

    def _take_exit(self) -> None:
        if self._mode == Mode.MOVING:
            tau, kind, current, lift, velocity = self._traj.exit
            self._track_knots(self._traj, tau)
            self._mass_before_segment_kg = self.injected_mass_kg(self._t0 + tau)
            mode = {EXIT_SEAT: Mode.SEATED, EXIT_STOP: Mode.OPEN}.get(kind, Mode.MOVING)
            self._enter(mode, self._t0 + tau, current, lift, velocity, kind)
            return
        t_exit, kind, threshold = self._hold_exit
        self._track(self._hold_current_a(t_exit), self._entry[1])
        self._mass_before_segment_kg = self.injected_mass_kg(t_exit)
        mode = self._mode if kind == EXIT_CURRENT_ZERO else Mode.MOVING
        self._enter(mode, t_exit, threshold, self._entry[1], 0.0, kind)

    def _take_edge(self, t_edge: float) -> None:
        current, lift, velocity = self._state_at(t_edge, edge=True)
        if self._mode == Mode.MOVING:
            self._track_knots(self._traj, t_edge - self._t0)
        self._track(current, lift)
        self._mass_before_segment_kg = self.injected_mass_kg(t_edge)
        _, new_level = self._take_inputs(t_edge, self._mass_before_segment_kg, self._mode)
        current = self.model.drive.current_after_edge_a(new_level, current)
        self._enter(self._mode, t_edge, current, lift, velocity, 'edge')

    def injected_mass_kg(self, t_s: float) -> float:
        """Gas mass injected from the start of the run to ``t_s`` (within the current segment).

        At a segment boundary, before the next segment is entered, this is the boundary total.
        """
        if self._mode == Mode.MOVING:
            return self._mass_before_segment_kg + self.model.mass_to_kg(self._traj,
                                                                        t_s - self._t0)
        return self._mass_before_segment_kg + self._segment_mass_flow_kg_per_s * (t_s - self._t0)

    def _hold_current_a(self, t_s: float) -> float:
        return kernels.hold_current_a(self._i_inf, self._entry[0], t_s - self._t0, self._tau_s)

    def _state_at(self, t_s: float, edge: bool = False) -> tuple[float, float, float]:
        """(I, x, v) at ``t_s`` in the current segment; ``edge``: exact at a drive edge that
        cuts a MOVING step, rather than read off the step's interpolant."""
        if self._mode != Mode.MOVING:
            return self._hold_current_a(t_s), self._entry[1], 0.0
        tau = t_s - self._t0
        traj = self._traj
        self.model.extend(traj, tau)
        knots = traj.knots
        k = knot_index(knots, tau)
        t0, i0, x0, v0, di0, a0, _ = knots[k]
        if edge and k + 1 < len(knots) and tau < knots[k + 1].tau_s:
            # Re-integrate the step that the edge cuts, exactly up to the edge.
            h = tau - t0
            if h <= 0.0:
                return i0, x0, v0
            while True:
                step = self.model.step(traj.level, i0, x0, v0, di0, a0, h)
                if step is not None:
                    break
                h *= 0.5
                t0, i0, x0, v0, di0, a0 = self._advance_within(t0, i0, x0, v0, di0, a0, h,
                                                               traj.level)
                h = tau - t0
            i1, x1, v1, _, _, _ = step
            return i1, min(max(x1, 0.0), self.params.stroke_m), v1
        if k + 1 >= len(knots):
            return i0, x0, v0
        t1, i1, x1, v1, di1, a1, _ = knots[k + 1]
        h = t1 - t0
        s = (tau - t0) / h
        stroke = self.params.stroke_m
        return (hermite(i0, di0, i1, di1, h, s),
                min(max(hermite(x0, v0, x1, v1, h, s), 0.0), stroke),
                hermite(v0, a0, v1, a1, h, s))

    def _advance_within(self, t0: float, i0: float, x0: float, v0: float, di0: float,
                        a0: float, h: float, level: int
                        ) -> tuple[float, float, float, float, float, float]:
        """One accepted step of at most ``h`` (halved until accepted): its end time and state."""
        while True:
            step = self.model.step(level, i0, x0, v0, di0, a0, h)
            if step is not None:
                i1, x1, v1, di1, a1, _ = step
                return t0 + h, i1, x1, v1, di1, a1
            h *= 0.5

    def _sample_at(self, t_s: float) -> Sample:
        if self._mode != Mode.MOVING:
            return self._hold_sample_at(t_s)
        current, lift, velocity = self._state_at(t_s)
        p = self.params
        e_force = physics.electromagnetic_force_n(current, lift, p)
        s_force = physics.spring_force_n(lift, p)
        friction = physics.coulomb_friction_n(velocity, e_force - s_force, p)
        self._track(current, lift)
        return Sample(t_s, Mode.MOVING, self.model.drive.coil_voltage_v(self._level, current),
                      current, lift, velocity, e_force, s_force, 0.0, friction,
                      physics.viscous_friction_n(velocity, p),
                      physics.aerodynamic_drag_n(velocity, p), self.model.flow.at(lift))

    def _hold_sample_at(self, t_s: float) -> Sample:
        """SEATED or OPEN: lift, spring, seat force and flow are the segment's constants."""
        current = kernels.hold_current_a(self._i_inf, self._entry[0], t_s - self._t0,
                                         self._tau_s)
        lift, gradient, spring, pressure, holding, voltage_on = self._hold_constants
        e_force = 0.5 * current * current * gradient
        driving = e_force - spring - pressure
        friction = holding if driving > holding else (-holding if driving < -holding else driving)
        # The report's peak current, inline (the most frequent sample; the lift is constant
        # and tracked when the segment ends).
        report = self._reports.report
        if report is not None and current > report.peak_current_a:
            report.peak_current_a = current
        voltage = voltage_on if voltage_on is not None else \
            self.model.drive.coil_voltage_v(self._level, current)
        return Sample(t_s, self._mode, voltage, current, lift, 0.0, e_force, spring, pressure,
                      friction, 0.0, 0.0, self._segment_mass_flow_kg_per_s)

    def _track_knots(self, traj: Trajectory, tau_end: float) -> None:
        """Report peaks over the knots the segment passed, up to ``tau_end``."""
        if self._reports.report is not None:
            self._track(*traj.peaks_until(tau_end))
