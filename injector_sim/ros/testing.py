"""pytest plugin: virtual injectors for your own ECU's integration tests.

In your ``conftest.py``::

    pytest_plugins = ['injector_sim.testing']

and in a test::

    def test_my_ecu(virtual_injectors):
        inj = virtual_injectors(names=['inj1', 'inj2'], params={'supply_voltage_v': 12.0})
        ecu = inj.start_process(['ros2', 'run', 'my_ecu', 'ecu'], name='ecu')  # your ECU
        assert inj.wait_reports(20, 'inj1', timeout_s=10.0)
        lift = inj.record('inj1', 'lift')
        inj.set_faults({'inj2': 'open_coil'})
        ...

The injector node runs as its own process (``lib/injector_sim/node`` of the installed
package), talked to over DDS from a probe node in the test process whose executor spins in a
background thread, so the helpers below can simply wait. Network rule: discovery stays on this
machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and the test run gets a ROS domain of its
own (60-99, claimed with a lock file in ``$TMPDIR/injector_sim_ros_domains``), set in
``os.environ`` at ``pytest_configure`` so every rclpy context and subprocess of the run uses it.
``INJECTOR_SIM_TEST_DOMAIN_ID`` picks the domain explicitly (a harness that has claimed one
already). See README, "Testing your ECU against injector_sim".
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from injector_sim.resources import executable_command
from injector_sim.ros.network import TEST_DOMAIN_RANGE, child_env, enforce_network_rule
from injector_sim.ros.waiting import wait_for
from injector_sim.storage.report_codec import REPORT_NUMBER_FIELDS, decode_report_values

__all__ = ['PACKAGE', 'STROKE_M', 'Diagnostic', 'Process', 'PulseReport', 'Recording',
           'VirtualInjectors', 'apply_network_rule', 'find_executable', 'network_env',
           'pytest_configure', 'virtual_injectors']

PACKAGE = 'injector_sim'
STROKE_M = 0.4e-3
"""Nominal stroke of the paper's injector."""



# --- network rule ------------------------------------------------------------------------------
def apply_network_rule() -> int:
    """LOCALHOST discovery and a private ROS_DOMAIN_ID in ``os.environ``; returns the domain.

    Idempotent within a process. ``INJECTOR_SIM_TEST_DOMAIN_ID`` selects the domain (no lock).
    """
    return enforce_network_rule(TEST_DOMAIN_RANGE, 'INJECTOR_SIM_TEST_DOMAIN_ID')


def network_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a subprocess of the test: ``base`` (default os.environ) under the
    network rule, on the test's domain, unbuffered Python output."""
    return child_env(dict(os.environ if base is None else base), apply_network_rule())


def pytest_configure(config) -> None:
    """Before any test (and any rclpy context) of the run: the network rule."""
    apply_network_rule()


def find_executable(name: str = 'node') -> list[str]:
    """Command line of an installed injector_sim executable: ``$INJECTOR_SIM_NODE`` (for
    ``node``), else ``<prefix>/lib/injector_sim/<name>`` of the first AMENT_PREFIX_PATH entry
    that has the package, else ``python -m <its module>`` of this interpreter
    (``resources.EXECUTABLES``)."""
    if name == 'node' and os.environ.get('INJECTOR_SIM_NODE'):
        return [os.environ['INJECTOR_SIM_NODE']]
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return executable_command(name, prefixes)


