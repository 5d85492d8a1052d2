"""A small sequential gas-injection ECU as a ROS 2 node (see docs/ecu.md).

The node wraps the ROS-free core :mod:`injector_sim.ecu.controller`:

- demand: ``rpm`` and ``load`` give the target gas mass per cylinder and cycle;
- timing: one ``~/command`` per cylinder per four-stroke cycle, in the firing order, equally
  spaced by cycle / N on the node's clock. A plain thread with absolute deadlines sends them
  (like the injector node's sampler): an rclpy timer at the injection spacing would add the
  executor's wake-up jitter and drift;
- pulse width from the per-injector characteristic (dead time + mass / flow), learned from the
  injectors' own pulse reports on /diagnostics (only pulses in the linear region);
- diagnostics: :class:`injector_sim.ecu.controller.FaultDetector` per injector on those reports; a
  confirmed fault is published at once on /diagnostics at level ERROR, and in the periodic
  status per cylinder (target, delivered mass, error, learned dead time and flow, fault).
"""

from __future__ import annotations

import statistics
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from injector_sim.ecu.controller import (
    FAULT_MESSAGES,
    EngineConfig,
    FaultDetector,
    InjectorCharacteristic,
    cycle_period_s,
    is_linear_region,
    target_gas_mass_kg,
)
from injector_sim.interface import COMMAND_TOPIC, DIAGNOSTICS_TOPIC
from injector_sim.model.params import ParameterError
from injector_sim.ros.diagnostics import DIAGNOSTICS_QOS, diagnostic_array, key_values
from injector_sim.ros.main import WorkerThread, run_until_signal
from injector_sim.ros.parameters import declare_settings
from injector_sim.settings import Setting
from injector_sim.storage.report_codec import PULSE_STATUS_SUFFIX, decode_report_values

NODE_NAME = 'ecu_demo'
DEFAULT_TOPICS = ['/injector/inj1', '/injector/inj2', '/injector/inj3', '/injector/inj4']
_NS = 1_000_000_000
_WIDTH_MATCH_S = 1e-7
CLOSE_GUARD_S = 3e-3
"""A command is not sent before the previous pulse of its injector ended plus this (the
plunger closes ~2.1 ms after the pulse end): a late wake-up must not merge two injections."""
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
STATUS_DIGITS = 6
"""Significant digits of the ECU's status values."""


class ConfigError(ValueError):
    """Invalid startup parameters (exit code 1, no traceback)."""


def parse_report(status: DiagnosticStatus) -> dict:
    """A pulse report's key/values as Python values (storage.report_codec)."""
    return decode_report_values({kv.key: kv.value for kv in status.values})


@dataclass
class Sent:
    """A command as sent: schedule instant, width, and the target it was meant to deliver."""

    scheduled_ns: int
    sent_ns: int
    width_s: float
    target_kg: float


@dataclass
class Cylinder:
    number: int
    topic: str  # injector topic prefix, also its hardware_id on /diagnostics
    characteristic: InjectorCharacteristic
    detector: FaultDetector
    publisher: object = None
    pending: deque = field(default_factory=deque)
    commands: int = 0
    reports: int = 0
    openings: int = 0
    missing_reports: int = 0
    unmatched_reports: int = 0
    merged_reports: int = 0
    delayed_commands: int = 0
    busy_until_ns: int = 0
    last_width_s: float | None = None
    last_target_kg: float | None = None
    last_mass_kg: float | None = None
    last_error: float | None = None
    errors: deque = field(default_factory=lambda: deque(maxlen=20))
    start_errors_s: deque = field(default_factory=lambda: deque(maxlen=200))


