"""The node's ROS translation, in this process under sim time: topics from the interface table,
parameters and descriptors through rclpy, diagnostics encoding. A /clock publisher driven by the
test, the node and a test subscriber share one executor spun here (see test/conftest.py for the
network rule). The serving arithmetic itself is tested without rclpy in test/serving."""

from __future__ import annotations

import math
import re
import threading
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from injector_sim.interface import INPUT_TOPICS, OUTPUT_TOPICS  # noqa: E402
from injector_sim.model.automaton.reports import PulseReport  # noqa: E402
from injector_sim.model.automaton.stepper import InjectorStepper  # noqa: E402
from injector_sim.model.params import (  # noqa: E402
    PARAMETER_FIELDS,
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
)
from injector_sim.ros.diagnostics import injector_status, pulse_status  # noqa: E402
from injector_sim.ros.node import InjectorNode  # noqa: E402
from injector_sim.ros.parameters import setting_descriptor  # noqa: E402
from injector_sim.ros.qos import output_qos  # noqa: E402
from injector_sim.ros.schedule import (  # noqa: E402
    Injection,
    horizon_message,
    matched_publishers,
    schedule_qos,
)
from injector_sim.ros.waiting import wait_for  # noqa: E402
from injector_sim.serving import (  # noqa: E402
    REPORT_COUNTERS,
    SERVING_SETTINGS,
    InjectorSummary,
    ServedReport,
)
from injector_sim.storage.report_codec import REPORT_FIELDS, decode_report_values  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
T0_NS = 1_000_000_000  # first /clock reading: 1 s
MS = 1_000_000
FLOAT_TOPICS = ('voltage', 'current', 'lift', 'force', 'mass_flow')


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
                JointState, prefix + 'joint_states',
                lambda m, n=name: self.joints[n].append(
                    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.position[0],
                     m.velocity[0], m.effort[0], list(m.name))), qos)
            for topic in FLOAT_TOPICS:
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

    def counters(self, name: str = '') -> dict[str, int]:
        return self.node.server.injector(name).counters

    def wait(self, predicate, timeout_s=60.0) -> bool:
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
        for injector in self.node.server.injectors:
            n = injector.counters['samples']
            if len(self.joints[injector.name]) < n or any(
                    len(self.floats[f'{injector.name}/{t}']) < n for t in FLOAT_TOPICS):
                return False
        return True

    def run_to(self, t_ns: int, step_ns: int = MS) -> None:
        while self.now_ns + step_ns <= t_ns:
            self.set_clock(self.now_ns + step_ns)
        if self.now_ns < t_ns:
            self.set_clock(t_ns)

    def _send(self, pub, msg, counter, name=''):
        counters = self.counters(name)
        before = sum(counters[k] for k in counter)
        pub.publish(msg)
        assert self.wait(lambda: sum(counters[k] for k in counter) > before)
        assert self.wait(self.drained)

    def command(self, width_s: float, name: str = '') -> None:
        self._send(self.cmd[name], Float64(data=width_s), ('commands', 'rejected_commands'),
                   name)

    def set_gate(self, on: bool, name: str = '') -> None:
        self._send(self.gate[name], Bool(data=on), ('gate_edges',), name)

    def statuses(self, suffix: str):
        return [s for a in self.diagnostics for s in a.status if s.name.endswith(suffix)]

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


# --- topics ---------------------------------------------------------------------------------
def test_topics_are_the_interface_table(harness):
    h = harness(overrides=[Parameter('injector_names', value=['inj1', 'inj2'])],
                names=('inj1', 'inj2'))
    node = h.node
    published = dict(node.get_publisher_names_and_types_by_node('injector', '/'))
    subscribed = dict(node.get_subscriber_names_and_types_by_node('injector', '/'))
    for name in ('inj1', 'inj2'):
        for topic in OUTPUT_TOPICS:
            assert published[f'/injector/{name}/{topic.name}'] == [topic.msg_type]
        for topic, msg_type in INPUT_TOPICS.items():
            assert subscribed[f'/injector/{name}/{topic}'] == [msg_type]
    assert published['/diagnostics'] == ['diagnostic_msgs/msg/DiagnosticArray']


