"""The handle of a test's virtual injectors: the injector node as its own process, a probe
node in the test process whose executor spins in a background thread, its inputs, parameters,
faults and life (kill, restart), and the processes of your ECU. What it reads of the node is
its mixin :class:`~injector_sim.ros.testing.outputs.ReceivedOutputs`, its assertions the mixin
:class:`~injector_sim.ros.testing.assertions.InjectorAssertions`.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from injector_sim.interface import SCHEDULE_TOPIC
from injector_sim.ros.schedule import ScheduleRecording, schedule_qos
from injector_sim.ros.testing.assertions import InjectorAssertions
from injector_sim.ros.testing.environment import apply_network_rule, find_executable, network_env
from injector_sim.ros.testing.outputs import ReceivedOutputs
from injector_sim.ros.testing.process import Process
from injector_sim.ros.testing.received import (
    Diagnostic,
    ReceivedReport,
    Recording,
    parse_report,
)
from injector_sim.ros.waiting import wait_for
from injector_sim.stamps import set_stamp


class VirtualInjectors(ReceivedOutputs, InjectorAssertions):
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
                    self._reports[name].append(parse_report(name, d))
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

    # Parameters.
    def set_parameters(self, values: Mapping[str, object], node: str | None = None,
                       timeout_s: float = 30.0) -> None:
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


def _param_text(value) -> str:
    """A ``-p name:=value`` value in YAML."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list | tuple):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)
