"""Where the extended preset's time goes, and what the tolerance buys: steps and RHS evaluations
per pulse by phase (mode, switch level, open coil), then the error-vs-tolerance curve of the
compiled run (events and injected mass against a run at tolerance 1e-11) with its speed.

    PYTHONPATH=. .venv/bin/python benchmarks/extended_phases.py [tolerance ...]

The paper's train: 5 ms pulses every 20 ms, events only, no cache. The phase table comes from
the stepper (which runs the same kernels as the compiled run) with its segment calls counted;
the curve from :class:`~injector_sim.model.automaton.compiled_automaton.CompiledAutomaton`,
best CPU time of three runs of 20 pulses. Docs: docs/performance.md, "Why the extended preset
stays near 40x".
"""

import collections
import sys
import time

from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.params import InjectorParams

EXTENDED = InjectorParams(model='extended')
PERIOD_S, WIDTH_S, PULSES = 0.02, 0.005, 20
TIGHT_TOLERANCE = 1e-11


def phase_table(tolerance: float = 1e-8, pulses: int = 3) -> None:
    """Steps and RHS evaluations per pulse in each (mode, level, open coil) of the train."""
    model = ExtendedModel(EXTENDED, tolerance=tolerance)
    counts: dict[tuple[int, int, bool], list[int]] = collections.defaultdict(lambda: [0, 0])
    extend = model.extend

    def counted(t0_s, y0, k0, h, t_edge_s, t_needed_s, mode, level, open_coil, out):
        before = model.rhs_evaluations
        rows, kind = extend(t0_s, y0, k0, h, t_edge_s, t_needed_s, mode, level, open_coil, out)
        entry = counts[(int(mode), int(level), bool(open_coil))]
        entry[0] += rows
        entry[1] += model.rhs_evaluations - before
        return rows, kind

    model.extend = counted
    stepper = ExtendedStepper(model)
    for k in range(pulses):
        stepper.command_pulse(PERIOD_S * k, WIDTH_S)
    stepper.advance_to(PERIOD_S * pulses)
    print(f'tolerance {tolerance:g}: per pulse')
    print(f'{"mode":8s}{"switch":8s}{"open coil":11s}{"steps":>8s}{"RHS":>8s}')
    for (mode, level, open_coil), (rows, evaluations) in sorted(counts.items()):
        print(f'{Mode(mode).name:8s}{"ON" if level else "OFF":8s}{str(open_coil):11s}'
              f'{rows / pulses:8.1f}{evaluations / pulses:8.1f}')
    print(f'{"all":27s}{sum(r for r, _ in counts.values()) / pulses:8.1f}'
          f'{sum(e for _, e in counts.values()) / pulses:8.1f}')


def _run(tolerance: float):
    automaton = CompiledAutomaton(EXTENDED, tolerance=tolerance, cache_size=0)
    pulses = [(PERIOD_S * k, WIDTH_S) for k in range(PULSES)]
    targets = [PERIOD_S * k for k in range(1, PULSES + 1)]
    result = automaton.run(pulses, targets)
    cpu_s = float('inf')
    for _ in range(3):
        start = time.process_time()
        automaton.run(pulses, targets)
        cpu_s = min(cpu_s, time.process_time() - start)
    return result, cpu_s


def tolerance_curve(tolerances: list[float]) -> None:
    """Event and mass errors against the tight run, RHS evaluations and speed per tolerance."""
    tight, _ = _run(TIGHT_TOLERANCE)
    sequence = [(t.from_mode, t.to_mode, t.reason) for t in tight.transitions]
    print(f'\nerror against tolerance {TIGHT_TOLERANCE:g}, {PULSES} pulses')
    print(f'{"tolerance":>10s}{"RHS/pulse":>11s}{"us/pulse":>10s}{"real-time x":>13s}'
          f'{"event err s":>13s}{"mass err":>10s}')
    for tolerance in tolerances:
        result, cpu_s = _run(tolerance)
        if [(t.from_mode, t.to_mode, t.reason) for t in result.transitions] != sequence:
            print(f'{tolerance:10.0e}  another event sequence')
            continue
        event = max(abs(a.t_s - b.t_s) for a, b in zip(result.transitions, tight.transitions,
                                                        strict=True))
        mass = max(abs(a.injected_mass_kg / b.injected_mass_kg - 1.0)
                   for a, b in zip(result.reports, tight.reports, strict=True))
        simulated_s = PERIOD_S * PULSES
        print(f'{tolerance:10.0e}{result.rhs_evaluations / PULSES:11.0f}'
              f'{cpu_s / PULSES * 1e6:10.1f}{simulated_s / cpu_s:13.0f}{event:13.1e}{mass:10.1e}')


def main() -> None:
    tolerances = [float(a) for a in sys.argv[1:]] or [1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4]
    phase_table()
    tolerance_curve(tolerances)


if __name__ == '__main__':
    main()
