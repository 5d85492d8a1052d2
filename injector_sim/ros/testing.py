"""pytest plugin: virtual injectors for your own ECU's integration tests.

In your ``conftest.py``::

    pytest_plugins = ['injector_sim.testing']

and in a test (the complete, runnable version: docs/examples/ecu_example, shown in
docs/testing.md)::

    def test_my_ecu(virtual_injectors):
        inj = virtual_injectors(names=['inj1', 'inj2'], params={'supply_voltage_v': 12.0})
        ecu = inj.start_executable('my_ecu', 'ecu', params={'enabled': False, ...})
        inj.wait_connected('/my_ecu')              # its publishers seen by every injector
        inj.set_parameters({'enabled': True}, node='/my_ecu')
        inj.wait_commands(20, 'inj1')              # counted by the node itself
        ...

The injector node runs as its own process (``lib/injector_sim/node`` of the installed
package), talked to over DDS from a probe node in the test process whose executor spins in a
background thread, so the helpers below can simply wait. When a test fails, the last lines of
the log of every process it started (the node, your ECU) are attached to its report.

Network rule: discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
and the test run gets a ROS domain of its own, set in ``os.environ`` at ``pytest_configure`` so
every rclpy context and subprocess of the run uses it: claimed with a lock file in
``$TMPDIR/injector_sim_ros_domains`` from ``INJECTOR_SIM_TEST_DOMAIN_RANGE`` (default
``60-99``), or exactly ``INJECTOR_SIM_TEST_DOMAIN_ID`` (locked too: a domain another run holds
is refused). A bad value stops pytest at once with a usage error naming the variable
(``injector_sim.ros.network.choose_domain``).

Fixture scope and cost: ``virtual_injectors`` is function-scoped: each test gets a node of its
own (started, discovered and stopped: about 2-5 s per test on a small machine, most of it the
node's start and DDS discovery; at teardown the node's exit after SIGINT takes most of a second,
the probe milliseconds). To share one node between the tests of a module (or session), build
the handle yourself, it is a context manager::

    @pytest.fixture(scope='module')
    def rig():
        with VirtualInjectors(['inj1', 'inj2']) as handle:
            yield handle

Then tests see each other's effects: reports and statuses accumulate (filter with ``since=``
/ ``since_stamp_ns=``), faults and parameters persist (``clear_faults()``), and a failure's
process logs are not attached (they belong to no single test).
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

from injector_sim import resources
from injector_sim.interface import (
    COMMAND_TOPIC,
    GATE_TOPIC,
    INPUT_TOPICS,
    JOINT_STATE,
    JOINT_STATE_TOPIC,
    LEGACY_JOINT_STATE_TOPIC,
    NODE_INPUT_TOPICS,
    OUTPUTS_BY_NAME,
    SCHEDULE_TOPIC,
    SIGNALS_TOPIC,
)
from injector_sim.resources import PACKAGE
from injector_sim.ros.network import DomainError, child_env, choose_domain, localhost_discovery
from injector_sim.ros.schedule import Injection, ScheduleRecording, schedule_qos
from injector_sim.ros.waiting import wait_for
from injector_sim.stamps import seconds_to_ns, set_stamp, stamp_ns
from injector_sim.storage.report_codec import (
    REPORT_COUNTERS,
    REPORT_NUMBER_FIELDS,
    decode_report_values,
)

__all__ = ['PACKAGE', 'RECORDABLE_TOPICS', 'START_TOLERANCE_NS', 'STROKE_M', 'Diagnostic',
           'Injection', 'Process', 'ReceivedReport', 'Recording', 'ScheduleRecording',
           'VirtualInjectors', 'apply_network_rule', 'executable', 'find_executable',
           'network_env', 'pytest_configure', 'pytest_runtest_makereport', 'virtual_injectors']

STROKE_M = 0.4e-3
"""Nominal stroke of the paper's injector."""
RECORDABLE_TOPICS = (*OUTPUTS_BY_NAME, *INPUT_TOPICS)
"""What :meth:`VirtualInjectors.record` can record of an injector (interface.py's table)."""
START_TOLERANCE_NS = 1_000
"""How close a scheduled injection's modelled start is to its intended instant (in time: the
node starts it exactly there) or to intended + lateness (late: it starts on receipt)."""
LOG_TAIL_LINES = 40
"""Lines of a process log shown in a failure message or attached to a failed test."""

# --- network rule ------------------------------------------------------------------------------
def apply_network_rule() -> int:
    """LOCALHOST discovery and a private ROS_DOMAIN_ID in ``os.environ``; returns the domain.

    Idempotent within a process. ``INJECTOR_SIM_TEST_DOMAIN_ID`` selects the domain,
    ``INJECTOR_SIM_TEST_DOMAIN_RANGE`` (``60-99``) where one is claimed; both validated, the
    domain locked (:func:`injector_sim.ros.network.choose_domain`; raises its DomainError).
    """
    localhost_discovery()
    domain = choose_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    return domain


