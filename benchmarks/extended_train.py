"""Real-time factor of the extended model (every extension on) on the paper's pulse train:
5 ms pulses every 20 ms (50 Hz) for 1 s, events only (no samples), one ExtendedStepper.

    .venv/bin/python benchmarks/extended_train.py [repeats]

Prints the time to the first result in this process (import, model, a one-pulse run: numba's
cache load or compilation included), then the best of ``repeats`` runs of the train (the model
built once, outside the timing) as wall and CPU real-time factors, and the RHS evaluations.
Runs on any commit of the extended stepper (it uses only its public interface).
"""

import sys
import time

START_S = time.perf_counter()

from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper  # noqa: E402
from injector_sim.model.params import InjectorParams  # noqa: E402

PULSES, PERIOD_S, WIDTH_S = 50, 0.02, 0.005


def run(model: ExtendedModel, pulses: int = PULSES) -> tuple[float, float, int]:
    """(wall s, CPU s, transitions) of one train on a fresh stepper."""
    wall, cpu = time.perf_counter(), time.process_time()
    stepper = ExtendedStepper(model, record_transitions=True)
    for k in range(pulses):
        stepper.command_pulse(PERIOD_S * k, WIDTH_S)
    stepper.advance_to(PERIOD_S * pulses)
    return time.perf_counter() - wall, time.process_time() - cpu, len(stepper.transitions)


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    model = ExtendedModel(InjectorParams(model='extended'))
    run(model, 1)
    print(f'first result in this process: {time.perf_counter() - START_S:.2f} s')
    model.rhs_evaluations = 0
    runs = [run(model) for _ in range(repeats)]
    simulated_s = PULSES * PERIOD_S
    wall = min(r[0] for r in runs)
    cpu = min(r[1] for r in runs)
    print(f'{PULSES} pulses ({simulated_s:g} s simulated), best of {repeats}: '
          f'wall {wall * 1e3:.1f} ms = {simulated_s / wall:.1f}x real time, '
          f'CPU {cpu * 1e3:.1f} ms = {simulated_s / max(cpu, 1e-9):.1f}x; '
          f'{runs[0][2]} transitions, {model.rhs_evaluations // repeats} RHS evaluations per run')


if __name__ == '__main__':
    main()
