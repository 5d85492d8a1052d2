"""The node as a managed (lifecycle) node (``node --managed``), its own process over DDS:
it serves only while active, and the lifecycle services drive it as a launch system would."""

from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

pytestmark = pytest.mark.integration

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
STROKE_M = 0.4e-3


class Lifecycle:
    def __init__(self, node, wait_for, name: str = '/injector') -> None:
        self.node, self.wait_for = node, wait_for
        self.get = node.create_client(GetState, f'{name}/get_state')
        self.change = node.create_client(ChangeState, f'{name}/change_state')
        assert wait_for(lambda: self.get.service_is_ready() and self.change.service_is_ready(),
                        30.0, spin=node), 'no lifecycle services'

    def _call(self, client, request):
        future = client.call_async(request)
        assert self.wait_for(future.done, 30.0, spin=self.node), 'no answer'
        return future.result()

    def state(self) -> int:
        return self._call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self._call(self.change, request).success


LAG_WARNINGS = ('fell behind', 'clock jumped')


def _statuses(rclpy_node, statuses: list) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from injector_sim.ros.qos import DIAGNOSTICS_QOS

    rclpy_node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: statuses.extend(
            {kv.key: kv.value for kv in s.values} for s in m.status
            if s.name == '/injector: status'), DIAGNOSTICS_QOS)


def _drained(received: list, rclpy_node, wait_for, quiet_s: float = 0.5,
             timeout_s: float = 30.0) -> bool:
    """Whether the stream went quiet for ``quiet_s`` (what was in flight before a transition
    arrives first, however loaded the machine) within ``timeout_s``."""
    for _ in range(int(timeout_s / quiet_s)):
        count = len(received)
        wait_for(lambda: False, quiet_s, spin=rclpy_node)
        if len(received) == count:
            return True
    return False


def test_managed_node_serves_only_while_active(ros_process, rclpy_node, wait_for):
    from std_srvs.srv import Trigger

    node = ros_process('node', '--managed')
    current, lift, statuses = [], [], []
    rclpy_node.create_subscription(Float64, '/injector/current',
                                   lambda m: current.append(m.data), QOS)
    rclpy_node.create_subscription(Float64, '/injector/lift', lambda m: lift.append(m.data), QOS)
    _statuses(rclpy_node, statuses)
    command = rclpy_node.create_publisher(Float64, '/injector/command', QOS)
    reset = rclpy_node.create_client(Trigger, '/injector/reset')
    lifecycle = Lifecycle(rclpy_node, wait_for)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED

    # Unconfigured: no topic, no reset service, no status, no "serving" line.
    assert not wait_for(lambda: command.get_subscription_count() or reset.service_is_ready()
                        or statuses or rclpy_node.count_publishers('/injector/current'),
                        2.0, spin=rclpy_node)
    assert 'serving' not in node.output()

    # Configured (inactive): the topics exist, the status says inactive, commands are ignored.
    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
    assert wait_for(lambda: command.get_subscription_count() > 0 and statuses, 30.0,
                    spin=rclpy_node), node.output()
    assert statuses[-1]['lifecycle_state'] == 'inactive'
    command.publish(Float64(data=0.005))
    assert not wait_for(lambda: current, 1.0, spin=rclpy_node)

    # Active: the grid samples flow and a command opens the injector.
    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
    assert wait_for(lambda: len(current) > 100, 30.0, spin=rclpy_node), node.output()
    for _ in range(5):
        command.publish(Float64(data=0.005))
        if wait_for(lambda: max(lift, default=0.0) >= 0.999 * STROKE_M, 5.0, spin=rclpy_node):
            break
    assert max(lift) >= 0.999 * STROKE_M, node.output()
    assert wait_for(lambda: statuses[-1]['lifecycle_state'] == 'active', 30.0, spin=rclpy_node)

    # Deactivated: the stream stops (after what was in flight) until activated again, a fresh
    # run then: no lag over the inactive span, also after a reset while inactive.
    for reset_while_inactive in (False, True):
        assert lifecycle.transition(Transition.TRANSITION_DEACTIVATE)
        assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
        assert _drained(current, rclpy_node, wait_for), 'samples kept coming while inactive'
        count = len(current)
        assert not wait_for(lambda c=count: len(current) > c, 1.5, spin=rclpy_node)
        if reset_while_inactive:
            future = reset.call_async(Trigger.Request())
            assert wait_for(future.done, 30.0, spin=rclpy_node) and future.result().success
            wait_for(lambda: False, 1.5, spin=rclpy_node)
        assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
        assert wait_for(lambda c=count: len(current) > c + 100, 30.0, spin=rclpy_node)
    assert not any(w in node.output() for w in LAG_WARNINGS), node.output()

    assert lifecycle.transition(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.transition(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert wait_for(lambda: not command.get_subscription_count(), 30.0, spin=rclpy_node)
    node.stop(expected_rc=0)
    assert 'Traceback' not in node.output()


def test_managed_node_exits_after_shutdown(ros_process, rclpy_node, wait_for):
    node = ros_process('node', '--managed')
    lifecycle = Lifecycle(rclpy_node, wait_for)
    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert wait_for(lambda: not node.alive(), 30.0), node.output()
    assert node.proc.returncode == 0, node.output()
    assert 'finalized: exiting' in node.output() and 'Traceback' not in node.output()


def test_help_names_the_managed_mode(installed_ws):
    import subprocess

    out = subprocess.run([str(installed_ws / 'lib' / 'injector_sim' / 'node'), '--help'],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert '--managed' in out
