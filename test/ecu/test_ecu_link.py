"""The ECU's awareness of its link (no ROS): unconfirmed injections, the rolling horizon, the
watch on a serving node, the lost and late warnings and status problems of a cylinder."""

from injector_sim.ecu.accounting import CommandLedger
from injector_sim.ecu.controller import FaultDetector, InjectorCharacteristic
from injector_sim.ecu.cylinder import Cylinder
from injector_sim.ecu.link import (
    IDLE_SILENCE_NS,
    MIN_COPIES,
    NodeWatch,
    PlannedInjection,
    RollingHorizon,
)

MS = 1_000_000


def cylinder() -> Cylinder:
    return Cylinder(1, '/injector/inj1', InjectorCharacteristic(), FaultDetector())


def accounted(ledger: CommandLedger) -> bool:
    return ledger.commands == ledger.matched + ledger.missing_reports + len(ledger.pending)


def test_an_injection_without_its_report_is_unconfirmed_after_the_timeout_until_it_comes():
    ledger = CommandLedger()
    ledger.sent(100 * MS, 0.005, 1e-5)
    ledger.sent(115 * MS, 0.005, 1e-5)
    timeout_ns = 250 * MS
    assert ledger.overdue(355 * MS, timeout_ns) == 0, 'the first ends at 105 ms'
    assert ledger.overdue(356 * MS, timeout_ns) == 1
    assert ledger.overdue(400 * MS, timeout_ns) == 2
    assert ledger.report(100 * MS, 0.005, 0.0) is not None, 'a late report still counts'
    assert ledger.overdue(400 * MS, timeout_ns) == 1 and accounted(ledger)
    ledger.sent(130 * MS, 0.005, 1e-5)
    ledger.report(130 * MS, 0.005, 0.0)  # the one at 115 ms never came: given up
    assert ledger.missing_reports == 1 and ledger.overdue(10**12, timeout_ns) == 0
    assert accounted(ledger) and ledger.matched == 2


def test_the_rolling_horizon_repeats_each_injection_until_it_starts_and_at_least_thrice():
    horizon = RollingHorizon()
    period_ns = 20 * MS
    horizon.plan(PlannedInjection(100 * MS, 'inj1', 0.004))
    assert [p.intended_ns for p in horizon.to_send(0, period_ns)] == [100 * MS]
    assert horizon.to_send(10 * MS, period_ns) == [], 'sent 10 ms ago'
    horizon.plan(PlannedInjection(115 * MS, 'inj2', 0.004))
    assert len(horizon.to_send(15 * MS, period_ns)) == 2, 'a new one: at once'
    assert [p.joint for p in horizon.first_sent] == ['inj2']
    assert len(horizon.to_send(35 * MS, period_ns)) == 2, 'again after the period'
    assert horizon.first_sent == []
    assert [p.joint for p in horizon.to_send(100 * MS, period_ns)] == ['inj2'], 'started'
    assert horizon.to_send(200 * MS, period_ns) == [] and not horizon.planned
    late = PlannedInjection(299 * MS, 'inj1', 0.004)
    horizon.plan(late)  # planned too late: still sent in MIN_COPIES messages, then dropped
    sends = [horizon.to_send(t * MS, period_ns) for t in range(300, 400, 10)]
    assert sum(late in sent for sent in sends) == MIN_COPIES and not horizon.planned
    assert (horizon.messages, horizon.copies) == (4 + MIN_COPIES, 6 + MIN_COPIES)


def test_a_node_owing_reports_is_silent_after_the_timeout_and_answers_again():
    watch = NodeWatch('/injector', last_heard_ns=0, timeout_ns=250 * MS)
    assert not watch.check(200 * MS, owes_reports=True)
    assert not watch.check(300 * MS, owes_reports=False), 'nothing owed: the idle timeout'
    assert watch.check(300 * MS, owes_reports=True)
    assert not watch.check(400 * MS, owes_reports=True), 'said once'
    assert watch.silent_for_ns(1000 * MS) == 1000 * MS
    assert watch.heard(1500 * MS) == 1500 * MS and watch.silent_since_ns is None
    assert watch.heard(1600 * MS) is None
    assert watch.check(1600 * MS + IDLE_SILENCE_NS + 1, owes_reports=False)
    assert watch.silences == 2


def test_a_cylinder_warns_of_lost_and_late_injections_rate_limited_and_in_its_status():
    c = cylinder()
    for k in range(3):
        c.ledger.sent((100 + 60 * k) * MS, 0.004, 1e-5)
    assert c.lost_late_warning(0.0, 0.25) is None and c.link_problems() == ''
    c.unconfirmed = c.ledger.overdue(450 * MS, 250 * MS)
    assert c.unconfirmed == 2
    warning = c.lost_late_warning(0.45, 0.25)
    assert warning.startswith('cylinder 1 (/injector/inj1): 2 injection(s) without a pulse')
    c.ledger.report(220 * MS + 3 * MS, 0.004, 0.003)  # the third, late; the first two lost
    c.unconfirmed = c.ledger.overdue(700 * MS, 250 * MS)
    assert (c.ledger.missing_reports, c.unconfirmed, c.ledger.late) == (2, 0, 1)
    assert c.lost_late_warning(0.7, 0.25) is None, 'one warning a second'
    assert 'started late (up to 3.000 ms' in c.lost_late_warning(1.7, 0.25)
    assert c.link_problems() == ('2 lost or unconfirmed since the last status, '
                                 '1 late since the last status')
    c.mark_status()
    assert c.link_problems() == '' and c.lost_late_warning(5.0, 0.25) is None
    values = c.status_values()
    assert (values['commands'], values['matched_reports'], values['missing_reports'],
            values['awaiting_reports'], values['unconfirmed']) == (3, 1, 2, 0, 0)


def test_a_long_horizon_sends_the_new_and_the_nearest_injections_each_in_several_copies():
    """6000 rpm, 4 cylinders (one injection every 5 ms) planned 200 ms ahead: 40 waiting, but
    a message carries the newly planned one and the nearest others, at most
    MAX_INJECTIONS_PER_MESSAGE (one datagram); each still goes out at planning and in at
    least MIN_COPIES messages, the first of them before its start."""
    from injector_sim.ecu.link import MAX_INJECTIONS_PER_MESSAGE

    horizon = RollingHorizon()
    copies: dict[int, list[int]] = {}
    for k in range(200):
        now_ns = k * 5 * MS
        injection = PlannedInjection(now_ns + 200 * MS, 'inj1', 0.003)
        horizon.plan(injection)
        sent = horizon.to_send(now_ns, 20 * MS)
        assert injection in sent and len(sent) <= MAX_INJECTIONS_PER_MESSAGE
        for p in sent:
            copies.setdefault(p.intended_ns, []).append(now_ns)
    for intended_ns, when in copies.items():
        if intended_ns <= 150 * 5 * MS:  # planned and started within the run
            assert len(when) >= MIN_COPIES, (intended_ns, when)
            assert sum(t < intended_ns for t in when) >= MIN_COPIES, (intended_ns, when)
