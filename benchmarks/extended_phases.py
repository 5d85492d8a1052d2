"""Where the extended preset's time goes, and what the tolerance buys: steps and RHS evaluations
by segment kind on the paper's train and on the ECU closed loop, the cost of one RHS evaluation
inside the compiled loop, then the error-vs-tolerance curve of the compiled run (events and
injected mass against a run at tolerance 1e-11) with its speed.

    PYTHONPATH=. .venv/bin/python benchmarks/extended_phases.py [--no-curve] [tolerance ...]

The segment table comes from the Python stepper (which runs the same kernels as the compiled
run, bit for bit, with the same counts) driven by :mod:`~injector_sim.analysis.workloads`, its
segment calls counted. A segment's kind is its mode, switch level, open coil and where the
plunger is in the pulse (the rise on the seat, the opening flight, the bounces at the stop, the
hold, the closing flight, the bounces at the seat, the rest). Docs: docs/performance.md,
"Where the extended preset's time goes".
"""

import collections
import dataclasses
import sys
import time

import numpy as np

from injector_sim.analysis import workloads
from injector_sim.analysis.extended_reference import solve_extended
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.extended_stepper import (
    TOLERANCE,
    ExtendedModel,
    ExtendedStepper,
)
from injector_sim.model.automaton.stepper import Mode
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import extended_kernels

EXTENDED = InjectorParams(model='extended')
PERIOD_S, WIDTH_S, PULSES = 0.02, 0.005, 20
TIGHT_TOLERANCE = 1e-11

_PHASE_AFTER = {'breakaway': 'opening flight', 'release': 'closing flight'}


class _Counter:
    """Counts the segment calls of one stepper by segment kind."""

    def __init__(self, model: ExtendedModel) -> None:
        self.model = model
        self.counts: dict[tuple, list[int]] = collections.defaultdict(lambda: [0, 0, 0])
        self.phase = 'rest'
        self.stepper: ExtendedStepper | None = None

    def attach(self, stepper: ExtendedStepper) -> ExtendedStepper:
        self.stepper = stepper
        start, extend = stepper._start, self.model.extend

        def counted_start(mode, t_s, y, reason, previous):
            n = self.model.size
            if reason in _PHASE_AFTER:
                self.phase = _PHASE_AFTER[reason]
            elif reason == 'bounce':
                at_stop = y[n] > 0.5 * self.model.params.stroke_m
                self.phase = 'bounces at the stop' if at_stop else 'bounces at the seat'
            elif reason in ('stop', 'seat'):  # captured
                self.phase = 'hold' if reason == 'stop' else 'rest'
            level_before = stepper._seg.level if reason == 'edge' else None
            start(mode, t_s, y, reason, previous)
            seg = stepper._seg
            if level_before is not None and seg.mode == Mode.MOVING \
                    and (seg.level != 0) != (level_before != 0):
                self.phase = 'opening flight' if seg.level else 'closing flight'
            if seg.mode == Mode.SEATED and seg.level != 0:
                self.phase = 'rise on the seat'
            self.counts[self._key()][2] += 1

        def counted_extend(t0_s, y0, k0, h, t_edge_s, t_needed_s, mode, level, open_coil,
                           out):
            before = self.model.rhs_evaluations
            rows, kind = extend(t0_s, y0, k0, h, t_edge_s, t_needed_s, mode, level,
                                open_coil, out)
            entry = self.counts[self._key()]
            entry[0] += rows
            entry[1] += self.model.rhs_evaluations - before
            return rows, kind

        stepper._start = counted_start
        self.model.extend = counted_extend
        return stepper

    def _key(self) -> tuple:
        seg = self.stepper._seg
        phase = self.phase
        if seg.mode == Mode.SEATED and seg.level == 0:
            phase = 'rest' if seg.open_coil else 'decay on the seat'
        return phase, seg.mode.name, 'ON' if seg.level else 'OFF', seg.open_coil


def _counted_workload(run, seconds: float, tolerance: float):
    counters: list[_Counter] = []

    def model(params, cache):
        counter = _Counter(ExtendedModel(params, tolerance=tolerance))
        counters.append(counter)
        return counter.model

    def stepper(model):
        return counters[-1].attach(ExtendedStepper(model))

    saved = workloads._model, workloads.stepper_for
    workloads._model, workloads.stepper_for = model, stepper
    try:
        result = run(EXTENDED, seconds, cache=False)
    finally:
        workloads._model, workloads.stepper_for = saved
    return result, counters[-1].counts


