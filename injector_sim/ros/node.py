"""ROS 2 node serving the injector model in real time (see docs/node.md).

The node is thin: it turns topics and parameters into calls on the ROS-free core
(:class:`injector_sim.model.stepper.InjectorStepper`) and the core's samples and pulse reports into
messages. Timing, in short:

- Sample instants lie on a fixed grid of the node's clock (wall time, or /clock under
  ``use_sim_time``): whole multiples of the sample period in integer nanoseconds, so nothing
  accumulates and a long run does not drift.
- One timer at ``batch_rate_hz`` (100 Hz by default) samples every grid instant that has come due
  since the previous tick and publishes them in a batch: a 1 kHz timer would cost most of a core.
- An input (``~/command``, a ``~/gate`` edge) first publishes the grid samples before its receipt
  instant, takes effect at that instant, and (``publish_command_sample``) publishes the state at
  that instant at once, so the first sample of a pulse leaves from the input callback.
- When the process falls behind by more than ``max_backlog_s``, the oldest due instants are
  skipped (the model still advances exactly through them) and counted in /diagnostics.
"""

from __future__ import annotations

import difflib
import math
import re
import sys
import threading
import time
from collections.abc import Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

from injector_sim.interface import JOINT_NAME, NODE_NAME
from injector_sim.model.drivers import SwitchLevel
from injector_sim.model.faults import FAULTS, apply_fault
from injector_sim.model.params import (
    PARAMETER_FIELDS,
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
    params_from_mapping,
)
from injector_sim.model.reports import PulseReport
from injector_sim.model.stepper import InjectorModel, InjectorStepper, Mode, Sample
from injector_sim.ros.main import Setting, run_until_signal
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    STATUS_SUFFIX,
    report_level_message,
    report_values,
    value_text,
)

SETTLED_CURRENT_A = 1e-6
"""A pending parameter change is applied once the coil current is below this (and seated)."""

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_NS = 1_000_000_000


NODE_SETTINGS: dict[str, Setting] = {
    'publish_rate_hz': Setting(
        1000.0, 'sample rate of the outputs [Hz]; the period is rounded to whole nanoseconds',
        read_only=True, minimum=1.0, maximum=100000.0),
    'batch_rate_hz': Setting(
        200.0, 'rate at which the sampler thread publishes the due samples in a batch [Hz]',
        read_only=True, minimum=1.0, maximum=10000.0),
    'max_pulse_width_s': Setting(
        0.1, 'longest accepted ~/command pulse width [s]; longer commands are rejected',
        minimum=0.0, maximum=3600.0),
    'max_backlog_s': Setting(
        0.25, 'when more than this much of due samples is pending, the oldest are skipped '
        '(the model still advances exactly) and counted as an overrun [s]',
        minimum=0.0, maximum=60.0),
    'max_catch_up_s': Setting(
        1.0, 'longest stretch of skipped model time that is integrated exactly; over a longer '
        'forward jump of the clock the model is fast-forwarded: restarted this long before the '
        'end of the jump with the same inputs, so the work stays bounded [s]',
        minimum=0.0, maximum=3600.0),
    'publish_command_sample': Setting(
        True, 'publish the state at the instant an input (command, gate edge) takes effect '
        'right away, an extra sample off the grid, for low command-to-sample latency'),
    'qos_depth': Setting(
        1000, 'history depth of the reliable output topics [samples]: 1 s of slack at 1 kHz for '
        'a reader (recorder) that is briefly starved of CPU', read_only=True,
        minimum=1, maximum=100000),
    'diagnostics_period_s': Setting(
        1.0, 'period of the status summary on /diagnostics [s] (node clock)', read_only=True,
        minimum=0.01, maximum=3600.0),
    'injector_names': Setting(
        [''], 'names of the injectors this node serves; [] or [""] means one, with topics '
        'directly under the node (~/command); with names each injector has ~/<name>/command, '
        '~/<name>/current, ...', read_only=True),
    'faults': Setting(
        [''], 'injected faults, applied at once: entries FAULT (every injector) or NAME=FAULT '
        '(one of injector_names); faults: ' + ', '.join(FAULTS)),
}


