"""The bench in one step: ``python -m injector_sim bringup`` (the PyPI setup) and the launch files
(a ROS install) start the node, the ECU demo and the recorder, or the node alone, from one
description (``injector_sim.ros.bringup``), in a namespace too; every process its own, over real
DDS."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from injector_sim.ros.bringup import bench_processes, parameter_text, ros_arguments
from injector_sim.storage import bag
from injector_sim.storage.report_codec import decode_report_values

REPO = Path(__file__).resolve().parents[2]


def test_bench_description_is_consistent():
    node, ecu, recorder = bench_processes(3, 'out/x')
    assert node.parameters['injector_names'] == ['inj1', 'inj2', 'inj3']
    assert ecu.parameters['injector_topics'] == ['injector/inj1', 'injector/inj2',
                                                 'injector/inj3'], 'relative: any namespace'
    assert ros_arguments(node, '/engine1/')[3:5] == ['-r', '__ns:=/engine1']
    assert sorted(ecu.parameters['firing_order']) == [1, 2, 3]
    assert recorder.arguments == ('-o', 'out/x')
    assert ros_arguments(node)[:3] == ['--ros-args', '-r', '__node:=injector']
    assert parameter_text(['a', 'b']) == "['a', 'b']" and parameter_text(True) == 'true'
    assert [p.executable for p in bench_processes(1)] == ['node', 'ecu_demo']
    with pytest.raises(ValueError, match='cylinders=17'):
        bench_processes(17)


def _pulses_per_injector(bag_dir: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for _, _, _, msg in bag.read_messages(bag_dir, ['/diagnostics']):
        for status in msg.status:
            if status.name.endswith(': pulse'):
                values = decode_report_values({kv.key: kv.value for kv in status.values})
                if (values['max_lift_m'] or 0.0) > 0.0:
                    counts[status.hardware_id] = counts.get(status.hardware_id, 0) + 1
    return counts


def _bench_recorded(out: Path, prefix: str) -> bool:
    """Whether the bench's bag (still being written) holds what ``_assert_bench_recorded``
    asks: metadata.yaml (flushed every 0.5 s) first, the pulses, read from the intact records,
    only then."""
    try:
        topics = {t['topic_metadata']['name']: t['message_count']
                  for t in bag.read_metadata(out)['topics_with_message_count']}
    except bag.BagError:  # not written yet
        return False
    if min(topics.get(f'{prefix}/{n}/joint_states', 0) for n in ('inj1', 'inj2')) <= 1000:
        return False
    pulses = _pulses_per_injector(out)
    return len(pulses) == 2 and min(pulses.values()) >= 10


def _assert_bench_recorded(out: Path, prefix: str, logs_text: str = '') -> None:
    """Samples of both injectors under ``prefix`` in the bag, and pulses the ECU commanded."""
    info = bag.bag_info(out)
    for name in ('inj1', 'inj2'):
        assert info.topics[f'{prefix}/{name}/joint_states'].count > 1000, logs_text
    pulses = _pulses_per_injector(out)
    assert set(pulses) == {f'{prefix}/inj1', f'{prefix}/inj2'}, logs_text
    assert min(pulses.values()) >= 10, pulses


@pytest.mark.parametrize('namespace', ['', 'engine1'])
def test_bringup_verb_runs_the_bench_and_records_it(ros_env, tmp_path, namespace):
    """Run until the bag holds the samples and pulses asked (three processes start one after
    the other: seconds on a quiet machine, many more on a loaded one), then Ctrl-C."""
    out, logs = tmp_path / 'bag', tmp_path / 'logs'
    prefix = f'/{namespace}/injector' if namespace else '/injector'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'injector_sim', 'bringup', '--cylinders', '2', '--out', str(out),
         '--duration', '120', '--logs', str(logs), '--namespace', namespace], env=ros_env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while proc.poll() is None and not _bench_recorded(out, prefix):
            time.sleep(1.0)
    finally:
        proc.send_signal(signal.SIGINT)
        stderr = proc.communicate(timeout=60)[1]
    logs_text = '\n'.join(f'--- {p.name}\n{p.read_text()[-2000:]}' for p in logs.glob('*.log'))
    assert proc.returncode == 0, stderr + logs_text
    _assert_bench_recorded(out, prefix, logs_text)


def test_bringup_verb_runs_the_node_alone_in_a_namespace(ros_env, tmp_path, rclpy_node,
                                                         wait_for):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    current = []
    rclpy_node.create_subscription(Float64, '/engine1/injector/inj2/current',
                                   lambda m: current.append(m.data),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    logs = tmp_path / 'logs'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'injector_sim', 'bringup', '--node-only', '--namespace',
         'engine1', '--injector-names', 'inj1,inj2', '--log-level', 'debug', '--duration', '60',
         '--logs', str(logs)], env={**ros_env, 'INJECTOR_SIM_ROS_DOMAIN_ID': ros_env[
            'ROS_DOMAIN_ID']}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        assert wait_for(lambda: len(current) > 100, 60.0, spin=rclpy_node), proc.poll()
    finally:
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert '[DEBUG]' in (logs / 'injector.log').read_text()


def test_bringup_refuses_an_existing_bag_dir(ros_env, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'injector_sim', 'bringup', '--out',
                           str(tmp_path)], env=ros_env, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2 and 'exists already' in proc.stderr


def _launch(*actions) -> int:
    """Run a launch description of ``actions`` (ends by itself) with launch's own service."""
    import launch

    service = launch.LaunchService()
    service.include_launch_description(launch.LaunchDescription(list(actions)))
    return service.run()


