"""The node's parameters through rclpy's own YAML path, in this process: ``ros2 param dump``
(yaml.dump of every value, as ros2param's dump verb writes it), ``ros2 param load`` (rclpy's
``AsyncParameterClient.load_parameter_file`` over the parameter services) and a restart from
the dump (``--params-file``, rcl's parser); params files with a shared ``/**`` section; and the
private rclpy attribute the parameter checks read (injector_sim.ros.rclpy_internals)."""

from __future__ import annotations

import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

from injector_sim.model.params import ParameterError  # noqa: E402
from injector_sim.ros.node import InjectorNode  # noqa: E402
from injector_sim.ros.parameters import params_file_paths, shared_section_names  # noqa: E402
from injector_sim.ros.rclpy_internals import parameter_overrides  # noqa: E402
from injector_sim.ros.waiting import wait_for  # noqa: E402


@pytest.fixture
def context(rclpy_context):
    return rclpy_context


def _node(context, path=None, **kwargs) -> InjectorNode:
    cli_args = ['--ros-args', '--params-file', str(path)] if path else None
    return InjectorNode(context=context, start_serving=False, cli_args=cli_args, **kwargs)


def _values(node) -> dict[str, object]:
    return {name: node.get_parameter(name).value for name in node._parameters}


def _dump(node, path) -> None:
    """What ``ros2 param dump`` writes (ros2param/verb/dump.py: get_value + yaml.dump)."""
    values = {p.name: parameter_value_to_python(p.get_parameter_value())
              for p in node.get_parameters(sorted(node._parameters))}
    path.write_text(yaml.dump({node.get_fully_qualified_name(): {'ros__parameters': values}},
                              default_flow_style=False))


def test_rclpy_keeps_the_overrides_where_the_node_reads_them(context, tmp_path):
    """Fails when rclpy renames or reshapes Node._parameter_overrides: the typo check and the
    type coercion of injector_sim.ros.parameters read it through parameter_overrides()."""
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    a_double: 1.5\n')
    node = rclpy.create_node('probe', context=context, cli_args=[
        '--ros-args', '--params-file', str(path)], parameter_overrides=[
        Parameter('a_string', value='x')])
    overrides = parameter_overrides(node)
    assert overrides['a_double'].value == 1.5 and overrides['a_string'].value == 'x'
    del overrides['a_double']  # what the coercion does with an untyped []: declare sees it
    assert node.declare_parameter('a_double', 2.5).value == 2.5
    overrides['a_string'] = Parameter('a_string', value='y')
    assert node.declare_parameter('a_string', 'z').value == 'y'
    node.destroy_node()


def test_dump_load_and_restart_keep_every_parameter(context, tmp_path):
    first = _node(context)
    first.set_parameters([Parameter('faults', value=['open_coil'])])
    first.set_parameters([Parameter('faults', value=[])])
    assert first.get_parameter('faults').value == [], 'one representation of no fault'
    first.set_parameters([Parameter('stroke_m', value=0.35e-3)])
    dump = tmp_path / 'dump.yaml'
    _dump(first, dump)
    assert 'contact_capture_height_m: 1.0e-06' in dump.read_text()  # what rclpy misreads

    # ros2 param load: every parameter set, or refused only as read-only.
    caller = rclpy.create_node('loader', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(first)
    executor.add_node(caller)
    client = AsyncParameterClient(caller, first.get_fully_qualified_name())
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.load_parameter_file(str(dump))
    assert wait_for(future.done, 30.0, spin=executor)
    descriptors = {name: first.describe_parameter(name) for name in first._parameters}
    refused = {name: r.reason for name, r in zip(sorted(_values(first)),
                                                 future.result().results, strict=True)
               if not r.successful}
    assert {n for n in refused if not descriptors[n].read_only} == set(), refused
    assert all('read-only' in reason for reason in refused.values()), refused
    executor.shutdown()
    caller.destroy_node()

    # A restart from the dump: the same values, the same types.
    values = _values(first)
    first.destroy_node()
    second = _node(context, dump)
    assert _values(second) == values
    assert second.get_parameter('faults').type_ == Parameter.Type.STRING_ARRAY
    second.destroy_node()


def test_a_shared_section_may_hold_other_nodes_parameters(context, tmp_path):
    path = tmp_path / 'robot.yaml'
    path.write_text('/**:\n  ros__parameters:\n    robot_description: "<robot/>"\n'
                    '    supply_voltage_v: 13.5\n'
                    '/injector:\n  ros__parameters:\n    faults: ["open_coil"]\n')
    node = _node(context, path)
    assert node.get_parameter('supply_voltage_v').value == 13.5
    assert node.server.injector('').fault == 'open_coil'
    assert not node.has_parameter('robot_description')
    node.destroy_node()
    assert shared_section_names(['x', '--ros-args', '--params-file', str(path)]) == {
        'robot_description', 'supply_voltage_v'}


@pytest.mark.parametrize(('text', 'named'), [
    ('/injector:\n  ros__parameters:\n    robot_description: x\n', "'robot_description'"),
    ('/**:\n  ros__parameters:\n    strok_m: 0.0005\n', "did you mean 'stroke_m'"),
    ('/**:\n  ros__parameters:\n    a: 1\n/**/injector:\n  ros__parameters:\n    a: 2\n',
     "'a'"),
])
def test_an_unknown_parameter_of_our_own_section_stays_fatal(context, tmp_path, text, named):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    with pytest.raises(ParameterError, match=named):
        _node(context, path)


def test_params_file_paths_are_read_from_the_ros_arguments():
    argv = ['node', '--params-file', 'not_ros', '--ros-args', '--params-file', 'a.yaml', '-p',
            'x:=1', '--', '--params-file', 'not_ros_either', '--ros-args', '--params-file',
            'b.yaml']
    assert params_file_paths(argv) == ['a.yaml', 'b.yaml']
