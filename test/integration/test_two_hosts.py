"""Two hosts made by the test itself (injector_sim.ros.two_hosts): two network namespaces
(``ip netns``) joined by a veth pair, addressed in 192.0.2.0/24 only, SUBNET discovery inside
them only. The node serving 4 injectors on host A; the ECU demo and the recorder on host B;
random loss on the veth each way (nftables ``numgen random``) of 0, 5 and 20 %.

What load cannot break is asserted: every injection the ECU sent is accounted for on both sides
of the link, as read back from the recorder's bag. The node's outputs run at 200 Hz here (the
accounting does not depend on the sample rate; 1 kHz across the link costs the shared CI
machine a core): ``python -m injector_sim two-hosts`` measures the 1 kHz case
(docs/multi_machine.md). Needs root for the namespaces (skipped with the reason otherwise) and
nft for the loss (scripts/bootstrap.sh installs nftables and iproute2 as root).
"""

from __future__ import annotations

import ipaddress
from pathlib import Path

import pytest

from injector_sim.ros import two_hosts

pytestmark = pytest.mark.integration

LOSSES_PERCENT = (0.0, 5.0, 20.0)
INJECTION_S = 8.0
PUBLISH_RATE_HZ = 200.0
LINK = ipaddress.ip_network('192.0.2.0/24')


@pytest.fixture(scope='module')
def namespaces_possible() -> None:
    reason = two_hosts.unavailable_reason()
    if reason is not None:
        pytest.skip(f'two hosts cannot be made on this machine: {reason}')


@pytest.fixture(scope='module')
def runs(namespaces_possible, installed_ws, make_ros_env, tmp_path_factory):
    """One run per loss level, made once for the tests of this module (cached)."""
    env = make_ros_env(installed_ws)
    made: dict[float, two_hosts.TwoHostRun] = {}

    def run_at(loss_percent: float) -> two_hosts.TwoHostRun:
        if loss_percent > 0.0 and (reason := two_hosts.loss_unavailable_reason()) is not None:
            pytest.skip(reason)
        if loss_percent not in made:
            out = tmp_path_factory.mktemp(f'two_hosts_{loss_percent:g}pct')
            run = made[loss_percent] = two_hosts.run_two_hosts(
                installed_ws, out, env, int(env['ROS_DOMAIN_ID']), loss_percent=loss_percent,
                seconds=INJECTION_S, publish_rate_hz=PUBLISH_RATE_HZ)
            fates = run.accounting() if run.cylinders else {}
            print(f'\ntwo hosts, {loss_percent:g} % loss: {fates}; link {run.link}; drain '
                  f'{run.drain}; recorder {run.recorder}')
        return made[loss_percent]

    return run_at


def _log_tails(run: two_hosts.TwoHostRun) -> str:
    parts = []
    for log in sorted(Path(run.logs).glob('*.log')):
        lines = log.read_text(errors='replace').splitlines()
        parts.append(f'--- {log.name}\n' + '\n'.join(lines[-15:]))
    return '\n'.join(parts)


def _assert_hosts_are_closed(run: two_hosts.TwoHostRun) -> None:
    """Each host routes 192.0.2.0/24 on its veth and nothing else (its loopback aside)."""
    for routes in run.routes:
        main = [r for r in routes if not r.startswith(('local ', 'broadcast ', 'multicast ',
                                                       'fe80::', 'anycast '))]
        assert len(main) == 1 and main[0].startswith(f'{LINK} dev isv'), routes
        for route in routes:
            for word in route.split():
                try:
                    address = ipaddress.ip_address(word)
                except ValueError:
                    continue
                assert address in LINK or address.is_loopback, route


def _loss_ids(loss_percent: float) -> str:
    return f'{loss_percent:g}pct_loss'


@pytest.mark.parametrize('loss_percent', LOSSES_PERCENT, ids=_loss_ids)
def test_both_sides_of_a_lossy_link_count_every_injection(runs, loss_percent):
    """The bench runs across the link, the loss is what was asked for, and each side's books
    balance: the node executed, merged or rejected each injection it received, counted; the
    ECU matched each report to its command by intended start and counted what it missed."""
    run = runs(loss_percent)
    _assert_hosts_are_closed(run)
    assert run.started, _log_tails(run)
    assert all(code == 0 for code in run.exit_codes.values()), (run.exit_codes, _log_tails(run))
    if loss_percent > 0.0:
        for direction in run.link:  # thousands of datagrams: the share is within a factor 2
            assert direction['sent'] > 500, run.link
            assert 0.5 * loss_percent < 100 * direction['dropped'] / direction['sent'] \
                < 2.0 * loss_percent, run.link
    assert len(run.cylinders) == 4
    for row in run.cylinders:
        assert row['ecu_status_ns'] is not None and row['node_status_ns'] is not None, row
        assert row['node_status_ns'] > row['ecu_status_ns'], row  # the node's word after the ECU's
        fate = two_hosts.injection_fates(row)
        assert fate['sent'] > 0 and fate['received'] > 0, row
        assert row['pending_scheduled'] == 0 and fate['node_unaccounted'] == 0, (fate, row)
        assert row['unmatched_reports'] == 0 and fate['pending'] >= 0, (fate, row)
        assert fate['matched'] <= fate['executed'] + fate['merged'], (fate, row)


@pytest.mark.parametrize('loss_percent', LOSSES_PERCENT, ids=_loss_ids)
def test_no_injection_sent_across_a_lossy_link_is_lost(runs, loss_percent):
    """Every injection the ECU sent reached the node and is executed or accounted for: each
    report matched by the ECU to its intended start, and what the ECU missed the node merged
    or rejected (counted). The ECU starts only once the node said it matched the ECU's
    schedule publisher, and each injection travels in several best-effort messages."""
    run = runs(loss_percent)
    assert run.started and run.cylinders, _log_tails(run)
    for row in run.cylinders:
        fate = two_hosts.injection_fates(row)
        assert fate['never_reached'] == 0, (fate, row)
        # An injection the node merged into the pulse before it gets no report of its own: the
        # ECU counts it missing once a later report comes, and it stays pending when it was the
        # last one sent (seen once at 0 % loss on a loaded machine). Either way the node counted
        # it: nothing the ECU has no report for is unaccounted on the node's side.
        unanswered = fate['missing'] + fate['pending']
        assert unanswered <= fate['merged'] + fate['rejected'] + fate['dropped'], (fate, row)
