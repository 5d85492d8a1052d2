"""The compiled kernels of a configuration loaded off the start-up path.

numba loads a kernel from its disk cache on the kernel's first call; the first call in a
process also initialises numba's typing and target contexts (~0.5 s of CPU, scipy.linalg
included: docs/performance.md, Start-up). So the node calls none before its first sample: a
served injector of the paper's preset at rest calls no kernel, and the compiled automaton (the
extended preset's) runs its kernels' Python functions meanwhile (``python_first``, the same
samples bit for bit); after its first sample the node runs :func:`load_kernels` beside the
sampler, then puts its steppers on the compiled kernels (:func:`use_compiled`). An input that
comes sooner waits for the load (a pulse in Python runs slower than real time).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from injector_sim.model.automaton.factory import Stepper, stepper_for
from injector_sim.model.params import InjectorParams

if TYPE_CHECKING:
    from injector_sim.serving.server import InjectorServer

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


def use_compiled(stepper: Stepper) -> None:
    """``stepper`` on the compiled kernels from its next call, if it runs a compiled automaton
    (the others have no kernel calls to switch); the same state carries on."""
    if getattr(stepper, 'calls', None) is not None:
        from injector_sim.model.automaton.compiled_stepper import COMPILED_CALLS

        stepper.calls = COMPILED_CALLS


def use_compiled_kernels(server: InjectorServer) -> None:
    """Every stepper of ``server`` (built ``python_first``) on the compiled kernels from its
    next call, and every one it builds from now on: once :func:`load_kernels` ran."""
    server.models.python_first = False
    for injector in server.injectors:
        use_compiled(injector.stepper)