# --- processes ---------------------------------------------------------------------------------
class Process:
    """A process of the test (injector node, your ECU), output in a log file."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str], log_path: Path) -> None:
        self.argv = list(argv)
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.argv, env=dict(env), stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.returncode: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def stop(self, expected_rc: int | None = 0, timeout_s: float = 15.0,
             sig: int = signal.SIGINT) -> int:
        """Signal (SIGINT, like Ctrl-C), wait, SIGKILL after ``timeout_s``; asserts the exit
        code (``expected_rc`` None: any)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                self._log.close()
                raise AssertionError(f'{self.argv[0]} ignored {signal.Signals(sig).name} for '
                                     f'{timeout_s} s:\n{self.output()}') from None
        self.returncode = self.proc.returncode
        self._log.close()
        if expected_rc is not None:
            assert self.returncode == expected_rc, (
                f'{self.argv[0]} exited with {self.returncode}, expected {expected_rc}:\n'
                f'{self.output()}')
        return self.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if not self._log.closed:
            self._log.close()


# --- records -----------------------------------------------------------------------------------
_NS = 1_000_000_000
@dataclass
class Diagnostic:
    """One DiagnosticStatus as received: ``values`` as strings, ``t`` the receipt time
    (time.monotonic())."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]
    t: float


@dataclass
class PulseReport:
    """A pulse report of one injector as received. Every report field
    (``storage.report_codec.REPORT_NUMBER_FIELDS``: ``start_s``, ``width_s``,
    ``opening_delay_s``, ..., ``injected_mass_kg``) reads as an attribute, ``None`` where the
    node says n/a; ``t`` is the receipt time (time.monotonic())."""

    injector: str
    start_stamp_ns: int | None
    numbers: dict[str, float | None]
    warnings: str
    level: int
    counters: dict[str, int] = field(default_factory=dict)
    t: float = 0.0

    def __getattr__(self, name: str):
        if name in REPORT_NUMBER_FIELDS:
            return self.numbers[name]
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    @property
    def opened(self) -> bool:
        return (self.max_lift_m or 0.0) > 0.0

    def as_dict(self) -> dict:
        """The key/values as ``injector_sim.ecu.controller`` expects them (FaultDetector, ...)."""
        return {**self.numbers, 'warnings': self.warnings}


def _parse_report(injector: str, status: Diagnostic) -> PulseReport:
    v = decode_report_values(status.values)
    counters = {k: int(v[k]) for k in ('commands', 'merged_commands', 'rejected_commands',
                                       'overruns', 'skipped_samples') if k in v}
    return PulseReport(injector=injector, start_stamp_ns=v['start_stamp_ns'],
                       warnings=v['warnings'], level=status.level, counters=counters,
                       t=status.t, numbers={k: v[k] for k in REPORT_NUMBER_FIELDS})


class Recording:
    """Values of one output topic of one injector, as received (JointState: the lift)."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self.times: list[float] = []  # time.monotonic() at receipt
        self.subscription = None

    def publishers(self) -> int:
        """Publishers matched with this recording's subscription."""
        return self.subscription.get_publisher_count()

    def mark(self) -> int:
        """An index to take ``since()`` from."""
        return len(self.values)

    def since(self, mark: int) -> list[float]:
        return self.values[mark:]

    def _add(self, value: float) -> None:
        self.values.append(value)
        self.times.append(time.monotonic())


