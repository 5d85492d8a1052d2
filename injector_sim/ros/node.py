"""ROS 2 node serving the injector model in real time (see docs/node.md).

A translator between ROS and the serving core (:class:`injector_sim.serving.InjectorServer`):
parameters are declared from the core's declarations and changes go to it; ``~/command`` and
``~/gate`` messages and ``~/schedule`` trajectories become calls on it; the batches it
returns (samples, pulse reports) become messages on the topics of :mod:`injector_sim.interface`.
Timing lives in the core.

Threads: the executor runs the input, parameter and status callbacks; a sampler thread wakes
every ``1/batch_rate_hz`` (200 Hz by default) of the steady clock and publishes the grid samples
that came due. One lock serialises their calls on the core; what they return is queued in that
order and published after the lock is released (:meth:`InjectorNode.flush`), so an input never
waits for the sampler's DDS writes (28 topics at 1 kHz with 4 injectors) nor writes them itself.
"""

from __future__ import annotations

import gc
import importlib
import operator
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from functools import partial

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSPolicyKind, QoSProfile
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from injector_sim.interface import (
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    GATE_TOPIC,
    INPUT_TOPICS,
    NODE_NAME,
    OUTPUT_TOPICS,
    RESET_SERVICE,
    SCHEDULE_TOPIC,
    SIGNAL_NAMES,
    SIGNALS_TOPIC,
    SUPPLY_VOLTAGE_TOPIC,
    joint_name,
)
from injector_sim.model.automaton.stepper import Sample
from injector_sim.model.params import (
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
    params_from_mapping,
)
from injector_sim.resources import doc_path
from injector_sim.ros.diagnostics import (
    diagnostic_array,
    injector_status,
    pulse_status,
)
from injector_sim.ros.main import WorkerThread, run_until_signal
from injector_sim.ros.parameters import (
    declare_model_parameters,
    declare_settings,
    install_type_coercion,
    reject_undeclared_overrides,
)
from injector_sim.ros.qos import DIAGNOSTICS_QOS, INPUT_QOS, output_qos
from injector_sim.ros.schedule import MATCHED_PUBLISHERS_KEY, schedule_qos, take_pending
from injector_sim.ros.wire import Wire
from injector_sim.serving import (
    SERVING_SETTINGS,
    Batch,
    InjectorServer,
    RateLimitedLog,
)
from injector_sim.serving.injector import ServedReport
from injector_sim.serving.kernels import load_kernels, use_compiled_kernels
from injector_sim.serving.settings import resolve_settings
from injector_sim.stamps import NS_PER_S, stamp_ns

QOS_POLICY_NAMES = {kind.value: kind.name for kind in QoSPolicyKind}
KERNEL_WAIT_S = 60.0
"""How long an input waits for the kernels' load (a compile on an empty cache under load)."""


def message_class(msg_type: str) -> type:
    """The rclpy message class of ``package/msg/Type``."""
    package, _, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class _Outputs:
    """The output publishers of one injector, from the topic table, each with the wire form of
    its message (:class:`Wire`)."""

    def __init__(self, node: InjectorNode, prefix: str, qos: QoSProfile,
                 injector: str) -> None:
        self.floats = []
        """(publisher, serialised bytes before the value, value packer, Sample index) of the
        Float64 outputs, in order: a Float64 is its encapsulation header and the double."""
        self.publishers = []
        for topic in OUTPUT_TOPICS:
            msg_class = message_class(topic.msg_type)
            publisher = node.create_publisher(msg_class, prefix + topic.name, qos,
                                              event_callbacks=node.qos_events(prefix + topic.name,
                                                                              publisher=True))
            self.publishers.append(publisher)
            if topic.name == SIGNALS_TOPIC:
                self.signals = publisher
                self.signals_wire = Wire(JointState(name=list(SIGNAL_NAMES),
                                                     position=[0.0] * len(SIGNAL_NAMES)),
                                          ('position',))
                self.signal_values = operator.attrgetter(*SIGNAL_NAMES)
            elif topic.sample_field is None:
                self.joint = publisher
                self.joint_wire = Wire(JointState(name=[joint_name(injector)], position=[0.0],
                                                   velocity=[0.0], effort=[0.0]),
                                        ('position', 'velocity', 'effort'))
            else:
                wire = Wire(msg_class(), ('data',))
                (packer, offset, _, _), = wire.runs
                if offset + packer.size != len(wire.template):
                    raise ValueError(f'{topic.msg_type}: the value is not its last field')
                self.floats.append((publisher, bytes(wire.template[:offset]), packer.pack,
                                    Sample._fields.index(topic.sample_field)))

    def publish(self, samples: Sequence[Sample], stamps_ns: Sequence[int]) -> None:
        """Publish samples topic by topic, as serialised messages (the Float64 topics carry no
        stamp). A topic nobody subscribes to is skipped for the batch (lazy publishing): a
        publish costs ~10 us of DDS write even without readers, and seven topics at 1 kHz are
        most of the node's CPU."""
        for pub, head, pack, field in self.floats:
            if pub.get_subscription_count():
                for s in samples:
                    pub.publish(head + pack(s[field]))
        pub = self.joint
        if pub.get_subscription_count():
            serialised = self.joint_wire.serialised
            for s, t_ns in zip(samples, stamps_ns, strict=True):
                pub.publish(serialised(t_ns, (s.lift_m, s.velocity_m_per_s, s.net_force_n)))
        pub = self.signals
        if pub.get_subscription_count():
            serialised, values = self.signals_wire.serialised, self.signal_values
            for s, t_ns in zip(samples, stamps_ns, strict=True):
                pub.publish(serialised(t_ns, values(s)))


