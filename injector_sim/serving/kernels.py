"""The compiled kernels of a configuration loaded off the start-up path.

numba loads a kernel from its disk cache on the kernel's first call; the first call in a
process also initialises numba's typing and target contexts (~0.5 s of CPU, scipy.linalg
included: docs/performance.md, Start-up). A served injector at rest calls no kernel of the
paper's preset, so the node publishes its first sample before paying that, then runs
:func:`load_kernels` beside the sampler: every kernel a pulse of its configuration calls is
loaded before the first command needs it. A command that comes sooner waits for the load
(numba's compiler lock), with the same results.
"""

from __future__ import annotations

from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.params import InjectorParams

PULSE_WIDTH_S = 5e-3
"""The pulse run: the paper's 5 ms, opening and closing, the MOVING phases both ways."""
SAMPLE_PERIOD_S = 1e-3
"""Sampled as the node samples (1 kHz), over the pulse and the closing after it."""
SAMPLES = 20


def load_kernels(params: InjectorParams) -> None:
    """Run one pulse of ``params`` on a private stepper and model (the served models'
    trajectory caches and counters stay their own pulses'), sampled: whatever that
    configuration's pulses compile is loaded (or compiled), with no list of kernels."""
    stepper = stepper_for(params)
    stepper.command_pulse(start_s=SAMPLE_PERIOD_S, width_s=PULSE_WIDTH_S)
    stepper.sample([SAMPLE_PERIOD_S * k for k in range(1, SAMPLES + 1)])
