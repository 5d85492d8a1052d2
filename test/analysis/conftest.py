"""Fixtures of the analysis room: a round trip costly enough to fit once per session."""

from __future__ import annotations

import pytest

from injector_sim.analysis.joint_study import round_trip
from injector_sim.model.params import InjectorParams


@pytest.fixture(scope='session')
def second_pressure_round_trip(tmp_path_factory):
    """The paper preset's first study truth fitted on its capture at 2 and 3 bar with its flow
    sheet: (truth, outcome). About 30 s."""
    return round_trip(InjectorParams(), 'coil_seat_spring_mass_moved',
                      tmp_path_factory.mktemp('round_trip'), added=('second-pressure',))