SETTINGS: dict[str, Setting] = {
    'rpm': Setting(2000.0, 'engine speed [1/min]', minimum=100.0, maximum=10000.0),
    'load': Setting(0.5, 'engine load: fraction of the full-load air charge [-]', minimum=0.0,
                    maximum=1.0),
    'cylinders': Setting(4, 'number of cylinders (four-stroke)', read_only=True, minimum=1,
                         maximum=16),
    'firing_order': Setting([1, 3, 4, 2], 'firing order: a permutation of 1..cylinders',
                            read_only=True),
    'injector_topics': Setting(
        list(DEFAULT_TOPICS), 'topic prefix of the injector of cylinder 1, 2, ... (its '
        '<prefix>/command is commanded; its pulse reports are the /diagnostics statuses with '
        'hardware_id <prefix>)', read_only=True),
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


def _percentile(values, q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class EcuDemo(Node):
    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_settings(self, SETTINGS)
        for name, value in p.items():
            SETTINGS[name].check(name, value)
        topics = [t.rstrip('/') for t in p['injector_topics'] if t]
        n = int(p['cylinders'])
        try:
            self.engine = EngineConfig(
                cylinders=n, firing_order=tuple(int(c) for c in p['firing_order']),
                cylinder_volume_m3=float(p['cylinder_volume_m3']),
                volumetric_efficiency=float(p['volumetric_efficiency']), gas=p['gas'])
        except ValueError as error:
            raise ConfigError(str(error)) from None
        if len(topics) != n or len(set(topics)) != n:
            raise ConfigError(f'injector_topics {p["injector_topics"]!r}: expected {n} distinct '
                              f'topic prefixes, one per cylinder')
        self.lock = threading.Lock()
        self.rpm = float(p['rpm'])
        self.load = float(p['load'])
        self.max_duty = float(p['max_duty'])
        self.enabled = bool(p['enabled'])
        self.error_tolerance = float(p['error_tolerance'])
        self.cylinders = [
            Cylinder(i + 1, topic,
                     InjectorCharacteristic(dead_time_s=float(p['initial_dead_time_s']),
                                            flow_kg_per_s=float(p['initial_flow_kg_per_s'])),
                     FaultDetector(confirm=int(p['fault_confirm'])))
            for i, topic in enumerate(topics)]
        self._by_topic = {c.topic: c for c in self.cylinders}
        for c in self.cylinders:
            c.publisher = self.create_publisher(Float64, f'{c.topic}/{COMMAND_TOPIC}',
                                                COMMAND_QOS)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.on_diagnostics,
                                 DIAGNOSTICS_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(float(p['diagnostics_period_s']), self.publish_status)
        self.injections = 0
        self._status_count = 0
        self.fuel_cuts = 0
        self.resyncs = 0
        self.lateness_s: deque = deque(maxlen=2000)
        self.get_logger().info(
            f'{n} cylinders, firing order {list(self.engine.firing_order)}, injectors {topics}, '
            f'{self.rpm:g} rpm, load {self.load:g}')
        self._scheduler = WorkerThread(self._run_scheduler, 'ecu_scheduler')
        self._stop = self._scheduler.stopping
        self._scheduler.start()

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

    # Timing.
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _run_scheduler(self) -> None:
        """Injection k at ``t_k = t_(k-1) + cycle/N`` (node clock, absolute, integer ns):
        nothing accumulates, a late wake-up delays one command, not the ones after it."""
        order = self.engine.firing_order
        n = len(order)
        while not self._stop.is_set() and self._now_ns() <= 0:  # sim time: wait for /clock
            self._stop.wait(0.01)
        self._wait_for_injectors()
        next_ns = self._now_ns() + 10_000_000
        k = 0
        while not self._stop.is_set():
            remaining_s = (next_ns - self._now_ns()) / _NS
            if remaining_s > 0.0:
                # capped: a sim clock may run at another rate; 5 ms keeps rpm changes prompt
                self._stop.wait(min(remaining_s, 0.005))
                continue
            try:
                with self.lock:
                    cycle_ns = round(cycle_period_s(self.rpm) * _NS)
                    self._inject(self.cylinders[order[k % n] - 1], next_ns, cycle_ns)
            except Exception as error:  # keep the engine running; a dead context ends it
                if not self.context.ok():
                    break
                self.get_logger().error(f'scheduler: {type(error).__name__}: {error}',
                                        throttle_duration_sec=1.0)
            k += 1
            next_ns += cycle_ns // n
            now_ns = self._now_ns()
            if now_ns - next_ns > cycle_ns:  # starved for over a cycle: start again from now
                self.resyncs += 1
                self.get_logger().warning(
                    f'scheduler fell behind by {(now_ns - next_ns) / 1e6:.1f} ms: resynchronised '
                    f'({self.resyncs} so far)', throttle_duration_sec=1.0)
                next_ns = now_ns

    def _injector_connected(self, cylinder: Cylinder) -> bool:
        """The injector's own ~/command subscription is known (a node whose fully qualified
        name prefixes the topic: its private topic) and every known subscription of the topic
        is matched by our publisher, so no command is lost to discovery."""
        topic = f'{cylinder.topic}/{COMMAND_TOPIC}'
        infos = self.get_subscriptions_info_by_topic(topic)
        owner = any(topic.startswith(
            (i.node_namespace.rstrip('/') + '/' + i.node_name).rstrip('/') + '/')
            for i in infos)
        return owner and cylinder.publisher.get_subscription_count() >= len(infos)

    def _wait_for_injectors(self) -> None:
        """Start the engine once every injector listens (a command published before that
        would be lost)."""
        started = time.monotonic()
        warned = False
        while not self._stop.is_set():
            missing = [c.topic for c in self.cylinders if not self._injector_connected(c)]
            if not missing:
                self.get_logger().info('all injectors connected: starting injection')
                return
            if not warned and time.monotonic() - started > 5.0:
                warned = True
                self.get_logger().warning(f'waiting for injectors {missing} (no node serves '
                                          'their command topics yet)')
            self._stop.wait(0.05)

    def _inject(self, cylinder: Cylinder, scheduled_ns: int, cycle_ns: int) -> None:
        target = target_gas_mass_kg(self.engine, self.load)
        width = cylinder.characteristic.width_for(target, self.max_duty * cycle_ns / _NS)
        cylinder.last_target_kg = target
        if not self.enabled or width <= 0.0:
            self.fuel_cuts += 1
            return
        sent_ns = self._now_ns()
        if sent_ns < cylinder.busy_until_ns:  # the previous pulse was late: do not merge
            cylinder.delayed_commands += 1
            self.lock.release()
            try:
                self._stop.wait((cylinder.busy_until_ns - sent_ns) / _NS)
            finally:
                self.lock.acquire()
            sent_ns = self._now_ns()
        cylinder.publisher.publish(Float64(data=width))
        cylinder.busy_until_ns = sent_ns + round((width + CLOSE_GUARD_S) * _NS)
        self.lateness_s.append((sent_ns - scheduled_ns) / _NS)
        self.injections += 1
        cylinder.commands += 1
        cylinder.last_width_s = width
        cylinder.pending.append(Sent(scheduled_ns, sent_ns, width, target))
        while len(cylinder.pending) > 50:  # reports stopped coming: forget the oldest
            cylinder.pending.popleft()
            cylinder.missing_reports += 1

    # Reports.
    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if not status.name.endswith(PULSE_STATUS_SUFFIX):
                continue
            cylinder = self._by_topic.get(status.hardware_id)
            if cylinder is not None:
                with self.lock:
                    self._on_report(cylinder, parse_report(status))

    def _match(self, cylinder: Cylinder, start_ns: int | None) -> Sent | None:
        """The command a report belongs to: the last one sent before the pulse started (the
        injector's receipt instant); older pending ones lost their report."""
        pending = cylinder.pending
        if start_ns is None:
            return None
        index = None
        for i, sent in enumerate(pending):
            if sent.sent_ns > start_ns:
                break
            index = i
        if index is None:
            return None
        for _ in range(index):
            pending.popleft()
            cylinder.missing_reports += 1
        return pending.popleft()

    def _on_report(self, cylinder: Cylinder, report: dict) -> None:
        cylinder.reports += 1
        if (report.get('max_lift_m') or 0.0) > 0.0:
            cylinder.openings += 1
        start_ns = report['start_stamp_ns']
        sent = self._match(cylinder, start_ns)
        width = report.get('width_s')
        if sent is None:
            cylinder.unmatched_reports += 1
        elif width is not None and abs(width - sent.width_s) > _WIDTH_MATCH_S:
            cylinder.merged_reports += 1  # merged with another command, or cut by a fault
            sent = None
        mass = report.get('injected_mass_kg')
        cylinder.last_mass_kg = mass
        if sent is not None and mass is not None and sent.target_kg > 0.0:
            cylinder.last_error = mass / sent.target_kg - 1.0
            cylinder.errors.append(cylinder.last_error)
            cylinder.start_errors_s.append((start_ns - sent.scheduled_ns) / _NS)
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
        recent = [abs(e) for e in c.errors]
        values = {
            'injector': c.topic, 'target_mass_kg': c.last_target_kg,
            'last_mass_kg': c.last_mass_kg, 'error': c.last_error,
            'max_abs_error_last_20': max(recent) if recent else None,
            'last_width_s': c.last_width_s,
            'dead_time_s': c.characteristic.dead_time_s,
            'flow_kg_per_s': c.characteristic.flow_kg_per_s,
            'adaptation_updates': c.characteristic.updates,
            'fault': fault or 'none', 'commands': c.commands, 'reports': c.reports,
            'openings': c.openings, 'missing_reports': c.missing_reports,
            'unmatched_reports': c.unmatched_reports, 'merged_reports': c.merged_reports,
            'delayed_commands': c.delayed_commands,
            'start_error_median_s': statistics.median(c.start_errors_s)
            if c.start_errors_s else None,
            'start_error_p99_s': _percentile(c.start_errors_s, 0.99),
            'start_error_max_s': max(c.start_errors_s) if c.start_errors_s else None,
        }
        if fault is not None:
            level, message = DiagnosticStatus.ERROR, FAULT_MESSAGES[fault]
        elif c.last_error is not None and abs(c.last_error) > self.error_tolerance:
            level, message = DiagnosticStatus.WARN, (
                f'mass error {100 * c.last_error:+.1f} % (adapting)')
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        return DiagnosticStatus(
            level=level, name=f'{self.get_name()}: cylinder {c.number}', message=message,
            hardware_id=c.topic, values=key_values(values, STATUS_DIGITS))

    def _engine_status(self) -> DiagnosticStatus:
        late = list(self.lateness_s)
        faults = [c.number for c in self.cylinders if c.detector.fault is not None]
        values = {
            'rpm': self.rpm, 'load': self.load, 'cycle_s': cycle_period_s(self.rpm),
            'target_mass_kg': target_gas_mass_kg(self.engine, self.load),
            'enabled': self.enabled, 'injections': self.injections, 'fuel_cuts': self.fuel_cuts,
            'resyncs': self.resyncs,
            'lateness_median_s': statistics.median(late) if late else None,
            'lateness_p99_s': _percentile(late, 0.99),
            'lateness_max_s': max(late) if late else None,
        }
        if faults:
            level = DiagnosticStatus.ERROR
            message = 'faulty injector(s) on cylinder(s) ' + ', '.join(map(str, faults))
        else:
            level, message = DiagnosticStatus.OK, 'running'
        return DiagnosticStatus(level=level, name=f'{self.get_name()}: engine', message=message,
                                hardware_id=self.get_fully_qualified_name(),
                                values=key_values(values, STATUS_DIGITS))

    def publish_status(self) -> None:
        with self.lock:
            statuses = [self._engine_status()] + [self._cylinder_status(c)
                                                  for c in self.cylinders]
            self._status_count += 1
            if self._status_count % 5 == 1:
                self.get_logger().info(self._summary())
        self.pub_diagnostics.publish(self._array(statuses))

    def _summary(self) -> str:
        parts = []
        for c in self.cylinders:
            error = 'n/a' if c.last_error is None else f'{100 * c.last_error:+.2f} %'
            parts.append(f'cyl {c.number}: error {error}, dead time '
                         f'{c.characteristic.dead_time_s * 1e3:.3f} ms, flow '
                         f'{c.characteristic.flow_kg_per_s * 1e3:.3f} mg/ms'
                         + (f', FAULT {c.detector.fault}' if c.detector.fault else ''))
        return (f'{self.rpm:g} rpm, load {self.load:g}, target '
                f'{target_gas_mass_kg(self.engine, self.load) * 1e6:.3f} mg, {self.injections} '
                'injections; ' + '; '.join(parts))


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
