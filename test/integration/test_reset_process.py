"""``~/reset`` (std_srvs/Trigger) end to end: the installed node as its own process, the service
called over DDS while a pulse is in progress.

What load cannot break is asserted: the call succeeds; the report in progress comes out cut
(with the counters it had); the first status after the call has every counter and the mass
total cleared and the model seated.
"""

from __future__ import annotations

import time

import pytest

pytest.importorskip('rclpy')

from std_srvs.srv import Trigger  # noqa: E402

from injector_sim.serving.injector import COUNTERS  # noqa: E402
from injector_sim.testing import virtual_injectors  # noqa: E402, F401  (the fixture)

pytestmark = pytest.mark.integration


def test_reset_over_dds_cuts_the_pulse_and_clears_the_status(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = virtual_injectors(['inj1', 'inj2'], env=ros_env,
                            command=[str(installed_ws / 'lib' / 'injector_sim' / 'node')])
    client = rig.node.create_client(Trigger, rig.node_fqn + '/reset')
    assert rig.wait_for(client.service_is_ready, 60.0), 'no ~/reset service'
    since_ns = rig.now_ns()
    for _ in range(3):
        sent_ns = rig.now_ns()
        rig.command('inj1', 0.004)
        rig.wait_reports(1, 'inj1', timeout_s=60.0, since_stamp_ns=sent_ns)
    rig.command('inj2', 0.004)
    before = rig.wait_reports(3, 'inj1', timeout_s=60.0, since_stamp_ns=since_ns)
    rig.wait_reports(1, 'inj2', timeout_s=60.0, since_stamp_ns=since_ns)
    rig.gate('inj1', True)  # a pulse in progress (on until the gate goes off)
    assert rig.wait_for(lambda: rig.statuses('inj1')[-1].values['mode'] == 'open', 60.0)
    status = rig.statuses('inj1')[-1].values
    assert float(status['injected_mass_total_kg']) > 0.0 and int(status['commands']) >= 3
    gate_on_ns = rig.now_ns()

    future = client.call_async(Trigger.Request())
    assert rig.wait_for(future.done, 60.0), 'no answer from ~/reset'
    called = time.monotonic()
    response = future.result()
    assert response.success, response.message

    (cut,) = rig.wait_reports(1, 'inj1', timeout_s=60.0,
                              since_stamp_ns=before[-1].start_stamp_ns)
    assert 'report cut by a reset' in cut.warnings
    assert cut.start_stamp_ns < gate_on_ns + 10**9 and cut.full_open_s is not None
    assert cut.counters['commands'] >= 3, 'issued with the counters it had'
    for name in ('inj1', 'inj2'):
        assert rig.wait_for(lambda name=name: any(
            s.t > called for s in rig.statuses(name)), 60.0), f'no status of {name}'
        values = next(s for s in rig.statuses(name) if s.t > called).values
        assert values['mode'] == 'seated' and values['gate'] == 'False'
        assert float(values['injected_mass_total_kg']) == 0.0
        counters = {k: int(values[k]) for k in COUNTERS if k != 'samples'}
        assert set(counters.values()) == {0}, counters
    sent_ns = rig.now_ns()
    rig.command('inj1', 0.004)
    (after,) = rig.wait_reports(1, 'inj1', timeout_s=60.0, since_stamp_ns=sent_ns)
    assert after.warnings == '' and after.counters['commands'] == 1
