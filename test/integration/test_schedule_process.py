"""``~/schedule`` end to end: the installed node as its own process, a JointTrajectory over DDS.

What machine load cannot break is asserted: an injection that arrived before its instant starts
exactly there (the report's start_stamp, on the node clock); one that arrived late starts at
once and says by how much (so start = intended + lateness, always); the horizon and the bound
reject and count. Whether an injection arrives in time depends on the transport: the margins
are generous (0.8 s) and the invariant holds either way.
"""

from __future__ import annotations

import time

import pytest

pytest.importorskip('rclpy')

from injector_sim.testing import virtual_injectors  # noqa: E402, F401  (the fixture)

pytestmark = pytest.mark.integration

MS = 1_000_000
US = 1_000
PARAMS = {'max_schedule_horizon_s': 2.0, 'max_scheduled': 20}


def start_rig(virtual_injectors, installed_ws, ros_env):  # noqa: F811
    return virtual_injectors(['inj1', 'inj2'], PARAMS, env=ros_env,
                             command=[str(installed_ws / 'lib' / 'injector_sim' / 'node')])


def test_scheduled_starts_are_the_intended_instants_and_late_ones_say_so(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = start_rig(virtual_injectors, installed_ws, ros_env)
    now_ns = rig.now_ns()
    reference_ns = now_ns + 800 * MS
    offsets_ns = [0, 20 * MS + 333, 40 * MS + 777_777]
    rig.schedule(reference_ns, [(o, [0.002, 0.0]) for o in offsets_ns])
    late_reference_ns = rig.now_ns() - 50 * MS
    rig.schedule(late_reference_ns, [(0, [0.0, 0.002])])
    on_time = rig.wait_reports(3, 'inj1', timeout_s=60.0, since_stamp_ns=now_ns)
    (late,) = rig.wait_reports(1, 'inj2', timeout_s=60.0, since_stamp_ns=now_ns)
    for report, offset_ns in zip(sorted(on_time, key=lambda r: r.start_stamp_ns), offsets_ns,
                                 strict=True):
        intended_ns = reference_ns + offset_ns
        assert report.lateness_s is not None
        assert abs(report.start_stamp_ns - (intended_ns + report.lateness_s * 1e9)) <= US
        if report.lateness_s == 0.0:  # arrived in time (0.8 s ahead: practically always)
            assert abs(report.start_stamp_ns - intended_ns) <= US
        assert report.width_s == pytest.approx(0.002, abs=1e-9)
        assert report.supply_voltage_v == 12.0 and len(report.params_id) == 8
    assert any(r.lateness_s == 0.0 for r in on_time), 'none of them arrived 0.8 s early'
    assert late.lateness_s >= 0.05
    assert abs(late.start_stamp_ns - (late_reference_ns + late.lateness_s * 1e9)) <= US
    signals = rig.record('inj1', 'signals')
    assert rig.record('inj1', 'joint_state') is rig.record('inj1', 'joint_states')
    assert rig.wait_for(lambda: len(signals.values) > 10, 60.0)
    counters = rig.counters('inj2', fresh_after=time.monotonic(), timeout_s=60.0)
    assert counters['late_commands'] == 1 and counters['scheduled_commands'] == 1
    print(f'lateness of the late one {late.lateness_s * 1e3:.3f} ms; on time '
          f'{[r.lateness_s for r in on_time]}')


def test_beyond_the_horizon_is_rejected_and_a_flood_is_bounded(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = start_rig(virtual_injectors, installed_ws, ros_env)
    now_ns = rig.now_ns()
    rig.schedule(now_ns, [(5_000 * MS, [0.002, 0.0])])  # 5 s ahead, horizon 2 s
    flood = [(1_000 * MS + 10 * MS * k, [0.0, 0.001]) for k in range(50)]
    rig.schedule(now_ns, flood)
    sent = time.monotonic()
    assert rig.wait_for(lambda: rig.counters('inj2', fresh_after=sent).get(
        'schedule_overflows', 0) + rig.counters('inj2').get('scheduled_commands', 0) == 50
        and rig.counters('inj1').get('beyond_horizon_commands', 0) == 1, 60.0), (
        rig.counters('inj1'), rig.counters('inj2'))
    inj2 = rig.counters('inj2')
    assert inj2['scheduled_commands'] == 20 and inj2['schedule_overflows'] == 30
    assert rig.counters('inj1')['scheduled_commands'] == 0
    reports = rig.wait_reports(20, 'inj2', timeout_s=60.0, since_stamp_ns=now_ns)
    assert len(reports) == 20
    assert rig.node_process.alive()