def network_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a subprocess of the test: ``base`` (default os.environ) under the
    network rule, on the test's domain, unbuffered Python output."""
    return child_env(dict(os.environ if base is None else base), apply_network_rule())


def pytest_configure(config) -> None:
    """Before any test (and any rclpy context) of the run: the network rule."""
    try:
        apply_network_rule()
    except DomainError as error:
        raise pytest.UsageError(f'injector_sim.testing: {error}') from None


def find_executable(name: str = 'node', package: str = PACKAGE) -> list[str]:
    """The command line of executable ``name`` of the installed ``package`` (what ``ros2 run
    package name`` starts, found through the ament index: :func:`injector_sim.resources.
    find_executable`); ``$INJECTOR_SIM_NODE`` for injector_sim's ``node`` if set.
    FileNotFoundError says what is missing (the package, or which executables it has)."""
    if package == PACKAGE and name == 'node' and os.environ.get('INJECTOR_SIM_NODE'):
        return [os.environ['INJECTOR_SIM_NODE']]
    return resources.find_executable(name, package)


def executable(package: str, name: str) -> str:
    """Deprecated: ``find_executable(name, package)``, a command line. The path of an
    installed executable (FileNotFoundError if only ``python -m`` would run it)."""
    import warnings

    warnings.warn('injector_sim.testing.executable(package, name) is deprecated: use '
                  'find_executable(name, package), a command line', DeprecationWarning,
                  stacklevel=2)
    argv = find_executable(name, package)
    if len(argv) != 1:
        raise FileNotFoundError(f'{package} {name} is not installed (it would run as '
                                f'{" ".join(argv)})')
    return argv[0]


# --- processes ---------------------------------------------------------------------------------
class Process:
    """A process of the test (injector node, your ECU), output in a log file."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str], log_path: Path,
                 name: str | None = None) -> None:
        self.argv = list(argv)
        self.name = name or Path(self.argv[0]).name
        self.log_path = Path(log_path)
        self.started = time.monotonic()
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.argv, env=dict(env), stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.returncode: int | None = None
        self.killed = False
        """Killed with SIGKILL (by :meth:`kill` while it ran): any exit code is expected."""

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        """The last ``lines`` lines of its log."""
        text = self.output().splitlines()
        cut = text[-lines:]
        head = [f'[... {len(text) - len(cut)} earlier lines in {self.log_path}]'] if \
            len(text) > len(cut) else []
        return '\n'.join(head + cut)

    def exit_description(self) -> str | None:
        """'exited with code 1 after 5.2 s' once it has exited (None while it runs)."""
        rc = self.proc.poll()
        if rc is None:
            return None
        if self.returncode is None:
            self.returncode = rc
            self._ended = time.monotonic()
        ended = getattr(self, '_ended', time.monotonic())
        how = f'code {rc}' if rc >= 0 else f'signal {signal.Signals(-rc).name}'
        return f'exited with {how} after {ended - self.started:.1f} s'

    def describe(self) -> str:
        """Its name, whether and how it exited, and the end of its log (for failure messages)."""
        state = self.exit_description() or 'still running'
        return (f'{self.name} ({self.argv[0]}) {state}; last lines of its log '
                f'({self.log_path}):\n{self.tail()}')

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
        """SIGKILL (no cleanup, no goodbye on DDS: a crash, a power loss)."""
        if self.proc.poll() is None:
            self.killed = True
            self.proc.kill()
            self.proc.wait()
        if not self._log.closed:
            self._log.close()


# --- records -----------------------------------------------------------------------------------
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
class ReceivedReport:
    """A pulse report of one injector as received (the model's own report is
    :class:`injector_sim.model.automaton.reports.PulseReport`; this is its wire form with the
    node's
    additions). Every report field
    (``storage.report_codec.REPORT_NUMBER_FIELDS``: ``start_s``, ``width_s``,
    ``opening_delay_s``, ..., ``injected_mass_kg``) reads as an attribute, ``None`` where the
    node says n/a; ``t`` is the receipt time in the test process (time.monotonic(): what
    ``since=`` compares with); ``start_stamp_ns`` the pulse's start on the node's clock (ROS
    time, nanoseconds: what ``since_stamp_ns=`` compares with)."""

    injector: str
    start_stamp_ns: int | None
    numbers: dict[str, float | None]
    warnings: str
    level: int
    counters: dict[str, int] = field(default_factory=dict)
    t: float = 0.0
    lateness_s: float | None = None
    """For an injection sent on ``~/schedule``: how late it started after its intended
    instant (0.0 on time); None for a ``~/command``."""
    supply_voltage_v: float | None = None
    """The supply voltage the pulse ran with [V]."""
    params_id: str | None = None
    """Identifier of the parameter set in force during the pulse (a short hash: equal for
    equal parameters)."""

    def __getattr__(self, name: str):
        if name in REPORT_NUMBER_FIELDS:
            return self.numbers[name]
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    @property
    def opened(self) -> bool:
        """The plunger lifted at all (``max_lift_m`` > 0), fully or not: see fully_opened."""
        return (self.max_lift_m or 0.0) > 0.0

    @property
    def fully_opened(self) -> bool:
        """The plunger reached the stop (the node reports ``full_open_s``)."""
        return self.full_open_s is not None

    def as_dict(self) -> dict:
        """The key/values as ``injector_sim.ecu.controller`` expects them (FaultDetector, ...)."""
        return {**self.numbers, 'warnings': self.warnings}


def __getattr__(name: str):
    if name == 'PulseReport':  # the former name, easily taken for the model's
        import warnings

        warnings.warn("injector_sim.testing.PulseReport is now ReceivedReport (the model's "
                      'report is injector_sim.model.automaton.reports.PulseReport)',
                      DeprecationWarning, stacklevel=2)
        return ReceivedReport
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def _parse_report(injector: str, status: Diagnostic) -> ReceivedReport:
    v = decode_report_values(status.values)
    counters = {k: v[k] for k in REPORT_COUNTERS if k in v}
    return ReceivedReport(injector=injector, start_stamp_ns=v['start_stamp_ns'],
                       warnings=v['warnings'], level=status.level, counters=counters,
                       t=status.t, numbers={k: v[k] for k in REPORT_NUMBER_FIELDS},
                       lateness_s=v['lateness_s'], supply_voltage_v=v['supply_voltage_v'],
                       params_id=v['params_id'])


class Recording:
    """Values of one output topic of one injector, as received: ``values`` the topic's value
    (joint_states: the lift; signals: its first signal, the voltage), ``signals`` every signal
    of ``~/signals`` by name (:data:`~injector_sim.interface.SIGNAL_NAMES`; empty for the other
    topics)."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self.signals: dict[str, list[float]] = {}
        self.times: list[float] = []  # time.monotonic() at receipt
        self.stamps_ns: list[int] = []
        """The sample instants on the node's clock (stamped topics: joint_states, signals;
        empty for the others): the receipt time lags them by however far the test process
        is behind."""
        self.subscription = None

    def publishers(self) -> int:
        """Publishers matched with this recording's subscription."""
        return self.subscription.get_publisher_count()

    def mark(self) -> int:
        """An index to take ``since()`` from."""
        return len(self.values)

    def since(self, mark: int) -> list[float]:
        return self.values[mark:]

    def _add_signals(self, msg) -> None:
        for name, value in zip(msg.name, msg.position, strict=True):
            self.signals.setdefault(name, []).append(value)
        self._add(msg.position[0], msg.header.stamp)

    def _add(self, value: float, stamp=None) -> None:
        self.values.append(value)
        self.times.append(time.monotonic())
        if stamp is not None:
            self.stamps_ns.append(stamp_ns(stamp))