# --- the handle --------------------------------------------------------------------------------
class VirtualInjectors:
    """The injector node as its own process plus a probe node in the test process.

    ``names``: injector_names of the node (``[]``: one injector, topics directly under the
    node); ``params``: node parameters (-p); ``node_name``/``namespace``: remaps;
    ``command``: the node's command line (default :func:`find_executable`); ``env``: base
    environment of the process (the network rule is applied on top).
    """

    def __init__(self, names: Sequence[str] = ('inj1', 'inj2', 'inj3', 'inj4'),
                 params: Mapping[str, object] | None = None, *, node_name: str = 'injector',
                 namespace: str = '', command: Sequence[str] | None = None,
                 env: Mapping[str, str] | None = None, log_dir: Path | None = None,
                 connect_timeout_s: float = 60.0) -> None:
        apply_network_rule()
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Bool, Float64

        self.names = [n for n in names if n]
        ns = namespace.rstrip('/')
        if ns and not ns.startswith('/'):
            ns = '/' + ns
        self.node_fqn = f'{ns}/{node_name}'
        self._log_dir = Path(log_dir or tempfile.mkdtemp(prefix='virtual_injectors_'))
        self.processes: list[Process] = []
        self._lock = threading.Lock()
        self._diagnostics: list[Diagnostic] = []
        self._reports: dict[str, list[PulseReport]] = {n: [] for n in self._keys()}
        self._statuses: dict[str, list[Diagnostic]] = {n: [] for n in self._keys()}
        self._recordings: dict[tuple[str, str], Recording] = {}
        self._param_clients: dict = {}
        self._float64, self._bool = Float64, Bool
        # deep reader histories: the probe's Python executor may fall behind for a while
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        argv = list(command or find_executable('node'))
        argv += ['--ros-args', '-r', f'__node:={node_name}']
        if ns:
            argv += ['-r', f'__ns:={ns}']
        argv += ['-p', f'injector_names:=[{",".join(self.names)}]']
        for key, value in (params or {}).items():
            argv += ['-p', f'{key}:={_param_text(value)}']
        self._env = network_env(env)
        self.node_process = self.start_process(argv, name='injector_node')

        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = rclpy.create_node(f'virtual_injectors_probe_{os.getpid()}_{id(self) % 10000}',
                                      context=self._context)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      self._qos)
        self._command_pubs = {n: self.node.create_publisher(Float64, self.prefix(n) + '/command',
                                                            10) for n in self._keys()}
        self._gate_pubs = {n: self.node.create_publisher(Bool, self.prefix(n) + '/gate', 10)
                           for n in self._keys()}
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name='virtual_injectors_spin',
                                         daemon=True)
        self._spinner.start()
        connected = self.wait_for(
            lambda: not self.node_process.alive() or (
                all(p.get_subscription_count() > 0 for p in self._command_pubs.values())
                and all(self._statuses[n] for n in self._keys())), connect_timeout_s)
        if not (connected and self.node_process.alive()):
            output = self.node_process.output()
            self.close(check=False)
            raise AssertionError(f'injector node did not come up within {connect_timeout_s} s:'
                                 f'\n{output}')

    # Topics.
    def _keys(self) -> list[str]:
        return self.names or ['']

    def prefix(self, name: str = '') -> str:
        """Topic prefix of injector ``name`` ('/injector/inj1'); also its hardware_id."""
        return f'{self.node_fqn}/{name}' if name else self.node_fqn

    @property
    def topics(self) -> list[str]:
        """Topic prefixes of all injectors, in ``names`` order (an ECU's injector_topics)."""
        return [self.prefix(n) for n in self._keys()]

    # Background executor.
    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self._context.ok():
                self._executor.spin_once(timeout_sec=0.1)
        except (ExternalShutdownException, Exception):  # shut down under our feet: done
            pass

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        prefixes = {self.prefix(n): n for n in self._keys()}
        with self._lock:
            for s in msg.status:
                level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
                d = Diagnostic(s.name, level, s.message, s.hardware_id,
                               {kv.key: kv.value for kv in s.values}, now)
                self._diagnostics.append(d)
                name = prefixes.get(s.hardware_id)
                if name is None:
                    continue
                if s.name.endswith(': pulse'):
                    self._reports[name].append(_parse_report(name, d))
                elif s.name.endswith(': status'):
                    self._statuses[name].append(d)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float,
                 step_s: float = 0.02) -> bool:
        """Poll ``predicate`` (the executor spins in the background) until true or timeout."""
        return wait_for(predicate, timeout_s, step_s=step_s)

    # Inputs.
    def command(self, name: str, width_s: float) -> None:
        """One injection of ``width_s`` on injector ``name`` ('' for an unnamed one)."""
        self._command_pubs[name].publish(self._float64(data=float(width_s)))

    def gate(self, name: str, on: bool) -> None:
        self._gate_pubs[name].publish(self._bool(data=bool(on)))

    # Outputs.
    def reports(self, name: str | None = None, since: float | None = None) -> list[PulseReport]:
        """Pulse reports received (of ``name``, or all, in receipt order), optionally those
        received after ``since`` (time.monotonic())."""
        with self._lock:
            found = [r for n in ([name] if name is not None else self._keys())
                     for r in self._reports[n]]
        if name is None:
            found.sort(key=lambda r: r.t)
        return [r for r in found if since is None or r.t > since]

    def wait_reports(self, count: int, name: str | None = None, timeout_s: float = 10.0,
                     since: float | None = None) -> list[PulseReport]:
        """Wait until ``count`` reports (of ``name``) arrived; returns them (asserts)."""
        ok = self.wait_for(lambda: len(self.reports(name, since)) >= count, timeout_s)
        found = self.reports(name, since)
        assert ok, (f'{len(found)} of {count} pulse reports of {name or "all injectors"} '
                    f'within {timeout_s} s')
        return found

    def statuses(self, name: str = '') -> list[Diagnostic]:
        """The node's periodic statuses of injector ``name`` (mode, fault, counters)."""
        with self._lock:
            return list(self._statuses[name])

    def counters(self, name: str = '', fresh_after: float | None = None,
                 timeout_s: float = 5.0) -> dict[str, int]:
        """The node's counters of injector ``name`` from its latest status (one received after
        ``fresh_after`` (time.monotonic()) if given: waits for it)."""
        if fresh_after is not None:
            assert self.wait_for(lambda: any(s.t > fresh_after for s in self.statuses(name)),
                                 timeout_s), f'no status of {name!r} within {timeout_s} s'
        last = self.statuses(name)[-1].values
        return {k: int(v) for k, v in last.items() if v.lstrip('-').isdigit()}

    def diagnostics(self, predicate: Callable[[Diagnostic], bool] | None = None,
                    since: float | None = None) -> list[Diagnostic]:
        """Every DiagnosticStatus seen on /diagnostics (any node: your ECU's too)."""
        with self._lock:
            found = list(self._diagnostics)
        return [d for d in found if (since is None or d.t > since)
                and (predicate is None or predicate(d))]

    def wait_diagnostic(self, predicate: Callable[[Diagnostic], bool], timeout_s: float = 10.0,
                        since: float | None = None) -> Diagnostic:
        """The first status (after ``since``) matching ``predicate``; asserts it came."""
        assert self.wait_for(lambda: bool(self.diagnostics(predicate, since)), timeout_s), \
            f'no matching /diagnostics status within {timeout_s} s'
        return self.diagnostics(predicate, since)[0]

    def record(self, name: str, topic: str, timeout_s: float = 10.0) -> Recording:
        """Start receiving ``~/<name>/<topic>`` (current, lift, voltage, force, mass_flow,
        joint_state, command); returns its Recording once the first sample is in (command:
        at once; ``publishers()`` tells when your ECU's publisher is matched). Each recorded
        1 kHz topic costs the node a DDS write per sample."""
        key = (name, topic)
        if key in self._recordings:
            return self._recordings[key]
        recording = self._recordings[key] = Recording()
        full = f'{self.prefix(name)}/{topic}'
        if topic == 'joint_state':
            from sensor_msgs.msg import JointState

            recording.subscription = self.node.create_subscription(
                JointState, full, lambda m: recording._add(m.position[0]), self._qos)
        else:
            recording.subscription = self.node.create_subscription(
                self._float64, full, lambda m: recording._add(m.data), self._qos)
            if topic == 'command':
                return recording
        assert self.wait_for(lambda: bool(recording.values), timeout_s), \
            f'no sample on {full} within {timeout_s} s'
        return recording

    # Parameters.
    def set_parameters(self, values: Mapping[str, object], node: str | None = None,
                       timeout_s: float = 10.0) -> None:
        """Set parameters of the injector node (or of ``node``, e.g. your ECU '/ecu');
        asserts every one was accepted."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        target = node or self.node_fqn
        client = self._param_clients.get(target)
        if client is None:
            client = self._param_clients[target] = AsyncParameterClient(self.node, target)
        assert client.wait_for_services(timeout_sec=timeout_s), \
            f'parameter services of {target} not available'
        done = threading.Event()
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout_s), f'set_parameters on {target}: no answer in {timeout_s} s'
        for (key, _), result in zip(values.items(), future.result().results, strict=True):
            assert result.successful, f'{target}: {key} rejected: {result.reason}'

    def set_faults(self, faults: Mapping[str, str] | str) -> None:
        """Inject faults now: {'inj2': 'open_coil'} (others healthy), or one fault name for
        every injector ('none' clears)."""
        if isinstance(faults, str):
            entries = [faults]
        else:
            entries = [f'{n}={f}' if n else f for n, f in faults.items()] or ['none']
        self.set_parameters({'faults': entries})

    def clear_faults(self) -> None:
        self.set_faults('none')

    # Assertions.
    def assert_every_command_opened(self, name: str, commands: int,
                                    timeout_s: float = 10.0) -> dict[str, int]:
        """Injector ``name`` received exactly ``commands`` commands (all accepted, none merged)
        and each gave exactly one pulse that opened fully and closed (no warned pulse), by
        the node's own counters in a status after the commands stopped; returns them."""
        counters = self.counters(name, fresh_after=time.monotonic() + 0.3, timeout_s=timeout_s)
        assert counters['commands'] == commands, (name, commands, counters)
        assert counters['rejected_commands'] == 0 and counters['merged_commands'] == 0, counters
        assert counters['pulses'] == commands and counters['warned_pulses'] == 0, counters
        return counters

    # Processes.
    def start_process(self, argv: Sequence[str], name: str = 'process',
                      env: Mapping[str, str] | None = None) -> Process:
        """Start a process (your ECU) on the test's network; stopped (SIGINT) at close()."""
        log = self._log_dir / f'{name}.{len(self.processes)}.log'
        process = Process(argv, network_env(env) if env is not None else self._env, log)
        self.processes.append(process)
        return process

    def close(self, check: bool = True) -> None:
        """Stop every process (SIGINT; the node must exit 0 when ``check``) and the probe."""
        errors = []
        for process in reversed(self.processes):
            try:
                process.stop(expected_rc=0 if check else None)
            except AssertionError as error:
                errors.append(str(error))
            finally:
                process.kill()
        context = getattr(self, '_context', None)
        if context is not None and context.ok():
            import rclpy

            self._executor.shutdown(timeout_sec=1.0)
            self._spinner.join(timeout=5.0)
            self.node.destroy_node()
            rclpy.shutdown(context=context)
        if errors:
            raise AssertionError('\n'.join(errors))

    def __enter__(self) -> VirtualInjectors:
        return self

    def __exit__(self, *exc) -> None:
        self.close(check=exc[0] is None)


def _param_text(value) -> str:
    """A ``-p name:=value`` value in YAML."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list | tuple):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


@pytest.fixture
def virtual_injectors(tmp_path) -> Iterator[Callable[..., VirtualInjectors]]:
    """Factory: ``virtual_injectors(names=[...], params={...}, ...)`` -> VirtualInjectors
    (arguments as :class:`VirtualInjectors`); everything it started is stopped at teardown,
    and the node must exit cleanly (code 0)."""
    started: list[VirtualInjectors] = []

    def start(*args, **kwargs) -> VirtualInjectors:
        kwargs.setdefault('log_dir', tmp_path)
        handle = VirtualInjectors(*args, **kwargs)
        started.append(handle)
        return handle

    yield start
    errors = []
    for handle in started:
        try:
            handle.close()
        except AssertionError as error:
            errors.append(str(error))
    assert not errors, '\n'.join(errors)
