"""What the project's ROS executables (node, ECU node) share: ``main`` (signals, executor, clean
exit codes) and the worker thread each runs beside the executor.

SIGINT and SIGTERM end the spin loop (exit 0, no traceback); invalid parameters or ROS
arguments (or an invalid network switch) end the process with exit 1 and one line on stderr.
Discovery follows the project's one network switch (``injector_sim.ros.network``): this machine
only unless the user opted in to their own network.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from injector_sim.ros.network import SwitchError, apply_discovery_switch

SWITCH_INTERVAL_S = 0.0005
"""Python's GIL switch interval in our ROS processes (default 5 ms). Each runs a worker thread
(the node's sampler, the ECU's scheduler) beside the executor thread; with 5 ms a callback
waited up to 5 ms for the interpreter (command-to-sample latency p99 ~4 ms)."""


class WorkerThread:
    """A daemon thread beside the executor (the node's sampler, the ECU's scheduler) and the
    event that stops it. ``target`` loops until :attr:`stopping` is set, waiting on it."""

    def __init__(self, target: Callable[[], None], name: str) -> None:
        self.stopping = threading.Event()
        self._thread = threading.Thread(target=target, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Set :attr:`stopping` and wait for the thread to end (unless called from it)."""
        self.stopping.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)


def make_executor():
    """rclpy's C++ EventsExecutor where available (lower wake-up cost and latency), else the
    SingleThreadedExecutor; INJECTOR_SIM_EXECUTOR=single|events chooses."""
    if os.environ.get('INJECTOR_SIM_EXECUTOR', 'events') == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def apply_network_switch(label: str) -> bool:
    """Before ``rclpy.init``: the discovery range the network switch asks for and the project's
    DDS profile, in os.environ (``network.apply_discovery_switch``; a replaced range noted on
    stderr); False, with one line on stderr, for an invalid switch."""
    try:
        note = apply_discovery_switch()
    except SwitchError as error:
        print(f'{label}: {error}', file=sys.stderr)
        return False
    if note:
        print(f'{label}: {note}', file=sys.stderr)
    return True


def run_until_signal(make_node: Callable[[], Node], label: str, args: list[str] | None,
                     config_errors: tuple[type[BaseException], ...] = (),
                     on_stop: Callable[[Node], None] | None = None,
                     finished: Callable[[Node], bool] | None = None) -> int:
    """Create the node with ``make_node`` and spin it until SIGINT or SIGTERM, or until
    ``finished(node)`` (checked after each executor wake-up: a managed node shut down)."""
    stop: list[int] = []
    wake = None

    def request_stop(signum, frame) -> None:
        stop.append(signum)
        if wake is not None:
            wake()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    if not apply_network_switch(label):
        return 1
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as error:  # _rclpy.RCLError: e.g. an unreadable params file
        print(f'{label}: invalid ROS arguments: {error}', file=sys.stderr)
        return 1
    node = None
    executor = None
    try:
        try:
            node = make_node()
        except (*config_errors, InvalidParameterValueException,
                InvalidParameterTypeException) as error:
            print(f'{label}: invalid parameters: {error}', file=sys.stderr)
            return 1
        executor = make_executor()
        if isinstance(executor, SingleThreadedExecutor):
            wake = node.create_guard_condition(lambda: None).trigger
        else:
            wake = executor.wake
        executor.add_node(node)
        while not stop and not (finished is not None and finished(node)):
            executor.spin_once(timeout_sec=0.5)
        if on_stop is not None:
            on_stop(node)
        if stop:
            node.get_logger().info(f'{signal.Signals(stop[0]).name}: shutting down')
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
