"""The extended model's automaton and real-time stepper (``model: extended``).

The paper's stepper (:mod:`injector_sim.model.stepper`) solves the holds in closed form and
integrates MOVING alone. With saturation or eddy currents the holds are no longer exponentials,
so here every mode is integrated by the same Dormand-Prince 5(4) step, with the lift and
velocity frozen in the holds. The state is

    y = (q..., x, v, m, E_supply, E_copper, E_eddy, E_friction, E_pressure, E_clamp)

with ``q`` the electrical state of :class:`~injector_sim.model.electrical.Electrical` (I, Phi
or (I, Phi)); the mass and the energy integrals ride along outside the error norm (they do not
feed back), so their Hermite interpolants give them at any instant. Guards are located on each
step's cubic Hermite interpolant: seat and stop contacts (with restitution: a bounce is a
MOVING -> MOVING event with the rebound velocity, capture below the threshold), velocity
reversal, current zero behind a blocking driver, breakaway and release as force thresholds on
the state, and the open coil's reconduction (raised: not modelled).

Steps are clipped to the drive edges, never to sample instants, so a run does not depend on
when it is sampled. No trajectory cache: every segment is integrated once, as it is reached
(docs/physics_integration_notes.md Sec. 2 describes the cache key if pulse trains need it).

:func:`~injector_sim.analysis.extended_reference.solve_extended` is the scipy reference that
this stepper is checked against (test/solver/test_extended_stepper.py).
"""

from __future__ import annotations

import bisect
import copy
import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Collection
from typing import TYPE_CHECKING

from injector_sim.model import flow, physics
from injector_sim.model.contacts import MAX_BOUNCES_PER_CONTACT, SEAT, STOP
from injector_sim.model.drivers import DrainClampCircuit, DriveSchedule, PwmHold, SwitchLevel
from injector_sim.model.electrical import Electrical
from injector_sim.model.extensions import Extensions
from injector_sim.model.integrator import hermite, hermite_root
from injector_sim.model.params import InjectorParams
from injector_sim.model.reports import ReportTracker
from injector_sim.model.seat_force import SeatForce
from injector_sim.model.stepper import (
    EXIT_CURRENT_ZERO,
    EXIT_REVERSE,
    EXIT_SEAT,
    EXIT_STOP,
    SUPPLY_MODELS,
    Mode,
    Sample,
    SteppedAutomaton,
    SupplySchedule,
    Transition,
    check_supply_voltage,
)

if TYPE_CHECKING:
    pass

_SETTLED_FLUX_WB = 1e-15
"""Below this the open coil's decaying flux is zeroed in a hold
(docs/physics_integration_notes.md Sec. 2)."""

ENERGY_TERMS = ('supply', 'copper', 'eddy', 'friction', 'pressure', 'clamp')
"""Integrated energy terms, in the order of the state vector."""