class InjectorNode(Node):
    """Serves one or more injectors (same parameters) on the grid of the node's clock."""

    def __init__(self, node_name: str = NODE_NAME, *, start_serving: bool = True,
                 **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        model_values = declare_model_parameters(self)
        setting_values = declare_settings(self, SERVING_SETTINGS)
        reject_undeclared_overrides(self, [*PARAMETER_NAMES, *SERVING_SETTINGS],
                                    argv=[*sys.argv, *(kwargs.get('cli_args') or [])])
        install_type_coercion(self)
        params = params_from_mapping(model_values, where=f'parameters of {node_name}')
        settings = resolve_settings(setting_values)
        self.log = RateLimitedLog(self._log_sink)
        self.lock = threading.Lock()
        self.sampler_waiting = False
        """Set while the sampler waits for the lock: input callbacks yield to it first."""
        self._outbox: deque[Batch | DiagnosticArray] = deque()
        """Batches the core returned and statuses, in its order, not yet published (appended
        under ``lock``, published under ``publish_lock``)."""
        self.publish_lock = threading.Lock()
        """Held by the one thread publishing the outbox (:meth:`flush`)."""
        self.server = InjectorServer(params, settings, clock=self._now_ns,
                                     label=self.get_fully_qualified_name(), log=self.log,
                                     python_first=True)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._batch_period_s = 1.0 / float(settings['batch_rate_hz'])
        self._sampler: WorkerThread | None = None
        self._kernel_loader: WorkerThread | None = None
        self._kernels_loaded = threading.Event()
        self._outputs: dict[str, _Outputs] = {}
        self._interface: list = []
        """The topics, service and timer of :meth:`create_interface` (destroyed together)."""
        self.pub_diagnostics = None
        if start_serving:
            self.create_interface()
            self.start_serving()

    def create_interface(self) -> None:
        """The node's topics, reset service and status timer (a managed node: at configure;
        before that it publishes, subscribes to and serves nothing)."""
        settings = self.server.settings
        qos = output_qos(int(settings['qos_depth']))
        entities = self._interface
        for injector in self.server.injectors:
            prefix = f'~/{injector.name}/' if injector.name else '~/'
            outputs = _Outputs(self, prefix, qos, injector.name)
            self._outputs[injector.name] = outputs
            entities += outputs.publishers
            for topic, callback in ((COMMAND_TOPIC, self._on_command),
                                    (GATE_TOPIC, self._on_gate)):
                entities.append(self.create_subscription(
                    message_class(INPUT_TOPICS[topic]), prefix + topic,
                    partial(callback, injector.name), INPUT_QOS,
                    event_callbacks=self.qos_events(prefix + topic)))
        for msg_class, topic, callback, input_qos in (
                (JointTrajectory, SCHEDULE_TOPIC, self._on_schedule, schedule_qos()),
                (Float64, SUPPLY_VOLTAGE_TOPIC, self._on_supply_voltage, INPUT_QOS)):
            entities.append(self.create_subscription(
                msg_class, '~/' + topic, callback, input_qos,
                event_callbacks=self.qos_events('~/' + topic)))
        self._schedule_subscription = entities[-2]
        entities.append(self.create_service(Trigger, '~/' + RESET_SERVICE, self._on_reset))
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                     DIAGNOSTICS_QOS)
        entities.append(self.pub_diagnostics)
        entities.append(self.create_timer(float(settings['diagnostics_period_s']),
                                          self.publish_summary))

    def destroy_interface(self) -> None:
        """Destroy what :meth:`create_interface` made (a managed node's cleanup, shutdown)."""
        with self.lock, self.publish_lock:
            entities, self._interface = self._interface, []
            self._outputs = {}
            self.pub_diagnostics = None
            self._outbox.clear()
        destroy = {Publisher: self.destroy_publisher, Subscription: self.destroy_subscription,
                   Service: self.destroy_service, Timer: self.destroy_timer}
        for entity in entities:
            destroy[type(entity)](entity)

    @property
    def serving(self) -> bool:
        """Whether the sampler runs and inputs are taken (a managed node: while active)."""
        return self._sampler is not None

    def start_serving(self) -> None:
        sampler = WorkerThread(lambda: self._run_sampler(sampler.stopping), 'injector_sampler')
        self._sampler = sampler
        sampler.start()

    def stop_serving(self) -> None:
        sampler, self._sampler = self._sampler, None
        if sampler is not None:
            sampler.stop()
        if self._kernel_loader is not None:
            self._kernel_loader.stop()  # waits for a load (5 s at most), not for a compile

    def _inactive(self, what: str) -> bool:
        """True (and a rate-limited warning) when an input arrives while not serving."""
        if self.serving:
            return False
        self.log.throttled('inactive', lambda: f'{what} ignored: the node is not active')
        return True

    def qos_events(self, topic: str, publisher: bool = False):
        """Event callbacks of an endpoint on ``topic``: only incompatible QoS, reported (a
        peer that can never match, e.g. a best-effort ``ros2 topic pub`` of ``~/command``,
        is otherwise silent); a warning per topic, rate-limited, with rmw's running count."""
        name = self.resolve_topic_name(topic)
        if publisher:
            what = 'a subscription with incompatible QoS ({}) receives nothing from here'
        else:
            what = 'a publisher with incompatible QoS ({}): nothing it sends arrives here'

        def report(event) -> None:
            policy = QOS_POLICY_NAMES.get(int(event.last_policy_kind), event.last_policy_kind)
            self.log.throttled('qos ' + name, lambda: (
                f'{name}: {what.format(policy)} (ours: reliable, volatile; '
                f'{event.total_count} so far)'))

        if publisher:
            return PublisherEventCallbacks(incompatible_qos=report, use_default_callbacks=False)
        return SubscriptionEventCallbacks(incompatible_qos=report, use_default_callbacks=False)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _log_sink(self, level: str, text: str) -> None:
        getattr(self.get_logger(), level)(text)

    def destroy_node(self) -> None:
        self.stop_serving()
        super().destroy_node()

    # Sampling (sampler thread).
    def _run_sampler(self, stopping: threading.Event) -> None:
        """Every batch period (steady clock), publish the due samples. A thread, not an rclpy
        timer: an executor wake-up costs far more than the batch itself."""
        period_s = self._batch_period_s
        next_s = time.monotonic()
        announced = False
        while not stopping.is_set():
            next_s += period_s
            delay_s = next_s - time.monotonic()
            if delay_s < -period_s:
                next_s = time.monotonic()  # far behind: do not try to make up wake-ups
            elif delay_s > 0.0 and stopping.wait(delay_s):
                break
            try:
                # threading.Lock is not fair: under a command flood the executor thread would
                # release and retake it before this thread, woken, gets the GIL. The flag makes
                # input callbacks yield once first.
                self.sampler_waiting = True
                with self.lock:
                    self.sampler_waiting = False
                    self._publish(self.server.catch_up())
                self.flush()
                if not announced:
                    announced = True
                    self._after_first_batch()
            except Exception as error:  # keep serving; a context shut down ends the loop
                if not self.context.ok():
                    break
                text = f'sampler: {type(error).__name__}: {error}'
                self.log.throttled('sampler', lambda text=text: text, level='error')

    def _after_first_batch(self) -> None:
        """What start-up leaves until the first batch is out (docs/performance.md, Start-up),
        done beside the sampler, not in it: the start-up line (rclpy's first log call of a
        process scans every loaded module for its caller: 0.06 s, 0.3 s under load, which the
        sampler fell behind by) and the compiled kernels of the served configuration (once per
        node: later ones are in the process already)."""
        if self._kernel_loader is None and not self._kernels_loaded.is_set():
            self._kernel_loader = WorkerThread(
                partial(self._announce, then_load=self.server.params), 'kernels')
            self._kernel_loader.start()
        else:
            self._announce()

    def _announce(self, then_load: InjectorParams | None = None) -> None:
        """Log the start-up line; then load the kernels of ``then_load`` (the loader thread)."""
        params = self.server.params
        self.get_logger().info(
            f'serving {len(self.server.injectors)} injector(s) '
            f'{[i.label for i in self.server.injectors]} at {NS_PER_S / self.server.period_ns:g} '
            f'Hz, driver {params.driver}, {params.supply_voltage_v:g} V')
        if then_load is not None:
            self._load_kernels(then_load)

    def _load_kernels(self, params: InjectorParams) -> None:
        """Load the compiled kernels, then serve with them (until then the steppers ran their
        Python functions: the same samples)."""
        try:
            load_kernels(params)
            with self.lock:
                use_compiled_kernels(self.server)
        finally:
            self._kernels_loaded.set()

    def serve(self) -> None:
        """Publish every grid sample that is due, for every injector (hold ``lock``)."""
        self._publish(self.server.catch_up())
        self.flush()

    def _publish(self, batches: list[Batch]) -> None:
        """Queue what the core returned for :meth:`flush` (hold ``lock``: the queue keeps the
        core's order)."""
        if self.pub_diagnostics is not None:  # else a managed node without topics
            self._outbox.extend(batches)

    def flush(self, wait: bool = True) -> None:
        """Publish what is queued, in order. ``wait`` False: if another thread is publishing,
        leave it to that one (which looks again after it let go)."""
        outbox = self._outbox
        while outbox:
            if not self.publish_lock.acquire(blocking=wait):
                return
            try:
                while outbox:
                    item = outbox.popleft()
                    if isinstance(item, DiagnosticArray):
                        self.pub_diagnostics.publish(item)
                        continue
                    if item.samples:
                        self._outputs[item.injector.name].publish(item.samples, item.stamps_ns)
                    if item.reports:
                        self._publish_reports(item.injector.label, item.reports)
            finally:
                self.publish_lock.release()

    # Inputs (executor thread).
    def _before_input(self) -> None:
        """Wait for the kernels' load (an input may start a MOVING phase, which would wait
        for it holding the lock, the sampler too), then let a waiting sampler have the lock
        first (see _run_sampler)."""
        if self._kernel_loader is not None:  # started by the first batch
            self._kernels_loaded.wait(KERNEL_WAIT_S)
        if self.sampler_waiting:
            time.sleep(0)

    def _on_command(self, name: str, msg) -> None:
        if self._inactive('command'):
            return
        self._before_input()
        with self.lock:
            self._publish(self.server.command(name, msg.data).batches)
        self.flush(wait=False)

    def _on_schedule(self, msg: JointTrajectory) -> None:
        """This message and every one waiting behind it (a backlog of rolling-horizon copies
        after the node fell behind), in order, in one callback. What the core returns (the
        grid up to the receipt of a late injection, its input sample) is left to the
        sampler's next :meth:`flush`: the next message may be waiting already."""
        if self._inactive('schedule'):
            return
        messages = [msg, *take_pending(self._schedule_subscription)]
        self._before_input()
        with self.lock:
            for m in messages:
                points = [(stamp_ns(p.time_from_start), p.positions) for p in m.points]
                self._publish(self.server.schedule(stamp_ns(m.header.stamp),
                                                   list(m.joint_names), points).batches)

    def _on_supply_voltage(self, msg: Float64) -> None:
        if self._inactive('supply voltage'):
            return
        self._before_input()
        with self.lock:
            self._publish(self.server.supply_voltage(msg.data).batches)
        self.flush(wait=False)

    def _on_reset(self, request, response):
        with self.lock:
            if self.serving:
                self._publish(self.server.reset())
            else:  # inactive: the time since deactivation is not sampled
                self.server.restart()
        self.flush()
        response.success = True
        response.message = (f'{len(self.server.injectors)} injector(s) seated, schedules, '
                            'gate and counters cleared')
        return response

    def _on_gate(self, name: str, msg) -> None:
        if self._inactive('gate'):
            return
        self._before_input()
        with self.lock:
            self._publish(self.server.gate(name, msg.data).batches)
        self.flush(wait=False)

    # Parameters.
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        self._before_input()
        with self.lock:
            try:
                batches = self.server.reconfigure({p.name: p.value for p in parameters})
            except ParameterError as error:
                return SetParametersResult(successful=False, reason=str(error))
            self._publish(batches)
        self.flush()
        return SetParametersResult(successful=True)

    # Diagnostics.
    def _publish_reports(self, label: str, reports: list[ServedReport]) -> None:
        self.pub_diagnostics.publish(diagnostic_array(
            self._now_ns(), [pulse_status(label, report) for report in reports]))

    lifecycle_state: str | None = None
    """A managed node's primary state ('unconfigured', 'inactive', 'active', 'finalized');
    None for a plain node."""

    @property
    def finished(self) -> bool:
        """The node is done and its process should exit (a managed node, once shut down)."""
        return self.lifecycle_state == 'finalized'

    def publish_summary(self) -> None:
        """Periodic status per injector: counters; WARN if a fault is injected or a problem
        counter rose since; a managed node's lifecycle state; the publishers its schedule
        subscription matched."""
        with self.lock:
            summaries = self.server.summary()
            if summaries and self.pub_diagnostics is not None:
                matched = {MATCHED_PUBLISHERS_KEY:
                           self._schedule_subscription.get_publisher_count()}
                self._outbox.append(diagnostic_array(self._now_ns(), [
                    injector_status(s, self.lifecycle_state, matched) for s in summaries]))
        if not self.serving:  # else the sampler's next flush: after the reports it counts
            self.flush()


