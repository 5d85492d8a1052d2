"""Coil resistance: Table 1 at 20 C, copper's 0.393 %/K around it."""

import dataclasses

import pytest

from injector_sim.model.elements.coil import CoilResistance, copper_resistance_ohm
from injector_sim.model.params import InjectorParams

P = InjectorParams()


def test_at_the_reference_temperature_the_resistance_is_the_papers_bit_for_bit():
    assert CoilResistance.from_params(P, True).resistance_ohm == P.coil_resistance_ohm
    assert copper_resistance_ohm(3.0, 293.15, 293.15, 3.93e-3) == 3.0


def test_disabled_ignores_the_temperature():
    hot = dataclasses.replace(P, coil_temperature_k=373.15)
    assert CoilResistance.from_params(hot).resistance_ohm == P.coil_resistance_ohm


@pytest.mark.parametrize(('celsius', 'ohm'), [(-20.0, 2.5284), (80.0, 3.7074), (120.0, 4.179)])
def test_copper_temperature_coefficient(celsius, ohm):
    hot = dataclasses.replace(P, coil_temperature_k=273.15 + celsius)
    assert CoilResistance.from_params(hot, True).resistance_ohm == pytest.approx(ohm, abs=1e-4)
