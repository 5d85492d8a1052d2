"""The extended model's automaton and real-time stepper (``model: extended``).

The paper's stepper (:mod:`injector_sim.model.automaton.stepper`) solves the holds in closed form
and
integrates MOVING alone. With saturation or eddy currents the holds are no longer exponentials,
so here every mode is integrated by the same Dormand-Prince 5(4) step, with the lift and
velocity frozen in the holds. The state is

    y = (q..., x, v, m, E_supply, E_copper, E_eddy, E_friction, E_pressure, E_clamp)

with ``q`` the electrical state of :class:`~injector_sim.model.elements.electrical.Electrical` (I,
Phi
or (I, Phi)); the mass and the energy integrals ride along outside the error norm (they do not
feed back), so their Hermite interpolants give them at any instant. Guards are located on each
step's cubic Hermite interpolant: seat and stop contacts (with restitution: a bounce is a
MOVING -> MOVING event with the rebound velocity, capture below the threshold), velocity
reversal, current zero behind a blocking driver, breakaway and release as force thresholds on
the state, and the open coil's reconduction (raised: not modelled).

The RHS, the step and each segment's knot loop with its guards run compiled
(:mod:`~injector_sim.model.solver.extended_kernels`, from the elements' own jitable functions); the
automaton here enters and leaves segments and appends the knots.

Steps are clipped to the drive edges, never to sample instants, so a run does not depend on
when it is sampled. No trajectory cache: every segment is integrated once, as it is reached
(docs/physics_integration_notes.md Sec. 2 describes the cache key if pulse trains need it).

:func:`~injector_sim.analysis.extended_reference.solve_extended` is the scipy reference that
this stepper is checked against (test/model/test_extended_stepper.py).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
from collections import OrderedDict
from collections.abc import Callable, Collection

import numpy as np

from injector_sim.model.automaton.base import (
    EXIT_REVERSE,
    EXIT_SEAT,
    EXIT_STOP,
    Mode,
    Sample,
    SteppedAutomaton,
    SupplySchedule,
    Transition,
    serves_extended,
    supply_variant,
)
from injector_sim.model.automaton.reports import ReportTracker
from injector_sim.model.elements import flow, physics
from injector_sim.model.elements.contacts import (
    CAPTURED_WARNING,
    MAX_BOUNCES_PER_CONTACT,
    SEAT,
    STOP,
)
from injector_sim.model.elements.drivers import (
    DrainClampCircuit,
    DriveSchedule,
    PwmHold,
    SwitchLevel,
)
from injector_sim.model.elements.electrical import Electrical
from injector_sim.model.elements.seat_force import SeatForce
from injector_sim.model.extensions import Extensions
from injector_sim.model.params import InjectorParams, check_supply_voltage_v
from injector_sim.model.solver import extended_kernels, kernels

__all__ = ('ENERGY_TERMS', 'TOLERANCE', 'ExtendedModel', 'ExtendedStepper', 'serves_extended')

ENERGY_TERMS = ('supply', 'copper', 'eddy', 'friction', 'pressure', 'clamp')
"""Integrated energy terms, in the order of the state vector."""

TOLERANCE = 3e-8
"""The extended model's default relative error tolerance of a step (its absolute ones follow
from it): the loosest on the error-vs-cost curve against the scipy reference that keeps the
agreement tests' events, injected mass and energy balance as close as 1e-8 did, 14 % fewer
RHS evaluations (docs/performance.md, "Where the extended preset's time goes")."""


class ExtendedModel:
    """Parameters and the composed extension elements, shared by any number of steppers."""

    def __init__(self, params: InjectorParams, *, tolerance: float = TOLERANCE,
                 max_step_s: float = 1e-4, cache_size: int = 0,
                 seat_force: Callable[[float], float] | None = None,
                 enable: bool | Collection[str] | None = None, warm_up: bool = True) -> None:
        """``seat_force`` overrides F_p(x) (conditioning studies); ``enable`` the extensions
        in effect (:func:`~injector_sim.model.extensions.enabled_extensions`); ``warm_up``:
        compile or load the stepper's kernels now (not for the compiled automaton, whose
        kernel has its own copy of the loop)."""
        del cache_size  # no trajectory cache on the extended path
        self.params = p = params
        self.ext = ext = Extensions.from_params(params, enable)
        self.el = el = Electrical(ext, params)
        self.drive = ext.drive
        self.pwm = PwmHold.from_params(params)
        self.tolerance = tolerance
        self.max_step_s = max_step_s
        self.max_hold_step_s = 10.0 * max_step_s
        """Holds relax to a static state: longer steps there (the error control still
        limits them where the electrical state moves, and by stability)."""
        tabulated = SeatForce.from_params(p, 'seat_force' in ext.enabled, tabulated=True)
        self.pressure_force_n = seat_force or tabulated.moving_force_n
        """F_p(x) off the seat (0 in the paper's MOVING)."""
        self.seated_force_n = seat_force(0.0) if seat_force else tabulated.seated_force_n
        if ext.series_flow is not None:
            self.mass_flow_kg_per_s = flow.SeriesFlowCurve.build(
                ext.series_flow, p.stroke_m).mass_flow_kg_per_s
        else:
            self.mass_flow_kg_per_s = flow.flow_curve(p).at
        self.seat_load_n = self.seated_force_n + physics.spring_force_n(0.0, p) \
            + p.static_friction_n
        """F_e beyond which the plunger leaves the seat."""
        self.stop_pull_n = physics.spring_force_n(p.stroke_m, p) \
            + self.pressure_force_n(p.stroke_m) - p.static_friction_n
        """F_e below which the plunger leaves the stop (none if <= 0)."""
        n = el.size
        self.size = n
        self.n_error = n + 2
        self.atol = (*([tolerance] * n), tolerance * 1e-3, tolerance)
        if el.kind != 'paper':
            self.atol = (*self.atol[:n - 1], tolerance * 1e-5, *self.atol[n:])
        self.rhs_evaluations = 0
        self._kernel_setup(tabulated, seat_force, warm_up)
        self.base: ExtendedModel = self
        """The model at the parameters' own supply voltage (itself, or the one this is a
        variant of)."""
        self._at_supply: OrderedDict[float, ExtendedModel] = OrderedDict()

    def at_supply_voltage(self, volts: float) -> ExtendedModel:
        """This model with the supply at ``volts`` (the drain clamp's coil voltage follows
        it): as :meth:`InjectorModel.at_supply_voltage`. ValueError outside the parameter's
        range or at or above the drain clamp voltage."""
        return supply_variant(self.base, volts, self.base._build_at_supply)

    def check_supply_voltage(self, volts: float) -> None:
        """ValueError where :meth:`at_supply_voltage` would raise, without building the
        variant (the compiled stepper's supply is a kernel argument, not a model)."""
        base = self.base
        if volts == base.params.supply_voltage_v or volts in base._at_supply:
            return
        check_supply_voltage_v(volts)
        base.drive.check_supply_voltage_v(volts)

    def _build_at_supply(self, volts: float) -> ExtendedModel:
        """Only the drive depends on the supply: the rest is shared, copied field by field
        (``copy.copy`` and ``dataclasses.replace`` of the whole extension set cost ~50 us,
        and the supply input changes up to every millisecond). The drive is rebuilt through
        its constructor, which checks the voltage against the drain clamp."""
        model = object.__new__(ExtendedModel)
        fields = model.__dict__
        fields.update(self.__dict__)
        fields.pop('can_open', None)  # the variant's own, computed when first asked
        model.params = self.params.with_supply_voltage(volts)
        drive = dataclasses.replace(self.ext.drive, supply_voltage_v=volts)
        ext = object.__new__(Extensions)
        ext.__dict__.update(self.ext.__dict__)
        ext.__dict__['drive'] = drive
        model.ext, model.drive = ext, drive
        model.config = self.config.copy()
        model.config[extended_kernels.SUPPLY_VOLTAGE] = volts
        model.rhs_evaluations = 0
        return model

    @functools.cached_property
    def can_open(self) -> bool:
        """Whether the steady ON current lifts the plunger off the seat at all (solving the
        magnetic network: computed when a report first needs it, not at every supply
        change)."""
        el = self.el
        steady_a = self.drive.coil_voltage_v(SwitchLevel.ON, 1.0) / el.resistance_ohm
        if el.kind != 'paper':
            return el.m.force_at_current_n(steady_a, 0.0) > self.seat_load_n
        return physics.electromagnetic_force_n(steady_a, 0.0, self.params) > self.seat_load_n

    cache_hits = cache_misses = 0
    """No trajectory cache (the paper model's counters, for the benchmarks)."""

    def _kernel_setup(self, tabulated: SeatForce, seat_force: Callable[[float], float] | None,
                      warm_up: bool) -> None:
        """The compiled RHS's config array (:mod:`~injector_sim.model.solver.extended_kernels`;
        ``config[extended_kernels.SUPPLY_VOLTAGE]`` is the supply voltage it reads) and, for a
        Python ``seat_force`` override, the pressure function the uncompiled loop calls."""
        p, el, ext, drive = self.params, self.el, self.ext, self.drive
        curve = tabulated.curve if tabulated.curve is not None else (
            flow.SeriesFlowCurve.build(ext.series_flow, p.stroke_m)
            if ext.series_flow is not None else None)
        self.config = extended_kernels.extended_config(
            moving=kernels.moving_params(p, drive, flow.flow_curve(p)), kind=el.code,
            drain_clamp=isinstance(drive, DrainClampCircuit), resistance_ohm=el.resistance_ohm,
            seat_force_enabled=tabulated.enabled, seated_force_n=tabulated.seated_force_n,
            seat_area_m2=tabulated.seat_area_m2,
            inlet_pressure_pa=tabulated.flow.inlet_pressure_pa,
            series_flow=ext.series_flow is not None, tolerance=self.tolerance, atol=self.atol,
            max_step_s=self.max_step_s, max_hold_step_s=self.max_hold_step_s,
            seat_load_n=self.seat_load_n, stop_pull_n=self.stop_pull_n, circuit=el.circuit,
            curve=curve)
        self._pressure = None if seat_force is None else (lambda c, x: seat_force(x))
        if warm_up:
            extended_kernels.warm_up(self.config)

    def derivative(self, y: list[float], mode: int, level: int, open_coil: bool) -> list[float]:
        """dy/dt in ``mode`` at switch ``level`` (``open_coil``: switch blocked, I = 0)."""
        self.rhs_evaluations += 1
        args = (self.config, np.array(y, dtype=np.float64), int(mode), int(level),
                bool(open_coil))
        if self._pressure is None:
            return extended_kernels.derivative(*args).tolist()
        return extended_kernels.derivative_with(self._pressure, *args).tolist()

    def try_step(self, y0: list[float], k1: list[float], h: float, mode: int, level: int,
                 open_coil: bool) -> tuple[list[float], list[float], float] | None:
        """One Dormand-Prince step: (y1, dy/dt at y1, next step size), or None if rejected."""
        self.rhs_evaluations += 6
        work = extended_kernels.step_work(len(y0))
        args = (self.config, np.array(y0, dtype=np.float64), np.array(k1, dtype=np.float64),
                float(h), int(mode), int(level), bool(open_coil), work)
        accepted, h_next = extended_kernels.try_step(*args) if self._pressure is None \
            else extended_kernels.try_step_with(self._pressure, *args)
        return (work[6].tolist(), work[5].tolist(), float(h_next)) if accepted else None

    def extend(self, t0_s: float, y0: list[float], k0: list[float], h: float, t_edge_s: float,
               t_needed_s: float, mode: int, level: int, open_coil: bool, out: np.ndarray
               ) -> tuple[int, str | None]:
        """:func:`extended_kernels.extend_with` from a segment's last knot: (rows written to
        ``out``, exit kind or None; an exit's time and state are in the row after them)."""
        args = (self.config, np.array([t0_s, h, t_edge_s, t_needed_s, *y0, *k0],
                                      dtype=np.float64), int(mode), int(level), open_coil, out)
        rows, code, evaluations = extended_kernels.extend(*args) if self._pressure is None \
            else extended_kernels.extend_with(self._pressure, *args)
        self.rhs_evaluations += evaluations
        return int(rows), (extended_kernels.EXIT_KINDS[code] if code >= 0 else None)

    # Forces on the state.
    def seat_load(self, q) -> float:
        """F_e on the seat minus what holds the plunger there (> 0: breakaway)."""
        return self.el.force(q, 0.0) - self.seat_load_n

    def stop_pull(self, q) -> float:
        """What pulls the plunger off the stop minus F_e there (> 0: release)."""
        return self.stop_pull_n - self.el.force(q, self.params.stroke_m)


class _Segment:
    """One mode's integration from its entry: knot times, states, derivatives."""

    __slots__ = ('mode', 'level', 'open_coil', 'times', 'states', 'slopes', 'h_next', 'exit')

    def __init__(self, mode: Mode, level: int, open_coil: bool, t_s: float, y: list[float],
                 dy: list[float], h: float) -> None:
        self.mode, self.level, self.open_coil = mode, level, open_coil
        self.times, self.states, self.slopes, self.h_next = [t_s], [y], [dy], [h]
        self.exit: tuple[float, str, list[float]] | None = None


def _hermite_state(seg: _Segment, k: int, s: float, size: int | None = None) -> list[float]:
    """:func:`~injector_sim.model.solver.integrator.hermite` of the first ``size`` components
    (all by default) in step ``k`` at fraction ``s``, its four weights computed once (the same
    operations in the same order: the same bits, held so by a test)."""
    t0, t1 = seg.times[k], seg.times[k + 1]
    h = t1 - t0
    s2 = s * s
    s3 = s2 * s
    w0, w1 = 2 * s3 - 3 * s2 + 1, 3 * s2 - 2 * s3
    v0, v1 = (s3 - 2 * s2 + s) * h, (s3 - s2) * h
    y0, y1, f0, f1 = seg.states[k], seg.states[k + 1], seg.slopes[k], seg.slopes[k + 1]
    if size is not None:
        y0, y1, f0, f1 = y0[:size], y1[:size], f0[:size], f1[:size]
    return [w0 * a + v0 * fa + w1 * b + v1 * fb
            for a, fa, b, fb in zip(y0, f0, y1, f1, strict=True)]


class ExtendedStepper(SteppedAutomaton):
    """:class:`~injector_sim.model.automaton.stepper.InjectorStepper`'s interface on the extended
    model."""

    def __init__(self, params: InjectorParams | ExtendedModel | None = None, *,
                 t0_s: float = 0.0, record_transitions: bool = False,
                 start_open: bool = False) -> None:
        if params is not None and not isinstance(params, ExtendedModel | InjectorParams):
            raise TypeError(f'ExtendedStepper runs an ExtendedModel, not {type(params).__name__}')
        self.model = params if isinstance(params, ExtendedModel) else ExtendedModel(params)
        p = self.model.params
        self.schedule = DriveSchedule(self.model.pwm)
        self.record_transitions = record_transitions
        self.transitions: list[Transition] = []
        self.impacts: list[tuple[float, str, float, bool]] = []
        """(t, SEAT or STOP, impact velocity, captured)."""
        self._reports = ReportTracker()
        self._reports.model = self.model
        self.t_s = t0_s
        self._level = SwitchLevel.OFF
        self._supply = SupplySchedule()
        self._next_edge_s = math.inf
        """The next drive edge or supply voltage change."""
        self._open_coil = False
        self._bounces = 0
        self._first_seat_contact_s: float | None = None
        self.energy_events = {'impacts': 0.0, 'cut': 0.0}
        n = self.model.size
        self._n = n
        y = [0.0] * (n + 3 + len(ENERGY_TERMS))
        if start_open:
            y[n] = p.stroke_m
        self._energy_start = self._stored_energy(y)
        self._seg: _Segment | None = None
        self._tracked = 0
        self._start(Mode.OPEN if start_open else Mode.SEATED, t0_s, y, 'start', None)

    # Inputs (command_pulse, set_gate, set_supply_voltage: SteppedAutomaton); a step ends
    # exactly at every input instant.

    # Evaluation.
    def _segment_exit_s(self, t_limit_s: float) -> float:
        """When the current segment ends by itself, integrating no further than ``t_limit_s``
        or the next input instant (inf if not by then)."""
        self._extend(min(t_limit_s, self._next_edge_s))
        exit_ = self._seg.exit
        return exit_[0] if exit_ is not None else math.inf

    @property
    def mode(self) -> Mode:
        return self._seg.mode

    def injected_mass_kg(self, t_s: float) -> float:
        return self.state_at(t_s)[self._n + 2]

    def energy_j(self, t_s: float | None = None) -> dict[str, float]:
        """Energy terms from the start of the run to ``t_s`` (the model time by default):
        'supply' delivered, every loss, and 'stored' (the change of magnetic, kinetic and
        spring energy)."""
        y = self.state_at(self.t_s if t_s is None else t_s)
        base = self._n + 3
        out = {name: y[base + k] for k, name in enumerate(ENERGY_TERMS)}
        out.update(self.energy_events)
        out['stored'] = self._stored_energy(y) - self._energy_start
        return out

    def energy_residual(self, t_s: float | None = None) -> float:
        """(delivered - every loss - stored change) / delivered."""
        e = self.energy_j(t_s)
        return (e['supply'] - sum(v for k, v in e.items() if k != 'supply')) / e['supply']

    # Integration.
    def _stored_energy(self, y: list[float]) -> float:
        n, p = self._n, self.params
        x, v = y[n], y[n + 1]
        return (self.model.el.energy(y[:n], x) + 0.5 * p.plunger_mass_kg * v * v
                + 0.5 * p.spring_stiffness_n_per_m * (p.spring_preload_m + x) ** 2)

    def _start(self, mode: Mode, t_s: float, y: list[float], reason: str,
               previous: Mode | None) -> None:
        """Enter ``mode`` at ``t_s`` with state ``y``; a hold whose threshold is already
        passed hands over to MOVING at once."""
        model, n = self.model, self._n
        if mode == Mode.SEATED and model.seat_load(y[:n]) > 0.0:
            self._note(t_s, previous, mode, reason)
            previous, mode, reason = mode, Mode.MOVING, 'breakaway'
            y[n + 1] = 0.0
            self._bounces = 0
        elif mode == Mode.OPEN and model.stop_pull_n > 0.0 and model.stop_pull(y[:n]) > 0.0:
            self._note(t_s, previous, mode, reason)
            previous, mode, reason = mode, Mode.MOVING, 'release'
            y[n + 1] = 0.0
            self._bounces = 0
        self._note(t_s, previous, mode, reason)
        if not self._open_coil and model.drive.blocks_at_zero(self._level) and \
                model.el.current(y[:n], y[n]) <= 0.0:
            self._open_coil = True  # nothing to conduct: the switch is blocked already
        dy = model.derivative(y, mode, self._level, self._open_coil)
        h = min(1e-6, model.max_step_s)
        self._seg = _Segment(mode, self._level, self._open_coil, t_s, y, dy, h)
        self._tracked = 0

    def _note(self, t_s: float, previous: Mode | None, mode: Mode, reason: str) -> None:
        if previous is None or (previous == mode and mode != Mode.MOVING):
            return
        if previous == mode and reason == 'edge':
            return
        if self.record_transitions:
            self.transitions.append(Transition(t_s, previous, mode, reason))
        if previous == Mode.SEATED and mode == Mode.MOVING:
            self._reports.lifted_off(t_s)

    def _extend(self, t_needed: float) -> None:
        """Integrate the segment until its last knot reaches ``t_needed`` or it exits
        (:meth:`ExtendedModel.extend`: the compiled loop, guards located inside)."""
        seg = self._seg
        size = len(seg.states[-1])
        out = extended_kernels.knot_buffer(size)
        while seg.exit is None and seg.times[-1] < t_needed:
            if len(seg.times) > 200000:
                raise RuntimeError('extended model: step size collapsed')
            rows, kind = self.model.extend(
                seg.times[-1], seg.states[-1], seg.slopes[-1], seg.h_next[-1],
                self._next_edge_s, t_needed, seg.mode, seg.level, seg.open_coil, out)
            block = out[:rows]
            seg.times.extend(block[:, 0].tolist())
            seg.h_next.extend(block[:, 1].tolist())
            seg.states.extend(block[:, 2:2 + size].tolist())
            seg.slopes.extend(block[:, 2 + size:].tolist())
            if kind is not None:
                seg.exit = (float(out[rows, 0]), kind, out[rows, 2:2 + size].tolist())

    def _track_until(self, t_s: float) -> None:
        seg, n = self._seg, self._n
        if self._reports.report is None:
            self._tracked = len(seg.times)
            return
        end = bisect.bisect_right(seg.times, t_s, self._tracked)
        if end > self._tracked:  # peak current and lift over the knots passed (maxima)
            states = seg.states[self._tracked:end]
            self._reports.track(self.model.el.peak_current(states), max([y[n] for y in states]))
            self._tracked = end

    def _take_exit(self) -> None:
        seg, model, n, p = self._seg, self.model, self._n, self.params
        t, kind, y = seg.exit
        y = list(y)
        self._track_until(t)
        self._reports.track(model.el.current(y[:n], y[n]), y[n])
        mode, reason = seg.mode, kind
        if kind in (EXIT_SEAT, EXIT_STOP):
            where = SEAT if kind == EXIT_SEAT else STOP
            x_contact = 0.0 if kind == EXIT_SEAT else p.stroke_m
            y[n] = x_contact
            pressure = model.seated_force_n if kind == EXIT_SEAT \
                else model.pressure_force_n(x_contact)
            driving = model.el.force(y[:n], x_contact) \
                - physics.spring_force_n(x_contact, p) - pressure
            into = (-driving if kind == EXIT_SEAT else driving) / p.plunger_mass_kg
            outcome = model.ext.contacts.impact(where, y[n + 1], into, p.plunger_mass_kg)
            captured = outcome.captured or self._bounces >= MAX_BOUNCES_PER_CONTACT
            if captured and not outcome.captured and self._reports.report is not None:
                self._reports.report.warnings.append(CAPTURED_WARNING)
            self.impacts.append((t, where, y[n + 1], captured))
            self.energy_events['impacts'] += outcome.dissipated_j if captured == \
                outcome.captured else 0.5 * p.plunger_mass_kg * y[n + 1] ** 2  # forced
            y[n + 1] = 0.0 if captured else outcome.velocity_m_per_s
            self._contact(t, kind, captured)
            if captured:
                mode = Mode.SEATED if kind == EXIT_SEAT else Mode.OPEN
                self._bounces = 0
            else:
                self._bounces += 1
                mode, reason = Mode.MOVING, 'bounce'
        elif kind == EXIT_REVERSE:
            y[n + 1] = 0.0
        elif kind == 'reconduct':
            raise NotImplementedError(f'at t = {t!r} s the eddy-current decay would make the '
                                      'clamp conduct again (not modelled)')
        elif kind in ('breakaway', 'release'):
            mode = Mode.MOVING
            y[n + 1] = 0.0
            self._bounces = 0
        else:  # current zero: the switch blocks
            y[:n] = model.el.cut(y[:n])
            self._open_coil = True
        if mode == Mode.SEATED and seg.mode == Mode.MOVING:
            self._seated(t, y)
        self._start(mode, t, y, reason, seg.mode)

    def _contact(self, t_s: float, kind: str, captured: bool) -> None:
        reports = self._reports
        report = reports.report
        if kind == EXIT_STOP:
            reports.reached_stop(t_s)  # the first contact, captured or not
            if report is not None and not captured:
                report.stop_bounces += 1
        elif report is not None and not reports.in_pulse:
            if self._first_seat_contact_s is None:
                self._first_seat_contact_s = t_s
            if not captured:
                report.seat_bounces += 1

    def _seated(self, t_s: float, y: list[float]) -> None:
        report = self._reports.report
        first = self._first_seat_contact_s
        self._first_seat_contact_s = None
        self._reports.seated(t_s, y[self._n + 2])
        if report is not None and report.full_close_s is not None and first is not None:
            report.full_close_s = first - (report.start_s + report.width_s)

    def _take_edge(self, t_edge: float) -> None:
        seg, model, n = self._seg, self.model, self._n
        y = list(seg.states[-1]) if seg.times[-1] == t_edge else self.state_at(t_edge)
        self._track_until(t_edge)
        current = model.el.current(y[:n], y[n])
        self._reports.track(current, y[n])
        old_level, new_level = self._take_inputs(t_edge, y[n + 2], seg.mode)
        model = self.model
        if old_level == SwitchLevel.OFF and new_level != SwitchLevel.OFF:
            self._first_seat_contact_s = None
        if new_level != SwitchLevel.OFF:
            self._open_coil = False
        if new_level == SwitchLevel.OFF and current != 0.0 and \
                model.drive.current_after_edge_a(new_level, current) == 0.0:
            before = model.el.energy(y[:n], y[n])
            y[:n] = model.el.cut(y[:n])
            self.energy_events['cut'] += before - model.el.energy(y[:n], y[n])
            self._open_coil = True
        self._start(seg.mode, t_edge, y, 'edge', seg.mode)

    def state_at(self, t_s: float, size: int | None = None) -> list[float]:
        """The state vector at ``t_s`` in the current segment (integrated that far): its first
        ``size`` components, all by default (a sample needs the coil's and the plunger's
        only, not the mass and energy integrals)."""
        seg = self._seg
        if t_s > seg.times[-1]:
            self._extend(t_s)
        k = bisect.bisect_right(seg.times, t_s) - 1
        if k < 0:
            k = 0
        if k + 1 >= len(seg.times):
            return list(seg.states[k][:size])
        t0, t1 = seg.times[k], seg.times[k + 1]
        return _hermite_state(seg, k, (t_s - t0) / (t1 - t0), size)

    def _sample_at(self, t_s: float) -> Sample:
        self._track_until(t_s)
        model, n, p = self.model, self._n, self.params
        seg = self._seg
        y = self.state_at(t_s, n + 2)
        stroke = p.stroke_m
        x = min(max(y[n], 0.0), stroke)
        v = y[n + 1]
        q = y[:n]
        current = model.el.current(q, x)
        self._reports.track(current, x)
        e_force = model.el.force(q, x)
        spring = physics.spring_force_n(x, p)
        mode = seg.mode
        if mode == Mode.SEATED:
            pressure = model.seated_force_n
        else:
            pressure = model.pressure_force_n(x)
        driving = e_force - spring - pressure
        if mode == Mode.MOVING:
            friction = physics.coulomb_friction_n(v, driving, p)
        else:
            holding = p.static_friction_n
            friction = holding if driving > holding else (
                -holding if driving < -holding else driving)
        voltage = 0.0 if seg.open_coil else model.drive.coil_voltage_v(self._level, current)
        flow_now = model.mass_flow_kg_per_s(x) if mode != Mode.SEATED else 0.0
        return Sample(t_s, mode, voltage, current, x, v, e_force, spring, pressure,
                      friction, physics.viscous_friction_n(v, p),
                      physics.aerodynamic_drag_n(v, p), flow_now)

