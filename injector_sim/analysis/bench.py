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
import json
import os
import pstats
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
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
    warm = stepper_for(model_for(params, cache_size=0), record_transitions=record_transitions)
    warm.command_pulse(1e-4, WIDTH_S)
    warm.sample([1e-3 * k for k in range(1, 21)])  # its kernels loaded before the clock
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
            'rhs_evaluations': getattr(stepper, 'rhs_evaluations', model.rhs_evaluations),
            'cache_hits': getattr(stepper, 'cache_hits', model.cache_hits),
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


def child_cpu_s(command: list[str]) -> float:
    """CPU (user + system) of ``command`` run to its end, from the kernel's rusage of the
    children reaped (microseconds; ``os.times`` counts 10 ms ticks)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def measure_simulate_cli(params_file: Path | None, pulses: int = 1001, pairs: int = 9
                         ) -> dict:
    """``simulate --pulses N --period 0.02 --json`` as its own process, measured from outside:
    the process CPU of the N-pulse run minus that of a one-pulse run (start-up, imports,
    compiled code loaded), against the N - 1 periods that adds. The two run in ``pairs``
    interleaved pairs (which one first alternating), so a drift of the machine's load meets
    both alike; the added CPU is the median of the pairs' differences, with their least and
    greatest: start-up CPU spreads by more than a short train costs, and the spread says how
    far the factor can be trusted."""
    def command(count: int) -> list[str]:
        line = [sys.executable, '-m', 'injector_sim', 'simulate', '--pulses', str(count),
                '--period', str(SIMULATE_PERIOD_S), '--json']
        return line if params_file is None else [*line, '--params', str(params_file)]

    child_cpu_s(command(1))  # numba's disk cache filled, if the first run after an install
    ones, manys = [], []
    for k in range(pairs):
        order = (1, pulses) if k % 2 == 0 else (pulses, 1)
        cpu = {count: child_cpu_s(command(count)) for count in order}
        ones.append(cpu[1])
        manys.append(cpu[pulses])
    return simulate_cli_row(pulses, ones, manys)


def simulate_cli_row(pulses: int, ones_s: Sequence[float], manys_s: Sequence[float]) -> dict:
    """The ``simulate`` process row from the pairs' CPU (one-pulse run, ``pulses``-pulse run):
    the median added CPU and its range; a factor only where the median adds CPU
    (``real_time_factor`` None otherwise), its range None at an end that adds none."""
    added = np.array(manys_s) - np.array(ones_s)
    simulated = (pulses - 1) * SIMULATE_PERIOD_S
    median_s, least_s, most_s = (float(v) for v in (np.median(added), added.min(), added.max()))

    def factor(added_s: float) -> float | None:
        return simulated / added_s if added_s > 0.0 else None

    return {'pulses': pulses, 'pairs': len(added), 'simulated_s': simulated,
            'cpu_s': float(np.median(manys_s)), 'one_pulse_cpu_s': float(np.median(ones_s)),
            'one_pulse_cpu_spread_s': float(np.max(ones_s) - np.min(ones_s)),
            'added_cpu_s': median_s, 'added_cpu_least_s': least_s, 'added_cpu_most_s': most_s,
            'real_time_factor': factor(median_s),
            'real_time_factor_least': factor(most_s), 'real_time_factor_most': factor(least_s)}


_WARM_PROCESS = """
import contextlib, io, json, sys, time
from injector_sim.__main__ import main
base, pulses, repeats = json.loads(sys.argv[1])

def cpu_of(count):
    with contextlib.redirect_stdout(io.StringIO()):
        started = time.process_time()
        main([*base, '--pulses', str(count)])
        return time.process_time() - started

cpu_of(1)
ones, manys = [], []
for k in range(repeats):
    for count in ((1, pulses) if k % 2 == 0 else (pulses, 1)):
        (ones if count == 1 else manys).append(cpu_of(count))
print(json.dumps([ones, manys]))
"""


def measure_simulate_warm(params_file: Path | None, pulses: int = 1001, repeats: int = 9
                          ) -> dict:
    """The same verb, ``main(['simulate', ...])``, in one process of its own once warm
    (imports done, compiled code loaded by a first one-pulse run): the process's CPU clock
    around each call, the N-pulse and one-pulse calls interleaved ``repeats`` times, the
    median difference. What the train adds to a run without the start-up whose spread the
    outside measurement has to see through; the row of :func:`simulate_cli_row`."""
    base = ['simulate', '--period', str(SIMULATE_PERIOD_S), '--json']
    if params_file is not None:
        base += ['--params', str(params_file)]
    out = subprocess.run([sys.executable, '-c', _WARM_PROCESS,
                          json.dumps([base, pulses, repeats])],
                         check=True, capture_output=True, text=True).stdout
    ones, manys = json.loads(out.strip().splitlines()[-1])
    return simulate_cli_row(pulses, ones, manys)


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
