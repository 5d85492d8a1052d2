"""Injector faults for testing ECU diagnostics: each one changes the physics, not the outputs.

A fault is a change of parameters (and, for a plunger stuck open, of the starting position);
the model then produces what a real faulty injector would: no lift, no current, current without
the back-EMF dip of a moving plunger, a shorter stroke.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from injector_sim.model.params import InjectorParams, ParameterError

STUCK_FRICTION_COEFFICIENT = 1e6
"""Static friction that no coil or spring force can overcome (a seized plunger)."""


@dataclass(frozen=True)
class Fault:
    description: str
    change: Callable[[InjectorParams], dict]
    starts_open: bool = False


FAULTS: dict[str, Fault] = {
    'none': Fault('healthy injector', lambda p: {}),
    'stuck_closed': Fault(
        'plunger seized on the seat: current rises as an RL circuit, no lift, no flow',
        lambda p: {'static_friction_coefficient': STUCK_FRICTION_COEFFICIENT}),
    'stuck_open': Fault(
        'plunger seized at the stop: flow whatever the command',
        lambda p: {'static_friction_coefficient': STUCK_FRICTION_COEFFICIENT},
        starts_open=True),
    'open_coil': Fault(
        'coil circuit open: no current, no force, no lift',
        lambda p: {'coil_resistance_ohm': 1e7}),
    'shorted_coil': Fault(
        'coil shorted: current set by the wiring (0.3 ohm), the winding makes no flux',
        lambda p: {'coil_resistance_ohm': 0.3,
                   'inductance_at_seat_h': p.inductance_at_seat_h * 0.01,
                   'inductance_gradient_h_per_m': p.inductance_gradient_h_per_m * 1e-3,
                   'inductance_gradient_slope_h_per_m2':
                       p.inductance_gradient_slope_h_per_m2 * 1e-3,
                   'inductance_gradient_curvature_h_per_m3':
                       p.inductance_gradient_curvature_h_per_m3 * 1e-3}),
    'reduced_stroke': Fault(
        'stop worn or fouled: half the stroke, less flow per pulse',
        lambda p: {'stroke_m': p.stroke_m * 0.5}),
}


def check_fault(fault: str, what: str = 'fault') -> None:
    """Raise :class:`ParameterError` (a ValueError) unless ``fault`` names a fault of
    :data:`FAULTS`; ``what`` says where the name came from. The one check of a fault name."""
    if fault not in FAULTS:
        raise ParameterError(f'{what} names unknown fault {fault!r}; expected one of '
                             + ', '.join(FAULTS))


def apply_fault(params: InjectorParams, fault: str) -> InjectorParams:
    """``params`` as the injector with ``fault``; ValueError for an unknown fault name."""
    check_fault(fault)
    changes = FAULTS[fault].change(params)
    return params.replace(**changes) if changes else params
