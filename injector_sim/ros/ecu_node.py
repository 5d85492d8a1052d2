"""A small sequential gas-injection ECU as a ROS 2 node (see docs/ecu.md).

The node wraps the ROS-free core :mod:`injector_sim.ecu.controller` and
:mod:`injector_sim.ecu.accounting`:

- demand: ``rpm`` and ``load`` give the target gas mass per cylinder and cycle;
- injectors: ``injector_topics``, or (default) every injector that the node ``injector_node``
  serves (its ``injector_names``), one cylinder each;
- timing: one injection per cylinder per four-stroke cycle, in the firing order, equally
  spaced by cycle / N on the node's clock, each planned ``schedule_lead_s`` ahead and from
  then on carried in every message on the node's ``~/schedule`` with its intended start until
  it starts (a rolling horizon, :mod:`injector_sim.ecu.link`, best effort: a lost message
  costs nothing, the node deduplicates by intended start), so the node starts it exactly
  there. A plain thread with absolute deadlines sends them (like the injector node's
  sampler): an rclpy timer would add the executor's wake-up jitter and drift;
- pulse width from the per-injector characteristic (dead time + mass / flow), learned from the
  injectors' own pulse reports on /diagnostics (only pulses in the linear region), matched to
  their commands by intended start (:mod:`injector_sim.ecu.accounting`);
- diagnostics: :class:`injector_sim.ecu.controller.FaultDetector` per injector on those reports; a
  confirmed fault is published at once on /diagnostics at level ERROR, and in the periodic
  status per cylinder (target, delivered mass, error, learned dead time and flow, fault,
  injections in time and late);
- awareness: an injection without its pulse report ``report_timeout_s`` after its end is
  unconfirmed (warned, status WARN), a serving node that owes reports and says nothing is
  silent (warned, engine status ERROR) until it speaks again; late starts are warned.
"""

from __future__ import annotations

import statistics
import sys
import threading
import time
from collections import deque
from dataclasses import replace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory

from injector_sim.ecu.controller import (
    FAULT_MESSAGES,
    EngineConfig,
    FaultDetector,
    InjectorCharacteristic,
    cycle_period_s,
    firing_order_for,
    is_linear_region,
    target_gas_mass_kg,
)
from injector_sim.ecu.cylinder import Cylinder, percentile
from injector_sim.ecu.link import WATCH_PERIOD_S, NodeWatch, PlannedInjection, RollingHorizon
from injector_sim.interface import (
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    SCHEDULE_TOPIC,
    injector_prefix,
)
from injector_sim.interface import NODE_NAME as INJECTOR_NODE_NAME
from injector_sim.model.params import ParameterError
from injector_sim.ros.diagnostics import diagnostic_array, key_values
from injector_sim.ros.main import WorkerThread, run_until_signal
from injector_sim.ros.parameters import declare_settings
from injector_sim.ros.qos import DIAGNOSTICS_QOS
from injector_sim.ros.schedule import Injection, horizon_messages, matched_publishers, schedule_qos
from injector_sim.serving.settings import injector_names
from injector_sim.settings import Setting
from injector_sim.stamps import NS_PER_S, seconds_to_ns
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    STATUS_SUFFIX,
    decode_report_values,
)

NODE_NAME = 'ecu_demo'
DEFAULT_INJECTOR_NODE = '/' + INJECTOR_NODE_NAME
"""The node whose injectors the ECU discovers by default: ``ros2 run injector_sim node``."""
CLOSE_GUARD_S = 3e-3
"""An injection is not scheduled before the previous pulse of its injector ended plus this
(the plunger closes ~2.1 ms after the pulse end): two injections must not merge."""
WARN_AFTER_S = 5.0
"""How long the ECU waits for its injectors before it says what it is waiting for."""
STATUS_DIGITS = 6
"""Significant digits of the ECU's status values."""


class ConfigError(ValueError):
    """Invalid startup parameters (exit code 1, no traceback)."""


