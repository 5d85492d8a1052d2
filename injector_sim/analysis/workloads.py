"""Stepper workloads that match use, for ``bench``: each runs the model offline, events only or
sampled like the node, and reports its real-time factor and the CPU one injector costs.

- ``paper_train``: the paper's 5 ms pulse every 20 ms on a fixed supply (every pulse starts
  from the same rest state: the trajectory cache's best case).
- ``ecu_closed_loop``: an ECU in closed loop on one injector: a pulse every 6 ms whose width is
  computed each cycle from a varying fuel demand and the injector characteristic learned from
  its own reports (:class:`~injector_sim.ecu.controller.InjectorCharacteristic`); the battery
  follows a cranking dip and then alternator ripple through the stepper's supply-voltage input,
  updated every millisecond; gaps are short enough that the plunger often re-opens before it
  seats. Nothing repeats, so the cache rarely hits: the figure users meet.
- ``characterize_sweep``: one pulse from rest per width at a few supply voltages and rail
  pressures, as the ``characterize`` verb runs them, in this process.

A closed-loop run is recorded as the open-loop :class:`DriveScript` it produced (pulses and
voltage steps), so the scipy reference can be timed on exactly the same drive.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from injector_sim.analysis import characterize
from injector_sim.ecu.controller import InjectorCharacteristic, is_linear_region
from injector_sim.model.automaton.factory import Model, Stepper, model_for, stepper_for
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.params import InjectorParams

VOLTAGE_UPDATE_PERIOD_S = 1e-3
"""How often the closed-loop workload's battery voltage is updated (an ECU's ADC rate)."""

ECU_PERIOD_S = 6e-3
"""Pulse period of the closed-loop workload: a 5 ms pulse leaves a 1 ms gap, shorter than the
full-close time (about 2.1 ms on the paper's injector), so the plunger re-opens unseated."""

ECU_MAX_WIDTH_S = 5.0e-3


@dataclass
class DriveScript:
    """An open-loop drive: pulses (start, width) and supply-voltage steps (instant, volts)."""

    t_end_s: float
    pulses: list[tuple[float, float]] = field(default_factory=list)
    voltage_steps: list[tuple[float, float]] = field(default_factory=list)


def battery_voltage_v(t_s: float) -> float:
    """A cranking dip and the alternator: 12.6 V at rest, the starter pulls it to 8.5 V within
    20 ms from 0.1 s, cranking at about 9.5 V with compression ripple (8 Hz) until 0.8 s, then
    the alternator brings it to 14.2 V within 0.2 s with 0.3 V of rectifier ripple (700 Hz).
    Values typical of a 12 V passenger car (SAE J1113-11 style cranking profile)."""
    if t_s < 0.1:
        return 12.6
    if t_s < 0.12:
        return 12.6 - (12.6 - 8.5) * (t_s - 0.1) / 0.02
    if t_s < 0.8:
        settle = min(1.0, (t_s - 0.12) / 0.1)
        return 8.5 + settle * 1.0 + 0.4 * math.sin(2 * math.pi * 8.0 * t_s)
    rise = min(1.0, (t_s - 0.8) / 0.2)
    return 9.5 + rise * (14.2 - 9.5) + 0.15 * math.sin(2 * math.pi * 700.0 * t_s)


def fuel_demand_kg(t_s: float) -> float:
    """Gas mass per pulse the ECU asks for: load steps and a slow swing, 1.5-5.5 mg."""
    return 1e-6 * (3.5 + 1.5 * math.sin(2 * math.pi * 1.3 * t_s)
                   + (0.5 if math.sin(2 * math.pi * 0.4 * t_s) > 0.0 else -0.5))


@dataclass
class RunResult:
    """One workload run: simulated and CPU seconds and what the model did."""

    simulated_s: float
    cpu_s: float
    rhs_evaluations: int
    pulses: int
    voltage_steps: int = 0
    cache_hits: int = 0
    reopened_unseated: int = 0
    script: DriveScript | None = None

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.cpu_s if self.cpu_s > 0.0 else math.inf

    @property
    def cpu_share_per_injector(self) -> float:
        """Share of one core that one injector served in real time takes."""
        return self.cpu_s / self.simulated_s


def _model(params: InjectorParams, cache: bool) -> Model:
    return model_for(params, cache_size=64 if cache else 0)


def _rhs_evaluations(stepper: Stepper, model) -> int:
    """The stepper's own count (the compiled one integrates outside the model), else the
    model's."""
    return int(getattr(stepper, 'rhs_evaluations', getattr(model, 'rhs_evaluations', 0)))


def _cache_hits(stepper: Stepper, model) -> int:
    return int(getattr(stepper, 'cache_hits', getattr(model, 'cache_hits', 0)))


def _drive(stepper: Stepper, script: DriveScript, sample_rate_hz: float,
           on_pulse: Callable[[float], float] | None = None) -> tuple[int, int]:
    """Run ``stepper`` through ``script`` (or, with ``on_pulse``, through its pulse instants with
    the width ``on_pulse(start)`` returns, recorded into the script), sampling at
    ``sample_rate_hz`` (0: events only). Returns (pulses, plunger re-openings while unseated)."""
    inputs = [(t, 1, v) for t, v in script.voltage_steps]
    inputs += [(t, 0, w) for t, w in script.pulses]
    inputs.sort()
    if on_pulse is not None:
        script.pulses = []
    period = 1.0 / sample_rate_hz if sample_rate_hz > 0.0 else math.inf
    next_sample_k = 1
    reopened = pulses = 0
    for t_s, kind, value in inputs:
        while next_sample_k * period < t_s:
            stepper.advance_to(next_sample_k * period)
            next_sample_k += 1
        stepper.advance_to(t_s)
        if kind == 1:
            stepper.set_supply_voltage(t_s, value)
            continue
        width = on_pulse(t_s) if on_pulse is not None else value
        if width <= 0.0:
            continue
        if on_pulse is not None:
            script.pulses.append((t_s, width))
        if stepper.mode != Mode.SEATED:
            reopened += 1
        stepper.command_pulse(t_s, width)
        pulses += 1
    while next_sample_k * period <= script.t_end_s:
        stepper.advance_to(next_sample_k * period)
        next_sample_k += 1
    stepper.advance_to(script.t_end_s)
    return pulses, reopened


def paper_train(params: InjectorParams, seconds: float, *, cache: bool,
                sample_rate_hz: float = 0.0) -> RunResult:
    script = DriveScript(seconds, [(k * 0.02 + 1e-4, 5e-3) for k in range(int(seconds / 0.02))])
    model = _model(params, cache)
    stepper = stepper_for(model)
    started = time.process_time()
    pulses, reopened = _drive(stepper, script, sample_rate_hz)
    cpu_s = time.process_time() - started
    return RunResult(seconds, cpu_s, _rhs_evaluations(stepper, model), pulses,
                     cache_hits=_cache_hits(stepper, model), reopened_unseated=reopened,
                     script=script)


def ecu_closed_loop(params: InjectorParams, seconds: float, *, cache: bool,
                    sample_rate_hz: float = 0.0) -> RunResult:
    """The closed loop; its result's ``script`` is the drive it produced."""
    steps = int(seconds / VOLTAGE_UPDATE_PERIOD_S)
    script = DriveScript(seconds, [
        (k * ECU_PERIOD_S + 1e-4, 0.0) for k in range(int(seconds / ECU_PERIOD_S))],
        [(k * VOLTAGE_UPDATE_PERIOD_S, round(battery_voltage_v(k * VOLTAGE_UPDATE_PERIOD_S), 3))
         for k in range(1, steps)])
    model = _model(params, cache)
    stepper = stepper_for(model)
    characteristic = InjectorCharacteristic()

    def on_pulse(start_s: float) -> float:
        for report in stepper.pop_reports():
            as_dict = {'width_s': report.width_s, 'full_open_s': report.full_open_s,
                       'full_close_s': report.full_close_s,
                       'injected_mass_kg': report.injected_mass_kg}
            if is_linear_region(as_dict):
                characteristic.update(report.width_s, report.injected_mass_kg)
        return characteristic.width_for(fuel_demand_kg(start_s), ECU_MAX_WIDTH_S)

    started = time.process_time()
    pulses, reopened = _drive(stepper, script, sample_rate_hz, on_pulse)
    cpu_s = time.process_time() - started
    return RunResult(seconds, cpu_s, _rhs_evaluations(stepper, model), pulses,
                     voltage_steps=len(script.voltage_steps),
                     cache_hits=_cache_hits(stepper, model), reopened_unseated=reopened,
                     script=script)


SWEEP_WIDTHS_S = tuple(w * 1e-3 for w in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0))
SWEEP_VOLTAGES_V = (9.0, 12.0, 14.0)
SWEEP_PRESSURES_PA = (1.5e5, 2.5e5)


