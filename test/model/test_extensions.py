"""The extension set: resolution from the parameters, and every extension off = the paper."""

import pytest

from injector_sim.model.elements import flow, physics
from injector_sim.model.elements.contacts import SEAT, STOP, inelastic_impact
from injector_sim.model.elements.drivers import DriveCircuit
from injector_sim.model.elements.magnetics import MagneticCircuit, PaperMagnetics
from injector_sim.model.extensions import EXTENSION_NAMES, Extensions, enabled_extensions
from injector_sim.model.params import InjectorParams

P = InjectorParams()


def test_the_paper_model_enables_nothing():
    assert enabled_extensions(P) == frozenset()
    assert enabled_extensions(P, True) == frozenset(EXTENSION_NAMES)
    assert enabled_extensions(P, {'contacts'}) == {'contacts'}
    with pytest.raises(ValueError, match='unknown extension'):
        enabled_extensions(P, {'magic'})


def test_every_extension_off_is_the_paper_bit_for_bit():
    ext = Extensions.from_params(P, False)
    assert isinstance(ext.magnetics, PaperMagnetics) and ext.drive == DriveCircuit.from_params(P)
    assert ext.coil_resistance.resistance_ohm == P.coil_resistance_ohm
    assert ext.series_flow is None
    curve = flow.flow_curve(P)
    for k in range(41):
        x = P.stroke_m * k / 40
        assert ext.mass_flow_kg_per_s(x, P) == curve.at(x)
        assert ext.seat_force.force_n(x) == (physics.seat_pressure_force_n(P) if x <= 0 else 0.0)
        for current in (0.5, 1.86, 4.0):
            assert ext.magnetics.force_at_current_n(current, x) == \
                physics.electromagnetic_force_n(current, x, P)
    for where, v in ((STOP, 0.83), (SEAT, -0.35)):
        assert ext.contacts.impact(where, v, 100.0, P.plunger_mass_kg) == inelastic_impact(
            v, P.plunger_mass_kg)


def test_every_extension_on_builds_the_extended_elements():
    ext = Extensions.from_params(P, True)
    assert isinstance(ext.magnetics, MagneticCircuit) and ext.magnetics.has_eddy_currents
    assert ext.drive.kind == 'drain_clamp' and ext.contacts.enabled
    assert ext.series_flow is not None and ext.seat_force.enabled
    assert ext.mass_flow_kg_per_s(P.stroke_m, P) < flow.static_flow_kg_per_s(P)
