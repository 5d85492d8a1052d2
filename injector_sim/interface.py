"""The node's interface as data: its topics, their message types and what each carries.

One home for the node (which creates the publishers), the recorder and the bag I/O (which
select and decode them) and the pytest plugin (which subscribes to them). ROS-free: message
types are named as ``package/msg/Type`` strings, resolved by rclpy or the rosbags typestore.
"""

from __future__ import annotations

from typing import NamedTuple

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'

SAMPLE_RATE_HZ = 1000.0
"""The node's sample rate by default (its ``publish_rate_hz``), and so that of a bag written
offline (``simulate --bag``) and the rate a bag's sample stamps are checked against."""

DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
"""Sim time: the node's clock when ``use_sim_time`` (recorded, so a replay knows when each
input arrived on it)."""
NODE_NAME = 'injector'
JOINT_NAME = 'plunger'
"""The joint of a node's single unnamed injector; a named one's is ``<name>_plunger``
(:func:`joint_name`), so joint names are unique across the injectors of a node."""
SINGLE_INJECTOR_JOINT = JOINT_NAME
"""The joint name a ``~/schedule`` may give a node's single unnamed injector (or '')."""


def joint_name(injector: str) -> str:
    """The JointState joint of ``injector`` ('' for a node's single unnamed one)."""
    return f'{injector}_{JOINT_NAME}' if injector else JOINT_NAME


def is_plunger_joint(name: str) -> bool:
    """A joint name of an injector's plunger, as written now or in older bags."""
    return name == JOINT_NAME or name.endswith('_' + JOINT_NAME)


class OutputTopic(NamedTuple):
    """A per-sample output of one injector, published as ``<injector namespace>/<name>``."""

    name: str
    msg_type: str
    sample_field: str | None
    """The :class:`~injector_sim.model.automaton.stepper.Sample` field a Float64 topic carries;
    None for
    the JointStates: ``joint_states`` (position lift, velocity, effort net force, stamped) and
    ``signals`` (every signal, :data:`SIGNAL_NAMES`)."""


OUTPUT_TOPICS = (
    OutputTopic('voltage', FLOAT64, 'voltage_v'),
    OutputTopic('current', FLOAT64, 'current_a'),
    OutputTopic('lift', FLOAT64, 'lift_m'),
    OutputTopic('force', FLOAT64, 'electromagnetic_force_n'),
    OutputTopic('mass_flow', FLOAT64, 'mass_flow_kg_per_s'),
    OutputTopic('joint_states', JOINT_STATE, None),
    OutputTopic('signals', JOINT_STATE, None),
)
"""Every output of an injector, in publishing order."""

JOINT_STATE_TOPIC = 'joint_states'
LEGACY_JOINT_STATE_TOPIC = 'joint_state'
"""The JointState topic's name before it followed the ROS convention (``joint_states``): bags
recorded then are read as if it were ``joint_states``."""
SIGNALS_TOPIC = 'signals'
"""sensor_msgs/JointState: every signal of one sample, stamped with the sample instant; ``name``
:data:`SIGNAL_NAMES` (SI units in the names), ``position`` their values, ``velocity`` and
``effort`` empty."""
SIGNAL_NAMES = ('voltage_v', 'current_a', 'lift_m', 'velocity_m_per_s',
                'electromagnetic_force_n', 'spring_force_n', 'pressure_force_n',
                'friction_force_n', 'viscous_force_n', 'drag_force_n', 'mass_flow_kg_per_s',
                'net_force_n')
"""The signals of ``~/signals``, in order: the fields of a model sample after ``t_s`` and
``mode``, then its ``net_force_n``; also the columns of a ``simulate`` trace after those two.
The one list of the sample's signals outside the model (held to
:class:`~injector_sim.model.automaton.stepper.Sample` by a test: importing the model here would
load the
compiler into every reader of the topic table)."""

OUTPUTS_BY_NAME = {topic.name: topic for topic in OUTPUT_TOPICS}
FLOAT_OUTPUTS = tuple(topic for topic in OUTPUT_TOPICS if topic.msg_type == FLOAT64)

COMMAND_TOPIC = 'command'
"""std_msgs/Float64: one pulse of ``data`` seconds from receipt."""
GATE_TOPIC = 'gate'
"""std_msgs/Bool: the switch level (an ECU's output pin)."""
INPUT_TOPICS = {COMMAND_TOPIC: FLOAT64, GATE_TOPIC: BOOL}
SCHEDULE_TOPIC = 'schedule'
"""trajectory_msgs/JointTrajectory on ``~/schedule`` (one per node, not per injector):
injections at intended instants. ``header.stamp`` the reference instant on the node clock (0:
the receipt instant); ``joint_names`` the injector names ('' or ``plunger`` for a single
unnamed injector); per point ``time_from_start`` one injection's start offset and
``positions[k]`` its width [s] for joint k (0 or NaN: none). An injection is known by its
injector and intended start: a repeated copy (a rolling horizon) never injects twice; taken
best effort (``ros/schedule.py``)."""
SUPPLY_VOLTAGE_TOPIC = 'supply_voltage'
"""std_msgs/Float64 on ``~/supply_voltage`` (one per node: the battery): the supply voltage
[V] from receipt on, as ``supply_voltage_v`` applied when each injector is next seated."""
RESET_SERVICE = 'reset'
"""std_srvs/Trigger on ``~/reset``: every injector seated from now on, its schedule, gate,
counters and totals cleared (parameters and faults stay)."""
NODE_INPUT_TOPICS = {SCHEDULE_TOPIC: JOINT_TRAJECTORY, SUPPLY_VOLTAGE_TOPIC: FLOAT64}
"""The node's own inputs (``~/<topic>``), next to each injector's :data:`INPUT_TOPICS`."""


def injector_prefix(node_namespace: str, injector: str) -> str:
    """Absolute topic prefix of ``injector`` ('' for the node's single unnamed one), e.g.
    ``/injector/inj1/`` for the node ``/injector``."""
    base = node_namespace.rstrip('/')
    return f'{base}/{injector}/' if injector else f'{base}/'


def split_output_topic(topic: str, msg_type: str) -> tuple[str, str] | None:
    """``('/injector/inj1', 'current')`` for an output topic of the right type, else None
    (the legacy ``joint_state`` as ``joint_states``)."""
    namespace, _, name = topic.rpartition('/')
    if name == LEGACY_JOINT_STATE_TOPIC:
        name = JOINT_STATE_TOPIC
    output = OUTPUTS_BY_NAME.get(name)
    if namespace and output is not None and output.msg_type == msg_type:
        return namespace, name
    return None


INPUTS_BY_NAME = {**INPUT_TOPICS, **NODE_INPUT_TOPICS}
"""Every input topic's basename -> type: an injector's and the node's."""


def split_input_topic(topic: str, msg_type: str) -> tuple[str, str] | None:
    """``('/injector/inj1', 'command')`` (or ``('/injector', 'schedule')``) for an input topic
    of the right type, else None: what an ECU asks of the node (recorded, replayed)."""
    namespace, _, name = topic.rpartition('/')
    if namespace and INPUTS_BY_NAME.get(name) == msg_type:
        return namespace, name
    return None
