"""The coil and magnetic circuit of the extended model behind one interface over the
electrical state ``q``: (I,) with the paper's magnetics, (Phi,) with the reluctance network
without eddy currents (I = V_m(Phi, x) / N), (I, Phi) with eddy currents.

Shared by the extended stepper (:mod:`injector_sim.model.extended_stepper`) and the scipy
reference (:mod:`injector_sim.analysis.extended_reference`).
"""

from __future__ import annotations

from injector_sim.model import physics
from injector_sim.model.extensions import Extensions
from injector_sim.model.magnetics import MagneticCircuit, PaperMagnetics
from injector_sim.model.params import InjectorParams


class Electrical:
    """The coil and magnetic circuit behind one interface over the state ``q``."""

    def __init__(self, ext: Extensions, p: InjectorParams) -> None:
        self.m = ext.magnetics
        self.p = p
        self.resistance_ohm = ext.coil_resistance.resistance_ohm
        if isinstance(self.m, PaperMagnetics):
            self.kind, self.size = 'paper', 1
        elif self.m.has_eddy_currents:
            self.kind, self.size = 'eddy', 2
        else:
            self.kind, self.size = 'static', 1

    def current(self, q, x: float) -> float:
        if self.kind == 'static':
            return self.m.current_a(q[0], x)
        return q[0]

    def force(self, q, x: float) -> float:
        if self.kind == 'paper':
            return physics.electromagnetic_force_n(q[0], x, self.p)
        return self.m.force_n(q[-1])

    def energy(self, q, x: float) -> float:
        if self.kind == 'paper':
            return physics.magnetic_energy_j(q[0], x, self.p)
        return self.m.stored_energy_j(self.current(q, x), q[-1], x)

    def derivative(self, q, u: float, x: float, v: float, open_coil: bool) -> list[float]:
        r = self.resistance_ohm
        if self.kind == 'paper':
            if open_coil:
                return [0.0]
            gradient = physics.inductance_gradient_h_per_m(x, self.p)
            return [(u - r * q[0] - gradient * v * q[0]) / physics.inductance_h(x, self.p)]
        m: MagneticCircuit = self.m
        if self.kind == 'static':
            if open_coil:
                return [0.0]
            return [m.static_derivatives(u, r, q[0], x, v)[2]]
        if open_coil:  # no coil current: the eddy currents alone carry the flux change
            return [0.0, -m.mmf_a(q[1], x) / m.eddy_conductance_s]
        return list(m.eddy_derivatives(u, r, q[0], q[1], x))

    def cut(self, q) -> list[float]:
        """State after the coil current is cut at once (collapse; diode blocking at zero)."""
        if self.kind == 'eddy':
            return [0.0, q[1]]
        return [0.0] * self.size

    def eddy_power(self, dq) -> float:
        return self.m.eddy_loss_w(dq[1]) if self.kind == 'eddy' else 0.0