def parse_faults(entries: Sequence[str], names: Sequence[str] | None) -> dict[str, str]:
    """Fault per injector name ('' for the unnamed one) from ``faults`` entries; with
    ``names`` None only the fault names are checked."""
    check_names = names is not None
    names = list(names or []) or ['']
    faults = dict.fromkeys(names, 'none')
    for entry in entries:
        if entry == '':
            continue
        name, _, fault = entry.rpartition('=')
        if fault not in FAULTS:
            raise ParameterError(f'faults: {entry!r} names unknown fault {fault!r}; expected '
                                 'one of ' + ', '.join(FAULTS))
        if '=' in entry and name not in faults:
            if not check_names:
                continue
            raise ParameterError(f'faults: {entry!r} names no injector of this node '
                                 f'(injector_names: {[n for n in names if n]})')
        for target in ([name] if '=' in entry else names):
            faults[target] = fault
    return faults


def output_qos(depth: int = 100) -> QoSProfile:
    """Samples: reliable (a recorder must lose nothing), volatile, keep last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""Commands and gate: reliable, a lost message is a lost injection. Depth 100: a burst (the
executor busy for a few ms, a command storm) is queued, not dropped; deeper would only let a
flood beyond what the node can take delay every command (an input takes effect on receipt)."""

DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""Pulse reports: reliable, 100 arrays deep (at 4 injectors x 50 Hz, 0.5 s of slack); with 10 a
briefly starved ECU lost 1-2 % of its reports."""


def model_descriptor(name: str) -> ParameterDescriptor:
    """Descriptor of one :class:`InjectorParams` field, from its dataclass metadata."""
    meta = PARAMETER_FIELDS[name].metadata
    unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
    descriptor = ParameterDescriptor(
        name=name, description=f'{meta["description"]}{unit}; source: {meta["source"]}',
        dynamic_typing=True)
    if 'choices' in meta:
        descriptor.type = ParameterType.PARAMETER_STRING
        descriptor.additional_constraints = 'one of ' + ', '.join(meta['choices'])
        return descriptor
    descriptor.type = ParameterType.PARAMETER_DOUBLE
    low, high = meta.get('minimum'), meta.get('maximum')
    if low is not None or high is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if high is None else float(high), step=0.0)]
    constraints = []
    if low is not None:
        constraints.append(('> ' if meta['exclusive_minimum'] else '>= ') + f'{low:g}')
    if high is not None:
        constraints.append(f'<= {high:g}')
    descriptor.additional_constraints = ' and '.join(['finite', *constraints])
    return descriptor


def setting_descriptor(name: str) -> ParameterDescriptor:
    setting = NODE_SETTINGS[name]
    descriptor = ParameterDescriptor(name=name, description=setting.description,
                                     read_only=setting.read_only)
    if isinstance(setting.default, bool):
        descriptor.type = ParameterType.PARAMETER_BOOL
    elif isinstance(setting.default, int):
        descriptor.type = ParameterType.PARAMETER_INTEGER
    elif isinstance(setting.default, float):
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=setting.minimum, to_value=setting.maximum, step=0.0)]
    else:
        descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
    return descriptor


def _check_setting(name: str, value) -> None:
    setting = NODE_SETTINGS[name]
    if isinstance(setting.default, bool):
        if not isinstance(value, bool):
            raise ParameterError(f'{name}={value!r}: expected true or false')
        return
    if name == 'faults':
        parse_faults(value, None)  # fault names; injector names are checked by the node
        return
    if isinstance(setting.default, list):
        names = [n for n in value if n != '']
        for n in names:
            if not _NAME_RE.match(n):
                raise ParameterError(f'{name}: {n!r} is not a valid name (letters, digits, _, '
                                     'starting with a letter)')
        if len(set(names)) != len(names):
            raise ParameterError(f'{name}={list(value)!r}: names must be unique')
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f'{name}={value!r}: expected a finite number')
    if value <= setting.minimum or value > setting.maximum:
        raise ParameterError(f'{name}={value!r} is not allowed: expected > {setting.minimum:g} '
                             f'and <= {setting.maximum:g}')


def _stamp(msg_stamp, t_ns: int) -> None:
    msg_stamp.sec = t_ns // _NS
    msg_stamp.nanosec = t_ns % _NS


class _Injector:
    """One served injector: its stepper, publishers, subscriptions and counters."""

    def __init__(self, node: InjectorNode, name: str, model: InjectorModel) -> None:
        self.node = node
        self.name = name
        prefix = f'~/{name}/' if name else '~/'
        label = node.get_fully_qualified_name() + (f'/{name}' if name else '')
        self.label = label
        self.stepper = InjectorStepper(model, t0_s=0.0)
        self.fault = 'none'
        self.pending_params: InjectorParams | None = None
        self.last_k = -1  # index of the last published grid instant
        self.input_sample_k = -2  # last_k when the last input sample was published
        self.counters = dict.fromkeys(
            ('commands', 'merged_commands', 'rejected_commands', 'gate_edges', 'samples',
             'input_samples', 'coalesced_input_samples', 'overruns', 'skipped_samples',
             'fast_forwards', 'pulses', 'warned_pulses', 'parameter_changes', 'clock_resets',
             'fault_changes'), 0)
        self._counters_at_summary = dict(self.counters)
        self.gate = False
        qos = output_qos(node.qos_depth)
        # No QoS event handlers: each one is a waitable the executor polls on every wake-up.
        pub_events = PublisherEventCallbacks(use_default_callbacks=False)
        sub_events = SubscriptionEventCallbacks(use_default_callbacks=False)

        def publisher(msg_type, topic):
            return node.create_publisher(msg_type, prefix + topic, qos,
                                         event_callbacks=pub_events)

        self.pub_current = publisher(Float64, 'current')
        self.pub_lift = publisher(Float64, 'lift')
        self.pub_force = publisher(Float64, 'force')
        self.pub_voltage = publisher(Float64, 'voltage')
        self.pub_mass_flow = publisher(Float64, 'mass_flow')
        self.pub_joint = publisher(JointState, 'joint_state')
        self.sub_command = node.create_subscription(
            Float64, prefix + 'command', self.on_command, INPUT_QOS, event_callbacks=sub_events)
        self.sub_gate = node.create_subscription(
            Bool, prefix + 'gate', self.on_gate, INPUT_QOS, event_callbacks=sub_events)
        self._msg_current = Float64()
        self._msg_lift = Float64()
        self._msg_force = Float64()
        self._msg_voltage = Float64()
        self._msg_mass_flow = Float64()
        self._msg_joint = JointState()
        self._msg_joint.name = [JOINT_NAME]
        self._float_topics = tuple(
            (pub, msg, Sample._fields.index(field)) for pub, msg, field in (
                (self.pub_voltage, self._msg_voltage, 'voltage_v'),
                (self.pub_current, self._msg_current, 'current_a'),
                (self.pub_lift, self._msg_lift, 'lift_m'),
                (self.pub_force, self._msg_force, 'electromagnetic_force_n'),
                (self.pub_mass_flow, self._msg_mass_flow, 'mass_flow_kg_per_s')))
        """Float64 outputs in publishing order: (publisher, reused message, Sample index)."""

    # Inputs (executor thread; the sampler thread runs concurrently, hence the lock).
    def on_command(self, msg: Float64) -> None:
        node = self.node
        if node.sampler_waiting:
            time.sleep(0)  # let the sampler have the lock first (see _run_sampler)
        with node.lock:
            self._on_command(msg)

    def on_gate(self, msg: Bool) -> None:
        node = self.node
        if node.sampler_waiting:
            time.sleep(0)
        with node.lock:
            self._on_gate(msg)

    def _on_command(self, msg: Float64) -> None:
        node = self.node
        width_s = msg.data
        if not math.isfinite(width_s) or width_s <= 0.0 or width_s > node.max_pulse_width_s:
            self.counters['rejected_commands'] += 1
            node.log_throttled(self.label + ':rejected', lambda: (
                f'{self.label}: rejected command {width_s!r} s: expected a finite pulse width '
                f'> 0 and <= max_pulse_width_s={node.max_pulse_width_s:g} s '
                f'({self.counters["rejected_commands"]} rejected so far)'))
            return
        t_ns = node.input_instant_ns(self)
        if t_ns is None:
            return
        self.counters['commands'] += 1
        t_s = node.model_time_s(t_ns)
        level_before = self.stepper.schedule.level_at(t_s)
        merged = self.stepper.command_pulse(t_s, width_s)
        if merged:
            self.counters['merged_commands'] += 1
            node.log_throttled(self.label + ':merged', lambda: (
                f'{self.label}: command of {width_s:g} s arrived during an active pulse and '
                f'was merged: the switch stays on until both are done '
                f'({self.counters["merged_commands"]} merged so far)'))
        node.after_input(self, t_ns, level_before)

    def _on_gate(self, msg: Bool) -> None:
        on = bool(msg.data)
        if on == self.gate:
            return
        node = self.node
        t_ns = node.input_instant_ns(self)
        if t_ns is None:
            return
        self.gate = on
        self.counters['gate_edges'] += 1
        t_s = node.model_time_s(t_ns)
        level_before = self.stepper.schedule.level_at(t_s)
        self.stepper.set_switch(t_s, on)
        node.after_input(self, t_ns, level_before)

    # Outputs.
    def publish(self, samples: Sequence[Sample], stamps_ns: Sequence[int]) -> None:
        """Publish samples topic by topic (the Float64 topics carry no stamp). A topic nobody
        subscribes to is skipped for the batch (lazy publishing): a publish costs ~10 us of
        serialisation even without readers, and six topics at 1 kHz are most of the node's CPU."""
        for pub, msg, field in self._float_topics:
            if pub.get_subscription_count():
                for s in samples:
                    msg.data = s[field]
                    pub.publish(msg)
        msg, pub = self._msg_joint, self.pub_joint
        if pub.get_subscription_count():
            stamp = msg.header.stamp
            for s, t_ns in zip(samples, stamps_ns, strict=True):
                stamp.sec = t_ns // _NS
                stamp.nanosec = t_ns % _NS
                msg.position = [s.lift_m]
                msg.velocity = [s.velocity_m_per_s]
                msg.effort = [s.net_force_n]
                pub.publish(msg)
        self.counters['samples'] += len(samples)

    def model_for(self, params: InjectorParams) -> InjectorModel:
        """The model of this injector for ``params``: with its fault, if any."""
        return self.node.model_for(apply_fault(params, self.fault))

    def new_stepper(self, params: InjectorParams, t0_s: float) -> None:
        """Continue from ``t0_s`` with a fresh stepper (seated, or at the stop when stuck
        open), keeping the gate level."""
        self.stepper = InjectorStepper(self.model_for(params), t0_s=t0_s,
                                       start_open=FAULTS[self.fault].starts_open)
        if self.gate:
            self.stepper.set_switch(t0_s, True)

    def reset(self) -> None:
        """Start over at model time 0 (new clock origin)."""
        self.new_stepper(self.node.params, 0.0)
        self.last_k = -1
        self.input_sample_k = -2

    def fast_forward(self, t_s: float) -> None:
        """Continue from about ``t_s`` with a fresh stepper that has the same inputs (the
        on-intervals still running at ``t_s``, the gate), instead of integrating up to it.

        For long forward jumps of the clock: the model forgets its state within a few time
        constants (milliseconds), so after the restart and the exact integration of the last
        ``max_catch_up_s`` it is back on the same trajectory. The restart instant is moved back
        by less than one PWM period so that the hold PWM keeps its phase."""
        old = self.stepper
        node = self.node
        node.publish_reports(self, old.pop_reports())
        cut = old.finish()
        for report in cut:
            report.warnings.append('report cut by a forward clock jump (fast-forwarded)')
        node.publish_reports(self, cut)
        running = [(a, b) for a, b in old.schedule.intervals if b > t_s]
        pwm = old.model.pwm
        t0_s = t_s
        for a, _ in running:
            if a < t_s and pwm is not None:
                t0_s = max(old.t_s, a + math.floor((t_s - a) / pwm.period_s) * pwm.period_s)
        stepper = InjectorStepper(self.model_for(self.pending_params or node.params), t0_s=t0_s,
                                  start_open=FAULTS[self.fault].starts_open)
        for a, b in running:
            start = max(a, t0_s)
            if b == math.inf:
                stepper.set_switch(start, True)
            elif b > start:
                stepper.command_pulse(start, b - start)
        self.stepper = stepper
        if self.pending_params is not None:
            self.pending_params = None
            self.counters['parameter_changes'] += 1
        self.counters['fast_forwards'] += 1

    def set_fault(self, fault: str) -> None:
        """Inject (or clear) a fault now: the physics changes from the current instant."""
        if fault == self.fault:
            return
        self.node.publish_reports(self, self.stepper.finish())
        self.fault = fault
        self.new_stepper(self.pending_params or self.node.params, self.stepper.t_s)
        self.pending_params = None
        self.counters['fault_changes'] += 1
        self.node.get_logger().warning(f'{self.label}: fault {fault}: {FAULTS[fault].description}')

    def try_apply_params(self) -> None:
        """Swap in pending parameters when seated, undriven, nothing scheduled, no current."""
        pending = self.pending_params
        if pending is None:
            return
        stepper = self.stepper
        if stepper.mode != Mode.SEATED or stepper.level != SwitchLevel.OFF:
            return
        if stepper.schedule.next_edge_after(stepper.t_s) != math.inf:
            return
        if abs(stepper.advance_to(stepper.t_s).current_a) > SETTLED_CURRENT_A:
            return
        self.node.publish_reports(self, stepper.pop_reports())
        self.new_stepper(pending, stepper.t_s)
        self.pending_params = None
        self.counters['parameter_changes'] += 1