SETTINGS: dict[str, Setting] = {
    'rpm': Setting(2000.0, 'engine speed [1/min]', minimum=100.0, maximum=10000.0),
    'load': Setting(0.5, 'engine load: fraction of the full-load air charge [-]', minimum=0.0,
                    maximum=1.0),
    'cylinders': Setting(0, 'number of cylinders (four-stroke); 0: one per injector',
                         read_only=True, minimum=0, maximum=16),
    'firing_order': Setting([1, 3, 4, 2], 'firing order: a permutation of 1..cylinders (with '
                            'cylinders 0 and another number of injectors: the standard order '
                            'for that number)', read_only=True),
    'injector_topics': Setting(
        [''], 'topic prefix of the injector of cylinder 1, 2, ... (its injections go to the '
        '~/schedule of the node serving <prefix>/command; its pulse reports are the '
        '/diagnostics statuses with hardware_id <prefix>); empty: every injector of '
        'injector_node', read_only=True),
    'injector_node': Setting(DEFAULT_INJECTOR_NODE, 'the injector node whose injectors (its '
                             'injector_names) are the cylinders when injector_topics is empty',
                             read_only=True),
    'schedule_lead_s': Setting(0.2, 'how long before its intended start an injection is '
                               "planned and first sent [s] (inside the node's "
                               'max_schedule_horizon_s, 1 s): how long a starved node or ECU '
                               'may hold it up without a late start',
                               minimum=0.0, maximum=0.9, exclusive_minimum=True),
    'schedule_repeat_period_s': Setting(
        0.02, 'a schedule message goes out at each planning and at least this often while '
        'injections are planned [s]; each carries every planned one not started yet (a '
        'rolling horizon: each travels in about schedule_lead_s / min(spacing, this) '
        'messages, at least 3)', minimum=0.001, maximum=1.0),
    'report_timeout_s': Setting(
        0.25, 'an injection whose pulse report has not come this long after its end is '
        'unconfirmed (warned); a serving node owing reports and silent this long is silent '
        '(warned, status ERROR) [s]', minimum=0.01, maximum=10.0),
    'max_duty': Setting(0.8, 'longest pulse as a fraction of the cycle [-]', minimum=0.05,
                        maximum=0.95),
    'enabled': Setting(True, 'send injections (false: fuel cut, the schedule keeps running)'),
    'initial_dead_time_s': Setting(1.0e-3, 'starting guess of the dead time [s]',
                                   read_only=True, minimum=0.0, maximum=0.02),
    'initial_flow_kg_per_s': Setting(1.5e-3, 'starting guess of the static flow [kg/s]',
                                     read_only=True, minimum=1e-6, maximum=1.0),
    'cylinder_volume_m3': Setting(0.4e-3, 'swept volume per cylinder [m^3]', read_only=True,
                                  minimum=1e-6, maximum=0.01),
    'volumetric_efficiency': Setting(0.85, 'volumetric efficiency [-]', read_only=True,
                                     minimum=0.05, maximum=1.5),
    'gas': Setting('lpg', 'fuel gas (lpg propane butane methane)', read_only=True),
    'fault_confirm': Setting(3, 'consecutive pulse reports that confirm a fault',
                             read_only=True, minimum=1, maximum=1000),
    'error_tolerance': Setting(0.02, 'relative mass error above which a cylinder is WARN [-]',
                               minimum=0.0, maximum=1.0),
    'diagnostics_period_s': Setting(1.0, 'period of the ECU status on /diagnostics [s]',
                                    read_only=True, minimum=0.01, maximum=3600.0),
}


