"""Waiting for something another process does: the one ``wait_for`` of the project (the test
harness's fixture, the pytest plugin, the benchmarks and test scripts use it).

rclpy is imported only when a node is to be spun.
"""

from __future__ import annotations

import time
from collections.abc import Callable

EXECUTOR_ATTRIBUTE = '_wait_for_executor'
"""Where :func:`wait_for` keeps the executor it made for a node (shut it down with the node)."""


def node_executor(node):
    """The SingleThreadedExecutor :func:`wait_for` spins ``node`` with (made on first use)."""
    executor = getattr(node, EXECUTOR_ATTRIBUTE, None)
    if executor is None:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        setattr(node, EXECUTOR_ATTRIBUTE, executor)
    return executor


def wait_for(predicate: Callable[[], object], timeout_s: float, spin=None,
             step_s: float = 0.05) -> bool:
    """Check ``predicate`` until it is true or ``timeout_s`` has passed; returns whether it is.

    Between checks, up to ``step_s`` of: spinning ``spin`` when given, an rclpy executor (its
    ``spin_once``) or node (spun by an executor of its own, see :func:`node_executor`), else
    sleeping (an executor spins elsewhere, or the predicate watches a process or a file).
    ``wait_for(lambda: False, 1.0, spin=node)`` spins ``node`` for a second.
    """
    if spin is not None and not hasattr(spin, 'spin_once'):
        spin = node_executor(spin)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if spin is not None:
            spin.spin_once(timeout_sec=step_s)
        else:
            time.sleep(step_s)
    return bool(predicate())
