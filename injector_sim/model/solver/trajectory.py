"""MOVING trajectories: the knots of one integrated phase, the mass along them, and their cache.

A trajectory is integrated in time ``tau`` relative to its entry and without regard to the drive
schedule, so it depends only on its switch level and entry state (I, x, v). That makes it
memoisable: :class:`TrajectoryCache` keeps the recent ones, and the steady-state segments of a
pulse train are integrated once and replayed. Integration itself is the model's job
(:meth:`injector_sim.model.automaton.stepper.InjectorModel.extend`); this module only stores and
reads.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import OrderedDict
from operator import itemgetter
from typing import NamedTuple

from injector_sim.model.elements.flow import FlowCurve, flow_at
from injector_sim.model.solver.integrator import hermite, hermite_integral
from injector_sim.model.solver.jit import jitable


class Knot(NamedTuple):
    """End point of one accepted integration step, with the step size proposed after it."""

    tau_s: float
    """Time since the trajectory's entry."""
    current_a: float
    lift_m: float
    velocity_m_per_s: float
    current_rate_a_per_s: float
    """dI/dt (Eq. 7)."""
    acceleration_m_per_s2: float
    """dv/dt (Eq. 8)."""
    next_step_s: float
    """Step size the error control proposes from here."""


class TrajectoryExit(NamedTuple):
    """Where a trajectory ends by itself: a guard crossing located on a step's interpolant."""

    tau_s: float
    kind: str
    """Which guard: one of the stepper's ``EXIT_*`` names."""
    current_a: float
    lift_m: float
    velocity_m_per_s: float


_tau_s = itemgetter(0)


def knot_index(knots: list[Knot], tau_s: float) -> int:
    """Index of the last knot at or before ``tau_s`` (0 if ``tau_s`` precedes them all)."""
    k = bisect_right(knots, tau_s, key=_tau_s) - 1
    return k if k > 0 else 0


class Trajectory:
    """Edge-free MOVING knots from one entry state, the injected mass from the entry to each
    knot, and the exit once integration has found it."""

    __slots__ = ('level', 'knots', 'mass_kg', 'exit', 'peaks')

    def __init__(self, level: int, entry: tuple[float, float, float], h0_s: float,
                 derivative: tuple[float, float]) -> None:
        self.level = level
        self.knots: list[Knot] = [Knot(0.0, *entry, *derivative, h0_s)]
        self.mass_kg: list[float] = [0.0]
        self.exit: TrajectoryExit | None = None
        self.peaks: tuple[float, float] | None = None
        """(current in A, lift in m) maxima up to the exit, once asked for."""

    def peaks_until(self, tau_s: float) -> tuple[float, float]:
        """Highest knot current (A) and lift (m) at or before ``tau_s``; memoised for the exit,
        which a replayed trajectory reaches on every pulse."""
        at_exit = self.exit is not None and tau_s == self.exit.tau_s
        if at_exit and self.peaks is not None:
            return self.peaks
        knots = self.knots[:knot_index(self.knots, tau_s) + 1]
        peaks = (max(k.current_a for k in knots), max(k.lift_m for k in knots))
        if at_exit:
            self.peaks = peaks
        return peaks


_GAUSS_NODES = (0.5 - 0.5 * math.sqrt(3 / 5), 0.5, 0.5 + 0.5 * math.sqrt(3 / 5))
_GAUSS_WEIGHTS = (5 / 18, 8 / 18, 5 / 18)


@jitable
def step_mass_kg(curve: FlowCurve, x0: float, v0: float, x1: float, v1: float, h: float,
                 s: float) -> float:
    """Mass through the seat over the first fraction ``s`` of a step: exact while the curtain
    limits the flow (linear in lift), 3-point Gauss-Legendre where the nozzle caps it.

    ``curve`` is anything with the :class:`FlowCurve` fields (the kernels pass their
    parameter tuple)."""
    if s <= 0.0:
        return 0.0
    per_lift, cap = curve.per_lift_kg_per_s_m, curve.max_kg_per_s
    if per_lift * max(x0, x1) <= cap:
        return per_lift * hermite_integral(x0, v0, x1, v1, h, s)
    (u0, u1, u2), (w0, w1, w2) = _GAUSS_NODES, _GAUSS_WEIGHTS
    return h * s * (w0 * flow_at(per_lift, cap, hermite(x0, v0, x1, v1, h, s * u0))
                    + w1 * flow_at(per_lift, cap, hermite(x0, v0, x1, v1, h, s * u1))
                    + w2 * flow_at(per_lift, cap, hermite(x0, v0, x1, v1, h, s * u2)))


CacheKey = tuple[int, float, float, float]
"""(switch level, I, x, v) at the trajectory's entry."""


class TrajectoryCache:
    """Least-recently-used memo of trajectories by entry; ``size`` 0 stores nothing."""

    __slots__ = ('size', 'hits', 'misses', '_entries')

    def __init__(self, size: int) -> None:
        self.size = size
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[CacheKey, Trajectory] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, key: CacheKey) -> Trajectory | None:
        """The stored trajectory for ``key`` (now the most recent), or None; counts either."""
        cached = self._entries.get(key)
        if cached is None:
            self.misses += 1
            return None
        self._entries.move_to_end(key)
        self.hits += 1
        return cached

    def put(self, key: CacheKey, trajectory: Trajectory) -> None:
        """Store ``trajectory``, dropping the least recently used one beyond ``size``."""
        if self.size:
            self._entries[key] = trajectory
            if len(self._entries) > self.size:
                self._entries.popitem(last=False)