# Dormand-Prince 5(4) tableau (as in integrator.py, as rows for the vector step).
_A = ((1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
      (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
      (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656))
_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)


class ExtendedModel:
    """Parameters and the composed extension elements, shared by any number of steppers."""

    def __init__(self, params: InjectorParams, *, tolerance: float = 1e-8,
                 max_step_s: float = 1e-4, cache_size: int = 0,
                 seat_force: Callable[[float], float] | None = None,
                 enable: bool | Collection[str] | None = None) -> None:
        """``seat_force`` overrides F_p(x) (conditioning studies); ``enable`` the extensions
        in effect (:func:`~injector_sim.model.extensions.enabled_extensions`)."""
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
        self.can_open = self._can_open()
        n = el.size
        self.size = n
        self.n_error = n + 2
        self.atol = (*([tolerance] * n), tolerance * 1e-3, tolerance)
        if el.kind != 'paper':
            self.atol = (*self.atol[:n - 1], tolerance * 1e-5, *self.atol[n:])
        self.rhs_evaluations = 0
        self.base: ExtendedModel = self
        """The model at the parameters' own supply voltage (itself, or the one this is a
        variant of)."""
        self._at_supply: OrderedDict[float, ExtendedModel] = OrderedDict()

    def at_supply_voltage(self, volts: float) -> ExtendedModel:
        """This model with the supply at ``volts`` (the drain clamp's coil voltage follows
        it): as :meth:`InjectorModel.at_supply_voltage`. ValueError outside the parameter's
        range or at or above the drain clamp voltage."""
        base = self.base
        if volts == base.params.supply_voltage_v:
            return base
        variants = base._at_supply
        model = variants.get(volts)
        if model is not None:
            variants.move_to_end(volts)
            return model
        model = copy.copy(base)  # only the drive depends on the supply: share the rest
        model.params = base.params.with_supply_voltage(volts)
        model.ext = dataclasses.replace(base.ext, drive=dataclasses.replace(
            base.ext.drive, supply_voltage_v=volts))
        model.drive = model.ext.drive
        model.can_open = model._can_open()
        model.rhs_evaluations = 0
        variants[volts] = model
        if len(variants) > SUPPLY_MODELS:
            variants.popitem(last=False)
        return model

    def _can_open(self) -> bool:
        """Whether the steady ON current lifts the plunger off the seat at all."""
        el = self.el
        steady_a = self.drive.coil_voltage_v(SwitchLevel.ON, 1.0) / el.resistance_ohm
        if el.kind != 'paper':
            return el.m.force_at_current_n(steady_a, 0.0) > self.seat_load_n
        return physics.electromagnetic_force_n(steady_a, 0.0, self.params) > self.seat_load_n

    cache_hits = cache_misses = 0
    """No trajectory cache (the paper model's counters, for the benchmarks)."""

    def derivative(self, y: list[float], mode: int, level: int, open_coil: bool) -> list[float]:
        """dy/dt in ``mode`` at switch ``level`` (``open_coil``: switch blocked, I = 0)."""
        self.rhs_evaluations += 1
        el, drive, p = self.el, self.drive, self.params
        n = self.size
        q, x, v = y[:n], y[n], y[n + 1]
        current = el.current(q, x)
        if open_coil:
            u = 0.0
        elif drive.blocks_at_zero(level):
            # The clamping voltage continued through I = 0 (the current-zero guard ends the
            # segment there): the interpolant of I stays smooth up to the root.
            u = drive.coil_voltage_v(level, 1.0)
        else:
            u = drive.coil_voltage_v(level, current)
        moving = mode == Mode.MOVING
        dq = el.derivative(q, u, x, v if moving else 0.0, open_coil)
        if moving:
            f_p = self.pressure_force_n(x)
            driving = el.force(q, x) - physics.spring_force_n(x, p) - f_p
            resisting = (physics.coulomb_friction_n(v, driving, p)
                         + physics.viscous_friction_n(v, p) + physics.aerodynamic_drag_n(v, p))
            accel = (driving - resisting) / p.plunger_mass_kg
            friction_power, pressure_power, dx = resisting * v, f_p * v, v
        else:
            accel = friction_power = pressure_power = dx = 0.0
        clamp = drive.clamp_voltage_v * current if isinstance(
            drive, DrainClampCircuit) and level == SwitchLevel.OFF and not open_coil else 0.0
        return [*dq, dx, accel, self.mass_flow_kg_per_s(x), u * current + clamp,
                el.resistance_ohm * current * current, el.eddy_power(dq), friction_power,
                pressure_power, clamp]

    def try_step(self, y0: list[float], k1: list[float], h: float, mode: int, level: int,
                 open_coil: bool) -> tuple[list[float], list[float], float] | None:
        """One Dormand-Prince step: (y1, dy/dt at y1, next step size), or None if rejected.

        The stages are written out (one comprehension over the components each), the inner
        loop of every segment."""
        f = self.derivative
        (a21,), (a31, a32), (a41, a42, a43), (a51, a52, a53, a54), \
            (a61, a62, a63, a64, a65) = _A
        b1, _, b3, b4, b5, b6 = _B
        k2 = f([y + h * a21 * p for y, p in zip(y0, k1, strict=True)], mode, level, open_coil)
        k3 = f([y + h * (a31 * p + a32 * q) for y, p, q in zip(y0, k1, k2, strict=True)],
               mode, level, open_coil)
        k4 = f([y + h * (a41 * p + a42 * q + a43 * r)
                for y, p, q, r in zip(y0, k1, k2, k3, strict=True)], mode, level, open_coil)
        k5 = f([y + h * (a51 * p + a52 * q + a53 * r + a54 * t)
                for y, p, q, r, t in zip(y0, k1, k2, k3, k4, strict=True)],
               mode, level, open_coil)
        k6 = f([y + h * (a61 * p + a62 * q + a63 * r + a64 * t + a65 * u)
                for y, p, q, r, t, u in zip(y0, k1, k2, k3, k4, k5, strict=True)],
               mode, level, open_coil)
        y1 = [y + h * (b1 * p + b3 * r + b4 * t + b5 * u + b6 * w)
              for y, p, r, t, u, w in zip(y0, k1, k3, k4, k5, k6, strict=True)]
        k7 = f(y1, mode, level, open_coil)
        e1, _, e3, e4, e5, e6, e7 = _E
        tolerance = self.tolerance
        total = 0.0
        for j in range(self.n_error):
            e = h * (e1 * k1[j] + e3 * k3[j] + e4 * k4[j] + e5 * k5[j] + e6 * k6[j]
                     + e7 * k7[j])
            scale = self.atol[j] + tolerance * max(abs(y0[j]), abs(y1[j]))
            total += (e / scale) ** 2
        error = math.sqrt(total / self.n_error)
        if error > 1.0 or not math.isfinite(error):
            return None
        factor = 5.0 if error == 0.0 else min(5.0, max(0.2, 0.9 * error ** -0.2))
        return y1, k7, min(h * factor, self.max_step_s if mode == Mode.MOVING
                           else self.max_hold_step_s)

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


def _hermite_state(seg: _Segment, k: int, s: float) -> list[float]:
    t0, t1 = seg.times[k], seg.times[k + 1]
    h = t1 - t0
    y0, y1, f0, f1 = seg.states[k], seg.states[k + 1], seg.slopes[k], seg.slopes[k + 1]
    return [hermite(a, fa, b, fb, h, s) for a, fa, b, fb in zip(y0, f0, y1, f1, strict=True)]


def _root(g: Callable[[float], float], g0: float, g1: float) -> float:
    """Fraction in (0, 1] where ``g`` changes sign (Illinois regula falsi, to ~1e-15)."""
    lo, hi, g_lo, g_hi = 0.0, 1.0, g0, g1
    if g_hi == 0.0:
        return 1.0
    side = 0
    for _ in range(200):
        s = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        value = g(s)
        if value == 0.0 or hi - lo < 1e-15:
            return s
        if (value > 0.0) == (g_hi > 0.0):
            hi, g_hi = s, value
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = s, value
            if side == -1:
                g_hi *= 0.5
            side = -1
    return hi


class ExtendedStepper(SteppedAutomaton):
    """:class:`~injector_sim.model.stepper.InjectorStepper`'s interface on the extended model."""

    def __init__(self, params: InjectorParams | ExtendedModel | None = None, *,
                 t0_s: float = 0.0, record_transitions: bool = False,
                 start_open: bool = False) -> None:
        self.model = params if isinstance(params, ExtendedModel) else ExtendedModel(params)
        self.params = p = self.model.params
        self.schedule = DriveSchedule(self.model.pwm)
        self.record_transitions = record_transitions
        self.transitions: list[Transition] = []
        self.impacts: list[tuple[float, str, float, bool]] = []
        """(t, SEAT or STOP, impact velocity, captured)."""
        self._reports = ReportTracker()
        self._reports.can_open = self.model.can_open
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

    # Inputs (as InjectorStepper's).
    def command_pulse(self, start_s: float, width_s: float) -> bool:
        if not (math.isfinite(start_s) and math.isfinite(width_s)) or width_s <= 0.0:
            raise ValueError(f'pulse start {start_s!r} s, width {width_s!r} s: expected finite '
                             'values and a width > 0')
        if start_s < self.t_s:
            raise ValueError(f'pulse start {start_s!r} s is before the model time {self.t_s!r} s')
        merged = self.schedule.add_interval(start_s, start_s + width_s)
        if merged:
            self._reports.merged_command()
        self._schedule_changed()
        return merged

    def set_switch(self, t_s: float, on: bool) -> None:
        if not math.isfinite(t_s) or t_s < self.t_s:
            raise ValueError(f'switch time {t_s!r} s is before the model time {self.t_s!r} s')
        self.schedule.gate(t_s, on)
        self._schedule_changed()

    def set_supply_voltage(self, t_s: float, volts: float) -> None:
        """As :meth:`InjectorStepper.set_supply_voltage`: taken like a drive edge (a step
        ends exactly there), the segment re-entered with the new supply."""
        check_supply_voltage(self.t_s, t_s, volts)
        self.model.at_supply_voltage(float(volts))  # validates the range; built once
        self._supply.add(t_s, float(volts))
        self._schedule_changed()

    @property
    def supply_voltage_v(self) -> float:
        """The supply voltage at the model time (the latest change at or before it)."""
        return self._supply.at(self.t_s, self.model.params.supply_voltage_v)

    def _schedule_changed(self) -> None:
        self._next_edge_s = min(self.schedule.next_edge_after(self.t_s), self._supply.next_s) \
            if self.schedule.level_at(self.t_s) == self._level else self.t_s
        seg = self._seg
        t_edge = self._next_edge_s
        if seg.times[-1] > t_edge:  # integrated past the new edge: cut back to it
            k = max(bisect.bisect_right(seg.times, t_edge) - 1, 0)
            del seg.times[k + 1:], seg.states[k + 1:], seg.slopes[k + 1:], seg.h_next[k + 1:]
            self._tracked = min(self._tracked, k + 1)
            seg.exit = None
        elif seg.exit is not None and seg.exit[0] > t_edge:
            seg.exit = None

    # Evaluation.
    def advance_to(self, t_s: float) -> Sample:
        if t_s < self.t_s:
            raise ValueError(f'cannot go back in time: {t_s!r} s < {self.t_s!r} s')
        while True:
            t_edge = self._next_edge_s
            self._extend(min(t_s, t_edge))
            seg = self._seg
            if seg.exit is not None and seg.exit[0] <= t_s and seg.exit[0] <= t_edge:
                self._take_exit()
            elif t_edge <= t_s:
                self._take_edge(t_edge)
            else:
                break
        self.t_s = t_s
        return self._sample_at(t_s)

    @property
    def mode(self) -> Mode:
        return self._seg.mode

    @property
    def level(self) -> SwitchLevel:
        return self._level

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

    def _guards(self, seg: _Segment) -> list[tuple[str, Callable[[list[float]], float]]]:
        """(kind, g) with g rising through 0 at the event, for the segment's mode."""
        model, n = self.model, self._n
        el, drive = model.el, model.drive
        found: list[tuple[str, Callable[[list[float]], float]]] = []
        if drive.blocks_at_zero(seg.level) and not seg.open_coil:
            found.append((EXIT_CURRENT_ZERO, lambda y: -el.current(y[:n], y[n])))
        if seg.open_coil and el.kind == 'eddy' and drive.blocks_at_zero(seg.level):
            lowest = drive.coil_voltage_v(seg.level, 1.0)
            found.append(('reconduct', lambda y: lowest - el.m.turns * el.derivative(
                y[:n], 0.0, y[n], 0.0, True)[1]))
        if seg.mode == Mode.SEATED:
            found.append(('breakaway', lambda y: model.seat_load(y[:n])))
        elif seg.mode == Mode.OPEN:
            if model.stop_pull_n > 0.0:
                found.append(('release', lambda y: model.stop_pull(y[:n])))
        return found

    def _extend(self, t_needed: float) -> None:
        """Integrate the segment until its last knot reaches ``t_needed`` or it exits."""
        seg = self._seg
        model, n, stroke = self.model, self._n, self.params.stroke_m
        guards = self._guards(seg)
        t_edge = self._next_edge_s
        settle = seg.mode != Mode.MOVING and seg.open_coil
        while seg.exit is None and seg.times[-1] < t_needed:
            if len(seg.times) > 200000:
                raise RuntimeError('extended model: step size collapsed')
            t0, y0, k0 = seg.times[-1], seg.states[-1], seg.slopes[-1]
            h = seg.h_next[-1]
            while True:
                clipped = t0 + h >= t_edge
                if clipped:
                    h = t_edge - t0
                step = model.try_step(y0, k0, h, seg.mode, seg.level, seg.open_coil)
                if step is not None:
                    break
                h *= 0.25
            y1, k1, h_next = step
            if settle and all(abs(c) < _SETTLED_FLUX_WB for c in y1[:n]) and any(y1[:n]):
                # The open coil's flux has decayed to nothing (force ~1e-17 N): zero it, so
                # the hold is a static state and the steps grow (instead of running at the
                # stability limit of the eddy decay for the rest of the hold).
                y1 = [0.0] * n + y1[n:]
                k1 = model.derivative(y1, seg.mode, seg.level, seg.open_coil)
            t1 = t_edge if clipped else t0 + h
            seg.times.append(t1)
            seg.states.append(y1)
            seg.slopes.append(k1)
            seg.h_next.append(h_next)
            k = len(seg.times) - 2
            hits: list[tuple[float, str]] = []
            x0, x1, v0, v1 = y0[n], y1[n], y0[n + 1], y1[n + 1]
            if seg.mode == Mode.MOVING:
                dx0, dx1, a0, a1 = k0[n], k1[n], k0[n + 1], k1[n + 1]
                if x0 > 0.0 >= x1:
                    hits.append((hermite_root(x0, dx0, x1, dx1, h, 0.0), EXIT_SEAT))
                if x0 < stroke <= x1:
                    hits.append((hermite_root(x0, dx0, x1, dx1, h, stroke), EXIT_STOP))
                if v0 * v1 < 0.0:
                    hits.append((hermite_root(v0, a0, v1, a1, h, 0.0), EXIT_REVERSE))
            for kind, g in guards:
                g0, g1 = g(y0), g(y1)
                if g0 < 0.0 <= g1:
                    hits.append((_root(lambda s, g=g, k=k: g(_hermite_state(seg, k, s)), g0, g1),
                                 kind))
            if hits:
                s, kind = min(hits)
                seg.exit = (t0 + s * (t1 - t0), kind, _hermite_state(seg, k, s))

    def _track_until(self, t_s: float) -> None:
        seg, n = self._seg, self._n
        if self._reports.report is None:
            self._tracked = len(seg.times)
            return
        el = self.model.el
        while self._tracked < len(seg.times) and seg.times[self._tracked] <= t_s:
            y = seg.states[self._tracked]
            self._reports.track(el.current(y[:n], y[n]), y[n])
            self._tracked += 1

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
                self._reports.report.warnings.append(
                    f'bounce sequence captured after {MAX_BOUNCES_PER_CONTACT} rebounds')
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
        old_level, new_level = self._level, self.schedule.level_at(t_edge)
        self._level = new_level
        supply = self._supply
        if supply.changes and supply.changes[0][0] <= t_edge:
            self.model = model = model.at_supply_voltage(supply.pop_until(t_edge))
            self._reports.can_open = model.can_open
        self._next_edge_s = min(self.schedule.next_edge_after(t_edge), supply.next_s)
        mass = y[n + 2]
        if old_level == SwitchLevel.OFF and new_level != SwitchLevel.OFF:
            self._reports.start(t_edge, mass, lifted=seg.mode != Mode.SEATED)
            self._first_seat_contact_s = None
        elif new_level == SwitchLevel.OFF and old_level != SwitchLevel.OFF:
            self._reports.end(t_edge, mass, seated=seg.mode == Mode.SEATED)
            self.schedule.forget_before(t_edge)
        if new_level != SwitchLevel.OFF:
            self._open_coil = False
        if new_level == SwitchLevel.OFF and current != 0.0 and \
                model.drive.current_after_edge_a(new_level, current) == 0.0:
            before = model.el.energy(y[:n], y[n])
            y[:n] = model.el.cut(y[:n])
            self.energy_events['cut'] += before - model.el.energy(y[:n], y[n])
            self._open_coil = True
        self._start(seg.mode, t_edge, y, 'edge', seg.mode)

    def state_at(self, t_s: float) -> list[float]:
        """The full state vector at ``t_s`` in the current segment (integrated that far)."""
        seg = self._seg
        if t_s > seg.times[-1]:
            self._extend(t_s)
        k = bisect.bisect_right(seg.times, t_s) - 1
        if k < 0:
            k = 0
        if k + 1 >= len(seg.times):
            return list(seg.states[k])
        t0, t1 = seg.times[k], seg.times[k + 1]
        return _hermite_state(seg, k, (t_s - t0) / (t1 - t0))

    def _sample_at(self, t_s: float) -> Sample:
        self._track_until(t_s)
        model, n, p = self.model, self._n, self.params
        seg = self._seg
        y = self.state_at(t_s)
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
        return Sample(t_s, int(mode), voltage, current, x, v, e_force, spring, pressure,
                      friction, physics.viscous_friction_n(v, p),
                      physics.aerodynamic_drag_n(v, p), flow_now)


def serves_extended(params: object) -> bool:
    """Whether ``params`` needs the extended automaton (model: extended with any extension
    on); with every ``*_model`` at ``paper`` the paper's stepper serves it bit for bit."""
    return isinstance(params, InjectorParams) and params.model == 'extended' and bool(
        Extensions.from_params(params).enabled)