def test_a_command_becomes_messages_with_the_stepper_states(harness):
    h = harness()
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 10 * MS)
    h.set_clock(T0_NS + 10 * MS + 500_123)
    h.command(0.005)
    t_cmd = h.now_ns
    h.run_to(T0_NS + 30 * MS, step_ns=MS // 2)
    joints = h.joints['']
    stamps = [j[0] for j in joints]
    assert sorted(set(s for s in stamps if s % MS == 0)) == \
        list(range(T0_NS, T0_NS + 31 * MS, MS)) and stamps == sorted(stamps)
    assert [s for s in stamps if s % MS] == [t_cmd]
    assert all(j[4] == ['plunger'] for j in joints)
    stepper = InjectorStepper(InjectorParams(), t0_s=0.0)
    expected = []
    for stamp in stamps:
        if stamp == t_cmd:
            stepper.command_pulse((t_cmd - T0_NS) / 1e9, 0.005)
        expected.append(stepper.advance_to((stamp - T0_NS) / 1e9))
    assert [j[1:4] for j in joints] == [(s.lift_m, s.velocity_m_per_s, s.net_force_n)
                                        for s in expected]
    for topic in OUTPUT_TOPICS:
        if topic.sample_field is not None:
            assert h.floats[f'/{topic.name}'] == [getattr(s, topic.sample_field)
                                                  for s in expected], topic.name
    assert h.wait(lambda: h.statuses(': pulse'))
    (report,) = h.statuses(': pulse')
    assert report.name == '/injector: pulse' and report.hardware_id == '/injector'
    v = decode_report_values(values(report))
    assert v['start_stamp_ns'] == t_cmd
    assert v['full_close_s'] == pytest.approx(2.137e-3, abs=2e-6)
    assert v['commands'] == 1


def test_gate_and_bad_commands_through_topics(harness):
    h = harness()
    h.set_clock(T0_NS)
    for width in (math.nan, -1.0, 0.2):
        h.command(width)
    h.run_to(T0_NS + 5 * MS)
    h.set_gate(True)
    h.run_to(T0_NS + 10 * MS)
    h.set_gate(False)
    h.run_to(T0_NS + 30 * MS)
    c = h.counters()
    assert c['rejected_commands'] == 3 and c['commands'] == 0 and c['gate_edges'] == 2
    assert h.wait(lambda: h.statuses(': pulse'))
    v = values(h.statuses(': pulse')[0])
    assert float(v['width_s']) == pytest.approx(0.005, abs=1e-12)
    assert v['rejected_commands'] == '3'


# --- parameters -----------------------------------------------------------------------------
def test_params_file_and_defaults(harness, tmp_path):
    h = harness(cli_args=['--ros-args', '--params-file', str(REPO / 'config/valtek_type30.yaml')])
    assert h.node.server.params == InjectorParams()
    h.close()
    text = (REPO / 'config/valtek_type30.yaml').read_text()
    custom = tmp_path / 'custom.yaml'
    custom.write_text(text.replace('supply_voltage_v: 12.0', 'supply_voltage_v: 24.0')
                      .replace("driver: 'collapse'", "driver: 'flyback'"))
    h = harness(cli_args=['--ros-args', '--params-file', str(custom)])
    assert h.node.server.params.supply_voltage_v == 24.0
    assert h.node.server.params.driver == 'flyback'


def test_descriptors_are_derived_from_the_declarations(harness):
    node = harness().node
    for name, setting in SERVING_SETTINGS.items():
        d = node.describe_parameter(name)
        assert d == setting_descriptor(name, setting)
        assert d.description == setting.description and d.read_only == setting.read_only
        if setting.kind is float:
            assert d.type == ParameterType.PARAMETER_DOUBLE
            (r,) = d.floating_point_range
            assert (r.from_value, r.to_value) == (setting.minimum, setting.maximum)
            bound = ('> ' if setting.exclusive_minimum else '>= ') + f'{setting.minimum:g}'
            assert bound in d.additional_constraints, name
        elif setting.kind is int:
            (r,) = d.integer_range
            first = setting.minimum + (1 if setting.exclusive_minimum else 0)
            assert (r.from_value, r.to_value) == (first, setting.maximum)
    assert node.describe_parameter('injector_names').type == \
        ParameterType.PARAMETER_STRING_ARRAY
    assert node.describe_parameter('publish_command_sample').type == \
        ParameterType.PARAMETER_BOOL
    for name in PARAMETER_NAMES:
        d = node.describe_parameter(name)
        meta = PARAMETER_FIELDS[name].metadata
        assert not d.dynamic_typing and meta['description'] in d.description
        if d.type == ParameterType.PARAMETER_DOUBLE:
            assert f' [{meta["unit"] or "-"}]' in d.description, name
            assert len(d.floating_point_range) == 1, name
            assert node.get_parameter(name).type_ == Parameter.Type.DOUBLE, name
        else:
            assert d.type == ParameterType.PARAMETER_STRING, name
    for name, setting in SERVING_SETTINGS.items():
        if setting.kind in (int, float):
            d = node.describe_parameter(name)
            assert re.search(r'\[[^\]]+\]', d.description), name
            assert d.floating_point_range or d.integer_range, name
    d = node.describe_parameter('supply_voltage_v')
    assert '[V]' in d.description and 'Table 2' in d.description
    assert d.floating_point_range[0].to_value == 60.0
    assert d.additional_constraints == 'finite and > 0 and <= 60'
    assert node.describe_parameter('driver').additional_constraints == \
        'one of collapse, freewheel, flyback, peak_hold'


def test_set_parameters_go_to_the_core(harness):
    h = harness()
    h.set_clock(T0_NS)
    node = h.node
    result = node.set_parameters([Parameter('stroke_m', value=0.0)])[0]
    assert not result.successful and 'stroke_m=0.0 is not allowed' in result.reason
    result = node.set_parameters([Parameter('max_backlog_s', value=0.0)])[0]
    assert not result.successful
    assert 'max_backlog_s=0.0 is not allowed: expected a finite number > 0' in result.reason
    result = node.set_parameters([Parameter('faults', value=['c=stuck_open'])])[0]
    assert not result.successful and 'names no injector' in result.reason
    for read_only in (Parameter('publish_rate_hz', value=10.0),
                      Parameter('qos_depth', value=5)):
        assert not node.set_parameters([read_only])[0].successful
    assert node.get_parameter('max_backlog_s').value == 0.25
    assert node.server.settings['max_backlog_s'] == 0.25
    h.command(0.005)
    h.run_to(T0_NS + 2 * MS)
    assert node.set_parameters([Parameter('supply_voltage_v', value=24),
                                Parameter('max_backlog_s', value=0.5)])[0].successful
    injector = node.server.injector()
    assert node.server.settings['max_backlog_s'] == 0.5
    assert injector.pending_params.supply_voltage_v == 24.0, 'int accepted for a double'
    h.run_to(T0_NS + 30 * MS)
    assert injector.stepper.params.supply_voltage_v == 24.0
    assert node.set_parameters([Parameter('faults', value=['open_coil'])])[0].successful
    assert injector.fault == 'open_coil'


def test_unknown_parameter_override_is_rejected():
    """rclpy would ignore an undeclared override silently; the node names it."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ParameterError, match=r"'strok_m' \(did you mean 'stroke_m'\?\)"):
            InjectorNode(context=context, parameter_overrides=[
                Parameter('strok_m', value=0.5e-3)])
        with pytest.raises(ParameterError, match='unique'):
            InjectorNode(context=context, parameter_overrides=[
                Parameter('injector_names', value=['a', 'a'])])
        with pytest.raises(ParameterError, match='max_pulse_width_s=0.0 is not allowed'):
            InjectorNode(context=context, parameter_overrides=[
                Parameter('max_pulse_width_s', value=0.0)])
    finally:
        rclpy.shutdown(context=context)


# --- diagnostics ----------------------------------------------------------------------------
def test_pulse_status_encoding():
    report = PulseReport(start_s=0.0105, width_s=0.005, opening_delay_s=2.17e-3,
                         max_lift_m=4e-4, peak_current_a=2.9, injected_mass_kg=6.7e-6,
                         warnings=['pulse too short to reach the stop', 'x'])
    counters = {k: i for i, k in enumerate(REPORT_COUNTERS)}
    status = pulse_status('/injector/inj1', ServedReport(report, T0_NS + 7, counters))
    assert status.name == '/injector/inj1: pulse' and status.hardware_id == '/injector/inj1'
    assert status.level == DiagnosticStatus.WARN
    assert status.message == 'pulse too short to reach the stop; x'
    v = values(status)
    assert list(v) == ['start_stamp', *(k for k in REPORT_FIELDS if k != 'warnings'),
                       'warnings', *REPORT_COUNTERS]
    assert v['start_stamp'] == '1.010500007' and v['full_open_s'] == 'n/a'
    assert v['opening_delay_s'] == '0.00217' and v['overruns'] == '3'
    ok = pulse_status('/injector', ServedReport(PulseReport(start_s=0.0), 0, counters))
    assert ok.level == DiagnosticStatus.OK and ok.message == 'pulse opened and closed'


def test_injector_status_encoding():
    summary = InjectorSummary('', '/injector', {'mode': 'seated', 'model_time_s': 1.5,
                                                'gate': False, 'commands': 3}, {})
    status = injector_status(summary)
    assert status.level == DiagnosticStatus.OK and status.message == 'ok'
    assert status.name == '/injector: status'
    assert values(status) == {'mode': 'seated', 'model_time_s': '1.5', 'gate': 'False',
                              'commands': '3'}
    warned = injector_status(summary._replace(rises={'rejected_commands': 2, 'overruns': 1}))
    assert warned.level == DiagnosticStatus.WARN
    assert warned.message == 'since the last status: rejected_commands +2, overruns +1'
    faulty = injector_status(summary._replace(values={**summary.values, 'fault': 'open_coil'}))
    assert (faulty.level, faulty.message) == (DiagnosticStatus.WARN, 'fault open_coil injected')
    inactive = injector_status(summary, lifecycle_state='inactive')
    assert (inactive.level, inactive.message) == (DiagnosticStatus.OK, 'inactive')
    assert values(inactive)['lifecycle_state'] == 'inactive'
    assert values(injector_status(summary, extra={'schedule_publishers': 2})) == {
        **values(status), 'schedule_publishers': '2'}


def test_summary_is_published_per_injector(harness):
    h = harness(overrides=[Parameter('injector_names', value=['a', 'b']),
                           Parameter('diagnostics_period_s', value=3600.0)], names=('a', 'b'))
    h.node.publish_summary()  # before the clock started: nothing
    h.set_clock(T0_NS)
    h.node.publish_summary()
    assert h.wait(lambda: len(h.statuses(': status')) == 2)
    h.command(-1.0, 'b')
    h.node.publish_summary()
    assert h.wait(lambda: len(h.statuses(': status')) == 4)
    a, b = h.statuses(': status')[-2:]
    assert (a.name, a.level) == ('/injector/a: status', DiagnosticStatus.OK)
    assert (b.name, b.level) == ('/injector/b: status', DiagnosticStatus.WARN)
    assert values(b)['rejected_commands'] == '1' and values(b)['fault'] == 'none'


def test_the_status_counts_the_schedule_publishers_the_node_matched(harness):
    """What the ECU waits for before its first injection (a best-effort reader drops what
    comes before it matched the writer): the count of the node's own subscription."""
    h = harness(overrides=[Parameter('diagnostics_period_s', value=3600.0)])
    h.set_clock(T0_NS)
    h.node.publish_summary()
    assert h.wait(lambda: len(h.statuses(': status')) == 1)
    assert matched_publishers(h.statuses(': status')[-1].values) == 0
    publisher = h.driver.create_publisher(JointTrajectory, '/injector/schedule', schedule_qos())
    assert h.wait(lambda: publisher.get_subscription_count() == 1)
    h.node.publish_summary()
    assert h.wait(lambda: len(h.statuses(': status')) == 2)
    assert matched_publishers(h.statuses(': status')[-1].values) == 1


def test_a_schedule_is_taken_while_the_outputs_are_being_written(harness):
    """The sampler writes the outputs after letting go of the model's lock, and a
    ``~/schedule`` callback writes none: an injection waits for no DDS write (at 1 kHz with 4
    injectors those were most of the node's CPU, and injections waited behind them). With the
    writing held up on purpose, the injection is taken, and once writing resumes the samples
    come out in order and the injection starts exactly at its instant."""
    h = harness()
    h.set_clock(T0_NS)
    publisher = h.driver.create_publisher(JointTrajectory, '/injector/schedule', schedule_qos())
    assert h.wait(lambda: publisher.get_subscription_count() == 1)
    start_ns = T0_NS + 20 * MS
    counters = h.counters()
    holding, taken, gave_up = threading.Event(), threading.Event(), []

    def write_slowly() -> None:  # a sampler busy writing (until taken, 10 s at most)
        with h.node.publish_lock:
            holding.set()
            gave_up.append(not taken.wait(10.0))

    writer = threading.Thread(target=write_slowly)
    writer.start()
    assert holding.wait(10.0)
    h.now_ns = T0_NS + 5 * MS
    h.clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=h.now_ns).to_msg()))
    assert h.wait(lambda: h.node.get_clock().now().nanoseconds == h.now_ns)
    publisher.publish(horizon_message([''], [Injection('', start_ns, 0.002)]))
    assert h.wait(lambda: counters['scheduled_commands'] == 1)
    taken.set()
    writer.join()
    assert gave_up == [False], 'the schedule callback waited for the writer'
    assert counters['late_commands'] == 0
    assert h.wait(h.drained)
    h.run_to(T0_NS + 40 * MS)
    stamps = [j[0] for j in h.joints['']]
    assert stamps == list(range(T0_NS, T0_NS + 41 * MS, MS))
    assert h.wait(lambda: h.statuses(': pulse'))
    (report,) = h.statuses(': pulse')
    v = decode_report_values(values(report))
    assert (v['start_stamp_ns'], v['lateness_s']) == (start_ns, 0.0)


