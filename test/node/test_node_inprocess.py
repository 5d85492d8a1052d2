"""The node in this process under sim time: a /clock publisher driven by the test, the node and a
test subscriber share one executor spun here (see test/conftest.py for the network rule)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64  # noqa: E402

from injector_sim.model.params import InjectorParams  # noqa: E402
from injector_sim.model.stepper import InjectorStepper  # noqa: E402
from injector_sim.ros.node import InjectorNode, output_qos  # noqa: E402
from injector_sim.ros.waiting import wait_for  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
T0_NS = 1_000_000_000  # first /clock reading: 1 s
MS = 1_000_000


class Harness:
    """Sim-time node plus a driver node (clock, inputs, output capture)."""

    def __init__(self, overrides=(), cli_args=None, names=('',)):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        params = [Parameter('use_sim_time', value=True), *overrides]
        self.node = InjectorNode(context=self.context, parameter_overrides=params,
                                 cli_args=cli_args)
        self.driver = rclpy.create_node('test_driver', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        self.clock_pub = self.driver.create_publisher(Clock, '/clock', 10)
        self.now_ns = 0
        self.joints: dict[str, list] = {}
        self.floats: dict[str, list] = {}
        self.diagnostics: list = []
        self.cmd: dict[str, object] = {}
        self.gate: dict[str, object] = {}
        qos = output_qos(1000)
        for name in names:
            prefix = f'/injector/{name}/' if name else '/injector/'
            self.joints[name] = []
            self.driver.create_subscription(
                JointState, prefix + 'joint_state',
                lambda m, n=name: self.joints[n].append(
                    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.position[0],
                     m.velocity[0], m.effort[0])), qos)
            for topic in ('current', 'lift', 'force', 'voltage'):
                key = f'{name}/{topic}'
                self.floats[key] = []
                self.driver.create_subscription(
                    Float64, prefix + topic, lambda m, k=key: self.floats[k].append(m.data), qos)
            self.cmd[name] = self.driver.create_publisher(Float64, prefix + 'command', 10)
            self.gate[name] = self.driver.create_publisher(Bool, prefix + 'gate', 10)
        self.driver.create_subscription(DiagnosticArray, '/diagnostics',
                                        self.diagnostics.append, 10)
        assert self.wait(lambda: all(p.get_subscription_count() for p in self.cmd.values())
                         and self.clock_pub.get_subscription_count() > 0)

    def wait(self, predicate, timeout_s=20.0) -> bool:
        return wait_for(predicate, timeout_s, spin=self.executor, step_s=0.01)

    def set_clock(self, t_ns: int) -> None:
        """Publish /clock, wait until the node sees it and has published the due samples."""
        self.now_ns = t_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 10**9)
        self.clock_pub.publish(msg)
        assert self.wait(lambda: self.node.get_clock().now().nanoseconds == t_ns)
        with self.node.lock:
            self.node.serve()
        assert self.wait(self.drained)

    def drained(self) -> bool:
        """Every sample the node published so far has arrived on every output topic."""
        for injector in self.node.injectors:
            n = injector.counters['samples']
            if len(self.joints[injector.name]) < n or any(
                    len(self.floats[f'{injector.name}/{t}']) < n
                    for t in ('current', 'lift', 'force', 'voltage')):
                return False
        return True

    def run_to(self, t_ns: int, step_ns: int = MS) -> None:
        while self.now_ns + step_ns <= t_ns:
            self.set_clock(self.now_ns + step_ns)
        if self.now_ns < t_ns:
            self.set_clock(t_ns)

    def _send(self, pub, msg, counter, name=''):
        injector = next(i for i in self.node.injectors if i.name == name)
        before = sum(injector.counters[k] for k in counter)
        pub.publish(msg)
        assert self.wait(lambda: sum(injector.counters[k] for k in counter) > before)
        assert self.wait(self.drained)

    def command(self, width_s: float, name: str = '') -> None:
        self._send(self.cmd[name], Float64(data=width_s), ('commands', 'rejected_commands'),
                   name)

    def set_gate(self, on: bool, name: str = '') -> None:
        self._send(self.gate[name], Bool(data=on), ('gate_edges',), name)

    def reports(self):
        return [s for a in self.diagnostics for s in a.status if s.name.endswith(': pulse')]

    def close(self):
        if not self.context.ok():
            return
        self.executor.shutdown()
        self.node.destroy_node()
        self.driver.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def harness():
    made = []

    def make(**kwargs) -> Harness:
        h = Harness(**kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def pulse_scenario(h: Harness, width_s=0.005, offset_ns=MS // 2 + 123) -> int:
    """Clock from 1 s, command at 1.010 s + offset, run to 1.040 s; returns the command ns."""
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 10 * MS)
    h.set_clock(T0_NS + 10 * MS + offset_ns)
    h.command(width_s)
    t_cmd = h.now_ns
    h.run_to(T0_NS + 40 * MS, step_ns=MS // 2)
    return t_cmd


def test_command_matches_the_stepper(harness):
    h = harness()
    t_cmd = pulse_scenario(h)
    joints = h.joints['']
    stamps = [j[0] for j in joints]
    assert stamps == sorted(stamps)
    grid = [s for s in stamps if s % MS == 0]
    assert grid == list(range(T0_NS, T0_NS + 41 * MS, MS)), 'every grid instant exactly once'
    assert [s for s in stamps if s % MS] == [t_cmd], 'one extra sample at the command instant'
    # The same run on the stepper directly.
    stepper = InjectorStepper(InjectorParams(), t0_s=0.0)
    expected = []
    for stamp in stamps:
        if stamp == t_cmd:
            stepper.command_pulse((t_cmd - T0_NS) / 1e9, 0.005)
        expected.append(stepper.advance_to((stamp - T0_NS) / 1e9))
    assert [j[1] for j in joints] == [s.lift_m for s in expected]
    assert [j[2] for j in joints] == [s.velocity_m_per_s for s in expected]
    assert [j[3] for j in joints] == [s.net_force_n for s in expected]
    assert h.floats['/current'] == [s.current_a for s in expected]
    assert h.floats['/voltage'] == [s.voltage_v for s in expected]
    assert h.floats['/force'] == [s.electromagnetic_force_n for s in expected]
    assert h.floats['/lift'] == [s.lift_m for s in expected]
    # Physics as in the paper: current rises at once, lift after the opening delay (2.170 ms),
    # closed 2.137 ms after the pulse end.
    by_stamp = dict(zip(stamps, range(len(stamps)), strict=True))
    i_cmd = by_stamp[t_cmd]
    assert h.floats['/voltage'][i_cmd] == 12.0 and h.floats['/voltage'][i_cmd - 1] == 0.0
    assert h.floats['/current'][i_cmd + 1] > 0.5
    first_lift = next(s for s, j in zip(stamps, joints, strict=True) if j[1] > 0.0)
    assert 2.170e-3 <= (first_lift - t_cmd) / 1e9 < 2.170e-3 + 1e-3
    end_ns = t_cmd + 5 * MS
    after = [(s, j[1]) for s, j in zip(stamps, joints, strict=True) if s >= end_ns]
    closed = next(s for s, lift in after if lift == 0.0)
    assert 2.137e-3 <= (closed - end_ns) / 1e9 < 2.137e-3 + 1e-3
    # Diagnostics report.
    assert h.wait(lambda: h.reports())
    (report,) = h.reports()
    v = values(report)
    assert report.level == b'\x00' and report.name == '/injector: pulse'
    assert float(v['opening_delay_s']) == pytest.approx(2.170e-3, abs=2e-6)
    assert float(v['full_open_s']) == pytest.approx(3.470e-3, abs=2e-6)
    assert float(v['full_close_s']) == pytest.approx(2.137e-3, abs=2e-6)
    assert float(v['width_s']) == pytest.approx(0.005, abs=1e-12)
    assert float(v['peak_current_a']) > 2.0
    assert v['start_stamp'] == f'{t_cmd // 10**9}.{t_cmd % 10**9:09d}'
    assert v['warnings'] == '' and v['commands'] == '1'


def test_command_on_a_grid_instant(harness):
    """The grid sample shows the state before the command, the input sample the state after,
    with the same stamp: deterministic whether or not the sampler got to the instant first."""
    h = harness()
    t_cmd = pulse_scenario(h, offset_ns=0)
    stamps = [j[0] for j in h.joints['']]
    assert all(s % MS == 0 for s in stamps) and stamps == sorted(stamps)
    assert len(stamps) == len(set(stamps)) + 1
    i = stamps.index(t_cmd)
    assert stamps[i + 1] == t_cmd
    assert h.floats['/voltage'][i:i + 2] == [0.0, 12.0]


def test_sim_time_runs_are_identical(harness):
    runs = []
    for _ in range(2):
        h = harness()
        pulse_scenario(h)
        runs.append((list(h.joints['']), dict(h.floats)))
        h.close()
    assert runs[0] == runs[1]


def test_gate_drives_like_a_command(harness):
    h = harness()
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 5 * MS)
    h.set_gate(True)
    h.run_to(T0_NS + 10 * MS)
    h.set_gate(False)
    h.run_to(T0_NS + 30 * MS)
    assert h.wait(lambda: h.reports())
    v = values(h.reports()[0])
    assert float(v['width_s']) == pytest.approx(0.005, abs=1e-12)
    assert float(v['opening_delay_s']) == pytest.approx(2.170e-3, abs=2e-6)
    assert float(v['full_close_s']) == pytest.approx(2.137e-3, abs=2e-6)
    assert h.node.injectors[0].counters['gate_edges'] == 2


def test_short_pulse_warns_and_merged_command_is_counted(harness):
    h = harness()
    h.set_clock(T0_NS)
    h.command(0.0005)
    h.run_to(T0_NS + 10 * MS)
    h.command(0.005)
    h.run_to(T0_NS + 12 * MS)
    h.command(0.005)  # during the active pulse: merged, on until 17 ms
    h.run_to(T0_NS + 40 * MS)
    assert h.wait(lambda: len(h.reports()) == 2)
    short, merged = h.reports()
    assert short.level == b'\x01' and 'pulse too short to open' in short.message
    v = values(merged)
    assert merged.level == b'\x01' and 'merged' in v['warnings']
    assert float(v['width_s']) == pytest.approx(0.007, abs=1e-9)
    assert v['merged_commands'] == '1'


def test_bad_commands_are_rejected(harness):
    h = harness()
    h.set_clock(T0_NS)
    for width in (math.nan, math.inf, -1.0, 0.0, 0.2):
        h.command(width)
    counters = h.node.injectors[0].counters
    assert counters['rejected_commands'] == 5 and counters['commands'] == 0
    h.run_to(T0_NS + 5 * MS)
    assert all(v == 0.0 for v in h.floats['/voltage'])


def test_params_file_and_defaults(harness, tmp_path):
    h = harness(cli_args=['--ros-args', '--params-file', str(REPO / 'config/valtek_type30.yaml')])
    assert h.node.params == InjectorParams()
    h.close()
    text = (REPO / 'config/valtek_type30.yaml').read_text()
    custom = tmp_path / 'custom.yaml'
    custom.write_text(text.replace('supply_voltage_v: 12.0', 'supply_voltage_v: 24.0')
                      .replace("driver: 'collapse'", "driver: 'flyback'"))
    h = harness(cli_args=['--ros-args', '--params-file', str(custom)])
    assert h.node.params.supply_voltage_v == 24.0 and h.node.params.driver == 'flyback'
    descriptor = h.node.describe_parameter('supply_voltage_v')
    assert '[V]' in descriptor.description and 'Table 2' in descriptor.description
    assert descriptor.floating_point_range[0].to_value == 60.0


def test_set_parameters_validated_and_applied_when_seated(harness):
    h = harness()
    h.set_clock(T0_NS)
    node = h.node
    bad = node.set_parameters([Parameter('stroke_m', value=0.0)])[0]
    assert not bad.successful and 'stroke_m=0.0 is not allowed' in bad.reason
    bad = node.set_parameters([Parameter('kinetic_friction_coefficient', value=0.9)])[0]
    assert not bad.successful and 'must not exceed static_friction' in bad.reason
    bad = node.set_parameters([Parameter('driver', value='bogus')])[0]
    assert not bad.successful and "driver='bogus'" in bad.reason
    assert not node.set_parameters([Parameter('supply_voltage_v', value=100.0)])[0].successful
    assert not node.set_parameters([Parameter('publish_rate_hz', value=10.0)])[0].successful
    assert node.params == InjectorParams()
    # Accepted during a pulse: applied once the plunger is seated again.
    h.command(0.005)
    h.run_to(T0_NS + 2 * MS)
    assert node.set_parameters([Parameter('supply_voltage_v', value=24.0)])[0].successful
    assert node.injectors[0].stepper.params.supply_voltage_v == 12.0
    assert h.floats['/voltage'][-1] == 12.0
    h.run_to(T0_NS + 30 * MS)
    assert node.injectors[0].stepper.params.supply_voltage_v == 24.0
    h.command(0.005)
    h.run_to(T0_NS + 32 * MS)
    assert h.floats['/voltage'][-1] == 24.0
    grid = [j[0] for j in h.joints[''] if j[0] % MS == 0]
    grid = sorted(set(grid))
    assert grid == list(range(T0_NS, T0_NS + 33 * MS, MS)), 'time continuity'


def test_backlog_is_bounded_and_counted(harness):
    h = harness(overrides=[Parameter('max_backlog_s', value=0.05)])
    h.set_clock(T0_NS)
    h.command(0.005)
    h.set_clock(T0_NS + 1000 * MS)  # one second at once
    counters = h.node.injectors[0].counters
    assert counters['overruns'] == 1 and counters['skipped_samples'] == 1000 - 50
    stamps = [j[0] for j in h.joints['']]
    assert stamps[-50:] == list(range(T0_NS + 951 * MS, T0_NS + 1001 * MS, MS))
    # The model advanced exactly through the skipped instants: the pulse was reported.
    assert h.wait(lambda: h.reports())
    assert float(values(h.reports()[0])['full_close_s']) == pytest.approx(2.137e-3, abs=2e-6)


def test_several_injectors_in_one_node(harness):
    h = harness(overrides=[Parameter('injector_names', value=['inj1', 'inj2'])],
                names=('inj1', 'inj2'))
    h.set_clock(T0_NS)
    h.command(0.005, name='inj1')
    h.run_to(T0_NS + 10 * MS)
    assert max(j[1] for j in h.joints['inj1']) == pytest.approx(4e-4)
    assert max(j[1] for j in h.joints['inj2']) == 0.0
    assert len(h.joints['inj2']) == 11
    assert h.wait(lambda: h.reports() is not None)
    h.run_to(T0_NS + 20 * MS)
    assert h.wait(lambda: h.reports())
    assert [r.name for r in h.reports()] == ['/injector/inj1: pulse']


def test_invalid_injector_names_rejected():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ValueError, match='unique'):
            InjectorNode(context=context, parameter_overrides=[
                Parameter('injector_names', value=['a', 'a'])])
    finally:
        rclpy.shutdown(context=context)


def test_faults_change_the_physics_at_once_and_are_validated(harness):
    h = harness(names=('a', 'b'), overrides=[
        Parameter('injector_names', value=['a', 'b']),
        Parameter('faults', value=['b=stuck_closed'])])
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 5 * MS)
    h.command(0.005, 'a')
    h.command(0.005, 'b')
    h.run_to(T0_NS + 25 * MS)
    lifts = {n: max(j[1] for j in h.joints[n]) for n in ('a', 'b')}
    assert lifts['a'] == pytest.approx(0.4e-3) and lifts['b'] == 0.0
    assert h.wait(lambda: len(h.reports()) >= 2)
    by_name = {r.name: values(r) for r in h.reports()}
    assert float(by_name['/injector/a: pulse']['injected_mass_kg']) > 1e-6
    assert float(by_name['/injector/b: pulse']['injected_mass_kg']) == 0.0
    # Runtime: clear b, make a stuck open; the change is immediate.
    result = h.node.set_parameters([Parameter('faults', value=['a=stuck_open'])])[0]
    assert result.successful
    h.run_to(T0_NS + 30 * MS)
    assert h.joints['a'][-1][1] == pytest.approx(0.4e-3)
    assert h.node.injectors[1].fault == 'none'
    for bad in (['a=melted'], ['c=stuck_open']):
        result = h.node.set_parameters([Parameter('faults', value=bad)])[0]
        assert not result.successful and 'faults' in result.reason
    assert h.node.injectors[0].fault == 'stuck_open'


# --- reliability ---------------------------------------------------------------------------
def _finite_outputs(h: Harness, name: str = '') -> bool:
    floats = [v for k, vs in h.floats.items() if k.startswith(f'{name}/') for v in vs]
    joints = [x for j in h.joints[name] for x in j[1:]]
    return all(math.isfinite(v) for v in floats + joints)


def _grid_ok(stamps: list[int], start_ns: int, end_ns: int) -> bool:
    """Every grid instant in [start, end] present, in order (an input sample on a grid
    instant repeats its stamp)."""
    grid = [s for s in stamps if s % MS == 0 and start_ns <= s <= end_ns]
    return stamps == sorted(stamps) and sorted(set(grid)) == list(range(start_ns, end_ns + 1, MS))


def test_clock_jumping_back_restarts_seated(harness):
    """A bag replayed in a loop: /clock goes back mid-pulse. The model restarts seated at the
    new reading (clock_resets, WARN status), the open pulse is reported, outputs stay finite
    and continue on the grid of the new origin."""
    h = harness()
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 5 * MS)
    h.command(0.010)
    h.run_to(T0_NS + 9 * MS)  # plunger moving or open
    node = h.node
    assert node.injectors[0].stepper.mode != 0
    back_ns = T0_NS - 500 * MS
    h.set_clock(back_ns)
    injector = node.injectors[0]
    assert injector.counters['clock_resets'] == 1
    assert node.origin_ns == back_ns and injector.stepper.t_s == 0.0
    assert injector.stepper.mode == 0 and injector.stepper.level == 0
    h.run_to(back_ns + 20 * MS)
    stamps = [j[0] for j in h.joints['']]
    after = stamps[stamps.index(back_ns):]
    assert after == list(range(back_ns, back_ns + 21 * MS, MS))
    assert all(j[1] == 0.0 for j in h.joints[''][-21:]), 'seated after the reset'
    assert h.floats['/current'][-1] == 0.0
    assert _finite_outputs(h)
    assert h.wait(lambda: h.reports())
    (report,) = h.reports()
    assert 'clock jumping back' in values(report)['warnings'] and report.level == b'\x01'
    node.publish_summary()

    def reset_status():
        return [s for a in h.diagnostics for s in a.status
                if s.name.endswith(': status') and 'clock_resets +1' in s.message]

    assert h.wait(reset_status) and reset_status()[0].level == b'\x01'


def test_forward_jump_is_fast_forwarded_and_matches_exact(harness):
    """/clock +30 s with the gate held on and peak_hold (one step per PWM edge): the node
    skips the samples (overrun), fast-forwards (restart 1 s before the end of the jump with the
    same inputs, PWM phase kept), and lands on the exact trajectory."""
    h = harness(overrides=[Parameter('driver', value='peak_hold')])
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 3 * MS)
    t_gate_ns = T0_NS + 3 * MS + 123_457
    h.set_clock(t_gate_ns)
    h.set_gate(True)
    h.run_to(T0_NS + 20 * MS)
    jump_ns = T0_NS + 20 * MS + 30_000 * MS
    h.set_clock(jump_ns)
    h.run_to(jump_ns + 5 * MS)
    counters = h.node.injectors[0].counters
    assert counters['overruns'] == 1 and counters['fast_forwards'] == 1
    assert counters['skipped_samples'] == 30_000 - 250  # max_backlog_s 0.25 s is published
    stamps = [j[0] for j in h.joints['']]
    assert stamps == sorted(stamps) and _finite_outputs(h)
    tail = [(s, j, c) for s, j, c in zip(stamps, h.joints[''], h.floats['/current'],
                                         strict=True) if s > jump_ns - 250 * MS]
    assert [s for s, _, _ in tail] == list(range(jump_ns - 249 * MS, jump_ns + 6 * MS, MS))
    # The exact trajectory, integrated through the whole jump.
    stepper = InjectorStepper(InjectorParams(driver='peak_hold'), t0_s=0.0)
    stepper.set_switch((t_gate_ns - T0_NS) / 1e9, True)
    for s, joint, current in tail:
        exact = stepper.advance_to((s - T0_NS) / 1e9)
        assert joint[1] == pytest.approx(exact.lift_m, abs=1e-12)
        assert current == pytest.approx(exact.current_a, abs=1e-9)
    assert min(j[1] for _, j, _ in tail) == pytest.approx(0.4e-3), 'held open by the PWM'


def test_huge_forward_jump_costs_bounded_work(harness):
    """/clock +1 h with the gate on and peak_hold: integrating through would be 7.2 million PWM
    edges (about 30 s here); fast-forwarding bounds it by max_catch_up_s (1 s of model time)."""
    h = harness(overrides=[Parameter('driver', value='peak_hold')])
    h.set_clock(T0_NS)
    h.set_gate(True)
    h.run_to(T0_NS + 10 * MS)
    start = time.monotonic()
    h.set_clock(T0_NS + 3600 * 10**9)
    elapsed_s = time.monotonic() - start
    print(f'1 h forward jump caught up in {elapsed_s * 1e3:.1f} ms')
    assert elapsed_s < 3.0, f'catch-up of a 1 h jump took {elapsed_s:.2f} s'
    injector = h.node.injectors[0]
    assert injector.counters['fast_forwards'] == 1
    assert injector.stepper.t_s == pytest.approx(3600.0)
    assert injector.stepper.mode == 2 and _finite_outputs(h)
    assert h.wait(lambda: h.reports())
    cut = h.reports()[-1]
    assert 'forward clock jump' in values(cut)['warnings']


def _bad_parameter_calls():
    nan, inf = math.nan, math.inf
    return [
        [Parameter('supply_voltage_v', value=nan)],
        [Parameter('supply_voltage_v', value=inf)],
        [Parameter('supply_voltage_v', value=-12.0)],
        [Parameter('stroke_m', value=0.0)],
        [Parameter('stroke_m', value='abc')],
        [Parameter('stroke_m', value=True)],
        [Parameter('driver', value='bogus')],
        [Parameter('driver', value=3.0)],
        [Parameter('kinetic_friction_coefficient', value=0.9)],
        [Parameter('inlet_pressure_pa', value=9e5)],
        [Parameter('max_pulse_width_s', value=nan)],
        [Parameter('max_pulse_width_s', value='long')],
        [Parameter('max_backlog_s', value=-1.0)],
        [Parameter('publish_command_sample', value=3)],
        [Parameter('publish_rate_hz', value=10.0)],
        [Parameter('qos_depth', value=5)],
        [Parameter('faults', value=['melted'])],
        [Parameter('faults', value=['nobody=open_coil'])],
    ]


def _node_state(node: InjectorNode) -> tuple:
    injector = node.injectors[0]
    stepper = injector.stepper
    return (node.params, node.max_pulse_width_s, node.max_backlog_s, node.max_catch_up_s,
            node.publish_command_sample, injector.pending_params, injector.fault, id(stepper),
            stepper.params, stepper.t_s, stepper.mode, stepper.level,
            stepper.schedule.intervals, dict(injector.counters),
            [(p.name, p.value) for p in node.get_parameters(
                [*(n for n in InjectorParams().to_dict()), 'max_pulse_width_s',
                 'max_backlog_s', 'publish_command_sample', 'faults'])])


def test_invalid_set_parameters_are_rejected_and_change_nothing(harness):
    """Every invalid runtime change (NaN, inf, out of range, wrong type, unknown choice,
    inconsistent, read-only), alone or atomically with a valid one, is rejected with a reason
    and leaves parameters, model and outputs exactly as they were (compared with a run
    without the calls)."""
    runs = []
    for with_bad_calls in (False, True):
        h = harness()
        h.set_clock(T0_NS)
        h.run_to(T0_NS + 2 * MS)
        h.command(0.005)
        h.run_to(T0_NS + 4 * MS)  # mid-pulse
        if with_bad_calls:
            node = h.node
            before = _node_state(node)
            for call in _bad_parameter_calls():
                result = node.set_parameters(call)[0]
                assert not result.successful and result.reason, call
                assert _node_state(node) == before, call
            result = node.set_parameters_atomically(
                [Parameter('supply_voltage_v', value=24.0), Parameter('stroke_m', value=-1.0)])
            assert not result.successful and 'stroke_m' in result.reason
            assert _node_state(node) == before
        h.run_to(T0_NS + 20 * MS)
        runs.append((list(h.joints['']), {k: list(v) for k, v in h.floats.items()}))
        h.close()
    assert runs[0] == runs[1]


def test_unknown_parameter_override_is_rejected():
    """rclpy would ignore an undeclared override silently; the node names it."""
    from injector_sim.model.params import ParameterError

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ParameterError, match=r"'strok_m' \(did you mean 'stroke_m'\?\)"):
            InjectorNode(context=context, parameter_overrides=[
                Parameter('strok_m', value=0.5e-3)])
    finally:
        rclpy.shutdown(context=context)


def _flood(h: Harness, widths, name: str = '') -> None:
    """Publish all commands at once (no waiting between them), then wait until all counted."""
    injector = next(i for i in h.node.injectors if i.name == name)
    before = injector.counters['commands'] + injector.counters['rejected_commands']
    for width in widths:
        h.cmd[name].publish(Float64(data=width))
        h.executor.spin_once(timeout_sec=0)
    assert h.wait(lambda: injector.counters['commands'] + injector.counters['rejected_commands']
                  >= before + len(widths))
    assert h.wait(h.drained)


GARBAGE = (math.nan, math.inf, -math.inf, -1e-3, 0.0, -0.0, 0.2, 1e300, 5e-324 * -1)


def test_command_storm_merges_rejects_and_keeps_the_grid(harness):
    """Garbage and overlapping commands faster than the injector responds, over 50 ms of sim
    time: rejected ones counted, valid ones merged into one on-interval, one input sample only
    (merged commands change nothing at their instant), every grid instant exactly once, no
    NaN, the schedule stays one interval."""
    h = harness()
    h.set_clock(T0_NS)
    injector = h.node.injectors[0]
    sent = rejected = 0
    for step in range(50):
        h.set_clock(T0_NS + step * MS + 500_000)
        widths = [GARBAGE[(step + k) % len(GARBAGE)] if k % 3 == 0 else 0.002 + 1e-5 * k
                  for k in range(30)]
        rejected += sum(1 for w in widths if not (0 < w <= 0.1))
        sent += len(widths)
        _flood(h, widths)
        assert len(injector.stepper.schedule.intervals) <= 1
    h.run_to(T0_NS + 80 * MS)
    c = injector.counters
    assert c['rejected_commands'] == rejected
    assert c['commands'] == sent - rejected
    assert c['merged_commands'] == c['commands'] - 1
    assert c['input_samples'] == 1
    stamps = [j[0] for j in h.joints['']]
    assert _grid_ok(stamps, T0_NS, T0_NS + 80 * MS)
    assert len(stamps) == 81 + 1 and stamps == sorted(stamps)
    assert _finite_outputs(h)
    assert h.wait(lambda: h.reports())
    (report,) = h.reports()
    assert 'merged' in values(report)['warnings']
    assert len(injector.stepper.schedule.intervals) <= 1, 'only the last one is kept'


def test_short_pulse_storm_is_coalesced(harness):
    """Separate pulses (20 us every 100 us of sim time, each a level change): at most one input
    sample per grid period; every pulse is still an injection with a report."""
    h = harness()
    h.set_clock(T0_NS)
    injector = h.node.injectors[0]
    t = T0_NS
    for _ in range(100):
        t += 100_000
        h.set_clock(t)
        _flood(h, [20e-6])
    h.run_to(T0_NS + 20 * MS)
    c = injector.counters
    assert c['commands'] == 100 and c['merged_commands'] == 0
    assert c['input_samples'] + c['coalesced_input_samples'] == 100
    assert c['input_samples'] <= 11
    stamps = [j[0] for j in h.joints['']]
    assert _grid_ok(stamps, T0_NS, T0_NS + 20 * MS) and _finite_outputs(h)
    assert len(stamps) <= 21 + 11
    assert h.wait(lambda: len(h.reports()) == 100)
    assert len(injector.stepper.schedule.intervals) <= 1


def test_schedule_stays_bounded_with_gate_and_commands():
    """forget_before at every pulse end: gate toggles, overlapping and separate commands for
    10 s of model time never leave more than a couple of intervals in the schedule."""
    for driver in ('collapse', 'peak_hold'):
        stepper = InjectorStepper(InjectorParams(driver=driver), t0_s=0.0)
        longest = 0
        for k in range(2000):
            t = k * 0.005
            stepper.advance_to(t)
            if k % 4 == 0:
                stepper.set_switch(t, True)
            elif k % 4 == 1:
                stepper.command_pulse(t, 0.003)  # merges with the gate
            elif k % 4 == 2:
                stepper.set_switch(t, False)
            else:
                stepper.command_pulse(t, 0.001)
                stepper.command_pulse(t, 0.002)
            longest = max(longest, len(stepper.schedule.intervals))
            stepper.pop_reports()
        assert longest <= 2, driver