def characterize_sweep(params: InjectorParams, *, cache: bool) -> RunResult:
    """The ``characterize`` protocol (one pulse from rest per width and operating point,
    each run :data:`characterize.SETTLE_S` past its end) in this process."""
    started = time.process_time()
    rows = characterize.sweep(params, SWEEP_WIDTHS_S, SWEEP_VOLTAGES_V, SWEEP_PRESSURES_PA,
                              jobs=1, cache_size=64 if cache else 0)
    cpu_s = time.process_time() - started
    simulated = sum(row.pulse_width_s + characterize.SETTLE_S for row in rows)
    return RunResult(simulated, cpu_s, 0, len(rows))


MODELS = ('paper', 'extended')


def model_params(model: str) -> InjectorParams:
    """The shipped parameters of ``model``: the paper's, or every extension on."""
    from injector_sim.model.params import load_params_file
    from injector_sim.resources import example_path

    if model == 'paper':
        return InjectorParams()
    return load_params_file(example_path('valtek_type30_extended.yaml'))


def run_reference(params: InjectorParams, script: DriveScript) -> RunResult:
    """The scipy reference (LSODA) on ``script``: the paper's model or the extended one."""
    started = time.process_time()
    if params.model == 'paper':
        from injector_sim.analysis.reference import solve_reference

        solution = solve_reference(params, script.pulses, script.t_end_s, method='LSODA',
                                   rtol=1e-10, supply_voltages=script.voltage_steps)
        evaluations = solution.rhs_evaluations
    else:
        from injector_sim.analysis.extended_reference import solve_extended

        solution = solve_extended(params, script.pulses, script.t_end_s,
                                  supply_voltages=script.voltage_steps)
        evaluations = int(getattr(solution, 'rhs_evaluations', 0))
    cpu_s = time.process_time() - started
    return RunResult(script.t_end_s, cpu_s, evaluations, len(script.pulses),
                     voltage_steps=len(script.voltage_steps))


