"""The ECU demo against the injector node, each in its own process over DDS (localhost).

Both are the installed executables (installed_ws); the node serves inj1..inj4 and is started
and talked to through injector_sim.testing (the virtual_injectors fixture users get with
``pytest_plugins = ['injector_sim.testing']``). Measured numbers are printed (pytest -s).
"""

from __future__ import annotations

import signal
import statistics
import time

import pytest

pytest.importorskip('rclpy')

# The harness (test/conftest.py) has claimed this run's domain already: the plugin keeps it
# (the same choice, injector_sim.ros.network.choose_domain, in the same process).
from injector_sim.ecu.controller import FAULT_MESSAGES, EngineConfig, target_gas_mass_kg  # noqa: E402
from injector_sim.testing import (  # noqa: E402
    START_TOLERANCE_NS,
    STROKE_M,
    VirtualInjectors,
    virtual_injectors,  # noqa: F401  (the fixture, as pytest_plugins would register it)
)

pytestmark = pytest.mark.integration

NAMES = ['inj1', 'inj2', 'inj3', 'inj4']
FIRING_ORDER = [1, 3, 4, 2]
LOAD = 0.5
TOLERANCE = 0.02
ECU = '/ecu_demo'
TARGET_KG = target_gas_mass_kg(EngineConfig(), LOAD)
SPACING_ORDER = [NAMES[c - 1] for c in FIRING_ORDER]


def node_command(installed_ws) -> list[str]:
    return [str(installed_ws / 'lib' / 'injector_sim' / 'node')]


def start_ecu(rig: VirtualInjectors, installed_ws, rpm: float, *extra: str):
    argv = [str(installed_ws / 'lib' / 'injector_sim' / 'ecu_demo'), '--ros-args',
            '-p', f'rpm:={rpm!r}', '-p', f'load:={LOAD!r}',
            '-p', 'injector_topics:=[' + ','.join(rig.topics) + ']', *extra]
    return rig.start_process(argv, name='ecu_demo')


def errors(reports) -> list[float]:
    return [r.injected_mass_kg / TARGET_KG - 1.0 for r in reports]


def cycles_to_converge(errs: list[float], tolerance: float = TOLERANCE) -> int | None:
    """Index of the first pulse from which every later one is within tolerance."""
    for i in range(len(errs)):
        if all(abs(e) <= tolerance for e in errs[i:]):
            return i
    return None


def assert_clean(process) -> None:
    out = process.output()
    assert 'Traceback' not in out, out


def overran_pulses(rig: VirtualInjectors) -> set[int]:
    """ids of the reports during whose pulse the node fell behind (``overruns`` rose since the
    injector's previous report)."""
    found = set()
    for n in NAMES:
        before = None
        for r in sorted(rig.reports(n), key=lambda r: r.start_stamp_ns):
            overruns = r.counters.get('overruns', 0)
            if before is not None and overruns > before:
                found.add(id(r))
            before = overruns
    return found


def ecu_status(rig: VirtualInjectors, name: str) -> dict[str, str]:
    """The ECU's latest status ``ecu_demo: <name>`` (its values as strings)."""
    found = rig.diagnostics(lambda d: d.name == f'ecu_demo: {name}')
    assert found, f'no status ecu_demo: {name}'
    return found[-1].values


