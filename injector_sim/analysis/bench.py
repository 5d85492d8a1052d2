"""Benchmarks of the model in this process: they measure and report; nothing here asserts a
time.

1. The real-time stepper's real-time factor (simulated s per CPU s) on the paper's 5 ms pulse at
   50 Hz, one injector: sampled at 1 kHz like the node, and events only; with the trajectory
   cache (as served) and without it (every trajectory integrated afresh); and events only
   through the compiled automaton, with and without its trajectory memo.
2. The same pulse train through the scipy reference (LSODA and Radau) and the ratio.
3. The stepper's worst event-time error against the reference on that run.

The node as its own process is :mod:`injector_sim.analysis.bench_node`, node scaling
:mod:`injector_sim.analysis.bench_scaling` (the ``bench`` verb runs them all).
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from injector_sim.analysis import procstat
from injector_sim.analysis.reference import solve_reference
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.factory import model_for, stepper_for
from injector_sim.model.params import InjectorParams

PERIOD_S = 0.02
WIDTH_S = 0.005


def train(seconds: float) -> list[tuple[float, float]]:
    return [(k * PERIOD_S + 1e-4, WIDTH_S) for k in range(int(round(seconds / PERIOD_S)))]


def run_stepper(params: InjectorParams, seconds: float, *, cache: bool, sample_rate_hz: float,
                record_transitions: bool = False) -> dict:
    """Serve the train the way the node does: schedule each pulse on arrival, sample the grid."""
    model = model_for(params, cache_size=64 if cache else 0)
    stepper = stepper_for(model, record_transitions=record_transitions)
    pulses = train(seconds)
    grid = np.arange(1, int(seconds * sample_rate_hz) + 1) / sample_rate_hz \
        if sample_rate_hz else np.array([seconds])
    started = time.process_time()
    k = 0
    for start, width in pulses:
        while k < len(grid) and grid[k] < start:
            stepper.advance_to(float(grid[k]))
            k += 1
        stepper.advance_to(start)
        stepper.command_pulse(start, width)
        stepper.pop_reports()
    while k < len(grid):
        stepper.advance_to(float(grid[k]))
        k += 1
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': model.rhs_evaluations, 'cache_hits': model.cache_hits,
            'samples': int(len(grid)) if sample_rate_hz else 0,
            'transitions': stepper.transitions}


def run_compiled(params: InjectorParams, seconds: float, *, cache: bool) -> dict:
    """The same train, events only, through the compiled automaton: the whole schedule in one
    run (compiled code loaded and a fresh memo before the clock starts)."""
    CompiledAutomaton(params, cache_size=0).run(train(0.02), [0.02])
    automaton = CompiledAutomaton(params, cache_size=64 if cache else 0)
    pulses = train(seconds)
    started = time.process_time()
    run = automaton.run(pulses, [seconds])
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': run.rhs_evaluations, 'cache_hits': run.cache_hits, 'samples': 0,
            'transitions': run.transitions}


SIMULATE_PERIOD_S = 0.02


CPU_RESOLUTION_S = 2.0 / os.sysconf('SC_CLK_TCK')
"""Two clock ticks of a child's CPU time (``os.times``): a longer train that adds less than
this, against the start-up's spread, is reported as a lower bound, not a factor."""


def measure_simulate_cli(params_file: Path | None, pulses: int = 1001, repeats: int = 3
                         ) -> dict:
    """``simulate --pulses N --period 0.02 --json`` as its own process, measured from outside:
    the process CPU (user + system, in clock ticks) of the N-pulse run minus that of a
    one-pulse run (start-up, imports, compiled code loaded), against the N - 1 periods that
    adds; the least of ``repeats`` runs each (start-up varies by more than a short train
    costs). ``real_time_factor`` is None where the difference is below
    :data:`CPU_RESOLUTION_S`; ``real_time_factor_at_least`` is the bound then."""
    def cpu_of(count: int) -> float:
        command = [sys.executable, '-m', 'injector_sim', 'simulate', '--pulses', str(count),
                   '--period', str(SIMULATE_PERIOD_S), '--json']
        if params_file is not None:
            command += ['--params', str(params_file)]
        before = os.times()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        after = os.times()
        return (after.children_user - before.children_user) \
            + (after.children_system - before.children_system)

    cpu_of(1)  # numba's disk cache filled, if this is the first run after an install
    one = min(cpu_of(1) for _ in range(repeats))
    many = min(cpu_of(pulses) for _ in range(repeats))
    simulated = (pulses - 1) * SIMULATE_PERIOD_S
    added_s = many - one
    resolved = added_s >= CPU_RESOLUTION_S
    return {'pulses': pulses, 'cpu_s': many, 'one_pulse_cpu_s': one,
            'real_time_factor': simulated / added_s if resolved else None,
            'real_time_factor_at_least': simulated / max(added_s, CPU_RESOLUTION_S)}


def run_reference(params: InjectorParams, seconds: float, method: str) -> dict:
    pulses = train(seconds)
    started = time.process_time()
    solution = solve_reference(params, pulses, seconds, method=method, rtol=1e-10)
    cpu_s = time.process_time() - started
    return {'cpu_s': cpu_s, 'real_time_factor': seconds / cpu_s,
            'rhs_evaluations': solution.rhs_evaluations, 'transitions': solution.transitions}


def worst_event_error_s(ours, theirs) -> float:
    if [(a.from_mode, a.to_mode, a.reason) for a in ours] != \
            [(b.from_mode, b.to_mode, b.reason) for b in theirs]:
        return float('inf')
    return max((abs(a.t_s - b.t_s) for a, b in zip(ours, theirs, strict=True)), default=0.0)


def profile_cold_stepper(params: InjectorParams, seconds: float = 1.0, top: int = 12) -> str:
    profiler = cProfile.Profile()
    profiler.enable()
    run_stepper(params, seconds, cache=False, sample_rate_hz=1000.0)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats('tottime').print_stats(top)
    return out.getvalue()


def machine() -> dict:
    return {'cpu': procstat.cpu_model(), 'cores': os.cpu_count(), 'python': sys.version.split()[0],
            'load_average': os.getloadavg()}
