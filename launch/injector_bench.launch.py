"""``ros2 launch injector_sim injector_bench.launch.py [cylinders:=4] [output_dir:=DIR]``.

The injector node serving ``cylinders`` injectors, the ECU demo commanding them and, with
``output_dir``, the recorder writing a bag there. Which processes and parameters is
``injector_sim.ros.bringup``'s (``python -m injector_sim bringup`` starts the same without
ros2 launch). Every name is relative: included under ``PushROSNamespace('engine1')`` the bench
runs as ``/engine1/injector``, ``/engine1/ecu_demo``. ``emulate_tty:=true`` for colours on a
terminal. Discovery stays on this machine unless the user opted in to their own network with
the project's one switch, ``INJECTOR_SIM_DISCOVERY_RANGE=SUBNET`` (docs/multi_machine.md): the
launch file sets the range that switch names and nothing else, so it never overrides it.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from injector_sim.ros.bringup import bench_processes
from injector_sim.ros.network import RANGE_VARIABLE, discovery_range


def _nodes(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    processes = bench_processes(int(arg('cylinders')), arg('output_dir') or None,
                                arg('params_file') or None)
    return [Node(package='injector_sim', executable=p.executable, name=p.name,
                 parameters=[*p.params_files, dict(p.parameters)] if p.parameters or
                 p.params_files else None,
                 arguments=list(p.arguments), output='screen')
            for p in processes]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('cylinders', default_value='4',
                              description='injectors served and commanded (1..16)'),
        DeclareLaunchArgument('output_dir', default_value='',
                              description='record a bag into this new directory ("": none)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='ROS params file for the injector node'),
        DeclareLaunchArgument('emulate_tty', default_value='false',
                              description='give the processes a terminal (colours; escape '
                                          'codes in a redirected log)'),
        SetEnvironmentVariable(RANGE_VARIABLE, discovery_range(os.environ)),
        OpaqueFunction(function=_nodes),
    ])
