"""The coil and magnetic circuit of the extended model behind one interface over the
electrical state ``q``: (I,) with the paper's magnetics, (Phi,) with the reluctance network
without eddy currents (I = V_m(Phi, x) / N), (I, Phi) with eddy currents.

Shared by the extended stepper (:mod:`injector_sim.model.automaton.extended_stepper`) and the scipy
reference (:mod:`injector_sim.analysis.extended_reference`). The equations are the
:func:`~injector_sim.model.solver.jit.jitable` functions below, on the kind code and plain
numbers, so
the compiled extended model (:mod:`~injector_sim.model.solver.extended_kernels`) runs them too.
"""

from __future__ import annotations

from injector_sim.model.elements import physics
from injector_sim.model.elements.magnetics import (
    CircuitParams,
    MagneticCircuit,
    PaperMagnetics,
    circuit_current_a,
    circuit_eddy_derivatives,
    circuit_eddy_loss_w,
    circuit_force_n,
    circuit_mmf_a,
    circuit_static_derivatives,
)
from injector_sim.model.extensions import Extensions
from injector_sim.model.params import InjectorParams
from injector_sim.model.solver.jit import jitable

PAPER, STATIC, EDDY = 0, 1, 2
"""Kind codes: the paper's magnetics (q = (I,)), the network without (q = (Phi,)) and with
eddy currents (q = (I, Phi))."""
KINDS = ('paper', 'static', 'eddy')


@jitable
def electrical_current(kind: int, q0: float, x_m: float, c: CircuitParams) -> float:
    """Coil current of the state whose first component is ``q0``."""
    if kind == STATIC:
        return circuit_current_a(q0, x_m, c)
    return q0


@jitable
def electrical_force(kind: int, q0: float, q_last: float, x_m: float, p,
                     c: CircuitParams) -> float:
    """F_e: Eq. 6 on the current (paper) or the Maxwell pull of the main flux (last entry)."""
    if kind == PAPER:
        return physics.electromagnetic_force_n(q0, x_m, p)
    return circuit_force_n(q_last, c.pole_area_m2)


@jitable
def electrical_derivative(kind: int, q0: float, q1: float, u: float, x_m: float, v: float,
                          open_coil: bool, resistance_ohm: float, p, c: CircuitParams
                          ) -> tuple[float, float]:
    """dq/dt (second entry 0 for the one-component kinds) at coil voltage ``u``; ``p`` holds
    the paper's inductance parameters under :mod:`physics`' names."""
    r = resistance_ohm
    if kind == PAPER:
        if open_coil:
            return 0.0, 0.0
        gradient = physics.inductance_gradient_h_per_m(x_m, p)
        return (u - r * q0 - gradient * v * q0) / physics.inductance_h(x_m, p), 0.0
    if kind == STATIC:
        if open_coil:
            return 0.0, 0.0
        return circuit_static_derivatives(u, r, q0, x_m, v, c)[2], 0.0
    if open_coil:  # no coil current: the eddy currents alone carry the flux change
        return 0.0, -circuit_mmf_a(q1, x_m, c) / c.eddy_conductance_s
    return circuit_eddy_derivatives(u, r, q0, q1, x_m, c)


@jitable
def electrical_eddy_power_w(kind: int, dq1: float, c: CircuitParams) -> float:
    """G (dPhi/dt)^2 with eddy currents, else 0."""
    if kind == EDDY:
        return circuit_eddy_loss_w(dq1, c.eddy_conductance_s)
    return 0.0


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
        self.code = KINDS.index(self.kind)
        self.circuit: CircuitParams | None = self.m.jit_params \
            if isinstance(self.m, MagneticCircuit) else None

    def current(self, q, x: float) -> float:
        return electrical_current(self.code, q[0], x, self.circuit)

    def peak_current(self, states) -> float:
        """The largest coil current over full state vectors ``states`` (non-empty)."""
        if self.code != STATIC:
            return max([y[0] for y in states])
        n = self.size
        return max([self.current(y, y[n]) for y in states])

    def force(self, q, x: float) -> float:
        return electrical_force(self.code, q[0], q[-1], x, self.p, self.circuit)

    def energy(self, q, x: float) -> float:
        if self.kind == 'paper':
            return physics.magnetic_energy_j(q[0], x, self.p)
        return self.m.stored_energy_j(self.current(q, x), q[-1], x)

    def derivative(self, q, u: float, x: float, v: float, open_coil: bool) -> list[float]:
        d0, d1 = electrical_derivative(self.code, q[0], q[1] if self.size == 2 else 0.0, u, x,
                                       v, open_coil, self.resistance_ohm, self.p, self.circuit)
        return [d0, d1] if self.size == 2 else [d0]

    def cut(self, q) -> list[float]:
        """State after the coil current is cut at once (collapse; diode blocking at zero)."""
        if self.kind == 'eddy':
            return [0.0, q[1]]
        return [0.0] * self.size

    def eddy_power(self, dq) -> float:
        return electrical_eddy_power_w(self.code, dq[1], self.circuit) \
            if self.size == 2 else 0.0