def test_an_injected_fault_shows_in_that_injectors_status(harness):
    h = harness(overrides=[Parameter('injector_names', value=['inj1', 'inj2']),
                           Parameter('faults', value=['inj2=open_coil']),
                           Parameter('diagnostics_period_s', value=3600.0)],
                names=('inj1', 'inj2'))
    h.set_clock(T0_NS)
    for _ in range(2):  # the fault is a state, not a rise: it stays WARN
        h.node.publish_summary()
    assert h.wait(lambda: len(h.statuses(': status')) == 4)
    inj1, inj2 = h.statuses(': status')[-2:]
    assert (inj1.name, inj1.level) == ('/injector/inj1: status', DiagnosticStatus.OK)
    assert (inj2.name, inj2.level) == ('/injector/inj2: status', DiagnosticStatus.WARN)
    assert inj2.message == 'fault open_coil injected' and values(inj2)['fault'] == 'open_coil'


def test_signals_carry_every_signal_stamped_equal_to_the_float_topics(harness):
    from injector_sim.interface import SIGNAL_NAMES

    h = harness()
    signals = []
    h.driver.create_subscription(
        JointState, '/injector/signals', lambda m: signals.append(
            (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.name),
             list(m.position))), output_qos(1000))
    assert h.wait(lambda: h.driver.count_publishers('/injector/signals') > 0)
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 3 * MS)
    h.set_clock(T0_NS + 3 * MS + 250_000)
    h.command(0.004)
    h.run_to(T0_NS + 20 * MS, step_ns=MS // 2)
    n = h.counters()['samples']
    assert h.wait(lambda: len(signals) >= n)
    assert [s[0] for s in signals] == [j[0] for j in h.joints['']]
    assert all(s[1] == list(SIGNAL_NAMES) for s in signals)
    column = {name: [s[2][k] for s in signals] for k, name in enumerate(SIGNAL_NAMES)}
    for topic in OUTPUT_TOPICS:
        if topic.sample_field is not None:
            assert column[topic.sample_field] == h.floats[f'/{topic.name}'], topic.name
    assert column['velocity_m_per_s'] == [j[2] for j in h.joints['']]
    assert column['net_force_n'] == [j[3] for j in h.joints['']]
    assert max(column['current_a']) > 1.0 and max(column['lift_m']) > 0.0


def test_joint_names_are_unique_per_injector(harness):
    h = harness(overrides=[Parameter('injector_names', value=['inj1', 'inj2'])],
                names=('inj1', 'inj2'))
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 2 * MS)
    assert {tuple(j[4]) for j in h.joints['inj1']} == {('inj1_plunger',)}
    assert {tuple(j[4]) for j in h.joints['inj2']} == {('inj2_plunger',)}


