"""Impacts at the seat and the stop (extension, docs/physics_extensions.md Sec. 2).

The paper omits rebound (Sec. 3, first simplification): the plunger stops dead at either end.
Here an impact is an instantaneous event with Newton's restitution coefficient e:

    v+ = -e v-,    energy dissipated = 1/2 m v-^2 (1 - e^2)

It is an event of the hybrid automaton (MOVING -> MOVING 'bounce'), not a stiff contact phase:
the contact time of the elastomer feet is taken as short against the flight between impacts.
A geometric sequence of bounces would never end (Zeno), so a rebound is *captured* (the plunger
rests on the contact) when it could not rise more than ``capture_height_m`` against the net
acceleration pushing it into the contact: (e v-)^2 < 2 a_into h_c. With e = 0 every impact is
captured with v+ = 0, which is the paper's inelastic stop exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable

SEAT, STOP = 'seat', 'stop'

MAX_BOUNCES_PER_CONTACT = 100
"""A bounce sequence longer than this is captured regardless (and should be reported): it can
only happen with e close to 1 and a capture height close to 0."""
CAPTURED_WARNING = f'bounce sequence captured after {MAX_BOUNCES_PER_CONTACT} rebounds'
"""The pulse report's warning when :data:`MAX_BOUNCES_PER_CONTACT` forced a capture."""


@jitable
def rebound_captured(rebound_speed_m_per_s: float, into_contact_m_per_s2: float,
                     capture_height_m: float) -> bool:
    """:meth:`Contact.captures` on plain numbers."""
    if rebound_speed_m_per_s == 0.0:
        return True
    if into_contact_m_per_s2 <= 0.0:
        return False
    return (rebound_speed_m_per_s * rebound_speed_m_per_s
            < 2.0 * into_contact_m_per_s2 * capture_height_m)


@jitable
def impact_outcome(enabled: bool, restitution_coefficient: float, capture_height_m: float,
                   at_seat: bool, velocity_m_per_s: float, into_contact_m_per_s2: float,
                   mass_kg: float) -> tuple[float, bool, float]:
    """:meth:`Contacts.impact` on plain numbers: (velocity after, captured, energy lost)."""
    if not enabled:
        return 0.0, True, 0.5 * mass_kg * velocity_m_per_s * velocity_m_per_s
    speed = abs(velocity_m_per_s)
    rebound = restitution_coefficient * speed
    dissipated = 0.5 * mass_kg * (speed * speed - rebound * rebound)
    if rebound_captured(rebound, into_contact_m_per_s2, capture_height_m):
        return 0.0, True, 0.5 * mass_kg * speed * speed
    return (rebound if at_seat else -rebound), False, dissipated


@dataclass(frozen=True)
class Contact:
    """One end of the stroke: restitution coefficient and capture height."""

    restitution_coefficient: float
    capture_height_m: float

    def rebound_speed_m_per_s(self, impact_speed_m_per_s: float) -> float:
        """|v+| = e |v-|."""
        return self.restitution_coefficient * impact_speed_m_per_s

    def captures(self, rebound_speed_m_per_s: float, into_contact_m_per_s2: float) -> bool:
        """Whether the plunger stays in contact after an impact.

        ``into_contact_m_per_s2`` is the acceleration the forces other than the contact give
        the plunger, positive towards the contact. A rebound of zero speed always rests (the
        hold mode's own condition then decides whether the plunger leaves at once); a plunger
        pulled away from the contact always leaves; otherwise the rebound rests when its height
        v+^2 / (2 a) stays below the capture height.
        """
        return rebound_captured(rebound_speed_m_per_s, into_contact_m_per_s2,
                                self.capture_height_m)


@dataclass(frozen=True)
class ImpactOutcome:
    """Velocity after the impact (signed, lift rate), whether it rests, the energy lost."""

    velocity_m_per_s: float
    captured: bool
    dissipated_j: float


def inelastic_impact(velocity_m_per_s: float, mass_kg: float) -> ImpactOutcome:
    """The paper's stop: the plunger comes to rest; all its kinetic energy is dissipated."""
    return ImpactOutcome(0.0, True, 0.5 * mass_kg * velocity_m_per_s * velocity_m_per_s)


@dataclass(frozen=True)
class Contacts:
    """Seat (x = 0) and stop (x = stroke); inelastic (the paper) when disabled."""

    enabled: bool
    seat: Contact
    stop: Contact

    @classmethod
    def from_params(cls, p: InjectorParams, enabled: bool | None = None) -> Contacts:
        if enabled is None:
            enabled = p.model == 'extended' and p.contact_model != 'paper'
        return cls(enabled, Contact(p.seat_restitution_coefficient, p.contact_capture_height_m),
                   Contact(p.stop_restitution_coefficient, p.contact_capture_height_m))

    def impact(self, where: str, velocity_m_per_s: float, into_contact_m_per_s2: float,
               mass_kg: float) -> ImpactOutcome:
        """Outcome of hitting ``where`` (SEAT or STOP) at lift rate ``velocity_m_per_s``
        (negative at the seat, positive at the stop)."""
        contact = self.seat if where == SEAT else self.stop
        return ImpactOutcome(*impact_outcome(
            self.enabled, contact.restitution_coefficient, contact.capture_height_m,
            where == SEAT, velocity_m_per_s, into_contact_m_per_s2, mass_kg))