def segment_table(tolerance: float = TOLERANCE, seconds: float = 0.3) -> None:
    """Steps, RHS evaluations and segments per simulated second by segment kind, both
    workloads."""
    for name, run in (('paper_train', workloads.paper_train),
                      ('ecu_closed_loop', workloads.ecu_closed_loop)):
        result, counts = _counted_workload(run, seconds, tolerance)
        scale = 1.0 / seconds
        print(f'\n{name}, tolerance {tolerance:g}, {result.pulses} pulses in {seconds:g} s; '
              'per simulated second:')
        print(f'{"kind":22s}{"mode":8s}{"switch":7s}{"open":6s}{"segments":>9s}{"steps":>9s}'
              f'{"RHS":>9s}{"RHS/step":>9s}{"share":>7s}')
        total_rhs = sum(e for _, e, _ in counts.values())
        order = ('rise on the seat', 'opening flight', 'bounces at the stop', 'hold',
                 'closing flight', 'bounces at the seat', 'decay on the seat', 'rest')
        for key in sorted(counts, key=lambda k: (order.index(k[0]), k[1:])):
            rows, evaluations, segments = counts[key]
            phase, mode, level, open_coil = key
            per_step = evaluations / rows if rows else 0.0
            print(f'{phase:22s}{mode:8s}{level:7s}{str(open_coil):6s}{segments * scale:9.0f}'
                  f'{rows * scale:9.0f}{evaluations * scale:9.0f}{per_step:9.2f}'
                  f'{evaluations / total_rhs:7.1%}')
        print(f'{"all":43s}{sum(s for *_, s in counts.values()) * scale:9.0f}'
              f'{sum(r for r, *_ in counts.values()) * scale:9.0f}{total_rhs * scale:9.0f}')


def rhs_cost(tolerance: float = TOLERANCE) -> None:
    """ns per RHS evaluation inside the compiled loop (a long segment per call, so the call's
    dispatch is spread over 256 steps), on the seat (electrical only) and while moving."""
    model = ExtendedModel(EXTENDED, tolerance=tolerance)
    n = model.size
    out = extended_kernels.knot_buffer(n + 9)
    for label, mode, level, x, v in (('SEATED, ON (electrical only)', Mode.SEATED, 1, 0.0, 0.0),
                                     ('MOVING, ON (the whole RHS)', Mode.MOVING, 1, 2e-4, 0.0)):
        y = np.zeros(n + 9)
        y[n], y[n + 1] = x, v
        if mode == Mode.MOVING:
            y[0], y[n - 1] = 1.0, 4e-5
        k = extended_kernels.derivative(model.config, y, int(mode), level, False)
        start = np.array([0.0, 1e-7, np.inf, 1.0, *y, *k])
        config = model.config.copy()
        config[extended_kernels._MAX_STEP] = config[extended_kernels._MAX_HOLD_STEP] = 1e-7
        best = float('inf')
        evaluations = 0
        for _ in range(5):
            started = time.process_time()
            total = 0
            for _ in range(20):
                rows, _, total_k = extended_kernels.extend(config, start, int(mode), level,
                                                           False, out)
                total += total_k
            best = min(best, time.process_time() - started)
            evaluations = total
        print(f'{label:32s}{best / evaluations * 1e9:7.0f} ns per RHS evaluation '
              f'(the step with its guards: {best / evaluations * 6e9:5.0f} ns)')


def rhs_parts(repeats: int = 2_000_000) -> None:
    """ns per call of the RHS alone and of its two costliest parts, in compiled loops (no
    dispatch): the series flow table and the magnetic circuit's MMF (the B-H curve)."""
    import numba

    from injector_sim.model.elements.magnetics import circuit_mmf_a

    model = ExtendedModel(EXTENDED)
    n = model.size

    @numba.njit
    def rhs(c, y, mode, repeats):
        out = np.empty(len(y))
        total = 0.0
        for k in range(repeats):
            y[n] = 1e-4 + 1e-9 * (k % 100)
            extended_kernels.derivative_into(None, c, y, mode, 1, False, out)
            total += out[0]
        return total

    @numba.njit
    def mmf(c, repeats):
        circuit = extended_kernels._circuit(c)
        total = 0.0
        for k in range(repeats):
            total += circuit_mmf_a(4e-5 + 1e-12 * (k % 100), 1e-4, circuit)
        return total

    @numba.njit
    def table(c, repeats):
        total = 0.0
        for k in range(repeats):
            face, flow = extended_kernels.moving_pressure_force_and_flow(
                c, 1e-4 + 1e-7 * (k % 100))
            total += face + flow
        return total

    y = np.zeros(n + 9)
    y[0], y[n - 1] = 1.0, 4e-5
    c = model.config
    for label, run in (('RHS, SEATED', lambda: rhs(c, y, int(Mode.SEATED), repeats)),
                       ('RHS, MOVING', lambda: rhs(c, y, int(Mode.MOVING), repeats)),
                       ('magnetic circuit MMF', lambda: mmf(c, repeats)),
                       ('series flow table', lambda: table(c, repeats))):
        run()
        best = float('inf')
        for _ in range(3):
            started = time.process_time()
            run()
            best = min(best, time.process_time() - started)
        print(f'{label:32s}{best / repeats * 1e9:7.1f} ns per call')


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