class ManagedInjectorNode(LifecycleNodeMixin, InjectorNode):
    """The injector node as a managed (lifecycle) node, for launch systems that configure and
    activate hardware drivers (``node --managed``). Parameters are declared and validated at
    construction (unconfigured: only the lifecycle and parameter services exist); configure
    creates the topics, the reset service and the status (lifecycle state included), cleanup
    and shutdown destroy them; only while active does it sample and take inputs. Deactivate
    publishes the state up to that instant and seats every injector (counters cleared);
    activate starts a fresh run at that instant, as does ``~/reset`` while inactive. After
    shutdown (finalized) the process exits."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        InjectorNode.__init__(self, node_name, start_serving=False, **kwargs)
        LifecycleNodeMixin.__init__(self)
        self.lifecycle_state = 'unconfigured'

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.create_interface()
        self._load_kernels(self.server.params)  # configure prepares: activate serves at once
        with self.lock:
            self.server.restart()
        self.lifecycle_state = 'inactive'
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.lock:
            self.server.restart()  # the grid samples of the inactive span are not published
        self.start_serving()
        self.lifecycle_state = 'active'
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_serving()
        with self.lock:
            self._publish(self.server.reset())
        self.flush()
        self.lifecycle_state = 'inactive'
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.destroy_interface()
        self.lifecycle_state = 'unconfigured'
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_serving()
        self.destroy_interface()
        self.lifecycle_state = 'finalized'
        self.get_logger().info('finalized: exiting')
        return super().on_shutdown(state)


def node_doc() -> str:
    """Where the node's manual is: the installed copy, else the source tree's."""
    try:
        return str(doc_path('node.md'))
    except FileNotFoundError as error:
        return f'docs/node.md of the injector_sim sources ({error})'


def usage() -> str:
    """What ``node --help`` prints: the command line, topics and parameters."""
    lines = [
        'usage: node [-h] [--ros-args -p NAME:=VALUE ... --params-file FILE -r __ns:=NS ...]',
        '',
        'Serve the injector model in real time. Exit code 0 on SIGINT/SIGTERM, 1 for invalid',
        'parameters.',
        '',
        f'  manual: {node_doc()}',
        '',
        '  --managed   run as a managed (lifecycle) node: serves only while active',
        '',
        f'per injector (~/ or ~/<name>/ with injector_names), in: '
        f'{", ".join(INPUT_TOPICS)}; out: {", ".join(t.name for t in OUTPUT_TOPICS)}',
        f'per node, in: {SCHEDULE_TOPIC} (trajectory_msgs/JointTrajectory), '
        f'{SUPPLY_VOLTAGE_TOPIC} (std_msgs/Float64); out: {DIAGNOSTICS_TOPIC}',
        '',
        'settings:']
    for name, setting in SERVING_SETTINGS.items():
        lines.append(f'  {name} (default {setting.default!r}): {setting.description}')
    lines += ['', "model parameters (InjectorParams, defaults the paper's injector): "
              + ', '.join(PARAMETER_NAMES)]
    return '\n'.join(lines)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM; exit code 0, or 1 for invalid parameters.
    ``-h``/``--help`` (before any ``--ros-args``) prints :func:`usage` and exits 0."""
    argv = sys.argv[1:] if args is None else list(args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '-h' in own or '--help' in own:
        print(usage())
        return 0
    node_class = ManagedInjectorNode if '--managed' in own else InjectorNode
    # The imported modules (~10^5 objects) leave the collector's sight: a full collection over
    # them held the interpreter 0.15-0.3 s during the kernels' load beside the sampler. Here,
    # not in the node: a process of its own holds no garbage yet to be kept by it.
    gc.freeze()
    return run_until_signal(node_class, 'injector_sim node', args, (ParameterError,),
                            finished=operator.attrgetter('finished'))


if __name__ == '__main__':
    sys.exit(main())