class InjectorNode(Node):
    """Serves one or more injectors (same parameters) on the grid of the node's clock."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._logged_at: dict[str, float] = {}
        for name in PARAMETER_NAMES:
            self.declare_parameter(name, getattr(InjectorParams(), name), model_descriptor(name))
        for name, setting in NODE_SETTINGS.items():
            self.declare_parameter(name, setting.default, setting_descriptor(name))
        self._reject_undeclared_overrides()
        values = {name: self.get_parameter(name).value for name in PARAMETER_NAMES}
        self.params = params_from_mapping(values, where=f'parameters of {node_name}')
        settings = {name: self.get_parameter(name).value for name in NODE_SETTINGS}
        for name, value in settings.items():
            _check_setting(name, value)
        self.max_pulse_width_s = float(settings['max_pulse_width_s'])
        self.max_backlog_s = float(settings['max_backlog_s'])
        self.max_catch_up_s = float(settings['max_catch_up_s'])
        self.publish_command_sample = bool(settings['publish_command_sample'])
        self.qos_depth = int(settings['qos_depth'])
        self.period_ns = max(1, round(_NS / float(settings['publish_rate_hz'])))
        names = [n for n in settings['injector_names'] if n != '']
        self._models: dict[InjectorParams, InjectorModel] = {}
        model = self.model_for(self.params)
        self.injectors = [_Injector(self, n, model) for n in (names or [''])]
        faults = parse_faults(settings['faults'], names)
        for injector in self.injectors:
            injector.set_fault(faults[injector.name])
        self.origin_ns: int | None = None
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     DIAGNOSTICS_QOS)
        self.lock = threading.Lock()
        self.sampler_waiting = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.summary_timer = self.create_timer(float(settings['diagnostics_period_s']),
                                               self.publish_summary)
        self.get_logger().info(
            f'serving {len(self.injectors)} injector(s) '
            f'{[i.label for i in self.injectors]} at {1e9 / self.period_ns:g} Hz, '
            f'driver {self.params.driver}, {self.params.supply_voltage_v:g} V')
        self._batch_period_s = 1.0 / float(settings['batch_rate_hz'])
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._run_sampler, name='injector_sampler',
                                         daemon=True)
        self._sampler.start()

    def log_throttled(self, key: str, message, level: str = 'warning') -> None:
        """Log ``message()`` at most once a second per ``key``. rclpy's own throttling
        (``throttle_duration_sec``) inspects the caller's stack on every call (about 0.5 ms
        here): a command storm would spend the node's time on suppressed warnings."""
        now = time.monotonic()
        if now - self._logged_at.get(key, -math.inf) < 1.0:
            return
        self._logged_at[key] = now
        getattr(self.get_logger(), level)(message())

    def _reject_undeclared_overrides(self) -> None:
        """rclpy silently ignores params-file and ``-p`` values of undeclared parameters; a
        typo would leave the default in place unnoticed. Reject them, naming the key."""
        overrides = getattr(self, '_parameter_overrides', None) or {}
        unknown = sorted(name for name in overrides if not self.has_parameter(name))
        if not unknown:
            return
        known = [*PARAMETER_NAMES, *NODE_SETTINGS]
        named = []
        for name in unknown:
            close = difflib.get_close_matches(name, known, n=1)
            named.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ''))
        raise ParameterError(
            f"unknown parameter{'s' if len(named) > 1 else ''} {', '.join(named)}: not a "
            f'parameter of {self.get_fully_qualified_name()} (params file or -p); see '
            "'ros2 param list' for the known ones")

    def destroy_node(self) -> None:
        self.stop_sampler()
        super().destroy_node()

    def stop_sampler(self) -> None:
        self._stop.set()
        if self._sampler.is_alive() and self._sampler is not threading.current_thread():
            self._sampler.join(timeout=5.0)

    def _run_sampler(self) -> None:
        """Sampler thread: every batch period (steady clock), publish the due samples. A
        thread, not an rclpy timer: an executor wake-up costs far more than the batch itself."""
        period_s = self._batch_period_s
        next_s = time.monotonic()
        while not self._stop.is_set():
            next_s += period_s
            delay_s = next_s - time.monotonic()
            if delay_s < -period_s:
                next_s = time.monotonic()  # far behind: do not try to make up wake-ups
            elif delay_s > 0.0 and self._stop.wait(delay_s):
                break
            try:
                # threading.Lock is not fair: under a command flood the executor thread would
                # release and retake it before this thread, woken, gets the GIL. The flag makes
                # input callbacks yield once first.
                self.sampler_waiting = True
                with self.lock:
                    self.sampler_waiting = False
                    self.serve()
            except Exception as error:  # keep serving; a context shut down ends the loop
                if not self.context.ok():
                    break
                text = f'sampler: {type(error).__name__}: {error}'
                self.log_throttled('sampler', lambda text=text: text, level='error')

    # Parameters.
    def model_for(self, params: InjectorParams) -> InjectorModel:
        model = self._models.get(params)
        if model is None:
            if len(self._models) > 8:
                self._models.clear()
            model = self._models[params] = InjectorModel(params)
        return model

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        with self.lock:
            return self._set_parameters(parameters)

    def _set_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in PARAMETER_FIELDS}
        settings = {p.name: p.value for p in parameters if p.name in NODE_SETTINGS}
        try:
            for name, value in settings.items():
                _check_setting(name, value)
            new = params_from_mapping(changes, base=self.params) if changes else self.params
            faults = parse_faults(settings['faults'], [i.name for i in self.injectors]) \
                if 'faults' in settings else None
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        if 'max_pulse_width_s' in settings:
            self.max_pulse_width_s = float(settings['max_pulse_width_s'])
        if 'max_backlog_s' in settings:
            self.max_backlog_s = float(settings['max_backlog_s'])
        if 'max_catch_up_s' in settings:
            self.max_catch_up_s = float(settings['max_catch_up_s'])
        if 'publish_command_sample' in settings:
            self.publish_command_sample = bool(settings['publish_command_sample'])
        if faults is not None:
            for injector in self.injectors:
                injector.set_fault(faults[injector.name])
        if new != self.params:
            self.params = new
            for injector in self.injectors:
                injector.pending_params = new
                injector.try_apply_params()
        return SetParametersResult(successful=True)

    # Time.
    def model_time_s(self, t_ns: int) -> float:
        return (t_ns - self.origin_ns) / _NS

    def _now_ns(self) -> int | None:
        """The clock reading, establishing the origin on the first reading > 0 (sim time waits
        for /clock); None before that. A clock that jumps back restarts the grid."""
        now_ns = self.get_clock().now().nanoseconds
        if now_ns <= 0:
            return None
        origin = self.origin_ns
        if origin is None or now_ns < origin + max(
                round(i.stepper.t_s * _NS) for i in self.injectors):
            if origin is not None:
                self.get_logger().warning(
                    f'clock jumped back to {now_ns / _NS:.9f} s: restarting the model seated')
            self.origin_ns = now_ns - now_ns % self.period_ns
            for injector in self.injectors:
                if origin is not None:
                    self.publish_reports(injector, injector.stepper.pop_reports())
                    cut = injector.stepper.finish()
                    for report in cut:
                        report.warnings.append('report cut by the clock jumping back')
                    self.publish_reports(injector, cut)
                    injector.counters['clock_resets'] += 1
                injector.reset()
        return now_ns

    # Serving.
    def serve(self) -> None:
        """Publish every grid instant that is due, for every injector (hold ``lock``)."""
        now_ns = self._now_ns()
        if now_ns is None:
            return
        k_due = (now_ns - self.origin_ns) // self.period_ns
        for injector in self.injectors:
            self._catch_up(injector, k_due)
            injector.try_apply_params()

    def _catch_up(self, injector: _Injector, k_last: int, reports: bool = True) -> None:
        """Sample and publish grid instants up to index ``k_last``, bounded by the backlog;
        with ``reports`` also the finished pulse reports (else they wait for the sampler)."""
        k0 = injector.last_k + 1
        if k_last < k0:
            return
        stepper = injector.stepper
        period_ns = self.period_ns
        max_samples = max(1, int(self.max_backlog_s * _NS // period_ns))
        if k_last - k0 + 1 > max_samples:
            skip_to = k_last - max_samples
            injector.counters['overruns'] += 1
            injector.counters['skipped_samples'] += skip_to - k0 + 1
            self.log_throttled(injector.label + ':overrun', lambda: (
                f'{injector.label}: fell behind by {(k_last - k0 + 1) * period_ns / 1e6:.1f} ms: '
                f'skipping {skip_to - k0 + 1} samples ({injector.counters["overruns"]} '
                'overruns so far)'))
            t_skip_s = skip_to * period_ns / _NS
            if t_skip_s - stepper.t_s > self.max_catch_up_s:
                self.log_throttled(injector.label + ':fast_forward', lambda: (
                    f'{injector.label}: clock jumped {t_skip_s - stepper.t_s:.3f} s ahead: '
                    f'fast-forwarding the model (exact over the last {self.max_catch_up_s:g} s)'))
                injector.fast_forward(t_skip_s - self.max_catch_up_s)
                stepper = injector.stepper
            stepper.advance_to(t_skip_s)
            k0 = skip_to + 1
        ks = range(k0, k_last + 1)
        samples = stepper.sample([k * period_ns / _NS for k in ks])
        origin_ns = self.origin_ns
        injector.publish(samples, [origin_ns + k * period_ns for k in ks])
        injector.last_k = k_last
        if reports:
            self.publish_reports(injector, stepper.pop_reports())

    def input_instant_ns(self, injector: _Injector) -> int | None:
        """Receipt instant of an input, after publishing the grid samples up to and including
        it (so a grid sample at that very instant shows the state before the input, whether or
        not the sampler got there first); None if the clock has not started (sim time without
        /clock yet)."""
        now_ns = self._now_ns()
        if now_ns is None:
            self.log_throttled(injector.label + ':no_clock', lambda: (
                f'{injector.label}: input ignored: the clock has not started (use_sim_time '
                'without /clock?)'))
            return None
        self._catch_up(injector, (now_ns - self.origin_ns) // self.period_ns, reports=False)
        injector.try_apply_params()
        t_model_ns = round(injector.stepper.t_s * _NS)
        return max(now_ns, self.origin_ns + t_model_ns)

    def after_input(self, injector: _Injector, t_ns: int, level_before: int) -> None:
        """Publish the state just after the input, at its instant, at once (an extra sample;
        on a grid instant it follows that instant's grid sample with the same stamp).

        Only when the input changed the switch level there (a merged command changes nothing
        at that instant), and at most one per grid period, so a command storm cannot multiply
        the output rate; the others are counted as ``coalesced_input_samples``."""
        if not self.publish_command_sample:
            return
        t_s = self.model_time_s(t_ns)
        stepper = injector.stepper
        if stepper.schedule.level_at(t_s) == level_before:
            return
        if injector.input_sample_k == injector.last_k:
            injector.counters['coalesced_input_samples'] += 1
            return
        injector.input_sample_k = injector.last_k
        sample = stepper.advance_to(t_s)
        injector.publish([sample], [t_ns])
        injector.counters['input_samples'] += 1

    # Diagnostics.
    def publish_reports(self, injector: _Injector, reports: list[PulseReport]) -> None:
        if not reports:
            return
        array = DiagnosticArray()
        _stamp(array.header.stamp, self.get_clock().now().nanoseconds)
        for report in reports:
            injector.counters['pulses'] += 1
            if report.warnings:
                injector.counters['warned_pulses'] += 1
            array.status.append(self._report_status(injector, report))
        self.pub_diagnostics.publish(array)

    def _report_status(self, injector: _Injector, report: PulseReport) -> DiagnosticStatus:
        values = report_values(report, self.origin_ns)
        values.update(self._counter_values(injector))
        level, message = report_level_message(report)
        return DiagnosticStatus(
            level=bytes([level]), name=injector.label + PULSE_STATUS_SUFFIX, message=message,
            hardware_id=injector.label,
            values=[KeyValue(key=k, value=value_text(v)) for k, v in values.items()])

    @staticmethod
    def _counter_values(injector: _Injector) -> dict[str, object]:
        c = injector.counters
        return {k: c[k] for k in ('commands', 'merged_commands', 'rejected_commands',
                                  'overruns', 'skipped_samples', 'fast_forwards',
                                  'clock_resets')}

    def publish_summary(self) -> None:
        """Periodic status per injector: counters; WARN if a problem counter rose since."""
        with self.lock:
            self._publish_summary()

    def _publish_summary(self) -> None:
        if self.origin_ns is None:
            return
        array = DiagnosticArray()
        _stamp(array.header.stamp, self.get_clock().now().nanoseconds)
        for injector in self.injectors:
            c = injector.counters
            before = injector._counters_at_summary
            rose = [k for k in ('rejected_commands', 'merged_commands', 'overruns',
                                'clock_resets', 'fast_forwards') if c[k] > before[k]]
            injector._counters_at_summary = dict(c)
            values = {'mode': Mode(injector.stepper.mode).name.lower(), 'fault': injector.fault,
                      'model_time_s': injector.stepper.t_s, 'gate': injector.gate,
                      'pending_parameters': injector.pending_params is not None, **c}
            array.status.append(DiagnosticStatus(
                level=DiagnosticStatus.WARN if rose else DiagnosticStatus.OK,
                name=injector.label + STATUS_SUFFIX,
                message=('since the last status: ' + ', '.join(f'{k} +{c[k] - before[k]}'
                                                              for k in rose)) if rose else 'ok',
                hardware_id=injector.label,
                values=[KeyValue(key=k, value=value_text(v)) for k, v in values.items()]))
        self.pub_diagnostics.publish(array)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM; exit code 0, or 1 for invalid parameters."""
    return run_until_signal(InjectorNode, 'injector_sim node', args, (ParameterError,))


if __name__ == '__main__':
    sys.exit(main())
