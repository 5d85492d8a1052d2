"""Reference solver of the extended model: scipy ``solve_ivp`` restarted at every event.

A prototype for the integration (docs/physics_integration_notes.md), independent of the
stepper: it composes the extension elements (:mod:`injector_sim.model.extensions`) into the
hybrid automaton the design asks for (docs/physics_extensions.md Sec. 7) and integrates every
mode numerically, including the holds (their closed forms no longer hold with saturation or
eddy currents). It also integrates the energy terms, so each run carries its own energy
balance. Slow; for studies and for checking the stepper on the extended model.

Electrical state ``q``: (I,) with the paper's magnetics, (Phi,) with the reluctance network
without eddy currents (I = V_m(Phi, x) / N), (I, Phi) with eddy currents.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from injector_sim.analysis.reference import first_event, supply_steps
from injector_sim.model.elements import physics
from injector_sim.model.elements.contacts import MAX_BOUNCES_PER_CONTACT, SEAT, STOP
from injector_sim.model.elements.drivers import (
    DrainClampCircuit,
    DriveSchedule,
    PwmHold,
    SwitchLevel,
)
from injector_sim.model.elements.electrical import Electrical as _Electrical
from injector_sim.model.extensions import Extensions
from injector_sim.model.params import InjectorParams

SEATED, MOVING, OPEN = 'SEATED', 'MOVING', 'OPEN'
_GUARD_TIME_S = 1e-3


@dataclass
class ExtendedSolution:
    """Transitions (t, from, to, reason), per-run counters and the energy balance."""

    transitions: list[tuple[float, str, str, str]] = field(default_factory=list)
    impacts: list[tuple[float, str, float, bool]] = field(default_factory=list)
    """(t, SEAT or STOP, impact velocity, captured)."""
    energy: dict[str, float] = field(default_factory=dict)
    mass_kg: float = 0.0
    times: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    """Dense samples (t, [q..., x, v]) when asked for with ``sample_period_s``."""

    def energy_residual(self) -> float:
        """(delivered - every loss - stored change) / delivered."""
        e = self.energy
        out = sum(v for k, v in e.items() if k not in ('supply', 'delivered'))
        return (e['supply'] - out) / e['supply']


def solve_extended(p: InjectorParams, pulses: Sequence[tuple[float, float]], t_end_s: float, *,
                   enable: bool | Collection[str] | None = True, rtol: float = 1e-10,
                   sample_period_s: float | None = None, seat_force=None,
                   supply_voltages: Sequence[tuple[float, float]] = ()) -> ExtendedSolution:
    """Solve from rest (seated, no current) at t = 0 to ``t_end_s``.

    ``enable`` selects the extensions (see :func:`extensions.enabled_extensions`);
    ``seat_force`` overrides the closing pressure force F_p(x) (a function of the lift), for
    conditioning studies; ``supply_voltages``: ``(t_s, volts)`` steps of the supply (the
    parameter's value before the first; the drain clamp's coil voltage follows it), each a
    restart of the integration.
    """
    ext = Extensions.from_params(p, enable)
    el = _Electrical(ext, p)
    drive = ext.drive
    steps = supply_steps(supply_voltages)
    schedule = DriveSchedule(PwmHold.from_params(p))
    for start_s, width_s in pulses:
        schedule.add_interval(start_s, start_s + width_s)
    f_p = seat_force or ext.seat_force.moving_force_n
    seated_f_p = seat_force(0.0) if seat_force else ext.seat_force.seated_force_n
    stroke, mass = p.stroke_m, p.plunger_mass_kg
    n = el.size
    ix, iv, imass = n, n + 1, n + 2
    names = ('supply', 'copper', 'eddy', 'friction', 'pressure', 'clamp')
    first_energy = n + 3
    out = ExtendedSolution()
    energy = dict.fromkeys(('impacts', 'cut', 'stored'), 0.0)

    def mechanical(q, x, v):
        driving = el.force(q, x) - physics.spring_force_n(x, p) - f_p(x)
        resisting = (physics.coulomb_friction_n(v, driving, p)
                     + physics.viscous_friction_n(v, p) + physics.aerodynamic_drag_n(v, p))
        return driving, resisting

    def rhs(_t, y, mode, level, open_coil):
        q, x, v = y[:n], y[ix], y[iv]
        current = el.current(q, x)
        if open_coil:
            u = 0.0
        elif drive.blocks_at_zero(level):
            # The clamp voltage continued through I = 0: the current-zero guard ends the
            # segment there, and a switch of u at the crossing would stall the implicit solver.
            u = drive.coil_voltage_v(level, 1.0)
        else:
            u = drive.coil_voltage_v(level, current)
        moving = mode == MOVING
        dq = el.derivative(q, u, x, v if moving else 0.0, open_coil)
        if moving:
            driving, resisting = mechanical(q, x, v)
            accel = (driving - resisting) / mass
            friction_power, pressure_power = resisting * v, f_p(x) * v
        else:
            accel = friction_power = pressure_power = 0.0
        clamp = drive.clamp_voltage_v * current if isinstance(
            drive, DrainClampCircuit) and level == SwitchLevel.OFF and not open_coil else 0.0
        supply = u * current + clamp
        return [*dq, v if moving else 0.0, accel, ext.mass_flow_kg_per_s(x, p), supply,
                el.resistance_ohm * current * current, el.eddy_power(dq), friction_power,
                pressure_power, clamp]

    def mechanical_energy(y):
        x, v = y[ix], y[iv]
        spring = p.spring_stiffness_n_per_m * (p.spring_preload_m + x) ** 2
        return 0.5 * mass * v * v + 0.5 * spring

    load_seat = lambda q: el.force(q, 0.0) - (  # noqa: E731
        seated_f_p + physics.spring_force_n(0.0, p) + p.static_friction_n)
    pull_stop = physics.spring_force_n(stroke, p) + f_p(stroke) - p.static_friction_n

    def guards(mode, level, open_coil, t0, y0):
        found = []

        def make(fun, direction, kind, sign_after=0.0):
            def guard(t, y, *_):
                value = fun(y)
                return sign_after * 1e-300 if t == t0 and value == 0.0 else value
            guard.terminal, guard.direction, guard.kind = True, direction, kind
            found.append(guard)

        if drive.blocks_at_zero(level) and not open_coil and el.current(y0[:n], y0[ix]) > 0.0:
            make(lambda y: el.current(y[:n], y[ix]), -1, 'current_zero')
        if open_coil and el.kind == 'eddy' and drive.blocks_at_zero(level):
            # Blocked switch: the decaying flux induces N dPhi/dt across the open coil; below
            # the clamp's conducting voltage the clamp would carry current again.
            lowest = drive.coil_voltage_v(level, 1.0)
            make(lambda y: el.m.turns * el.derivative(y[:n], 0.0, y[ix], 0.0, True)[1] - lowest,
                 -1, 'reconduct')
        if mode == SEATED:
            make(lambda y: load_seat(y[:n]), 1, 'breakaway')
        elif mode == OPEN:
            if pull_stop > 0.0:
                make(lambda y: pull_stop - el.force(y[:n], stroke), 1, 'release')
        else:
            d, r = mechanical(y0[:n], y0[ix], y0[iv])
            accel0 = (d - r) / mass
            # A contact counts only when moving into it: x + T max(v, 0) is x for v < 0 and
            # stays positive while a plunger just off the seat (x ~ -1e-19 from round-off)
            # creeps away from it.
            make(lambda y: y[ix] + _GUARD_TIME_S * max(y[iv], 0.0), -1, SEAT, 1.0)
            make(lambda y: y[ix] - stroke - _GUARD_TIME_S * max(-y[iv], 0.0), 1, STOP, -1.0)
            make(lambda y: y[iv], 0, 'reverse', math.copysign(1.0, accel0) if y0[iv] == 0.0
                 else 0.0)
        return found

    def settle(t, mode, y):
        if mode == SEATED and load_seat(y[:n]) > 0.0:
            out.transitions.append((t, SEATED, MOVING, 'breakaway'))
            return MOVING
        if mode == OPEN and pull_stop > 0.0 and el.force(y[:n], stroke) < pull_stop:
            out.transitions.append((t, OPEN, MOVING, 'release'))
            return MOVING
        return mode

    def blocked(level_now, q, x):
        """A switch that blocks at zero with no current through it: the coil is open (at
        rest before the first pulse, or a pulse ending on a current already at zero)."""
        return drive.blocks_at_zero(level_now) and el.current(q, x) <= 0.0

    t, mode = 0.0, SEATED
    y = np.zeros(n + 3 + len(names))
    level = schedule.level_at(0.0)
    open_coil = blocked(level, y[:n], 0.0)
    energy_start = el.energy(y[:n], 0.0) + mechanical_energy(y)
    bounces = 0
    next_sample = 0.0
    atol = [*([1e-12] * n), 1e-15, 1e-12, 1e-18, *([1e-12] * len(names))]
    if el.kind != 'paper':
        atol[n - 1] = 1e-17  # flux in Wb
    while t < t_end_s:
        while steps and steps[0][0] <= t:
            drive = dataclasses.replace(drive, supply_voltage_v=steps.pop(0)[1])
        t_edge = min(schedule.next_edge_after(t), steps[0][0] if steps else math.inf, t_end_s)
        events = guards(mode, level, open_coil, t, y)
        sol = solve_ivp(rhs, (t, t_edge), y, method='Radau', rtol=rtol, atol=atol,
                        args=(mode, level, open_coil), events=events or None,
                        dense_output=True, first_step=1e-9 if mode == MOVING else None)
        if sol.status < 0:
            raise RuntimeError(f'extended reference failed at t = {t!r} s: {sol.message}')
        hit = first_event(events, sol, t)
        t_stop = hit[0] if hit is not None else sol.t[-1]
        if sample_period_s:
            while next_sample <= t_stop:
                out.times.append(next_sample)
                out.states.append(sol.sol(next_sample)[:n + 2])
                next_sample += sample_period_s
        if hit is None:
            t, y = t_stop, sol.y[:, -1].copy()
            if t >= t_end_s:
                break
            new_level = schedule.level_at(t)
            if new_level != SwitchLevel.OFF:
                open_coil = False
            current = el.current(y[:n], y[ix])
            if new_level == SwitchLevel.OFF and drive.current_after_edge_a(
                    new_level, current) == 0.0 and current != 0.0:
                before = el.energy(y[:n], y[ix])
                y[:n] = el.cut(y[:n])
                energy['cut'] += before - el.energy(y[:n], y[ix])
                open_coil = True
            elif blocked(new_level, y[:n], y[ix]):
                open_coil = True
            level = new_level
            mode = settle(t, mode, y)
            continue
        t, kind, y = hit
        new_mode = mode
        if kind in ('breakaway', 'release'):
            new_mode, y[iv] = MOVING, 0.0
            y[ix] = 0.0 if kind == 'breakaway' else stroke
            bounces = 0
        elif kind in (SEAT, STOP):
            x_contact = 0.0 if kind == SEAT else stroke
            y[ix] = x_contact
            pressure = seated_f_p if kind == SEAT else f_p(stroke)
            driving = el.force(y[:n], x_contact) - physics.spring_force_n(x_contact, p) - pressure
            into = (-driving if kind == SEAT else driving) / mass
            outcome = ext.contacts.impact(kind, y[iv], into, mass)
            if not outcome.captured and bounces >= MAX_BOUNCES_PER_CONTACT:
                raise RuntimeError('bounce sequence did not end')
            energy['impacts'] += outcome.dissipated_j
            out.impacts.append((t, kind, y[iv], outcome.captured))
            y[iv] = outcome.velocity_m_per_s
            if outcome.captured:
                new_mode = SEATED if kind == SEAT else OPEN
                bounces = 0
            else:
                bounces += 1
                kind = 'bounce'
        elif kind == 'reverse':
            y[iv] = 0.0
        elif kind == 'reconduct':
            raise NotImplementedError(f'at t = {t!r} s the eddy-current decay would make the '
                                      'clamp conduct again (not modelled)')
        else:  # current_zero: the switch blocks
            y[:n] = el.cut(y[:n])
            open_coil = True
        if new_mode != mode or new_mode == MOVING:
            out.transitions.append((t, mode, new_mode, kind))
        mode = settle(t, new_mode, y)
    for k, name in enumerate(names):
        energy[name] = y[first_energy + k]
    energy['stored'] = el.energy(y[:n], y[ix]) + mechanical_energy(y) - energy_start
    supply = energy.pop('supply')
    out.energy = {'supply': supply, **energy}
    out.mass_kg = y[imass]
    return out


def pulse_events(solution: ExtendedSolution, start_s: float, width_s: float
                 ) -> dict[str, float | int | None]:
    """Times of one pulse: opening delay, first stop contact (from the start), first seat
    contact and final seating (from the end), bounce counts and impact speeds."""
    end_s = start_s + width_s
    delay = full_open = full_close = settled = None
    for t, _from_mode, to_mode, reason in solution.transitions:
        if t < start_s:
            continue
        if reason == 'breakaway' and delay is None and t < end_s:
            delay = t - start_s
        if to_mode == SEATED and t >= end_s:
            settled = t - end_s
    stop_bounces = seat_bounces = 0
    stop_speed = seat_speed = None
    for t, where, velocity, captured in solution.impacts:
        if t < start_s:
            continue
        if where == STOP and t <= end_s:
            full_open = t - start_s if full_open is None else full_open
            stop_speed = abs(velocity) if stop_speed is None else stop_speed
            stop_bounces += not captured
        elif where == SEAT and t >= end_s:
            full_close = t - end_s if full_close is None else full_close
            seat_speed = abs(velocity) if seat_speed is None else seat_speed
            seat_bounces += not captured
    return {'opening_delay_s': delay, 'full_open_s': full_open, 'full_close_s': full_close,
            'settled_s': settled, 'stop_bounces': stop_bounces, 'seat_bounces': seat_bounces,
            'stop_impact_m_per_s': stop_speed, 'seat_impact_m_per_s': seat_speed}