def test_sweep_800_to_6000_rpm(virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = virtual_injectors(NAMES, command=node_command(installed_ws), env=ros_env)
    schedule = rig.record_schedule()
    t_start = time.monotonic()
    # enabled only once the probe's schedule subscription is matched: it sees every injection
    ecu = start_ecu(rig, installed_ws, 800.0, '-p', 'enabled:=false')
    assert rig.wait_for(lambda: schedule.publishers() > 0, 30.0), ecu.output()
    rig.set_parameters({'enabled': True}, node=ECU)
    results = {}
    for rpm, hold_s in ((800.0, 4.0), (2000.0, 2.5), (4000.0, 2.5), (6000.0, 3.0)):
        if rpm != 800.0:
            rig.set_parameters({'rpm': rpm}, node=ECU)
        t0 = time.monotonic()
        if rpm == 800.0:  # cold start: the first reports tell how fast the adaptation learns
            rig.wait_reports(8, 'inj1', timeout_s=30.0, since=t_start)
            t0 = time.monotonic()
        time.sleep(hold_s)
        window = [r for r in rig.reports(since=t0 + 0.5) if r.t < time.monotonic()]
        assert window and all(r.opened for r in window), window[:3]
        # a late injection starts on receipt: only one that late can merge (warned); a node
        # starved while it ran the pulse (its overruns counter rose) may have cut it: the node's
        # own word that a dose is not clean, load's doing, not the ECU's
        starved = overran_pulses(rig)
        warned = [r for r in window if r.warnings or id(r) in starved]
        own = [r for r in window if not (r.warnings or id(r) in starved)]
        bad = [r for r in own if abs(errors([r])[0]) > TOLERANCE]
        assert not bad, (rpm, [(r.injector, r.start_stamp_ns, r.injected_mass_kg, r.warnings,
                                r.counters) for r in bad[:3]])
        late = [r.lateness_s for r in window if r.lateness_s > 0.0]
        results[rpm] = {
            'pulses': len(window), 'in_time': len(window) - len(late), 'late': len(late),
            'max_lateness_ms': max(late, default=0.0) * 1e3, 'warned': len(warned),
            'max_abs_error': max(abs(e) for e in errors(own)),
            'mean_error': statistics.fmean(errors(own))}
    cold = errors(rig.reports('inj1', since=t_start))
    results['cold_start_inj1_errors'] = [round(e, 4) for e in cold[:8]]
    results['cold_start_pulses_to_2pct'] = {
        n: cycles_to_converge(errors(rig.reports(n, since=t_start))[:25]) for n in NAMES}
    ecu.stop(expected_rc=0)  # publishes its final status
    assert_clean(ecu)
    assert 'SIGINT: shutting down' in ecu.output()
    # every injection the ECU sent reached the node: the ECU's final count and the node's are
    # equal (waited for: a starved test process receives both statuses late); then this
    # process's recording has caught up with them
    ecu_commands = {n: lambda k=k: int(ecu_status(rig, f'cylinder {k}')['commands'])
                    for k, n in enumerate(NAMES, start=1)}
    assert rig.wait_for(lambda: all(ecu_commands[n]() == rig.counters(n)['commands']
                                    for n in NAMES), 60.0), {
        n: (ecu_commands[n](), rig.counters(n)['commands']) for n in NAMES}
    assert rig.wait_for(lambda: all(len(schedule.of(n)) >= ecu_commands[n]() for n in NAMES),
                        60.0), {n: (len(schedule.of(n)), ecu_commands[n]()) for n in NAMES}
    # the injections go out in the firing order, on the cycle timeline
    order = [i.injector for i in sorted(schedule.injections, key=lambda i: i.intended_ns)]
    first = SPACING_ORDER.index(order[0])
    assert order == [SPACING_ORDER[(first + k) % 4] for k in range(len(order))]
    counts = {}
    for number, n in enumerate(NAMES, start=1):
        injections = schedule.of(n)
        counts[n] = len(injections)
        # every injection reached the node; in time: started exactly at its instant; late:
        # started on receipt, counted, its lateness reported
        c = rig.assert_every_injection_started(n, injections)
        assert len(rig.reports(n)) >= 0.99 * counts[n]  # the probe may lose a report
        # the ECU's own accounting: every report matched to its command by intended start
        status = ecu_status(rig, f'cylinder {number}')
        in_time, ecu_late = int(status['in_time']), int(status['late'])
        assert int(status['commands']) == counts[n], status
        assert int(status['unmatched_reports']) == 0, status
        # (the last ones were still ahead or in flight when it stopped: no bound on how many)
        assert in_time + ecu_late == int(status['reports']) > 0, status
        assert ecu_late <= c['late_commands'], (status, c)
        if ecu_late == 0:
            assert float(status['start_error_max_s']) == 0.0, status
    engine = ecu_status(rig, 'engine')
    results['commands'] = counts
    results['ecu_in_time_late'] = (engine['in_time'], engine['late'])
    print(f'\nECU sweep (load 0.5, target {TARGET_KG:.4g} kg):')
    for key, value in results.items():
        print(f'  {key}: {value}')
    for n, count in results['cold_start_pulses_to_2pct'].items():
        assert count is not None and count <= 6, (n, count)


def test_injections_sent_too_late_start_on_receipt_and_are_counted(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    """``schedule_lead_s`` 1 us: no transport is that fast, so the node gets the injections
    after their instant; each starts at once, says how late, and the ECU counts it late."""
    rig = virtual_injectors(NAMES, command=node_command(installed_ws), env=ros_env)
    schedule = rig.record_schedule()
    ecu = start_ecu(rig, installed_ws, 2000.0, '-p', 'enabled:=false',
                    '-p', 'schedule_lead_s:=1e-06')
    assert rig.wait_for(lambda: schedule.publishers() > 0, 30.0), ecu.output()
    rig.set_parameters({'enabled': True}, node=ECU)
    rig.wait_reports(5, 'inj1', timeout_s=30.0)
    rig.set_parameters({'enabled': False}, node=ECU)
    time.sleep(0.3)
    ecu.stop(expected_rc=0)
    assert_clean(ecu)
    for number, n in enumerate(NAMES, start=1):
        c = rig.assert_every_injection_started(n, schedule.of(n))
        late = [r for r in rig.reports(n) if r.lateness_s > 0.0]
        assert late and c['late_commands'] >= len(late), c
        status = ecu_status(rig, f'cylinder {number}')
        assert int(status['late']) > 0 and float(status['lateness_max_s']) > 0.0, status
        assert float(status['start_error_max_s']) > 0.0, status
    print(f'\n1 us lead: late {ecu_status(rig, "engine")["late"]}, in time '
          f'{ecu_status(rig, "engine")["in_time"]}')


def test_bare_node_and_bare_ecu_demo_meet(ros_process, rclpy_node, wait_for):
    """``ros2 run injector_sim node`` and ``ros2 run injector_sim ecu_demo``, both without
    arguments: the ECU finds the node's one injector and runs one cylinder on it."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    from injector_sim.ros.schedule import message_injections, schedule_qos
    from injector_sim.storage.report_codec import decode_report_values

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    reports, engine, intended = [], [], []

    def on_diagnostics(msg) -> None:
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            if s.name.endswith(': pulse') and s.hardware_id == '/injector':
                reports.append(decode_report_values(values))
            elif s.name == 'ecu_demo: engine':
                engine.append(values)

    def on_schedule(msg) -> None:
        assert list(msg.joint_names) == ['']  # the node's single unnamed injector
        intended.extend(i.intended_ns for i in message_injections(msg))

    rclpy_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, qos)
    rclpy_node.create_subscription(JointTrajectory, '/injector/schedule', on_schedule,
                                   schedule_qos())
    node = ros_process('node')
    ecu = ros_process('ecu_demo')
    assert wait_for(lambda: (len(reports) >= 10 and len(intended) >= 5)
                    or not (node.alive() and ecu.alive()), 90.0, spin=rclpy_node), (
        node.output(), ecu.output(), len(reports), len(intended))
    assert "injectors ['/injector']" in ecu.output()
    for r in reports:
        start_ns = r['start_stamp_ns'] - round(r['lateness_s'] * 10**9)
        assert r['lateness_s'] >= 0.0 and (r['max_lift_m'] or 0.0) > 0.0, r
        if start_ns >= intended[0]:  # sent once the probe listened: it saw its instant
            assert min(abs(t - start_ns) for t in intended) <= START_TOLERANCE_NS, r
    # the ECU's own status: one cylinder, its reports matched and classed in time or late
    assert wait_for(lambda: engine and int(engine[-1]['in_time']) + int(engine[-1]['late']) >= 5,
                    60.0, spin=rclpy_node), engine[-1:]
    assert engine[-1]['cylinders'] == '1', engine[-1]
    ecu.stop(expected_rc=0)
    node.stop(expected_rc=0)
    assert 'Traceback' not in ecu.output() + node.output()
    late = sum(r['lateness_s'] > 0.0 for r in reports)
    print(f'\nbare pair: {len(reports)} pulses, {len(reports) - late} in time, {late} late')


def test_supply_voltage_change_is_compensated(virtual_injectors, installed_ws,  # noqa: F811
                                              ros_env):
    """12 -> 10 V at 3000 rpm: every injector feels the drop and the ECU brings its doses back
    within 2 % in a few pulses. Pulses are taken by their start on the node's clock (however
    late this process receives them), and counted, not timed; a pulse the node says it did not
    serve cleanly (a warning, or its overruns counter rose: a starved node) is load's, not the
    ECU's, as in the sweep."""
    rig = virtual_injectors(NAMES, command=node_command(installed_ws), env=ros_env,
                            params={'supply_voltage_v': 12.0})
    ecu = start_ecu(rig, installed_ws, 3000.0)
    rig.wait_reports(40, timeout_s=60.0)

    def clean(reports):
        starved = overran_pulses(rig)
        return [r for r in reports if not (r.warnings or id(r) in starved)]

    assert rig.wait_for(lambda: all(len(clean(rig.reports(n))) >= 30 for n in NAMES), 60.0)
    before = [r for n in NAMES for r in clean(rig.reports(n))[-5:]]
    assert max(abs(e) for e in errors(before)) <= TOLERANCE, errors(before)
    rig.set_parameters({'supply_voltage_v': 10.0})
    changed_ns = rig.now_ns()  # the node has answered: every later pulse runs at 10 V
    assert rig.wait_for(lambda: all(len(clean(rig.reports(n, since_stamp_ns=changed_ns))) >= 60
                                    for n in NAMES), 60.0)
    summary = {}
    for n in NAMES:
        errs = errors(clean(rig.reports(n, since_stamp_ns=changed_ns)))
        n_back = cycles_to_converge(errs)
        summary[n] = {'worst_error': round(max(errs, key=abs), 4),
                      'cycles_back_within_2pct': n_back, 'pulses': len(errs)}
        assert max(abs(e) for e in errs) > TOLERANCE, ('the drop was not felt', n, errs[:5])
        assert n_back is not None and n_back <= 8, (n, errs[:12])
    ecu.stop(expected_rc=0, sig=signal.SIGTERM)
    assert_clean(ecu)
    assert 'SIGTERM: shutting down' in ecu.output()
    print('\nsupply 12 -> 10 V at 3000 rpm, load 0.5:', summary)


def _rig(installed_ws, make_ros_env, log_dir):
    return VirtualInjectors(NAMES, command=node_command(installed_ws),
                            env=make_ros_env(installed_ws), log_dir=log_dir)


@pytest.fixture(scope='module')
def fault_rig(installed_ws, make_ros_env, tmp_path_factory):
    """One node and one ECU (2000 rpm) for all fault cases; inj2 observed."""
    with _rig(installed_ws, make_ros_env, tmp_path_factory.mktemp('fault_rig')) as rig:
        ecu = start_ecu(rig, installed_ws, 2000.0)
        rig.wait_reports(40, timeout_s=60.0)
        rig.signals = rig.record('inj2', 'signals', timeout_s=60.0)  # lift and current, stamped
        yield rig
        assert_clean(ecu)


def _cylinder(rig, number: int, since: float):
    return [d for d in rig.diagnostics(lambda d: d.name == f'ecu_demo: cylinder {number}',
                                       since=since)]


def _stamped_after(recording, stamp_ns: int) -> tuple[list[float], list[float]]:
    """Lift and current of the ``~/signals`` samples stamped after ``stamp_ns``, by the
    samples' own instants (however late this process received them)."""
    stamps = recording.stamps_ns[:]  # a sample's signals are in before its stamp
    lift, current = recording.signals['lift_m'], recording.signals['current_a']
    after = [i for i, s in enumerate(stamps) if s > stamp_ns]
    return [lift[i] for i in after], [current[i] for i in after]


OBSERVED = {
    'stuck_closed': lambda lift, cur: max(lift) == 0.0 and max(cur) > 2.0,
    'stuck_open': lambda lift, cur: min(lift) >= 0.99 * STROKE_M,  # lift without a command
    'open_coil': lambda lift, cur: max(cur) < 1e-3 and max(lift) == 0.0,
    'shorted_coil': lambda lift, cur: max(cur) > 8.0 and max(lift) == 0.0,
    'reduced_stroke': lambda lift, cur: abs(max(lift) - 0.2e-3) < 0.01e-3,
}


@pytest.mark.parametrize('fault', list(OBSERVED))
def test_fault_is_seen_and_detected(fault_rig, fault):
    rig = fault_rig
    t_set = time.monotonic()
    rig.set_faults({'inj2': fault})
    applied_ns = rig.now_ns()
    status = rig.wait_diagnostic(
        lambda d: d.name == 'ecu_demo: cylinder 2' and d.level == 2, timeout_s=30.0,
        since=t_set)
    t_detect = status.t - t_set
    assert status.message == FAULT_MESSAGES[fault], status
    assert status.values['fault'] == fault and status.hardware_id == '/injector/inj2'
    # what the injector does from 0.1 s after the node confirmed the fault until 0.6 s, by the
    # samples' own instants (the test process may receive samples of before the fault later)
    assert rig.wait_for(lambda: rig.signals.stamps_ns[-1] > applied_ns + 600_000_000, 30.0)
    lift, current = _stamped_after(rig.signals, applied_ns + 100_000_000)
    assert lift and OBSERVED[fault](lift, current), (fault, max(lift), min(lift), max(current))
    # the other cylinders stay healthy; the engine status names the faulty cylinder
    # (the first engine status after the detection: when that comes is load's)
    engine = rig.wait_diagnostic(lambda d: d.name == 'ecu_demo: engine', timeout_s=30.0,
                                 since=status.t)
    assert engine.level == 2 and engine.message.endswith('cylinder(s) 2'), engine
    for number in (1, 3, 4):
        assert all(d.level < 2 for d in _cylinder(rig, number, t_set)), number
    rig.clear_faults()
    t_clear = time.monotonic()
    rig.wait_diagnostic(lambda d: d.name == 'ecu_demo: cylinder 2' and d.level < 2
                        and d.values['fault'] == 'none', timeout_s=30.0, since=t_clear)
    print(f'\n{fault}: detected {t_detect * 1e3:.0f} ms after the fault was set; inj2 max lift '
          f'{max(lift) * 1e3:.3f} mm, min lift {min(lift) * 1e3:.3f} mm, max current '
          f'{max(current):.3g} A')


def test_invalid_parameters_exit_1_without_traceback(ros_process, wait_for):
    process = ros_process('ecu_demo', '--ros-args', '-p', 'firing_order:=[1,2,2,4]')
    assert wait_for(lambda: not process.alive(), 60.0)
    out = process.log_path.read_text(errors='replace')
    assert process.proc.returncode == 1, out
    assert 'not a permutation' in out and 'Traceback' not in out, out