# --- the handle --------------------------------------------------------------------------------
class VirtualInjectors:
    """The injector node as its own process plus a probe node in the test process.

    ``names``: injector_names of the node (default ``[]``, as the node's: one injector,
    topics directly under the node); ``params``: node parameters (-p);
    ``node_name``/``namespace``: remaps; ``command``: the node's command line (default
    :func:`find_executable`); ``env``: base environment of the process (the network rule is
    applied on top).
    """

    def __init__(self, names: Sequence[str] = (),
                 params: Mapping[str, object] | None = None, *, node_name: str = 'injector',
                 namespace: str = '', command: Sequence[str] | None = None,
                 env: Mapping[str, str] | None = None, log_dir: Path | None = None,
                 connect_timeout_s: float = 60.0) -> None:
        apply_network_rule()
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool, Float64

        from injector_sim.ros.qos import output_qos

        self.names = [n for n in names if n]
        ns = namespace.rstrip('/')
        if ns and not ns.startswith('/'):
            ns = '/' + ns
        self.node_fqn = f'{ns}/{node_name}'
        self._log_dir = Path(log_dir or tempfile.mkdtemp(prefix='virtual_injectors_'))
        self.processes: list[Process] = []
        self._lock = threading.Lock()
        self._diagnostics: list[Diagnostic] = []
        self._reports: dict[str, list[ReceivedReport]] = {n: [] for n in self._keys()}
        self._statuses: dict[str, list[Diagnostic]] = {n: [] for n in self._keys()}
        self._recordings: dict[tuple[str, str], Recording] = {}
        self._param_clients: dict = {}
        self._schedule_recording: ScheduleRecording | None = None
        self._float64, self._bool = Float64, Bool
        # deep reader histories: the probe's Python executor may fall behind for a while
        self._qos = output_qos()
        argv = list(command or find_executable('node'))
        argv += ['--ros-args', '-r', f'__node:={node_name}']
        if ns:
            argv += ['-r', f'__ns:={ns}']
        argv += ['-p', f'injector_names:=[{",".join(self.names)}]']
        for key, value in (params or {}).items():
            argv += ['-p', f'{key}:={_param_text(value)}']
        self._env = network_env(env)
        self._node_argv = argv
        self._last_heard: float | None = None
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
        from trajectory_msgs.msg import JointTrajectory

        # made now and matched while the node comes up: best effort takes nothing from a
        # publisher its reader has not matched yet, so a first message sent at once may vanish
        self._schedule_pub = self.node.create_publisher(
            JointTrajectory, f'{self.node_fqn}/{SCHEDULE_TOPIC}', schedule_qos())
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self.spin_error: BaseException | None = None
        """What a callback of the probe raised (the spinner stops): raised again by
        :meth:`wait_for` and :meth:`close`, so a callback's bug is not a later timeout."""
        self._spinner = threading.Thread(target=self._spin, name='virtual_injectors_spin',
                                         daemon=True)
        self._spinner.start()
        connected = self.wait_for(
            lambda: not self.node_process.alive() or (
                all(p.get_subscription_count() > 0 for p in self._command_pubs.values())
                and self._schedule_pub.get_subscription_count() > 0
                and all(self._statuses[n] for n in self._keys())), connect_timeout_s)
        if not (connected and self.node_process.alive()):
            if self.node_process.alive():
                matched = sum(p.get_subscription_count() > 0
                              for p in self._command_pubs.values())
                statuses = [n or '(unnamed)' for n in self._keys() if self._statuses[n]]
                what = (f'did not come up within {connect_timeout_s} s (command topics '
                        f'subscribed: {matched} of {len(self._command_pubs)}; statuses '
                        f'received from: {statuses or "none"})')
            else:
                what = f'{self.node_process.exit_description()}, before it came up'
            description = self.node_process.describe()
            self.close(check=False)
            raise AssertionError(f'injector node {what}.\n{description}')

    # Topics.
    def _keys(self) -> list[str]:
        return self.names or ['']

    def _key(self, name: str) -> str:
        """``name`` if this node serves it, else a KeyError naming the ones it does."""
        if name not in self._keys():
            raise KeyError(f'{name!r} is not an injector of {self.node_fqn}: '
                           f'{self._keys()} (None: every one)')
        return name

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
            while not self._stop.is_set():  # set by close(), before the executor shuts down
                self._executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:  # the context shut down under our feet: done
            pass
        except Exception as error:  # a callback's bug: raised in the test's thread
            self.spin_error = error

    def _raise_spin_error(self) -> None:
        if self.spin_error is not None:
            raise RuntimeError('a callback of the VirtualInjectors probe raised: '
                               f'{self.spin_error!r}') from self.spin_error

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
                else:
                    continue  # an ECU's status about this injector
                self._last_heard = now

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float,
                 step_s: float = 0.02) -> bool:
        """Poll ``predicate`` (the executor spins in the background) until true or timeout;
        raises what a probe callback raised instead of waiting on."""
        self._raise_spin_error()
        met = wait_for(lambda: self.spin_error is not None or predicate(), timeout_s,
                       step_s=step_s)
        self._raise_spin_error()
        return met

    # Inputs.
    def command(self, name: str, width_s: float) -> None:
        """One injection of ``width_s`` on injector ``name`` ('' for an unnamed one)."""
        self._command_pubs[name].publish(self._float64(data=float(width_s)))

    def gate(self, name: str, on: bool) -> None:
        self._gate_pubs[name].publish(self._bool(data=bool(on)))

    def schedule(self, reference_ns: int, points: Sequence[tuple[int, Sequence[float]]],
                 joints: Sequence[str] | None = None, copies: int = 1) -> None:
        """Injections at intended instants on the node's clock (``~/schedule``, a
        trajectory_msgs/JointTrajectory): ``points`` of (start offset from ``reference_ns``
        [ns], width [s] per joint); ``joints`` the injector names (default: all, in order).
        Best effort, as the node takes it: ``copies`` > 1 sends the message that often (the
        node ignores the copies by intended start; with ``reference_ns`` 0 each is new)."""
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=list(joints if joints is not None else self._keys()))
        set_stamp(msg.header.stamp, reference_ns)
        for offset_ns, widths in points:
            point = JointTrajectoryPoint(positions=[float(w) for w in widths])
            set_stamp(point.time_from_start, offset_ns)
            msg.points.append(point)
        for _ in range(copies):
            self._schedule_pub.publish(msg)

    # Outputs.
    def reports(self, name: str | None = None, since: float | None = None, *,
                since_stamp_ns: int | None = None) -> list[ReceivedReport]:
        """Pulse reports received (of ``name``, or all, in receipt order).

        ``since``: only those *received* after it, a ``time.monotonic()`` of the test process
        (take it before the action whose pulses you want; receipt lags the pulse by the
        pulse's length and the transport). ``since_stamp_ns``: only pulses that *started*
        after it on the node's clock (``start_stamp_ns``, ROS time in ns; :meth:`now_ns` is
        that clock now, unless the node runs on /clock): independent of when the test
        process got round to receiving them."""
        with self._lock:
            found = [r for n in ([name] if name is not None else self._keys())
                     for r in self._reports[n]]
        if name is None:
            found.sort(key=lambda r: r.t)
        return [r for r in found if (since is None or r.t > since) and (
            since_stamp_ns is None
            or (r.start_stamp_ns is not None and r.start_stamp_ns > since_stamp_ns))]

    def wait_reports(self, count: int, name: str | None = None, timeout_s: float = 10.0,
                     since: float | None = None, *,
                     since_stamp_ns: int | None = None) -> list[ReceivedReport]:
        """Wait until ``count`` reports (of ``name``; ``since``, ``since_stamp_ns`` as in
        :meth:`reports`) arrived; returns them (asserts)."""
        ok = self.wait_for(lambda: len(self.reports(name, since, since_stamp_ns=since_stamp_ns))
                           >= count or not self.node_process.alive(), timeout_s)
        found = self.reports(name, since, since_stamp_ns=since_stamp_ns)
        assert ok and len(found) >= count, (
            f'{len(found)} of {count} pulse reports of {name or "all injectors"} within '
            f'{timeout_s} s{self._node_state()}')
        return found

    def now_ns(self) -> int:
        """ROS time now (ns) on the probe's clock: the node's clock too (both system time),
        unless the node has use_sim_time; for ``since_stamp_ns=``."""
        return self.node.get_clock().now().nanoseconds

    def _node_state(self) -> str:
        """'' while the node runs, else how it ended and its log (for failure messages)."""
        if self.node_process.alive():
            return ''
        return f'; the node has ended: {self.node_process.describe()}'

    def statuses(self, name: str | None = None) -> list[Diagnostic]:
        """The node's periodic statuses (mode, fault, counters) of injector ``name`` (None:
        of every injector, in receipt order; '' is a single unnamed injector's name)."""
        with self._lock:
            if name is not None:
                return list(self._statuses[self._key(name)])
            found = [d for n in self._keys() for d in self._statuses[n]]
        return sorted(found, key=lambda d: d.t)

    def counters(self, name: str | None = None, fresh_after: float | None = None,
                 timeout_s: float = 5.0) -> dict[str, int]:
        """The node's counters of injector ``name`` from its latest status (None: summed over
        every injector's latest, a single injector's own; one received after ``fresh_after``
        (time.monotonic()) if given: waits for it)."""
        keys = [self._key(name)] if name is not None else self._keys()
        if fresh_after is not None:
            assert self.wait_for(lambda: all(any(s.t > fresh_after for s in self.statuses(n))
                                             for n in keys), timeout_s), (
                f'no status of {keys} within {timeout_s} s')
        total: dict[str, int] = {}
        for n in keys:
            for counter, value in _int_values(self.statuses(n)[-1].values).items():
                total[counter] = total.get(counter, 0) + value
        return total

    def wait_commands(self, count: int, name: str | None = None,
                      timeout_s: float = 10.0) -> dict[str, dict[str, int]]:
        """Wait until injector ``name`` (None: every one) has *received* at least ``count``
        commands, by the node's own counter (``commands`` in its status, 1 Hz, or in a pulse
        report): what your ECU sent and the node got, whoever else listens. Returns the
        latest counters per injector (asserts)."""
        keys = [name] if name is not None else self._keys()

        def latest(n: str) -> dict[str, int]:  # counters only grow: the most commands
            with self._lock:
                found = [_int_values(d.values) for d in self._statuses[n]]
                found += [r.counters for r in self._reports[n]]
            return max(found, key=lambda c: c.get('commands', -1), default={})

        ok = self.wait_for(lambda: all(latest(n).get('commands', 0) >= count for n in keys)
                           or not self.node_process.alive(), timeout_s)
        result = {n: latest(n) for n in keys}
        assert ok and all(result[n].get('commands', 0) >= count for n in keys), (
            f'commands received by the node, wanted {count}: '
            f'{ {n or "(unnamed)": c.get("commands", 0) for n, c in result.items()} } within '
            f'{timeout_s} s{self._node_state()}')
        return result

    def command_publishers(self, name: str = '') -> list[str]:
        """Nodes (``/namespace/name``) the probe sees publishing on injector ``name``'s
        command topic, from the ROS graph (the probe itself left out)."""
        return sorted({_fqn(i) for i in self.node.get_publishers_info_by_topic(
            f'{self.prefix(name)}/{COMMAND_TOPIC}')} - {self.node.get_fully_qualified_name()})

    def wait_connected(self, node: str, timeout_s: float = 30.0,
                       topics: Sequence[str] = (COMMAND_TOPIC,)) -> None:
        """Wait until your ECU node ``node`` ('/my_ecu' or 'my_ecu') publishes on ``topics``
        (default: the command topic) of every injector (the node's own inputs, ``schedule``
        and ``supply_voltage``: the node's one topic) and the injector node subscribes to
        each, by the ROS graph as the probe sees it (both endpoints discovered; discovery on
        one host reaches every participant at about the same time, but this is not the
        injector node's own word: it does not report its matched publishers). The pattern
        that does not race: start your ECU disabled, wait for this, then enable it. Asserts,
        naming the topics still missing and who publishes on them; fails at once when a
        process of the test exited."""
        target = node if node.startswith('/') else '/' + node
        probe = self.node.get_fully_qualified_name()
        fulls = [f'{self.node_fqn}/{topic}' for topic in topics if topic in NODE_INPUT_TOPICS]
        fulls += [f'{self.prefix(n)}/{topic}' for n in self._keys() for topic in topics
                  if topic not in NODE_INPUT_TOPICS]

        def missing() -> list[str]:
            gone = []
            for full in fulls:
                pubs = {_fqn(i) for i in self.node.get_publishers_info_by_topic(full)}
                pubs.discard(probe)
                subs = {_fqn(i) for i in self.node.get_subscriptions_info_by_topic(full)}
                if target not in pubs or self.node_fqn not in subs:
                    gone.append(f'{full} (publishers: {sorted(pubs) or "none"}; injector '
                                f'node subscribed: {self.node_fqn in subs})')
            return gone

        ok = self.wait_for(lambda: not missing() or self._exited(), timeout_s)
        gone = missing()
        if ok and not gone:
            return
        exited = [p.describe() for p in self.processes if not p.alive()]
        raise AssertionError(
            f'{target} not connected to every injector within {timeout_s} s; missing: '
            + '; '.join(gone) + (''.join(f'\n{d}' for d in exited)))

    def _exited(self) -> bool:
        """A process of the test has exited (before close())."""
        return any(not p.alive() for p in self.processes)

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
        """Start receiving ``~/<name>/<topic>`` (:data:`RECORDABLE_TOPICS`: current, lift,
        voltage, force, mass_flow, joint_states (the lift), signals (every signal, in
        :attr:`Recording.signals`); the inputs command, gate); returns its
        Recording once the first sample is in (inputs: at once; ``publishers()`` tells when
        your ECU's publisher is matched *with this recording*, not with the node: use
        :meth:`wait_connected`). An unknown injector or topic is a ValueError at once. Each
        recorded 1 kHz topic costs the node a DDS write per sample."""
        if topic == LEGACY_JOINT_STATE_TOPIC:
            topic = JOINT_STATE_TOPIC  # the former name
        key = (name, topic)
        if key in self._recordings:
            return self._recordings[key]
        full = f'{self.prefix(name)}/{topic}'
        if name not in self._keys() or topic not in RECORDABLE_TOPICS:
            under = sorted(t for t, _ in self.node.get_topic_names_and_types()
                           if t.startswith(self.node_fqn + '/'))
            raise ValueError(
                f'{full} is not a topic of this node: injectors {self._keys()}, topics '
                f'{list(RECORDABLE_TOPICS)}; in the graph now under {self.node_fqn}: {under}')
        recording = self._recordings[key] = Recording()
        if OUTPUTS_BY_NAME.get(topic) is not None and OUTPUTS_BY_NAME[topic].msg_type == \
                JOINT_STATE:
            from sensor_msgs.msg import JointState

            add = recording._add_signals if topic == SIGNALS_TOPIC else (
                lambda m: recording._add(m.position[0], m.header.stamp))
            recording.subscription = self.node.create_subscription(JointState, full, add,
                                                                   self._qos)
        else:
            kind = self._bool if topic == GATE_TOPIC else self._float64
            recording.subscription = self.node.create_subscription(
                kind, full, lambda m: recording._add(m.data), self._qos)
            if topic in INPUT_TOPICS:
                return recording
        ok = self.wait_for(lambda: bool(recording.values) or not self.node_process.alive(),
                           timeout_s)
        assert ok and recording.values, (
            f'no sample on {full} within {timeout_s} s (publishers matched: '
            f'{recording.publishers()}){self._node_state()}')
        return recording

    def record_schedule(self) -> ScheduleRecording:
        """Start receiving the node's ``~/schedule`` (what your ECU schedules: intended starts
        and widths per injector); returns its ScheduleRecording at once (``publishers()`` tells
        when your ECU's publisher is matched with it: start your ECU disabled, wait, enable)."""
        if self._schedule_recording is None:
            from trajectory_msgs.msg import JointTrajectory

            recording = ScheduleRecording()
            recording.subscription = self.node.create_subscription(
                JointTrajectory, f'{self.node_fqn}/{SCHEDULE_TOPIC}', recording.add,
                schedule_qos(self._qos.depth))
            self._schedule_recording = recording
        return self._schedule_recording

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

    # The node's life: what your ECU has to notice.
    def last_heard_s(self) -> float | None:
        """Seconds since the node's last pulse report or status; None before the first."""
        heard = self._last_heard
        return None if heard is None else time.monotonic() - heard

    def node_alive(self, within_s: float = 2.0) -> bool:
        """The node's process runs and it spoke within ``within_s`` (its status comes every
        ``diagnostics_period_s``, 1 s by default)."""
        heard = self.last_heard_s()
        return self.node_process.alive() and heard is not None and heard <= within_s

    def kill_node(self) -> None:
        """SIGKILL the node: no cleanup, no goodbye on DDS (a crash, a power loss)."""
        self.node_process.kill()

    def restart_node(self, timeout_s: float = 60.0) -> Process:
        """Start the node again, the same command line; returns once each injector's status
        came from it (its counters start from 0)."""
        started = time.monotonic()
        self.node_process = self.start_process(self._node_argv, name='injector_node')
        assert self.wait_for(lambda: all(any(d.t > started for d in self.statuses(n))
                                         for n in self._keys()), timeout_s), (
            f'the restarted node did not come up within {timeout_s} s{self._node_state()}')
        return self.node_process

    def unexecuted(self, name: str, injections: Sequence[Injection]) -> list[Injection]:
        """Of ``injections`` (:meth:`record_schedule`'s: each once), those of injector
        ``name`` with no pulse report starting at their intended instant (or intended +
        lateness): lost on the way, or their reports were."""
        started = {r.start_stamp_ns - seconds_to_ns(r.lateness_s) for r in self.reports(name)
                   if r.start_stamp_ns is not None and r.lateness_s is not None}
        return [i for i in injections if i.injector == name and i.intended_ns is not None
                and not any(abs(i.intended_ns - t) <= START_TOLERANCE_NS for t in started)]

    # Assertions.
    def assert_every_command_opened(self, name: str, commands: int | None = None,
                                    timeout_s: float = 10.0, *,
                                    allow_merged: bool = False) -> dict[str, int]:
        """Injector ``name`` received exactly ``commands`` commands (None: as many as the node
        counted, at least one; all accepted, none merged) and each gave exactly one pulse that
        opened fully and closed (no warned pulse), by the node's own counters in a status
        after the commands stopped; returns them.

        ``allow_merged``: a ``~/command`` takes effect on receipt, so on a loaded machine a late
        one can land in the previous pulse and merge with it (counted, and that pulse warned);
        then every command must have opened a pulse of its own or merged."""
        counters = self.counters(name, fresh_after=time.monotonic() + 0.3, timeout_s=timeout_s)
        if commands is None:
            commands = counters['commands']
            assert commands > 0, (name, 'no command received', counters)
        assert counters['commands'] == commands, (name, commands, counters)
        merged = counters['merged_commands']
        assert counters['rejected_commands'] == 0 and (allow_merged or merged == 0), counters
        assert counters['pulses'] + merged == commands, counters
        assert counters['warned_pulses'] <= merged, counters
        return counters

    def assert_every_injection_started(self, name: str,
                                       injections: Sequence[Injection] | None = None,
                                       timeout_s: float = 10.0) -> dict[str, int]:
        """For an ECU that schedules ahead on ``~/schedule``: every pulse report of injector
        ``name`` is a scheduled injection that started exactly at its intended instant (within
        :data:`START_TOLERANCE_NS`; ``lateness_s`` 0) or, late, on receipt and said by how much
        (``lateness_s`` > 0, start = intended + lateness); late ones are what the node counts
        as ``late_commands``. By the node's counters in a status after the injections stopped:
        ``injections`` (from :meth:`record_schedule`; None: as many as the node counted, at
        least one) all received and accepted, each one pulse of its own, or merged behind a
        late one (at most one merge per late injection). Nothing here depends on how many were
        late: that is machine load. Returns the counters.

        Waits (up to ``timeout_s``) for a status in which the node has taken all of them and
        reported their pulses: a loaded node may still have some in its input queue."""
        counters = self.counters(name, fresh_after=time.monotonic() + 0.3, timeout_s=timeout_s)
        if injections is not None:
            def settled() -> bool:
                c = self.counters(name)
                return (c['commands'] >= len(injections)
                        and c['pulses'] + c['merged_commands'] >= c['commands'])

            self.wait_for(settled, timeout_s)
            counters = self.counters(name)
        commands = counters['commands'] if injections is None else len(injections)
        assert commands > 0, (name, 'no injection received', counters)
        assert counters['commands'] == commands == counters['scheduled_commands'], (
            name, commands, counters)
        for key in ('rejected_commands', 'beyond_horizon_commands', 'schedule_overflows',
                    'dropped_scheduled'):
            assert counters[key] == 0, (name, key, counters)
        merged, late = counters['merged_commands'], counters['late_commands']
        assert counters['pulses'] + merged == commands and merged <= late, counters
        reports = self.reports(name)
        intended = sorted(i.intended_ns for i in injections or () if i.intended_ns is not None)
        reported_late = 0
        for r in reports:
            assert r.lateness_s is not None and r.lateness_s >= 0.0, ('not scheduled', r)
            start_ns = r.start_stamp_ns - seconds_to_ns(r.lateness_s)
            reported_late += r.lateness_s > 0.0
            if injections is not None:
                near = min(intended, key=lambda t, s=start_ns: abs(t - s), default=None)
                assert near is not None and abs(near - start_ns) <= START_TOLERANCE_NS, (
                    'a pulse that started neither at an intended instant nor intended + '
                    'lateness', r, near)
        # the probe may lose a report (reliable, but a history of its own): then fewer; a
        # late injection that merged has no report of its own
        assert reported_late <= late, (name, reported_late, counters)
        if len(reports) == commands - merged:
            assert reported_late >= late - merged, (name, reported_late, counters)
        return counters

    # Processes.
    def start_process(self, argv: Sequence[str], name: str = 'process',
                      env: Mapping[str, str] | None = None) -> Process:
        """Start a process (your ECU) on the test's network; stopped (SIGINT) at close()."""
        log = self._log_dir / f'{name}.{len(self.processes)}.log'
        process = Process(argv, network_env(env) if env is not None else self._env, log,
                          name=name)
        self.processes.append(process)
        return process

    def start_executable(self, package: str, executable_name: str, *args: str,
                         params: Mapping[str, object] | None = None,
                         remaps: Mapping[str, str] | None = None, name: str | None = None,
                         env: Mapping[str, str] | None = None) -> Process:
        """Start ``executable_name`` of the installed ``package`` (what ``ros2 run package
        executable_name args`` would, found by :func:`find_executable`), with ``params`` as
        ``-p key:=value`` and ``remaps`` as ``-r from:=to``; as :meth:`start_process`."""
        argv = [*find_executable(executable_name, package), *args]
        ros_args = [a for k, v in (remaps or {}).items() for a in ('-r', f'{k}:={v}')]
        ros_args += [a for k, v in (params or {}).items()
                     for a in ('-p', f'{k}:={_param_text(v)}')]
        if ros_args:
            argv += ['--ros-args', *ros_args]
        return self.start_process(argv, name=name or executable_name, env=env)

    def close(self, check: bool = True) -> None:
        """Stop every process (SIGINT; the node must exit 0 when ``check``) and the probe."""
        errors = []
        for process in reversed(self.processes):
            try:
                process.stop(expected_rc=0 if check and not process.killed else None)
            except AssertionError as error:
                errors.append(str(error))
            finally:
                process.kill()
        context = getattr(self, '_context', None)
        if context is not None and context.ok():
            import rclpy

            self._stop.set()  # the spinner ends within one spin_once; then nothing spins
            self._executor.wake()
            self._spinner.join(timeout=5.0)
            self._executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            rclpy.shutdown(context=context)
        if errors:
            raise AssertionError('\n'.join(errors))
        self._raise_spin_error()

    def __enter__(self) -> VirtualInjectors:
        return self

    def __exit__(self, *exc) -> None:
        self.close(check=exc[0] is None)