REFERENCE_GRID = [(w, u, g) for w in (0.5e-3, 20e-3) for u in (9.0, 16.0) for g in (0.0, 4.5e5)] \
    + [(5e-3, 12.0, 3.0e5)]
"""test/model/test_extended_stepper.py's grid: width, supply, gauge pressure (every extension
on the paper's parameters)."""
REFERENCE_TRAINS = {
    'late_pulse': [(3.7e-3, 5e-3)],
    'reopen_while_closing': [(1.3e-3, 5e-3), (7.3e-3, 5e-3)],
    'reopen_while_bouncing': [(0.9e-3, 5e-3), (8.7e-3, 3e-3)],
    'train_seating_between': [(2.1e-3, 2.5e-3), (14.6e-3, 4e-3), (27.9e-3, 1.2e-3)],
}
"""test/model/test_lead_in_agreement.py's pulse lists (the extended preset)."""
TAIL_S = 0.012


def _reference_cases():
    paper = InjectorParams()
    for width_s, supply_v, gauge_pa in REFERENCE_GRID:
        p = dataclasses.replace(paper, supply_voltage_v=supply_v,
                                inlet_pressure_pa=paper.manifold_pressure_pa + gauge_pa)
        yield p, True, [(0.0, width_s)], width_s + TAIL_S
    for pulses in REFERENCE_TRAINS.values():
        yield EXTENDED, None, pulses, pulses[-1][0] + pulses[-1][1] + TAIL_S


def reference_curve(tolerances: list[float]) -> None:
    """Worst event error, mass error and energy residual against the scipy reference over the
    agreement tests' cases, and the RHS evaluations, per tolerance."""
    cases = [(p, enable, pulses, t_end, solve_extended(p, pulses, t_end, enable=enable))
             for p, enable, pulses, t_end in _reference_cases()]
    print(f'\nagainst the scipy reference (Radau, rtol 1e-10), {len(cases)} cases of the '
          'agreement tests')
    print(f'{"tolerance":>10s}{"RHS":>9s}{"event err s":>13s}{"mass err":>10s}'
          f'{"energy res":>12s}')
    for tolerance in tolerances:
        event = mass = energy = 0.0
        evaluations = 0
        for p, enable, pulses, t_end, reference in cases:
            model = ExtendedModel(p, tolerance=tolerance, enable=enable)
            stepper = ExtendedStepper(model, record_transitions=True)
            for start_s, width_s in pulses:
                stepper.command_pulse(start_s, width_s)
            stepper.advance_to(t_end)
            ours = [(t.from_mode.name, t.to_mode.name, t.reason) for t in stepper.transitions]
            if ours != [(f, t, r) for _, f, t, r in reference.transitions]:
                event = float('inf')
                continue
            event = max([event, *(abs(t.t_s - ref[0]) for t, ref in zip(
                stepper.transitions, reference.transitions, strict=True))])
            mass = max(mass, abs(stepper.injected_mass_kg(t_end) / reference.mass_kg - 1.0))
            energy = max(energy, abs(stepper.energy_residual()))
            evaluations += model.rhs_evaluations
        print(f'{tolerance:10.0e}{evaluations:9d}{event:13.1e}{mass:10.1e}{energy:12.1e}')


def main() -> None:
    args = [a for a in sys.argv[1:] if a != '--no-curve']
    tolerances = [float(a) for a in args] or [1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4]
    segment_table()
    rhs_cost()
    rhs_parts()
    if '--no-curve' not in sys.argv:
        reference_curve(tolerances)
        tolerance_curve(tolerances)


if __name__ == '__main__':
    main()
