"""``~/supply_voltage`` end to end: the installed node as its own process, std_msgs/Float64 over
DDS, the pulse reports on /diagnostics.

Load-proof by construction: each voltage is confirmed by the node's own status before the
pulses of its block are sent, one pulse at a time after the previous report (so each starts
seated with no current and its dead time is exact whatever the transport's delay); the dip
that must fall inside a dead time is sent to a coil whose dead time lasts about a second.
"""

from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import Float64  # noqa: E402

from injector_sim.model.automaton.stepper import InjectorStepper  # noqa: E402
from injector_sim.model.params import InjectorParams  # noqa: E402
from injector_sim.testing import virtual_injectors  # noqa: E402, F401  (the fixture)

pytestmark = pytest.mark.integration

WIDTH_S = 0.005


def offline_delay_s(volts: float) -> float:
    """The opening delay of one pulse from rest at ``volts`` on the offline stepper."""
    stepper = InjectorStepper(InjectorParams())
    stepper.set_supply_voltage(0.0, volts)
    stepper.command_pulse(1e-3, WIDTH_S)
    stepper.advance_to(0.05)
    (report,) = stepper.pop_reports()
    return report.opening_delay_s


class Supply:
    def __init__(self, rig) -> None:
        self.rig = rig
        self.pub = rig.node.create_publisher(Float64, rig.node_fqn + '/supply_voltage', 10)
        assert rig.wait_for(lambda: self.pub.get_subscription_count() > 0, 60.0)

    def set(self, volts: float) -> None:
        """Publish ``volts`` and wait for a status of the node that has it in force."""
        self.pub.publish(Float64(data=volts))
        assert self.rig.wait_for(lambda: float(
            self.rig.statuses('')[-1].values['supply_voltage_v']) == pytest.approx(volts),
            10.0), f'{volts} V not in force: {self.rig.statuses("")[-1].values}'


def one_pulse(rig, width_s: float = WIDTH_S):
    since_ns = rig.now_ns()
    rig.command('', width_s)
    (report,) = rig.wait_reports(1, '', timeout_s=60.0, since_stamp_ns=since_ns)
    return report


def test_the_supply_input_changes_the_dead_time_mid_run(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = virtual_injectors([], env=ros_env,
                            command=[str(installed_ws / 'lib' / 'injector_sim' / 'node')])
    supply = Supply(rig)
    delays = {}
    for volts in (9.0, 16.0):
        supply.set(volts)
        expected = offline_delay_s(volts)
        for _ in range(3):
            report = one_pulse(rig)
            assert report.supply_voltage_v == volts
            assert report.opening_delay_s == pytest.approx(expected, abs=1e-9)
            assert report.warnings == ''
        delays[volts] = expected
    assert delays[16.0] < delays[9.0]
    status = rig.statuses('')[-1].values
    assert status['supply_voltage_changes'] == '2' and status['parameter_changes'] == '0'
    print(f'dead time 9 V {delays[9.0] * 1e3:.4f} ms, 16 V {delays[16.0] * 1e3:.4f} ms')


def test_a_dip_during_the_dead_time_lengthens_it(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    """A coil of L(0) = 5 H (tau = 1.7 s): the dead time lasts about a second, so the dip sent
    right after the command arrives inside it whatever the load; the report's supply (that at
    the pulse start) says which arrived first, and either way the dead time is longer."""
    params = {'inductance_at_seat_h': 5.0, 'max_pulse_width_s': 5.0}
    rig = virtual_injectors([], params, env=ros_env,
                            command=[str(installed_ws / 'lib' / 'injector_sim' / 'node')])
    supply = Supply(rig)
    undipped = one_pulse(rig, 3.0)
    since_ns = rig.now_ns()
    rig.command('', 3.0)
    supply.pub.publish(Float64(data=9.0))
    (dipped,) = rig.wait_reports(1, '', timeout_s=60.0, since_stamp_ns=since_ns)
    assert dipped.supply_voltage_v in (12.0, 9.0)
    assert undipped.supply_voltage_v == 12.0
    assert dipped.opening_delay_s > undipped.opening_delay_s * 1.05
    assert dipped.full_open_s is not None
    print(f'dead time undipped {undipped.opening_delay_s:.3f} s, with the dip '
          f'{dipped.opening_delay_s:.3f} s (supply at the start {dipped.supply_voltage_v} V)')
