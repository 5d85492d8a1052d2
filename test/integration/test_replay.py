"""``simulate --replay BAG``: a run recorded from the node with the ECU demo (real processes,
real DDS), replayed offline through the same serving core and model.

With the node's parameters every pulse report is the same as published (every value to its 9
digits), but for pulses the supply-voltage step ran through (the node took it when it received
it, an instant a wall-clock bag does not hold); with other parameters the differences are
tabled. On sim time every report is the same, on-receipt commands included.
"""

from __future__ import annotations

import json
import time

import pytest

from injector_sim.__main__ import main as cli
from injector_sim.model.params import load_params_file, render_params_file
from injector_sim.resources import default_params_path
from injector_sim.ros.recorder import parse_summary

pytestmark = [pytest.mark.integration, pytest.mark.slow]

INJECTORS = ('inj1', 'inj2')
SUPPLY_STEP_V = 11.0


def _replay(capsys, *args: str) -> list[dict]:
    assert cli(['simulate', '--json', *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope='module')
def ecu_bag(tmp_path_factory, installed_ws, make_ros_env):
    """Node (2 injectors), ECU demo at 3000 rpm and the recorder; a supply voltage step sent
    mid-run from here. Returns (bag, wall-clock instant of the step)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64

    from injector_sim.ros.qos import DIAGNOSTICS_QOS
    from injector_sim.ros.waiting import EXECUTOR_ATTRIBUTE, wait_for
    from injector_sim.storage.report_codec import decode_report_values
    from injector_sim.testing import Process

    env = make_ros_env(installed_ws)
    tmp = tmp_path_factory.mktemp('replay')
    exe = installed_ws / 'lib' / 'injector_sim'
    path = tmp / 'ecu_run'
    node = Process([str(exe / 'node'), '--ros-args', '-p',
                    f'injector_names:=[{",".join(INJECTORS)}]', '-p', 'qos_depth:=1000'],
                   env, tmp / 'node.log')
    recorder = Process([str(exe / 'record'), '-o', str(path)], env, tmp / 'record.log')
    ecu = Process([str(exe / 'ecu_demo'), '--ros-args', '-p', 'rpm:=3000.0'], env,
                  tmp / 'ecu.log')
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('replay_probe', context=context)
    stepped: dict[str, int] = {}  # pulse reports at the stepped supply, per injector

    def on_diagnostics(msg) -> None:
        for status in msg.status:
            if status.name.endswith(': pulse') and decode_report_values(
                    {kv.key: kv.value for kv in status.values}).get(
                        'supply_voltage_v') == SUPPLY_STEP_V:
                stepped[status.hardware_id] = stepped.get(status.hardware_id, 0) + 1

    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, DIAGNOSTICS_QOS)
    try:
        deadline = time.monotonic() + 90.0
        # the recorder finds the ECU's topic at a poll: seconds under machine load (an ECU
        # warning meanwhile is no reason to stop waiting)
        while time.monotonic() < deadline \
                and 'subscribed to /injector/schedule' not in recorder.output():
            time.sleep(0.2)
        assert 'subscribed to /injector/schedule' in recorder.output(), (
            recorder.output(), ecu.output())
        time.sleep(2.0)
        supply = probe.create_publisher(Float64, '/injector/supply_voltage', 10)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and supply.get_subscription_count() < 2:
            time.sleep(0.1)  # the node and the recorder (its next poll) match the publisher
        assert supply.get_subscription_count() >= 2, recorder.output()
        time.sleep(0.5)
        step_ns = time.time_ns()
        supply.publish(Float64(data=SUPPLY_STEP_V))
        # pulses after the step on both injectors (2 s on a quiet machine), however loaded
        assert wait_for(lambda: len(stepped) == len(INJECTORS) and min(stepped.values()) >= 40,
                        60.0, spin=probe), (stepped, node.output(), ecu.output())
        recorder.stop(expected_rc=0)
    finally:
        executor = getattr(probe, EXECUTOR_ATTRIBUTE, None)  # made by wait_for(spin=probe)
        if executor is not None:
            executor.shutdown()
        probe.destroy_node()
        rclpy.shutdown(context=context)
        for process in (ecu, recorder, node):
            process.kill()
    return path, step_ns


def test_same_params_give_the_same_reports(ecu_bag, capsys):
    path, step_ns = ecu_bag
    [result] = _replay(capsys, '--replay', str(path))
    assert result['node'] == '/injector' and not result['sim_time']
    assert result['params_id'] in result['recorded_params_ids']
    # a pulse the node started late (machine load) started when it received it: an instant
    # the bag does not hold, and the injector's next pulse began from the state it left; one
    # whose schedule message the recorder missed (machine load, counted missing in its table)
    # cannot be replayed: none of these is compared
    pulses = [p for p in result['comparisons'] if p['compared']]
    assert pulses, result['pulses']  # how many is machine load (printed below)
    assert all(p['recorded'] is not None and p['replayed'] is not None for p in pulses), [
        p for p in pulses if p['recorded'] is None or p['replayed'] is None][:3]
    volts = {float(p['recorded']['supply_voltage_v'])
             for p in result['comparisons'] if p['recorded'] is not None}
    assert volts == {12.0, SUPPLY_STEP_V}, volts  # the step is in the bag and the reports
    # The node took the step when it received it (machine load: up to ~100 ms after it was
    # sent), replayed at its send time: the pulses between, and the one it ran through, differ.
    took_ns = min((p['start_stamp_ns'] for p in result['comparisons']
                   if p['recorded'] is not None
                   and float(p['recorded']['supply_voltage_v']) == SUPPLY_STEP_V),
                  default=None)
    differing = [p for p in pulses if not p['identical']]
    for p in differing:
        assert step_ns - 50_000_000 <= p['start_stamp_ns'] < took_ns, (p, step_ns, took_ns)
    print(f'\nreplay: {len(pulses) - len(differing)} of {len(pulses)} pulses identical, '
          f'{result["late_in_run"]} late in the run, {result["after_late_in_run"]} right after '
          f'one, {result["input_missing"]} inputs missing')


def test_other_params_give_the_difference_table(ecu_bag, capsys, tmp_path):
    path, _ = ecu_bag
    params = load_params_file(default_params_path())
    changed = tmp_path / 'heavier.yaml'
    changed.write_text(render_params_file(params.replace(
        plunger_mass_kg=params.plunger_mass_kg * 1.5)))
    [result] = _replay(capsys, '--replay', str(path), '--params', str(changed))
    assert result['params_id'] not in result['recorded_params_ids']
    both = [p for p in result['comparisons'] if p['compared']
            and p['recorded'] is not None and p['replayed'] is not None]
    assert both and not any(p['identical'] for p in both)
    assert all(float(p['replayed']['opening_time_s']) > float(p['recorded']['opening_time_s'])
               for p in both)  # a heavier plunger opens slower
    assert cli(['simulate', '--replay', str(path), '--params', str(changed)]) == 0
    text = capsys.readouterr().out
    assert 'opening_time [us]' in text and 'mass [%]' in text and '0 identical' in text


def test_sim_time_run_replays_bit_for_bit(ros_process, rclpy_node, wait_for, tmp_path, capsys):
    """The node on sim time, /clock stepped by this test, commands, a gate pulse and a supply
    voltage change sent between steps: every replayed report equals the recorded one, the
    on-receipt commands too (their instant is the /clock value sent before them)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64

    ms = 1_000_000
    t0_ns = 1000 * 10**9
    node = ros_process('node', '--ros-args', '-p', 'use_sim_time:=true')
    path = tmp_path / 'sim_run'
    pubs = {name: rclpy_node.create_publisher(cls, topic, 10) for name, cls, topic in (
        ('clock', Clock, '/clock'), ('command', Float64, '/injector/command'),
        ('gate', Bool, '/injector/gate'), ('supply', Float64, '/injector/supply_voltage'))}
    stamps: list[int] = []
    rclpy_node.create_subscription(
        JointState, '/injector/joint_states',
        lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
        QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()), 60.0,
                    spin=rclpy_node), node.output()
    recorder = ros_process('record', '-o', str(path))
    topics = 7 + 5  # the outputs, /diagnostics, /clock, command, gate, supply_voltage
    assert wait_for(lambda: recorder.output().count('subscribed to') >= topics
                    or not recorder.alive(), 60.0, spin=rclpy_node), recorder.output()
    wait_for(lambda: False, 1.0, spin=rclpy_node)  # the last subscriptions match
    now = [0]

    def seen(t_ns: int) -> int:
        return sum(s == t_ns for s in stamps[-4:])

    def set_clock(t_ns: int) -> None:
        now[0] = t_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 10**9)
        pubs['clock'].publish(msg)
        assert wait_for(lambda: seen(t_ns) >= 1, 30.0, spin=rclpy_node), f'sample at {t_ns}'

    def send(name: str, msg, sample: bool = True) -> None:
        before = seen(now[0])
        pubs[name].publish(msg)
        if sample:  # the input's own sample: the node took it at this clock
            assert wait_for(lambda: seen(now[0]) > before, 30.0, spin=rclpy_node), name
        else:
            wait_for(lambda: False, 0.3, spin=rclpy_node)

    script = {10: ('command', Float64(data=0.005)), 30: ('supply', Float64(data=10.5)),
              40: ('command', Float64(data=0.004)), 70: ('gate', Bool(data=True)),
              76: ('gate', Bool(data=False)), 100: ('command', Float64(data=0.006))}
    set_clock(t0_ns)
    for k in range(1, 140):
        set_clock(t0_ns + k * ms)
        if k in script:
            name, msg = script[k]
            send(name, msg, sample=name != 'supply')
    recorder.stop(expected_rc=0)
    node.stop()

    [result] = _replay(capsys, '--replay', str(path))
    assert result['sim_time'] and result['late_in_run'] == 0, result
    both = [p for p in result['comparisons']
            if p['recorded'] is not None and p['replayed'] is not None]
    assert both and all(p['identical'] for p in both), [
        p for p in result['comparisons'] if not p['identical']]
    # 3 commands and a gate pulse; fewer only where the recorder counted a message missing
    table = parse_summary(recorder.output())
    lost = {t: row['sent'] - row['recorded'] for t, row in table.items()
            if row['sent'] is not None and row['sent'] != row['recorded']}
    assert len(both) == result['pulses'] == 4 or lost, (result, table)
    if len(both) == 4:
        assert {p['recorded']['supply_voltage_v'] for p in both} == {'12', '10.5'}
