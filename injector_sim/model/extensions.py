"""The extended model's parameter sets, one per extension (docs/physics_extensions.md).

Each extension is its own frozen element built from :class:`InjectorParams`, enabled when
``model == 'extended'`` and its ``*_model`` choice is not ``'paper'``; disabled, each element
computes exactly what the paper's model does (bit for bit), so the extended model with every
extension off is the paper's. ``enable`` overrides the resolution (tests, studies): True or
False for all, or a set of extension names to enable.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from injector_sim.model.elements.coil import CoilResistance
from injector_sim.model.elements.contacts import Contacts
from injector_sim.model.elements.drivers import DrainClampCircuit, DriveCircuit, drive_circuit_for
from injector_sim.model.elements.flow import SeriesFlow, flow_curve
from injector_sim.model.elements.magnetics import MagneticCircuit, PaperMagnetics, magnetics_for
from injector_sim.model.elements.seat_force import SeatForce
from injector_sim.model.params import InjectorParams

EXTENSION_NAMES = ('seat_force', 'contacts', 'magnetics', 'coil_resistance', 'switch_off',
                   'series_flow')
"""In the order of docs/physics_extensions.md; each maps to one ``*_model`` parameter."""

EXTENSION_SWITCHES = {
    'seat_force': 'seat_force_model', 'contacts': 'contact_model',
    'magnetics': 'magnetic_model', 'coil_resistance': 'coil_resistance_model',
    'switch_off': 'switch_off_model', 'series_flow': 'flow_area_model'}


def enabled_extensions(p: InjectorParams,
                       enable: bool | Collection[str] | None = None) -> frozenset[str]:
    """Names of the extensions in effect for ``p`` (or as ``enable`` overrides)."""
    if enable is None:
        if p.model != 'extended':
            return frozenset()
        return frozenset(name for name, switch in EXTENSION_SWITCHES.items()
                         if getattr(p, switch) != 'paper')
    if isinstance(enable, bool):
        return frozenset(EXTENSION_NAMES) if enable else frozenset()
    unknown = sorted(set(enable) - set(EXTENSION_NAMES))
    if unknown:
        raise ValueError(f'unknown extension {unknown[0]!r}: expected '
                         + ', '.join(EXTENSION_NAMES))
    return frozenset(enable)


@dataclass(frozen=True)
class Extensions:
    """Every element of the extended model for one parameter set."""

    enabled: frozenset[str]
    seat_force: SeatForce
    contacts: Contacts
    magnetics: PaperMagnetics | MagneticCircuit
    coil_resistance: CoilResistance
    drive: DriveCircuit | DrainClampCircuit
    series_flow: SeriesFlow | None
    """None when disabled: the paper's :class:`flow.FlowCurve` applies."""

    @classmethod
    def from_params(cls, p: InjectorParams,
                    enable: bool | Collection[str] | None = None) -> Extensions:
        on = enabled_extensions(p, enable)
        return cls(on, SeatForce.from_params(p, 'seat_force' in on),
                   Contacts.from_params(p, 'contacts' in on),
                   magnetics_for(p, 'magnetics' in on),
                   CoilResistance.from_params(p, 'coil_resistance' in on),
                   drive_circuit_for(p, 'switch_off' in on),
                   SeriesFlow.from_params(p) if 'series_flow' in on else None)

    def mass_flow_kg_per_s(self, x_m: float, p: InjectorParams) -> float:
        """Mass flow at lift ``x_m``: the paper's curve, or the series restrictions."""
        if self.series_flow is None:
            return flow_curve(p).at(x_m)
        return self.series_flow.mass_flow_kg_per_s(x_m)
