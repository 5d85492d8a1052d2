"""The bench in one step: ``python -m injector_sim bringup`` (the PyPI setup) and the launch file
(a ROS install) start the node, the ECU demo and the recorder from one description
(``injector_sim.ros.bringup``); every process its own, over real DDS."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from injector_sim.ros.bringup import bench_processes, parameter_text, ros_arguments
from injector_sim.storage import bag
from injector_sim.storage.report_codec import decode_report_values

REPO = Path(__file__).resolve().parents[2]


def test_bench_description_is_consistent():
    node, ecu, recorder = bench_processes(3, 'out/x')
    assert node.parameters['injector_names'] == ['inj1', 'inj2', 'inj3']
    assert ecu.parameters['injector_topics'] == ['/injector/inj1', '/injector/inj2',
                                                 '/injector/inj3']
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


def test_bringup_verb_runs_the_bench_and_records_it(ros_env, tmp_path):
    out, logs = tmp_path / 'bag', tmp_path / 'logs'
    proc = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'bringup', '--cylinders', '2', '--out', str(out),
         '--duration', '10', '--logs', str(logs)], env=ros_env, capture_output=True, text=True,
        timeout=120, check=False)
    logs_text = '\n'.join(f'--- {p.name}\n{p.read_text()[-2000:]}' for p in logs.glob('*.log'))
    assert proc.returncode == 0, proc.stderr + logs_text
    info = bag.bag_info(out)
    for name in ('inj1', 'inj2'):
        assert info.topics[f'/injector/{name}/joint_states'].count > 1000, logs_text
    pulses = _pulses_per_injector(out)
    assert set(pulses) == {'/injector/inj1', '/injector/inj2'}, logs_text
    assert min(pulses.values()) >= 10, pulses


def test_bringup_refuses_an_existing_bag_dir(ros_env, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'injector_sim', 'bringup', '--out',
                           str(tmp_path)], env=ros_env, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2 and 'exists already' in proc.stderr


def test_launch_file_brings_up_the_same_bench(installed_ws, tmp_path):
    pytest.importorskip('launch_ros', reason='launch_ros is not on PyPI: this test runs where '
                        'ROS 2 is installed (the bringup verb test covers the PyPI setup)')
    import launch
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    out = tmp_path / 'bag'
    path = installed_ws / 'share' / 'injector_sim' / 'launch' / 'injector_bench.launch.py'
    service = launch.LaunchService()
    service.include_launch_description(launch.LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(str(path)), launch_arguments={
            'cylinders': '2', 'output_dir': str(out)}.items()),
        launch.actions.TimerAction(period=10.0, actions=[
            launch.actions.Shutdown(reason='test done')]),
    ]))
    assert service.run() == 0
    pulses = _pulses_per_injector(out)
    assert set(pulses) == {'/injector/inj1', '/injector/inj2'}
