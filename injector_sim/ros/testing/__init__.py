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

from collections.abc import Callable, Iterator

import pytest

from injector_sim.resources import PACKAGE
from injector_sim.ros.network import DomainError
from injector_sim.ros.schedule import Injection, ScheduleRecording
from injector_sim.ros.testing.assertions import START_TOLERANCE_NS
from injector_sim.ros.testing.environment import (
    apply_network_rule,
    executable,
    find_executable,
    network_env,
)
from injector_sim.ros.testing.handle import VirtualInjectors
from injector_sim.ros.testing.process import Process
from injector_sim.ros.testing.received import (
    RECORDABLE_TOPICS,
    Diagnostic,
    ReceivedReport,
    Recording,
)

__all__ = ['PACKAGE', 'RECORDABLE_TOPICS', 'START_TOLERANCE_NS', 'STROKE_M', 'Diagnostic',
           'Injection', 'Process', 'ReceivedReport', 'Recording', 'ScheduleRecording',
           'VirtualInjectors', 'apply_network_rule', 'executable', 'find_executable',
           'network_env', 'pytest_configure', 'pytest_runtest_makereport', 'virtual_injectors']

STROKE_M = 0.4e-3
"""Nominal stroke of the paper's injector."""


def pytest_configure(config) -> None:
    """Before any test (and any rclpy context) of the run: the network rule."""
    try:
        apply_network_rule()
    except DomainError as error:
        raise pytest.UsageError(f'injector_sim.testing: {error}') from None


def __getattr__(name: str):
    if name == 'PulseReport':  # the former name, easily taken for the model's
        import warnings

        warnings.warn("injector_sim.testing.PulseReport is now ReceivedReport (the model's "
                      'report is injector_sim.model.automaton.reports.PulseReport)',
                      DeprecationWarning, stacklevel=2)
        return ReceivedReport
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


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