def test_supply_voltage_topic_changes_the_model_not_the_parameter(harness):
    """Behaviour change: the topic used to set the parameter (a change taken when seated);
    now the model follows the input at once and the parameter stays the default."""
    h = harness()
    pub = h.driver.create_publisher(Float64, '/injector/supply_voltage', 10)
    assert h.wait(lambda: pub.get_subscription_count() > 0)
    h.set_clock(T0_NS)
    h.run_to(T0_NS + 2 * MS)
    pub.publish(Float64(data=13.0))
    assert h.wait(lambda: h.counters()['supply_voltage_changes'] == 1)
    assert h.node.server.injector('').stepper.supply_voltage_v == 13.0
    assert h.counters()['parameter_changes'] == 0
    assert h.node.get_parameter('supply_voltage_v').value == 12.0
    pub.publish(Float64(data=-1.0))
    assert h.wait(lambda: h.counters()['rejected_supply_voltages'] == 1)
    h.command(0.002)
    assert h.floats['/voltage'][-1] == 13.0


def test_parameter_types_are_static_and_loose_values_coerced(harness):
    h = harness(overrides=[Parameter('supply_voltage_v', value=13),
                           Parameter('faults', Parameter.Type.BOOL_ARRAY, [])])
    node = h.node
    assert node.get_parameter('supply_voltage_v').type_ == Parameter.Type.DOUBLE
    assert node.get_parameter('supply_voltage_v').value == 13.0
    assert node.server.params.supply_voltage_v == 13.0
    assert node.get_parameter('faults').type_ == Parameter.Type.STRING_ARRAY
    # ros2 param set /injector supply_voltage_v 14  (an integer)
    (result,) = node.set_parameters([Parameter('supply_voltage_v', value=14)])
    assert result.successful, result.reason
    p = node.get_parameter('supply_voltage_v')
    assert p.type_ == Parameter.Type.DOUBLE and p.value == 14.0
    # a string is refused with a reason; the type stays
    (result,) = node.set_parameters([Parameter('supply_voltage_v', value='fourteen')])
    assert not result.successful and result.reason
    assert node.get_parameter('supply_voltage_v').type_ == Parameter.Type.DOUBLE
    # faults:="[]" clears the faults (ROS reads [] as an empty bool array)
    (result,) = node.set_parameters([Parameter('faults', value=['stuck_closed'])])
    assert result.successful and node.server.injector('').fault == 'stuck_closed'
    (result,) = node.set_parameters([Parameter('faults', Parameter.Type.BOOL_ARRAY, [])])
    assert result.successful, result.reason
    assert node.server.injector('').fault == 'none'
    assert node.get_parameter('faults').type_ == Parameter.Type.STRING_ARRAY
    (result,) = node.set_parameters([Parameter('max_scheduled', value=5.0)])
    assert not result.successful, 'a double for an integer is not silently truncated'


def test_reset_service_seats_and_clears(harness):
    from std_srvs.srv import Trigger

    h = harness()
    client = h.driver.create_client(Trigger, '/injector/reset')
    assert h.wait(client.service_is_ready)
    h.set_clock(T0_NS)
    h.command(0.005)
    h.run_to(T0_NS + 3 * MS)
    assert h.counters()['commands'] == 1
    future = client.call_async(Trigger.Request())
    assert h.wait(future.done)
    assert future.result().success and 'seated' in future.result().message
    assert h.counters()['commands'] == 0
    assert h.wait(lambda: any('report cut by a reset' in s.message
                              for s in h.statuses(': pulse')))
    h.run_to(T0_NS + 20 * MS)
    assert h.floats['/current'][-1] == 0.0
