"""Reference solver: scipy ``solve_ivp`` (Radau or LSODA) at tight tolerance, restarted at events.

Independent of the stepper's closed forms and its integrator: every mode is integrated
numerically (Eq. 7 with fixed lift while SEATED or OPEN), and every guard is an event function
located by scipy. It shares only the equations (:mod:`injector_sim.model.elements.physics`) and
the drive
schedule (the input), and it is slow: it is used to validate the stepper, not to serve.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from injector_sim.model.automaton.stepper import (
    EXIT_CURRENT_ZERO,
    EXIT_REVERSE,
    EXIT_SEAT,
    EXIT_STOP,
    Mode,
    Transition,
)
from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import DriveCircuit, DriveSchedule, PwmHold, SwitchLevel
from injector_sim.model.params import InjectorParams


@dataclass
class _Piece:
    t0_s: float
    t1_s: float
    mode: Mode
    level: int
    solution: object  # scipy OdeSolution over [t0, t1]


class ReferenceSolution:
    """Piecewise dense solution with its mode transitions."""

    def __init__(self, pieces: list[_Piece], transitions: list[Transition],
                 params: InjectorParams) -> None:
        self.pieces = pieces
        self.transitions = transitions
        self.params = params
        self.rhs_evaluations = 0

    def state_at(self, times_s: Sequence[float]) -> np.ndarray:
        """(current_a, lift_m, velocity_m_per_s) rows at ``times_s``."""
        times = np.asarray(times_s, dtype=float)
        out = np.full((len(times), 3), np.nan)
        starts = np.array([p.t0_s for p in self.pieces])
        index = np.clip(np.searchsorted(starts, times, side='right') - 1, 0, len(starts) - 1)
        for k, piece in enumerate(self.pieces):
            mask = index == k
            if mask.any():
                out[mask] = np.asarray(piece.solution(times[mask])).T.reshape(-1, 3)
        out[:, 1] = np.clip(out[:, 1], 0.0, self.params.stroke_m)
        return out


def first_event(events, sol, t_s: float):
    """``(t, kind, state)`` of the earliest event ``solve_ivp`` found strictly after ``t_s``
    (each event function carries its ``kind``), or None."""
    hit = None
    for fun, times, states in zip(events, sol.t_events, sol.y_events, strict=True):
        for t_hit, y_hit in zip(times, states, strict=True):
            if t_hit > t_s and (hit is None or t_hit < hit[0]):
                hit = (t_hit, fun.kind, y_hit.copy())
                break
    return hit


def supply_steps(supply_voltages: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """A supply voltage schedule ``(t_s, volts)`` in time order, the last of equal instants
    kept (as the steppers' ``set_supply_voltage`` takes them)."""
    steps: dict[float, float] = {}
    for t_s, volts in supply_voltages:
        steps[float(t_s)] = float(volts)
    return sorted(steps.items())


def solve_reference(params: InjectorParams, pulses: Sequence[tuple[float, float]], t_end_s: float,
                    *, method: str = 'Radau', rtol: float = 1e-11,
                    supply_voltages: Sequence[tuple[float, float]] = ()) -> ReferenceSolution:
    """Solve from rest (seated, no current) at t = 0 to ``t_end_s`` for ``(start_s, width_s)``
    pulses; ``supply_voltages``: ``(t_s, volts)`` steps of the supply (the parameter's value
    before the first), each a restart of the integration."""
    drive = DriveCircuit.from_params(params)
    steps = supply_steps(supply_voltages)
    schedule = DriveSchedule(PwmHold.from_params(params))
    for start_s, width_s in pulses:
        schedule.add_interval(start_s, start_s + width_s)
    stroke = params.stroke_m
    load_seat = physics.seat_pressure_force_n(params) + physics.spring_force_n(0.0, params) \
        + params.static_friction_n
    pull_stop = physics.spring_force_n(stroke, params) - params.static_friction_n
    atol = [1e-12, 1e-15, 1e-12]
    pieces: list[_Piece] = []
    transitions: list[Transition] = []
    t, y, mode = 0.0, np.zeros(3), Mode.SEATED
    level = schedule.level_at(0.0)
    evaluations = 0

    def rhs(_t: float, state: np.ndarray) -> list[float]:
        nonlocal evaluations
        evaluations += 1
        current, lift, velocity = state
        voltage = drive.coil_voltage_v(level, current)
        if drive.blocks_at_zero(level) and current <= 0.0:
            voltage = 0.0
        if mode != Mode.MOVING:
            return [physics.current_derivative_a_per_s(voltage, current, lift, 0.0, params),
                    0.0, 0.0]
        return [physics.current_derivative_a_per_s(voltage, current, lift, velocity, params),
                velocity, physics.moving_acceleration_m_per_s2(current, lift, velocity, params)]

    def events_for(mode_now: Mode, level_now: int, t_start: float, entry: np.ndarray) -> list:
        """Guards of the mode. A guard that is zero at the segment start (x = 0 after breakaway,
        v = 0 after a reversal) reports there the sign it takes just after, so that the start
        itself is not taken for a crossing."""
        found = []
        accel = physics.moving_acceleration_m_per_s2(entry[0], entry[1], entry[2], params)

        def make(index_or_fun, direction, kind, sign_after=0.0):
            def guard(t_now, s):
                value = index_or_fun(s) if callable(index_or_fun) else s[index_or_fun]
                return sign_after * 1e-300 if t_now == t_start and value == 0.0 else value
            guard.terminal, guard.direction, guard.kind = True, direction, kind
            found.append(guard)

        if drive.blocks_at_zero(level_now) and entry[0] > 0.0:
            make(0, -1, EXIT_CURRENT_ZERO)
        if mode_now == Mode.SEATED:
            make(lambda s: physics.electromagnetic_force_n(s[0], 0.0, params) - load_seat,
                 1, 'breakaway')
        elif mode_now == Mode.OPEN:
            if pull_stop > 0.0:
                make(lambda s: pull_stop - physics.electromagnetic_force_n(s[0], stroke, params),
                     1, 'release')
        else:
            make(1, -1, EXIT_SEAT, 1.0)
            make(lambda s: s[1] - stroke, 1, EXIT_STOP, -1.0)
            make(2, 0, EXIT_REVERSE, math.copysign(1.0, accel) if entry[2] == 0.0 else 0.0)
        return found

    def settle(t_now: float, mode_now: Mode, state: np.ndarray) -> Mode:
        """Leave a hold at once when its condition already fails on entry."""
        if mode_now == Mode.SEATED and \
                physics.electromagnetic_force_n(state[0], 0.0, params) > load_seat:
            transitions.append(Transition(t_now, Mode.SEATED, Mode.MOVING, 'breakaway'))
            return Mode.MOVING
        if mode_now == Mode.OPEN and pull_stop > 0.0 and \
                physics.electromagnetic_force_n(state[0], stroke, params) < pull_stop:
            transitions.append(Transition(t_now, Mode.OPEN, Mode.MOVING, 'release'))
            return Mode.MOVING
        return mode_now

    while t < t_end_s:
        while steps and steps[0][0] <= t:
            drive = dataclasses.replace(drive, supply_voltage_v=steps.pop(0)[1])
        t_edge = min(schedule.next_edge_after(t), steps[0][0] if steps else math.inf, t_end_s)
        events = events_for(mode, level, t, y)
        sol = solve_ivp(rhs, (t, t_edge), y, method=method, rtol=rtol, atol=atol,
                        events=events or None, dense_output=True,
                        first_step=1e-9 if mode == Mode.MOVING else None)
        if sol.status < 0:
            raise RuntimeError(f'reference solver failed at t = {t!r} s: {sol.message}')
        hit = first_event(events, sol, t)
        t_stop = hit[0] if hit is not None else sol.t[-1]
        pieces.append(_Piece(t, t_stop, mode, level, sol.sol))
        if hit is None:
            t, y = t_stop, sol.y[:, -1].copy()
            if t >= t_end_s:
                break
            level = schedule.level_at(t)
            y[0] = drive.current_after_edge_a(level, y[0])
            mode = settle(t, mode, y)
            continue
        t, kind, y = hit
        new_mode = mode
        if kind == 'breakaway' or kind == 'release':
            new_mode, y[2] = Mode.MOVING, 0.0
            y[1] = 0.0 if kind == 'breakaway' else stroke
        elif kind == EXIT_SEAT:
            new_mode, y[1], y[2] = Mode.SEATED, 0.0, 0.0
        elif kind == EXIT_STOP:
            new_mode, y[1], y[2] = Mode.OPEN, stroke, 0.0
        elif kind == EXIT_REVERSE:
            y[2] = 0.0
        else:
            y[0] = 0.0
        if new_mode != mode or new_mode == Mode.MOVING:
            transitions.append(Transition(t, mode, new_mode, kind))
        mode = settle(t, new_mode, y)
    solution = ReferenceSolution(pieces, transitions, params)
    solution.rhs_evaluations = evaluations
    return solution


def pulse_times(transitions: Sequence[Transition], pulses: Sequence[tuple[float, float]]
                ) -> list[dict[str, float | None]]:
    """Opening delay, full open (from the pulse start) and full close (from the pulse end) of
    each pulse, from a transition list. Used to compare solvers on the same footing."""
    out = []
    for k, (start_s, width_s) in enumerate(pulses):
        end_s = start_s + width_s
        next_start = pulses[k + 1][0] if k + 1 < len(pulses) else math.inf
        delay = full_open = full_close = None
        for tr in transitions:
            if not start_s <= tr.t_s < next_start:
                continue
            if tr.from_mode == Mode.SEATED and tr.to_mode == Mode.MOVING and tr.t_s < end_s \
                    and delay is None:
                delay = tr.t_s - start_s
            elif tr.to_mode == Mode.OPEN and tr.t_s <= end_s and full_open is None:
                full_open = tr.t_s - start_s
            elif tr.to_mode == Mode.SEATED and tr.t_s >= end_s and full_close is None:
                full_close = tr.t_s - end_s
        out.append({'opening_delay_s': delay, 'full_open_s': full_open,
                    'full_close_s': full_close})
    return out


__all__ = ['ReferenceSolution', 'SwitchLevel', 'pulse_times', 'solve_reference', 'supply_steps']