def _launch_file(installed_ws: Path, name: str):
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    return PythonLaunchDescriptionSource(
        str(installed_ws / 'share' / 'injector_sim' / 'launch' / name))


LAUNCH_SKIP = ('launch_ros is not on PyPI: this test runs where ROS 2 is installed (the bringup '
               'verb tests cover the PyPI setup)')


def test_launch_file_brings_up_the_bench_in_a_namespace(installed_ws, tmp_path):
    pytest.importorskip('launch_ros', reason=LAUNCH_SKIP)
    from launch.actions import GroupAction, IncludeLaunchDescription, Shutdown, TimerAction
    from launch_ros.actions import PushROSNamespace

    out = tmp_path / 'bag'
    assert _launch(
        GroupAction([PushROSNamespace('engine1'), IncludeLaunchDescription(
            _launch_file(installed_ws, 'injector_bench.launch.py'), launch_arguments={
                'cylinders': '2', 'output_dir': str(out)}.items())]),
        TimerAction(period=30.0, actions=[Shutdown(reason='test done')])) == 0
    _assert_bench_recorded(out, '/engine1/injector')


def test_node_launch_file_in_a_namespace_managed_with_autostart(installed_ws, tmp_path):
    """The node alone, managed and autostarted, in a namespace inside a pushed one: it serves
    (the recorder, started beside it, records its samples there)."""
    pytest.importorskip('launch_ros', reason=LAUNCH_SKIP)
    from launch.actions import GroupAction, IncludeLaunchDescription, Shutdown, TimerAction
    from launch_ros.actions import Node, PushROSNamespace

    out = tmp_path / 'bag'
    assert _launch(
        GroupAction([PushROSNamespace('engine1'), IncludeLaunchDescription(
            _launch_file(installed_ws, 'injector.launch.py'), launch_arguments={
                'namespace': 'cell', 'injector_names': 'inj1,inj2', 'managed': 'true',
                'use_sim_time': 'false', 'log_level': 'info'}.items())]),
        Node(package='injector_sim', executable='record', arguments=['-o', str(out)]),
        TimerAction(period=30.0, actions=[Shutdown(reason='test done')])) == 0
    topics = bag.bag_info(out).topics
    assert topics['/engine1/cell/injector/inj2/joint_states'].count > 1000, sorted(topics)
