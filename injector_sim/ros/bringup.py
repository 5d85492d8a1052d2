"""The injector bench and the node alone as data: which executables, named how, with which
parameters and ROS arguments.

One description serves two ways of starting them: the launch files
``share/injector_sim/launch/injector_bench.launch.py`` and ``injector.launch.py`` (``ros2 launch``
on a ROS install) turn it into launch_ros ``Node`` actions, and ``python -m injector_sim bringup``
(the PyPI setup, which has no ``ros2 launch``) starts the same processes itself. Every name is
relative, so the bench works in any namespace (``PushROSNamespace``, ``--namespace``). No ROS
import here.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from injector_sim.interface import NODE_NAME
from injector_sim.processes import interrupt
from injector_sim.resources import find_executable

MAX_CYLINDERS = 16
FIRING_ORDERS = {1: [1], 2: [1, 2], 3: [1, 3, 2], 4: [1, 3, 4, 2], 5: [1, 2, 4, 5, 3],
                 6: [1, 5, 3, 6, 2, 4], 8: [1, 8, 4, 3, 6, 5, 7, 2]}
"""Common four-stroke firing orders; other counts fire in cylinder order."""


@dataclass(frozen=True)
class BenchProcess:
    """One process of the bench: an injector_sim executable, its node name, its parameters
    (``-p``) and plain arguments."""

    executable: str
    name: str
    parameters: Mapping[str, object] = field(default_factory=dict)
    arguments: tuple[str, ...] = ()
    params_files: tuple[str, ...] = ()
    log_level: str | None = None


def injector_names(cylinders: int) -> list[str]:
    return [f'inj{k}' for k in range(1, cylinders + 1)]


def firing_order(cylinders: int) -> list[int]:
    return FIRING_ORDERS.get(cylinders, list(range(1, cylinders + 1)))


LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')


def node_process(name: str = NODE_NAME, params_file: str | None = None,
                 names: Sequence[str] = (), use_sim_time: bool = False, managed: bool = False,
                 log_level: str | None = None) -> BenchProcess:
    """The injector node alone: its name, params file, injectors (none: one unnamed), sim
    time, managed (lifecycle) or not, log level."""
    if log_level is not None and log_level not in LOG_LEVELS:
        raise ValueError(f'log_level={log_level!r}: expected one of {", ".join(LOG_LEVELS)}')
    parameters: dict[str, object] = {}
    if names:
        parameters['injector_names'] = list(names)
    if use_sim_time:
        parameters['use_sim_time'] = True
    return BenchProcess('node', name, parameters, ('--managed',) if managed else (),
                        (params_file,) if params_file else (), log_level)


def bench_processes(cylinders: int = 4, output_dir: str | None = None,
                    params_file: str | None = None) -> list[BenchProcess]:
    """The injector node serving ``cylinders`` injectors, the ECU demo commanding them (by
    relative topic names, so in the node's namespace) and, with ``output_dir``, the recorder
    writing a bag there."""
    if not 1 <= cylinders <= MAX_CYLINDERS:
        raise ValueError(f'cylinders={cylinders!r}: expected 1..{MAX_CYLINDERS}')
    names = injector_names(cylinders)
    processes = [
        node_process(NODE_NAME, params_file, names),
        BenchProcess('ecu_demo', 'ecu_demo', {
            'cylinders': cylinders, 'firing_order': firing_order(cylinders),
            'injector_topics': [f'{NODE_NAME}/{n}' for n in names]}),
    ]
    if output_dir:
        processes.append(BenchProcess('record', 'injector_recorder', arguments=(
            '-o', str(output_dir))))
    return processes


def parameter_text(value: object) -> str:
    """A parameter value as ``-p name:=value`` takes it (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"'{value}'"
    if isinstance(value, list | tuple):
        return '[' + ', '.join(parameter_text(v) for v in value) + ']'
    return repr(value)


def ros_arguments(process: BenchProcess, namespace: str = '') -> list[str]:
    """The command-line arguments ``ros2 run`` would be given for ``process`` (in
    ``namespace``, '': the root)."""
    args = [*process.arguments, '--ros-args', '-r', f'__node:={process.name}']
    if namespace.strip('/'):
        args += ['-r', f'__ns:=/{namespace.strip("/")}']
    if process.log_level:
        args += ['--log-level', process.log_level]
    for path in process.params_files:
        args += ['--params-file', path]
    for name, value in process.parameters.items():
        args += ['-p', f'{name}:={parameter_text(value)}']
    return args


def run_bench(processes: Sequence[BenchProcess], log_dir: Path, duration_s: float | None,
              env: Mapping[str, str] | None = None, namespace: str = '') -> int:
    """Start ``processes`` in order (in ``namespace``; each one's output in
    ``log_dir/<name>.log``), run for
    ``duration_s`` (None: until SIGINT or SIGTERM or a process exits), stop them in reverse
    order with SIGINT. Returns 0 when every process exited cleanly, else the first non-zero
    exit code."""
    log_dir.mkdir(parents=True, exist_ok=True)
    stop = False

    def on_signal(signum, frame) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    started: list[tuple[BenchProcess, subprocess.Popen, object]] = []
    try:
        for process in processes:
            log = open(log_dir / f'{process.name}.log', 'wb')
            argv = [*find_executable(process.executable), *ros_arguments(process, namespace)]
            print(f'bringup: {" ".join(argv)}', file=sys.stderr)
            started.append((process, subprocess.Popen(
                argv, env=dict(env or os.environ), stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, start_new_session=True), log))
        deadline = math.inf if duration_s is None else time.monotonic() + duration_s
        while not stop and time.monotonic() < deadline:
            exited = [(p, popen.returncode) for p, popen, _ in started if popen.poll() is not None]
            if exited:
                for p, rc in exited:
                    print(f'bringup: {p.name} exited with {rc} (log: {log_dir}/{p.name}.log)',
                          file=sys.stderr)
                break
            time.sleep(0.1)
    finally:
        codes = []
        for process, popen, log in reversed(started):
            if interrupt(popen, timeout_s=15.0):
                print(f'bringup: {process.name} ignored SIGINT, killed', file=sys.stderr)
            log.close()
            codes.append(popen.returncode)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return next((rc for rc in reversed(codes) if rc != 0), 0)

