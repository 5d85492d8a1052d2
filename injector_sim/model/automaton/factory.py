"""The one place that picks the model and the automaton for a parameter set.

The paper's preset (``model: paper``, or ``model: extended`` with every extension at its paper
variant) runs :class:`~injector_sim.model.automaton.stepper.InjectorModel` (closed-form holds,
trajectory memo); any extension on runs :class:`~injector_sim.model.automaton.extended_stepper.
ExtendedModel`. Either is served in real time by the compiled automaton
(:class:`~injector_sim.model.automaton.compiled_stepper.CompiledStepper`, the one loop of every
configuration) when numba compiles, else by its Python reference stepper
(:class:`~injector_sim.model.automaton.stepper.InjectorStepper`, :class:`~injector_sim.model.
automaton.extended_stepper.ExtendedStepper`), which also serve recorded transitions and a
Python seat force. Each Python class serves only its own configurations (the paper's raises on
extended parameters), so the code says which automaton runs: callers that take any parameters
go through :func:`model_for` and :func:`stepper_for`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Union

from injector_sim.model.automaton.base import serves_extended
from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver import jit

if TYPE_CHECKING:
    from injector_sim.model.automaton.compiled_stepper import CompiledStepper

Model = InjectorModel | ExtendedModel
Stepper = Union[InjectorStepper, ExtendedStepper, 'CompiledStepper']  # noqa: UP007
"""The compiled stepper is imported when a stepper is first asked for with numba compiling
(``INJECTOR_SIM_JIT=0`` imports neither numba nor it)."""


def model_for(params: InjectorParams | None = None, *, tolerance: float | None = None,
              max_step_s: float = 1e-4, cache_size: int = 64, warm_up: bool = True) -> Model:
    """The model that serves ``params`` (the paper's when None); ``tolerance``: the step's
    error tolerance (None: the model's own default); ``cache_size`` is the paper model's
    trajectory memo (the extended model has none); ``warm_up``: load its kernels now."""
    params = params if params is not None else InjectorParams()
    options = {} if tolerance is None else {'tolerance': tolerance}
    if serves_extended(params):
        return ExtendedModel(params, max_step_s=max_step_s, warm_up=warm_up, **options)
    return InjectorModel(params, max_step_s=max_step_s, cache_size=cache_size,
                         warm_up=warm_up, **options)


def stepper_for(params_or_model: InjectorParams | Model | None = None, *, t0_s: float = 0.0,
                record_transitions: bool = False, start_open: bool = False,
                python_first: bool = False) -> Stepper:
    """The real-time stepper of ``params_or_model``: parameters (the paper's when None) get
    their model from :func:`model_for`; a model gets the compiled automaton where
    :func:`~injector_sim.model.automaton.compiled_stepper.serves_compiled`, else its Python
    stepper (:class:`InjectorStepper`, :class:`ExtendedStepper`). ``python_first``: the
    compiled automaton starts on its kernels' Python functions, bit for bit the same, until its
    ``calls`` are set to the compiled ones (a process that serves before numba has loaded)."""
    model = params_or_model if isinstance(params_or_model, InjectorModel | ExtendedModel) \
        else model_for(params_or_model)
    if jit.ENABLED:
        from injector_sim.model.automaton.compiled_stepper import (
            COMPILED_CALLS,
            PYTHON_CALLS,
            CompiledStepper,
            serves_compiled,
        )

        if serves_compiled(model, record_transitions):
            return CompiledStepper(model, t0_s=t0_s, start_open=start_open,
                                   calls=PYTHON_CALLS if python_first else COMPILED_CALLS)
    if isinstance(model, ExtendedModel):
        return ExtendedStepper(model, t0_s=t0_s, record_transitions=record_transitions,
                               start_open=start_open)
    return InjectorStepper(model, t0_s=t0_s, record_transitions=record_transitions,
                           start_open=start_open)