def _int_values(values: Mapping[str, str]) -> dict[str, int]:
    """The integer values (the counters) of a status's key/values."""
    return {k: int(v) for k, v in values.items() if v.lstrip('-').isdigit()}


def _fqn(info) -> str:
    """'/namespace/name' of a graph endpoint's node."""
    return f'{info.node_namespace.rstrip("/")}/{info.node_name}'


def _param_text(value) -> str:
    """A ``-p name:=value`` value in YAML."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list | tuple):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


_HANDLES = pytest.StashKey[list]()
"""The VirtualInjectors a test's fixture started (for the report hook)."""


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed test's report gets a section per process it started (the node, your ECU):
    the last lines of its log, and how it ended."""
    report = yield
    if report.failed:
        for handle in item.stash.get(_HANDLES, []):
            for process in handle.processes:
                state = process.exit_description() or 'running'
                report.sections.append((f'{process.name} log ({state}, {process.log_path})',
                                        process.tail()))
    return report


@pytest.fixture
def virtual_injectors(request, tmp_path) -> Iterator[Callable[..., VirtualInjectors]]:
    """Factory: ``virtual_injectors(names=[...], params={...}, ...)`` -> VirtualInjectors
    (arguments as :class:`VirtualInjectors`); everything it started is stopped at teardown,
    and the node must exit cleanly (code 0). Function scope: a node per test (see the
    module's docstring for sharing one, and the cost)."""
    started: list[VirtualInjectors] = []
    request.node.stash[_HANDLES] = started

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
