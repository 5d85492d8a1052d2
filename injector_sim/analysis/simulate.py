"""Offline runs: pulse trains through the real-time stepper, sampled on a fixed grid."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from injector_sim.errors import InputError
from injector_sim.interface import SIGNAL_NAMES
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.reports import PulseReport
from injector_sim.model.automaton.stepper import Sample
from injector_sim.model.params import InjectorParams
from injector_sim.storage.report_codec import REPORT_NUMBER_FIELDS, report_dict

TRACE_COLUMNS = ('t_s', 'mode', *SIGNAL_NAMES)
"""Columns of a trace, in CSV order: the instant, the mode and the signals of ``~/signals``;
forces in N (resisting forces positive when resisting)."""

SUMMARY_KEYS = tuple(k for k in REPORT_NUMBER_FIELDS if k not in ('start_s', 'width_s'))
"""Report fields the JSON summary lifts to its top level (the first pulse's)."""


@dataclass
class SimulationResult:
    params: InjectorParams
    pulses: list[tuple[float, float]]
    trace: dict[str, np.ndarray]
    reports: list[PulseReport]

    def summary(self) -> dict:
        """The JSON summary: the first pulse's times at top level, every pulse in ``pulses``."""
        per_pulse = [report_dict(r) for r in self.reports]
        first = per_pulse[0] if per_pulse else dict.fromkeys(SUMMARY_KEYS)
        return {**{k: first.get(k) for k in SUMMARY_KEYS}, 'warnings': first.get('warnings', []),
                'supply_voltage_v': self.params.supply_voltage_v, 'driver': self.params.driver,
                'inlet_pressure_pa': self.params.inlet_pressure_pa,
                'manifold_pressure_pa': self.params.manifold_pressure_pa,
                'pulses': per_pulse}


def pulse_train(pulse_width_s: float, pulses: int = 1, period_s: float | None = None,
                start_s: float = 1e-3) -> list[tuple[float, float]]:
    """``pulses`` pulses of ``pulse_width_s`` every ``period_s`` from ``start_s``."""
    if not math.isfinite(pulse_width_s) or pulse_width_s <= 0.0:
        raise InputError(f'--pulse-width {pulse_width_s!r}: expected a finite width > 0 s')
    if pulses < 1:
        raise InputError(f'--pulses {pulses!r}: expected at least 1')
    if pulses > 1:
        if period_s is None:
            raise InputError('--period is required with --pulses > 1')
        if not math.isfinite(period_s) or period_s <= 0.0:
            raise InputError(f'--period {period_s!r}: expected a finite period > 0 s')
        if period_s < pulse_width_s:
            raise InputError(f'--period {period_s!r} s is shorter than --pulse-width '
                             f'{pulse_width_s!r} s: pulses would merge')
    return [(start_s + k * (period_s or 0.0), pulse_width_s) for k in range(pulses)]


def simulate(params: InjectorParams, pulses: Sequence[tuple[float, float]], *,
             t_end_s: float | None = None, sample_period_s: float | None = 1e-5,
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Run ``pulses`` from rest until ``t_end_s`` (default: 15 ms after the last pulse ends,
    long enough to close), sampling every ``sample_period_s``; with ``None`` nothing is sampled
    (the trace is empty) and the run costs only its events. The reports are the same either
    way (samples are read off the dense output and never change the integration), but for the
    peak current, which the samples can raise in its last digits.

    Events only, every model runs in the compiled automaton
    (:mod:`~injector_sim.model.automaton.compiled_automaton`, unless ``progress`` is asked for): it
    advances to the same 100 instants as the stepper here, with the same reports (its memo on,
    as the stepper's cache: a replayed trajectory is the integrated one, bit for bit)."""
    if t_end_s is None:
        t_end_s = max(start + width for start, width in pulses) + 15e-3
    if sample_period_s is None and progress is None:
        run = CompiledAutomaton(params).run(
            pulses, [t_end_s * k / 100 for k in range(1, 101)])
        return SimulationResult(params, list(pulses), {}, run.reports)
    stepper = stepper_for(params)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    if sample_period_s is None:
        for k in range(1, 101):
            stepper.advance_to(t_end_s * k / 100)
            if progress is not None:
                progress(k / 100)
        return SimulationResult(params, list(pulses), {}, stepper.finish())
    count = int(math.floor(t_end_s / sample_period_s + 1e-9)) + 1
    rows: list[Sample] = []
    chunk = max(1, count // 100)
    for k in range(count):
        rows.append(stepper.advance_to(k * sample_period_s))
        if progress is not None and k % chunk == 0:
            progress(k / count)
    reports = stepper.finish()
    trace = {name: np.array([getattr(s, name) for s in rows], dtype=float)
             for name in TRACE_COLUMNS}
    return SimulationResult(params, list(pulses), trace, reports)


def write_trace_csv(result: SimulationResult, path: str) -> None:
    data = np.column_stack([result.trace[c] for c in TRACE_COLUMNS])
    np.savetxt(path, data, delimiter=',', header=','.join(TRACE_COLUMNS), comments='',
               fmt='%.10g')