class EcuDemo(Node):
    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_settings(self, SETTINGS)
        for name, value in p.items():
            SETTINGS[name].check(name, value)
        # Relative names resolve in this node's namespace (a namespaced bench).
        topics = [self.resolve_topic_name(t.rstrip('/')) for t in p['injector_topics'] if t]
        self._cylinder_count = int(p['cylinders'])
        self._firing_order = tuple(int(c) for c in p['firing_order'])
        self.injector_node = p['injector_node']
        if topics:
            self._check_cylinders(topics)
        try:  # validated now (a discovered count may adapt the order: _set_cylinders)
            self.engine = EngineConfig(
                cylinders=self._cylinder_count or len(topics) or len(self._firing_order),
                firing_order=self._firing_order,
                cylinder_volume_m3=float(p['cylinder_volume_m3']),
                volumetric_efficiency=float(p['volumetric_efficiency']), gas=p['gas'])
        except ValueError as error:
            raise ConfigError(str(error)) from None
        self.injector_node = self.resolve_topic_name(self.injector_node)
        self._topics = topics
        self.lock = threading.Lock()
        self.rpm = float(p['rpm'])
        self.load = float(p['load'])
        self.max_duty = float(p['max_duty'])
        self.enabled = bool(p['enabled'])
        self.error_tolerance = float(p['error_tolerance'])
        self.schedule_lead_s = float(p['schedule_lead_s'])
        self.schedule_repeat_period_s = float(p['schedule_repeat_period_s'])
        self.report_timeout_s = float(p['report_timeout_s'])
        self._initial = (float(p['initial_dead_time_s']), float(p['initial_flow_kg_per_s']),
                         int(p['fault_confirm']))
        self.cylinders: list[Cylinder] = []
        self._by_topic: dict[str, Cylinder] = {}
        self._schedule_pubs: dict[str, object] = {}
        self._horizons: dict[str, RollingHorizon] = {}
        """Per schedule topic (serving node): its planned injections."""
        self._watches: dict[str, NodeWatch] = {}
        """Per schedule topic: whether its node still answers."""
        self._joints: dict[str, list[str]] = {}
        self._by_joint: dict[tuple[str, str], Cylinder] = {}
        self._watched_ns = 0
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.on_diagnostics,
                                 DIAGNOSTICS_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(float(p['diagnostics_period_s']), self.publish_status)
        self.injections = 0
        self._status_count = 0
        self.fuel_cuts = 0
        self.resyncs = 0
        self.send_delays_s: deque = deque(maxlen=2000)
        where = f'injectors {topics}' if topics else f'the injectors of {self.injector_node}'
        self.get_logger().info(f'{where}, {self.rpm:g} rpm, load {self.load:g}, injections '
                               f'scheduled {self.schedule_lead_s * 1e3:g} ms ahead')
        self._scheduler = WorkerThread(self._run_scheduler, 'ecu_scheduler')
        self._stop = self._scheduler.stopping
        self._scheduler.start()

    def _check_cylinders(self, topics: list[str]) -> None:
        """One distinct injector per cylinder (``cylinders`` 0: as many as there are)."""
        n = self._cylinder_count or len(topics)
        if len(topics) != n or len(set(topics)) != n:
            raise ConfigError(f'injector_topics {topics!r}: expected {n} distinct topic '
                              'prefixes, one per cylinder')

    def destroy_node(self) -> None:
        self.stop_scheduler()
        super().destroy_node()

    def stop_scheduler(self) -> None:
        self._scheduler.stop()

    # Parameters.
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Runtime settings (the ones not read-only) are attributes of the same name."""
        changes = {p.name: p.value for p in parameters if p.name in SETTINGS}
        try:
            for name, value in changes.items():
                SETTINGS[name].check(name, value)
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        with self.lock:
            for name, value in changes.items():
                if not SETTINGS[name].read_only:
                    setattr(self, name, SETTINGS[name].kind(value))
        return SetParametersResult(successful=True)

    # Injectors.
    def _discover(self) -> list[str] | None:
        """Topic prefixes of the injectors ``injector_node`` serves, from its
        ``injector_names`` parameter (the node's own word, complete at once: the graph shows
        its subscriptions one by one); waits for the node. None when stopped."""
        client = AsyncParameterClient(self, self.injector_node)
        started = time.monotonic()
        warned = False
        while not self._stop.is_set():
            if client.services_are_ready():
                done = threading.Event()
                future = client.get_parameters(['injector_names'])
                future.add_done_callback(lambda _, done=done: done.set())
                if done.wait(2.0) and future.result() is not None and future.result().values:
                    names = injector_names(future.result().values[0].string_array_value)
                    return [injector_prefix(self.injector_node, n).rstrip('/')
                            for n in names or ['']]
            if not warned and time.monotonic() - started > WARN_AFTER_S:
                warned = True
                self.get_logger().warning(f'waiting for the injector node {self.injector_node} '
                                          '(injector_topics is empty: its injectors are the '
                                          'cylinders)')
            self._stop.wait(0.1)
        return None

    def _set_cylinders(self, topics: list[str]) -> None:
        n = len(topics)
        order = (self._firing_order if self._cylinder_count or self._topics
                 else firing_order_for(n, self._firing_order))
        dead_time_s, flow_kg_per_s, confirm = self._initial
        with self.lock:
            self.engine = replace(self.engine, cylinders=n, firing_order=order)
            self.cylinders = [
                Cylinder(i + 1, topic, InjectorCharacteristic(dead_time_s=dead_time_s,
                                                              flow_kg_per_s=flow_kg_per_s),
                         FaultDetector(confirm=confirm))
                for i, topic in enumerate(topics)]
            self._by_topic = {c.topic: c for c in self.cylinders}
        self.get_logger().info(f'{n} cylinder(s), firing order {list(order)}, injectors '
                               f'{topics}')

    def _serving_node(self, cylinder: Cylinder) -> str | None:
        """The node serving the injector: the one subscribed to ``<prefix>/command`` whose
        fully qualified name prefixes it (its private topic)."""
        topic = f'{cylinder.topic}/{COMMAND_TOPIC}'
        for info in self.get_subscriptions_info_by_topic(topic):
            fqn = (info.node_namespace.rstrip('/') + '/' + info.node_name).rstrip('/')
            if topic.startswith(fqn + '/'):
                return fqn
        return None

    def _injector_connected(self, cylinder: Cylinder) -> bool:
        """The node serving the injector is known, the graph shows its own subscription of its
        ``~/schedule`` (not a recorder's), our publisher matches every known best-effort one
        of that topic (a reliable one cannot take best effort: named in the warning), and the
        node's status counts every publisher we know of (ours too) as matched by it: a
        best-effort reader drops what comes before its side matched (seconds under loss)."""
        if cylinder.schedule_topic is None:
            node = self._serving_node(cylinder)
            if node is None:
                return False
            cylinder.joint = cylinder.topic[len(node):].strip('/')
            cylinder.schedule_topic = f'{node}/{SCHEDULE_TOPIC}'
            if cylinder.schedule_topic not in self._schedule_pubs:
                self._schedule_pubs[cylinder.schedule_topic] = self.create_publisher(
                    JointTrajectory, cylinder.schedule_topic, schedule_qos())
        infos = [i for i in self.get_subscriptions_info_by_topic(cylinder.schedule_topic)
                 if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT]
        serving = cylinder.schedule_topic[:-len(SCHEDULE_TOPIC) - 1]
        listening = any(f"{i.node_namespace.rstrip('/')}/{i.node_name}" == serving
                        for i in infos)
        topic = cylinder.schedule_topic
        return (listening and self._schedule_pubs[topic].get_subscription_count() >= len(infos)
                and cylinder.node_schedule_publishers >= self.count_publishers(topic))

    def _wait_for_injectors(self) -> bool:
        """Start the engine once every injector listens (an injection published before that
        would be lost); False when stopped first."""
        started = time.monotonic()
        warned = False
        while not self._stop.is_set():
            missing = [c.topic for c in self.cylinders if not self._injector_connected(c)]
            if not missing:
                self._start_links()
                self.get_logger().info('all injectors connected: starting injection')
                return True
            if not warned and time.monotonic() - started > WARN_AFTER_S:
                warned = True
                self.get_logger().warning(
                    f'waiting for injectors {missing} (no node serves them, its ~/schedule '
                    'subscription is reliable, or its status has not yet counted our publisher)')
            self._stop.wait(0.05)
        return False

    def _start_links(self) -> None:
        """A rolling horizon and a watch per serving node, from now."""
        now_ns = self._now_ns()
        with self.lock:
            for c in self.cylinders:
                topic = c.schedule_topic
                if topic not in self._horizons:
                    self._horizons[topic] = RollingHorizon()
                    self._watches[topic] = NodeWatch(topic[:-len(SCHEDULE_TOPIC) - 1], now_ns)
                    self._joints[topic] = []
                self._joints[topic].append(c.joint)
                self._by_joint[topic, c.joint] = c

    # Timing.
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _run_scheduler(self) -> None:
        """Injection k at ``t_k = t_(k-1) + cycle/N`` (node clock, absolute, integer ns), sent
        at ``t_k - schedule_lead_s``: nothing accumulates, a late wake-up delays one send, not
        the ones after it, and the node starts each at ``t_k`` if it arrives in time."""
        while not self._stop.is_set() and self._now_ns() <= 0:  # sim time: wait for /clock
            self._stop.wait(0.01)
        topics = self._topics or self._discover()
        if topics is None:
            return
        try:
            self._check_cylinders(topics)
        except ConfigError as error:
            self.get_logger().error(f'{self.injector_node}: {error}: not injecting')
            return
        self._set_cylinders(topics)
        if not self._wait_for_injectors():
            return
        order = self.engine.firing_order
        n = len(order)
        next_ns = self._now_ns() + seconds_to_ns(self.schedule_lead_s) + 10_000_000
        k = 0
        while not self._stop.is_set():
            lead_ns = round(self.schedule_lead_s * NS_PER_S)
            now_ns = self._now_ns()
            self._tend_links(now_ns)
            remaining_s = (next_ns - lead_ns - now_ns) / NS_PER_S
            if remaining_s > 0.0:
                # capped: a sim clock may run at another rate; 5 ms keeps rpm changes prompt
                self._stop.wait(min(remaining_s, 0.005))
                continue
            try:
                with self.lock:
                    cycle_ns = seconds_to_ns(cycle_period_s(self.rpm))
                    self._inject(self.cylinders[order[k % n] - 1], next_ns, next_ns - lead_ns,
                                 cycle_ns)
            except Exception as error:  # keep the engine running; a dead context ends it
                if not self.context.ok():
                    break
                self.get_logger().error(f'scheduler: {type(error).__name__}: {error}',
                                        throttle_duration_sec=1.0)
            k += 1
            next_ns += cycle_ns // n
            now_ns = self._now_ns()
            if now_ns - (next_ns - lead_ns) > cycle_ns:  # starved for a cycle: start from now
                self.resyncs += 1
                self.get_logger().warning(
                    f'scheduler fell behind by {(now_ns - next_ns + lead_ns) / 1e6:.1f} ms: '
                    f'resynchronised ({self.resyncs} so far)', throttle_duration_sec=1.0)
                next_ns = now_ns + lead_ns

    def _inject(self, cylinder: Cylinder, intended_ns: int, due_ns: int, cycle_ns: int) -> None:
        """Schedule one injection of ``cylinder`` at ``intended_ns`` (sent now, due at
        ``due_ns``)."""
        target = target_gas_mass_kg(self.engine, self.load)
        width = cylinder.characteristic.width_for(target, self.max_duty * cycle_ns / NS_PER_S)
        cylinder.last_target_kg = target
        if not self.enabled or width <= 0.0:
            self.fuel_cuts += 1
            return
        if intended_ns < cylinder.busy_until_ns:  # the previous pulse is not over: no merge
            cylinder.delayed_commands += 1
            intended_ns = cylinder.busy_until_ns
        self._horizons[cylinder.schedule_topic].plan(
            PlannedInjection(intended_ns, cylinder.joint, width, target))
        now_ns = self._now_ns()
        self._send(cylinder.schedule_topic, now_ns)
        self.send_delays_s.append((now_ns - due_ns) / NS_PER_S)
        cylinder.busy_until_ns = intended_ns + round((width + CLOSE_GUARD_S) * NS_PER_S)
        self.injections += 1
        cylinder.last_width_s = width

    def _send(self, topic: str, now_ns: int) -> None:
        """The node's planned injections when a message is due (hold ``lock``); one sent the
        first time enters its cylinder's ledger (``commands``: what was sent)."""
        horizon, period_ns = self._horizons[topic], round(self.schedule_repeat_period_s * NS_PER_S)
        planned = horizon.to_send(now_ns, period_ns)
        for p in horizon.first_sent:
            self._by_joint[topic, p.joint].ledger.sent(p.intended_ns, p.width_s, p.target_kg)
        for msg in horizon_messages(self._joints[topic], [
                Injection(p.joint, p.intended_ns, p.width_s) for p in planned]):
            self._schedule_pubs[topic].publish(msg)

    # Awareness.
    def _tend_links(self, now_ns: int) -> None:
        """Send the horizons that are due; every :data:`WATCH_PERIOD_S` look for unconfirmed
        injections, late ones and silent nodes, and warn."""
        with self.lock:
            for topic in self._horizons:
                self._send(topic, now_ns)
            if now_ns - self._watched_ns < WATCH_PERIOD_S * NS_PER_S:
                return
            self._watched_ns = now_ns
            timeout_ns = round(self.report_timeout_s * NS_PER_S)
            owing = set()
            for c in self.cylinders:
                c.unconfirmed = c.ledger.overdue(now_ns, timeout_ns)
                if c.unconfirmed:
                    owing.add(c.schedule_topic)
                warning = c.lost_late_warning(now_ns / NS_PER_S, self.report_timeout_s)
                if warning:
                    self.get_logger().warning(warning)
            for topic, watch in self._watches.items():
                watch.timeout_ns = timeout_ns
                if watch.check(now_ns, topic in owing):
                    owed = sum(c.unconfirmed for c in self.cylinders
                               if c.schedule_topic == topic)
                    self.get_logger().warning(
                        f'injector node {watch.name} silent for '
                        f'{(now_ns - watch.last_heard_ns) / NS_PER_S:.3f} s (dead?): {owed} '
                        'injection(s) without their pulse report; still sending')

    # Reports.
    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            with self.lock:
                cylinder = self._by_topic.get(status.hardware_id)
                if cylinder is None or status.name not in (
                        cylinder.topic + PULSE_STATUS_SUFFIX, cylinder.topic + STATUS_SUFFIX):
                    continue  # not the serving node's (the ECU's own statuses share the id)
                self._heard(cylinder)
                if status.name.endswith(PULSE_STATUS_SUFFIX):
                    values = {kv.key: kv.value for kv in status.values}
                    self._on_report(cylinder, decode_report_values(values))
                else:
                    cylinder.node_schedule_publishers = matched_publishers(status.values)

    def _heard(self, cylinder: Cylinder) -> None:
        watch = self._watches.get(cylinder.schedule_topic)
        if watch is None:
            return
        silent_ns = watch.heard(self._now_ns())
        if silent_ns is not None:
            self.get_logger().info(f'injector node {watch.name} answers again after '
                                   f'{silent_ns / NS_PER_S:.3f} s')

    def _on_report(self, cylinder: Cylinder, report: dict) -> None:
        if (report.get('max_lift_m') or 0.0) > 0.0:
            cylinder.openings += 1
        sent = cylinder.ledger.report(report['start_stamp_ns'], report.get('width_s'),
                                      report.get('lateness_s'))
        mass = report.get('injected_mass_kg')
        cylinder.last_mass_kg = mass
        if sent is not None and mass is not None and sent.target_kg > 0.0:
            cylinder.last_error = mass / sent.target_kg - 1.0
            cylinder.errors.append(cylinder.last_error)
        was = cylinder.detector.fault
        new = cylinder.detector.observe(report)
        if new is not None:
            self.get_logger().error(f'cylinder {cylinder.number} ({cylinder.topic}): '
                                    f'{FAULT_MESSAGES[new]}')
            self.pub_diagnostics.publish(self._array([self._cylinder_status(cylinder)]))
        elif was is not None and cylinder.detector.fault is None:
            self.get_logger().info(f'cylinder {cylinder.number} ({cylinder.topic}): fault '
                                   f'{was} cleared')
        if cylinder.detector.fault in (None, 'reduced_stroke') and is_linear_region(report):
            cylinder.characteristic.update(report['width_s'], mass)

    # Diagnostics.
    def _array(self, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
        return diagnostic_array(self._now_ns(), statuses)

    def _cylinder_status(self, c: Cylinder) -> DiagnosticStatus:
        fault = c.detector.fault
        values = c.status_values()
        link = c.link_problems()
        if fault is not None:
            level, message = DiagnosticStatus.ERROR, FAULT_MESSAGES[fault]
        elif link:
            level, message = DiagnosticStatus.WARN, link
        elif c.last_error is not None and abs(c.last_error) > self.error_tolerance:
            level, message = DiagnosticStatus.WARN, (
                f'mass error {100 * c.last_error:+.1f} % (adapting)')
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        return DiagnosticStatus(
            level=level, name=f'{self.get_name()}: cylinder {c.number}', message=message,
            hardware_id=c.topic, values=key_values(values, STATUS_DIGITS))

    def _silent_nodes(self, now_ns: int) -> list[str]:
        return [f'{w.name} silent for {w.silent_for_ns(now_ns) / NS_PER_S:.3f} s'
                for w in self._watches.values() if w.silent_since_ns is not None]

    def _engine_status(self) -> DiagnosticStatus:
        delays = list(self.send_delays_s)
        faults = [c.number for c in self.cylinders if c.detector.fault is not None]
        values = {
            'rpm': self.rpm, 'load': self.load, 'cycle_s': cycle_period_s(self.rpm),
            'target_mass_kg': target_gas_mass_kg(self.engine, self.load),
            'enabled': self.enabled, 'cylinders': len(self.cylinders),
            'schedule_lead_s': self.schedule_lead_s, 'injections': self.injections,
            'in_time': sum(c.ledger.in_time for c in self.cylinders),
            'late': sum(c.ledger.late for c in self.cylinders), 'fuel_cuts': self.fuel_cuts,
            'resyncs': self.resyncs, 'unconfirmed': sum(c.unconfirmed for c in self.cylinders),
            'missing_reports': sum(c.ledger.missing_reports for c in self.cylinders),
            'schedule_messages': sum(h.messages for h in self._horizons.values()),
            'schedule_copies': sum(h.copies for h in self._horizons.values()),
            'silent_nodes': sum(w.silent_since_ns is not None for w in self._watches.values()),
            'node_silences': sum(w.silences for w in self._watches.values()),
            'send_delay_median_s': statistics.median(delays) if delays else None,
            'send_delay_p99_s': percentile(delays, 0.99),
            'send_delay_max_s': max(delays) if delays else None,
        }
        silent = self._silent_nodes(self._now_ns())
        troubled = [c.number for c in self.cylinders if c.link_problems()]
        if silent:
            level = DiagnosticStatus.ERROR
            message = 'injector node ' + ', '.join(silent) + ' (dead?)'
        elif faults:
            level = DiagnosticStatus.ERROR
            message = 'faulty injector(s) on cylinder(s) ' + ', '.join(map(str, faults))
        elif troubled:
            level = DiagnosticStatus.WARN
            message = ('lost, unconfirmed or late injections on cylinder(s) '
                       + ', '.join(map(str, troubled)))
        elif not self.cylinders:
            level, message = DiagnosticStatus.WARN, 'waiting for injectors'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        return DiagnosticStatus(level=level, name=f'{self.get_name()}: engine', message=message,
                                hardware_id=self.get_fully_qualified_name(),
                                values=key_values(values, STATUS_DIGITS))

    def publish_status(self) -> None:
        with self.lock:
            statuses = [self._engine_status()] + [self._cylinder_status(c)
                                                  for c in self.cylinders]
            for c in self.cylinders:
                c.mark_status()
            self._status_count += 1
            if self._status_count % 5 == 1:
                self.get_logger().info(self._summary())
        self.pub_diagnostics.publish(self._array(statuses))

    def _summary(self) -> str:
        parts = [c.summary_text() for c in self.cylinders]
        return (f'{self.rpm:g} rpm, load {self.load:g}, target '
                f'{target_gas_mass_kg(self.engine, self.load) * 1e6:.3f} mg, {self.injections} '
                'injections; ' + ('; '.join(parts) or 'waiting for injectors'))


def _finish(node: EcuDemo) -> None:
    node.stop_scheduler()
    node.publish_status()  # the final counts
    time.sleep(0.1)


def main(args: list[str] | None = None) -> int:
    """Run the ECU until SIGINT or SIGTERM; exit code 0, or 1 for invalid parameters."""
    return run_until_signal(EcuDemo, 'injector_sim ecu_demo', args, (ConfigError, ParameterError),
                            on_stop=_finish)


if __name__ == '__main__':
    sys.exit(main())
