"""``ros2 launch injector_sim injector.launch.py [namespace:=NS] [params_file:=FILE] ...``.

The injector node alone, for your own ECU: ``namespace`` (relative: inside any
``PushROSNamespace``), ``node_name``, ``params_file``, ``injector_names`` (``inj1,inj2``; empty:
one unnamed injector), ``use_sim_time``, ``managed`` (a lifecycle node) with ``autostart``
(configure, then activate once configured), ``log_level``. Which process and parameters is
``injector_sim.ros.bringup.node_process``'s (``python -m injector_sim bringup --node-only``
starts the same without ros2 launch). ``emulate_tty:=true`` for colours on a terminal. Discovery
stays on this machine unless the user opted in to their own network with the project's one
switch, ``INJECTOR_SIM_DISCOVERY_RANGE=SUBNET`` (docs/multi_machine.md): the launch file sets the
range that switch names and nothing else, so it never overrides it.
"""

import os

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from injector_sim.interface import NODE_NAME
from injector_sim.ros.bringup import LOG_LEVELS, node_process
from injector_sim.ros.network import RANGE_VARIABLE, discovery_range


def _flag(text: str) -> bool:
    if text.lower() not in ('true', 'false'):
        raise ValueError(f'{text!r}: expected true or false')
    return text.lower() == 'true'


def _node(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    managed = _flag(arg('managed'))
    process = node_process(arg('node_name'), arg('params_file') or None,
                           [n for n in arg('injector_names').split(',') if n],
                           _flag(arg('use_sim_time')), managed, arg('log_level'))
    options = dict(package='injector_sim', executable=process.executable, name=process.name,
                   namespace=arg('namespace'),
                   parameters=[*process.params_files, dict(process.parameters)],
                   arguments=list(process.arguments),
                   ros_arguments=['--log-level', process.log_level], output='screen')
    if not managed:
        return [Node(**options)]
    node = LifecycleNode(**options)
    actions = [node]
    if _flag(arg('autostart')):
        def change(transition: int) -> EmitEvent:
            return EmitEvent(event=ChangeState(
                lifecycle_node_matcher=matches_action(node), transition_id=transition))

        actions += [
            RegisterEventHandler(OnStateTransition(
                target_lifecycle_node=node, start_state='configuring', goal_state='inactive',
                entities=[change(Transition.TRANSITION_ACTIVATE)])),
            change(Transition.TRANSITION_CONFIGURE),
        ]
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node (relative to any pushed one)'),
        DeclareLaunchArgument('node_name', default_value=NODE_NAME, description='node name'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='ROS params file for the node ("": the defaults)'),
        DeclareLaunchArgument('injector_names', default_value='',
                              description='injectors served, comma-separated ("": one, '
                                          'unnamed: ~/command)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='run on /clock'),
        DeclareLaunchArgument('managed', default_value='false',
                              description='a managed (lifecycle) node'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='managed: configure and activate it at once'),
        DeclareLaunchArgument('log_level', default_value='info', choices=list(LOG_LEVELS),
                              description='log level of the node'),
        DeclareLaunchArgument('emulate_tty', default_value='false',
                              description='give the node a terminal (colours; escape codes '
                                          'in a redirected log)'),
        SetEnvironmentVariable(RANGE_VARIABLE, discovery_range(os.environ)),
        OpaqueFunction(function=_node),
    ])
