"""Impacts: the paper's inelastic stop, restitution, capture (no Zeno sequence)."""

import dataclasses
import math

import pytest

from injector_sim.model.elements.contacts import (
    SEAT,
    STOP,
    Contact,
    Contacts,
    inelastic_impact,
)
from injector_sim.model.params import InjectorParams

P = InjectorParams()
M = P.plunger_mass_kg


def test_disabled_contacts_are_the_paper_inelastic_stop_whatever_the_coefficients():
    contacts = Contacts.from_params(dataclasses.replace(P, stop_restitution_coefficient=0.9))
    assert not contacts.enabled
    for where, v in ((STOP, 0.83), (SEAT, -0.35)):
        outcome = contacts.impact(where, v, 1000.0, M)
        assert outcome == inelastic_impact(v, M)
        assert outcome.velocity_m_per_s == 0.0 and outcome.captured
        assert outcome.dissipated_j == 0.5 * M * v * v


def test_zero_restitution_is_the_paper_stop_exactly():
    p = dataclasses.replace(P, seat_restitution_coefficient=0.0, stop_restitution_coefficient=0.0)
    contacts = Contacts.from_params(p, True)
    for where, v in ((STOP, 0.83), (SEAT, -0.35)):
        for into in (-100.0, 0.0, 2600.0):
            assert contacts.impact(where, v, into, M) == inelastic_impact(v, M)


def test_restitution_reverses_the_velocity_and_dissipates_the_rest():
    contacts = Contacts.from_params(P, True)
    e = P.stop_restitution_coefficient
    out = contacts.impact(STOP, 0.83, 2600.0, M)
    assert not out.captured and out.velocity_m_per_s == pytest.approx(-e * 0.83)
    assert out.dissipated_j == pytest.approx(0.5 * M * 0.83 ** 2 * (1 - e * e))
    out = contacts.impact(SEAT, -0.35, 336.0, M)
    assert not out.captured and out.velocity_m_per_s == pytest.approx(e * 0.35)


def test_capture_when_the_rebound_could_not_clear_the_capture_height():
    c = Contact(0.5, 1e-6)
    a = 2600.0
    limit = math.sqrt(2 * a * 1e-6)
    assert c.captures(0.99 * limit, a) and not c.captures(1.01 * limit, a)
    assert not c.captures(1e-9, -1.0)  # pulled away from the contact: it leaves
    assert c.captures(0.0, -1.0)  # at rest: the hold mode's condition decides


def test_a_bounce_sequence_ends_after_the_geometric_count():
    """Constant acceleration into the stop: rebounds e^k v0, captured once below sqrt(2 a h)."""
    contacts = Contacts.from_params(P, True)
    e, h, a, v = P.stop_restitution_coefficient, P.contact_capture_height_m, 2600.0, 0.83
    bounces = 0
    while True:
        out = contacts.impact(STOP, v, a, M)
        if out.captured:
            break
        bounces += 1
        v = -out.velocity_m_per_s  # ballistic flight returns at the same speed
    expected = math.ceil(math.log(e * 0.83 / math.sqrt(2 * a * h)) / math.log(1 / e))
    assert bounces == expected and bounces > 0
