"""Coil resistance versus winding temperature (extension, docs/physics_extensions.md Sec. 4).

The paper takes R = 3 ohm (Table 1) independent of temperature (Sec. 3, third simplification).
Copper's resistance is linear in temperature near room temperature:

    R(T) = R_ref (1 + alpha (T - T_ref)),  alpha = 3.93e-3 1/K at T_ref = 20 C (IEC 60028)

so a coil at 100 C has 31 % more resistance than on the bench: less current, later breakaway.
"""

from __future__ import annotations

from dataclasses import dataclass

from injector_sim.model.params import InjectorParams


def copper_resistance_ohm(resistance_at_reference_ohm: float, temperature_k: float,
                          reference_temperature_k: float, coefficient_per_k: float) -> float:
    """R_ref (1 + alpha (T - T_ref)); exactly R_ref at T = T_ref (alpha * 0.0 adds nothing)."""
    return resistance_at_reference_ohm * (
        1.0 + coefficient_per_k * (temperature_k - reference_temperature_k))


@dataclass(frozen=True)
class CoilResistance:
    """The coil resistance the model uses: Table 1's when disabled, copper's R(T) when enabled."""

    enabled: bool
    resistance_at_reference_ohm: float
    temperature_k: float
    reference_temperature_k: float
    coefficient_per_k: float

    @classmethod
    def from_params(cls, p: InjectorParams, enabled: bool | None = None) -> CoilResistance:
        if enabled is None:
            enabled = p.model == 'extended' and p.coil_resistance_model != 'paper'
        return cls(enabled, p.coil_resistance_ohm, p.coil_temperature_k,
                   p.coil_reference_temperature_k, p.coil_temperature_coefficient_per_k)

    @property
    def resistance_ohm(self) -> float:
        if not self.enabled:
            return self.resistance_at_reference_ohm
        return copper_resistance_ohm(self.resistance_at_reference_ohm, self.temperature_k,
                                     self.reference_temperature_k, self.coefficient_per_k)