WORKLOADS = ('paper_train', 'ecu_closed_loop', 'characterize_sweep')
REFERENCE_RUN = 'scipy LSODA'


def run_workloads(seconds: float, reference_seconds: float, *,
                  models: tuple[str, ...] = MODELS,
                  progress: Callable[[str], None] | None = None) -> list[dict]:
    """Every workload on every model: cache on and off, events only and sampled at 1 kHz, and
    the scipy reference on the same drive (``reference_seconds`` of it; 0 skips it)."""
    rows = []

    def add(model: str, workload: str, run: str, result: RunResult) -> None:
        rows.append({'model': model, 'workload': workload, 'run': run,
                     'real_time_factor': result.real_time_factor,
                     'cpu_share_per_injector': result.cpu_share_per_injector,
                     'simulated_s': result.simulated_s, 'cpu_s': result.cpu_s,
                     'rhs_evaluations': result.rhs_evaluations, 'pulses': result.pulses,
                     'voltage_steps': result.voltage_steps, 'cache_hits': result.cache_hits,
                     'reopened_unseated': result.reopened_unseated})

    for model in models:
        params = model_params(model)
        paper_train(params, 0.1, cache=False)  # compile or load the kernels outside the clock
        characterize.sweep(params, [1e-3], [12.0], [2e5], jobs=1)
        caches = (True, False) if model == 'paper' else (False,)
        for name, function in (('paper_train', paper_train), ('ecu_closed_loop', ecu_closed_loop)):
            if progress is not None:
                progress(f'{model} model: {name}, {seconds:g} s')
            for cache in caches:
                for rate in (0.0, 1000.0):
                    label = ('events only' if rate == 0.0 else '1 kHz samples') + \
                        ('' if cache else ', no cache')
                    add(model, name, label, function(params, seconds, cache=cache,
                                                     sample_rate_hz=rate))
            if reference_seconds > 0.0:
                script = function(params, reference_seconds, cache=True).script
                add(model, name, REFERENCE_RUN, run_reference(params, script))
        if progress is not None:
            progress(f'{model} model: characterize_sweep')
        for cache in caches:
            add(model, 'characterize_sweep', 'events only' + ('' if cache else ', no cache'),
                characterize_sweep(params, cache=cache))
    return rows


def format_rows(rows: list[dict]) -> list[str]:
    """The workload table: one line per run."""
    lines = [f"{'model':9} {'workload':19} {'run':26} {'real-time x':>11} "
             f"{'CPU/injector':>12} {'pulses':>7} {'V steps':>8} {'re-opened':>9}"]
    for row in rows:
        lines.append(f"{row['model']:9} {row['workload']:19} {row['run']:26} "
                     f"{row['real_time_factor']:11.1f} "
                     f"{100 * row['cpu_share_per_injector']:11.2f}% {row['pulses']:7d} "
                     f"{row['voltage_steps']:8d} "
                     f"{'-' if row['run'] == REFERENCE_RUN else row['reopened_unseated']:>9}")
    return lines
