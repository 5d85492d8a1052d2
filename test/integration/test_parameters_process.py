"""Parameter typing of the installed node, as ``-p`` and ``ros2 param set`` (the parameter
service) send values: an integer for a double is that double, ``[]`` clears the faults, the
type never changes; ``node --help`` prints usage without starting the node."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from injector_sim.testing import virtual_injectors  # noqa: E402, F401  (the fixture)

pytestmark = pytest.mark.integration


def node_command(installed_ws) -> list[str]:
    return [str(installed_ws / 'lib' / 'injector_sim' / 'node')]


def test_help_prints_usage_and_exits_0(installed_ws, ros_env):
    proc = subprocess.run([*node_command(installed_ws), '--help'], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('usage: node') and 'max_schedule_horizon_s' in proc.stdout
    assert 'serving' not in proc.stderr, 'the node did not start'
    manual = Path(proc.stdout.split('manual: ', 1)[1].split()[0])
    assert manual == installed_ws / 'share' / 'injector_sim' / 'doc' / 'node.md', manual
    assert manual.read_text().startswith('#'), 'the installed manual'


def test_integers_for_doubles_and_empty_faults(virtual_injectors, installed_ws,  # noqa: F811
                                               ros_env):
    rig = virtual_injectors([], {'supply_voltage_v': 13, 'faults': []}, env=ros_env,
                            command=node_command(installed_ws))
    assert rig.counters('', fresh_after=time.monotonic())['fault_changes'] == 0
    assert rig.statuses('')[-1].values['supply_voltage_v'] == '13'
    rig.set_parameters({'supply_voltage_v': 14})  # as `ros2 param set ... 14`
    rig.set_parameters({'faults': ['stuck_closed']})
    assert rig.wait_for(lambda: rig.statuses('')[-1].values['fault'] == 'stuck_closed', 60.0)
    rig.set_parameters({'faults': []})  # as `faults:="[]"`
    assert rig.wait_for(lambda: rig.statuses('')[-1].values['fault'] == 'none'
                        and rig.statuses('')[-1].values['supply_voltage_v'] == '14', 60.0), \
        rig.statuses('')[-1].values
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(rig.node, rig.node_fqn)
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.get_parameter_types(['supply_voltage_v', 'faults'])
    assert rig.wait_for(future.done, 60.0)
    assert list(future.result().types) == [ParameterType.PARAMETER_DOUBLE,
                                           ParameterType.PARAMETER_STRING_ARRAY]
    with pytest.raises(AssertionError, match='supply_voltage_v rejected'):
        rig.set_parameters({'supply_voltage_v': 'high'})
