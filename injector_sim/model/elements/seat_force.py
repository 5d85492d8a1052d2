"""Seat pressure force continuous in lift (extension, docs/physics_extensions.md Sec. 1).

The paper's Eq. 5 switches the pressure force off in a step once the lift exceeds 5e-7 mm, and
the step's position then conditions the opening time (the plunger creeps off the seat with an
almost zero net force, so moving the step by 0.5 um moves full opening by 0.13 ms).

Physically the force is the rail-to-face pressure difference on the seat area. Seated, the
face sees the manifold pressure p2; lifted, it sees the pressure p_m between the seat curtain
and the nozzle, which the two restrictions in series fix (:class:`flow.SeriesFlow`):

    F_p(x) = A_seat (p1 - p_m(x)),   p_m(0) = p2,  p_m rising with the curtain area

F_p(0) is the paper's identified seat force exactly; the recovery scale is the lift at which
the curtain passes as much as the nozzle, C_n A_n / (C_s pi d_seat) = 0.43 mm here, so no
threshold enters. F_p acts on the way down too (it grows as the plunger nears the seat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from injector_sim.model.elements.flow import SeriesFlow, SeriesFlowCurve
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable


def paper_seat_pressure_force_n(x_m: float, seated_force_n: float) -> float:
    """Eq. 5 as the paper states it: the seated force at x <= 0, zero once lifted."""
    return seated_force_n if x_m <= 0.0 else 0.0


@jitable
def face_force_n(seat_area_m2: float, inlet_pressure_pa: float, face_pressure_pa: float
                 ) -> float:
    """A_seat (p1 - p_m): the lifted plunger's closing pressure force."""
    return seat_area_m2 * (inlet_pressure_pa - face_pressure_pa)


@dataclass(frozen=True)
class SeatForce:
    """Closing force of the gas on the plunger: Eq. 5 (disabled) or A_seat (p1 - p_m(x))."""

    enabled: bool
    seat_area_m2: float
    flow: SeriesFlow
    curve: SeriesFlowCurve | None = None
    """When set, p_m comes from this table (the hot path) instead of the root search."""

    @classmethod
    def from_params(cls, p: InjectorParams, enabled: bool | None = None, *,
                    tabulated: bool = False) -> SeatForce:
        if enabled is None:
            enabled = p.model == 'extended' and p.seat_force_model != 'paper'
        flow = SeriesFlow.from_params(p)
        curve = SeriesFlowCurve.build(flow, p.stroke_m) if tabulated and enabled else None
        return cls(enabled, p.seat_area_m2, flow, curve)

    @property
    def seated_force_n(self) -> float:
        """A_seat (p1 - p2): the paper's (identified) Eq. 5 value, the same expression as
        ``InjectorParams.seat_pressure_force_n``."""
        return self.seat_area_m2 * (self.flow.inlet_pressure_pa - self.flow.outlet_pressure_pa)

    def force_n(self, x_m: float) -> float:
        """Closing pressure force at lift ``x_m`` (positive towards the seat), as a function of
        the lift alone: Eq. 5 (disabled) or A_seat (p1 - p_m(x))."""
        if not self.enabled:
            return paper_seat_pressure_force_n(x_m, self.seated_force_n)
        if x_m <= 0.0:
            return self.seated_force_n
        pm = (self.curve.face_pressure_pa(x_m) if self.curve is not None
              else self.flow.intermediate_pressure_pa(x_m))
        return face_force_n(self.seat_area_m2, self.flow.inlet_pressure_pa, pm)

    def moving_force_n(self, x_m: float) -> float:
        """The force while MOVING. Disabled: zero, also at x = 0 (the stepper's MOVING mode,
        physics.moving_acceleration_m_per_s2, has no F_p: the step is at lift-off). Enabled:
        :meth:`force_n`, continuous through x = 0."""
        if not self.enabled:
            return 0.0
        return self.force_n(x_m)

    @property
    def recovery_lift_m(self) -> float:
        """Lift at which the seat curtain's C_d area equals the nozzle's: the scale over which
        the face pressure recovers (a property of the geometry, not a threshold)."""
        f = self.flow
        return (f.nozzle_discharge_coefficient * f.nozzle_area_m2
                / (f.seat_discharge_coefficient * math.pi * f.seat_diameter_m))
