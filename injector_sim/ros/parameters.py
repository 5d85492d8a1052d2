"""ROS parameter descriptors from the project's declarations, for the node and the ECU node.

Two sources: :class:`injector_sim.settings.Setting` declarations (serving settings, ECU
settings) and the field metadata of :class:`InjectorParams`. Ranges become a
``FloatingPointRange``/``IntegerRange`` (inclusive, as rclpy checks them); an exclusive minimum
is spelled out in ``additional_constraints`` and enforced by the declaration's own validator,
so rclpy and the validator agree on every bound.

Types are static: a parameter keeps the type of its declaration for the node's life. What a
params file, ``-p`` or ``ros2 param set`` writes loosely is coerced to it first
(:func:`coerce_parameter`): an integer for a double parameter becomes that double (``13`` for
``13.0``), a string that is a number too (rclpy's own YAML path, ``ros2 param load`` and
``set``, turns ``1.0e-06`` into the string ``'1e-06'``), an empty array of any type becomes an
empty array of the parameter's type (``faults:="[]"``, which ROS reads as a bool array); any
other type mismatch is refused by rclpy with its reason, and the type stays.

Overrides of parameters the node does not have are fatal (rclpy would ignore a typo silently),
except those of a params file's shared sections (``/**:`` and other wildcard node names, which
also hold other nodes' parameters, e.g. ``robot_description``): those are left alone with an
info line, unless the name is close to one of the node's own (then it is a typo).
"""

from __future__ import annotations

import difflib
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from injector_sim.model.params import (
    PARAMETER_FIELDS,
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
    params_from_mapping,
)
from injector_sim.ros.rclpy_internals import parameter_overrides
from injector_sim.settings import Setting, range_text

_INT64_MAX = 2**63 - 1


def _float_range(low: float | None, high: float | None) -> list[FloatingPointRange]:
    """The range of a double parameter; open ends as +-inf (every double has one)."""
    return [FloatingPointRange(from_value=-math.inf if low is None else float(low),
                               to_value=math.inf if high is None else float(high), step=0.0)]


def _constraints(low: float | None, high: float | None, exclusive_minimum: bool) -> str:
    return ' and '.join(['finite', *filter(None, [range_text(low, high, exclusive_minimum)])])


def setting_descriptor(name: str, setting: Setting) -> ParameterDescriptor:
    """The descriptor of a declared setting: type from its default, range from its bounds."""
    descriptor = ParameterDescriptor(name=name, description=setting.description,
                                     read_only=setting.read_only)
    kind = setting.kind
    low, high = setting.minimum, setting.maximum
    if kind is bool:
        descriptor.type = ParameterType.PARAMETER_BOOL
    elif kind is int:
        descriptor.type = ParameterType.PARAMETER_INTEGER
        if low is not None or high is not None:
            first = -_INT64_MAX - 1 if low is None else math.floor(low) + 1 \
                if setting.exclusive_minimum else math.ceil(low)
            last = _INT64_MAX if high is None else math.floor(high)
            descriptor.integer_range = [IntegerRange(from_value=first, to_value=last, step=1)]
    elif kind is float:
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        descriptor.floating_point_range = _float_range(low, high)
        descriptor.additional_constraints = _constraints(low, high, setting.exclusive_minimum)
    elif kind is str:
        descriptor.type = ParameterType.PARAMETER_STRING
    elif setting.item_kind is int:
        descriptor.type = ParameterType.PARAMETER_INTEGER_ARRAY
    else:
        descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
    return descriptor


def model_descriptor(name: str) -> ParameterDescriptor:
    """The descriptor of one :class:`InjectorParams` field, from its dataclass metadata:
    statically typed (a params file's ``12`` for ``12.0`` is coerced, :func:`coerce_parameter`),
    the unit in the description (``[-]`` for a dimensionless number)."""
    meta = PARAMETER_FIELDS[name].metadata
    choices = 'choices' in meta or isinstance(getattr(InjectorParams(), name), str)
    unit = '' if choices else f' [{meta.get("unit") or "-"}]'
    descriptor = ParameterDescriptor(
        name=name, description=f'{meta["description"]}{unit}; source: {meta["source"]}')
    if choices:
        descriptor.type = ParameterType.PARAMETER_STRING
        if 'choices' in meta:
            descriptor.additional_constraints = 'one of ' + ', '.join(meta['choices'])
        return descriptor
    descriptor.type = ParameterType.PARAMETER_DOUBLE
    low, high = meta.get('minimum'), meta.get('maximum')
    descriptor.floating_point_range = _float_range(low, high)
    descriptor.additional_constraints = _constraints(low, high, meta['exclusive_minimum'])
    return descriptor


_ARRAY_TYPES = (ParameterType.PARAMETER_BYTE_ARRAY, ParameterType.PARAMETER_BOOL_ARRAY,
                ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY,
                ParameterType.PARAMETER_STRING_ARRAY)


def _number(text: str) -> float | None:
    """The number a string parameter spells (``'1e-06'``), else None."""
    try:
        return float(text)
    except ValueError:
        return None


def coerce_parameter(parameter: Parameter, declared_type: int) -> Parameter:
    """``parameter`` as the declared type where the value means the same: an integer, or a
    string that is a number, for a double; an empty array of any type (or no value:
    ``-p name:=[]``) for an array; else unchanged (rclpy then refuses it)."""
    kind = parameter.type_.value
    if kind == declared_type:
        return parameter
    if declared_type == ParameterType.PARAMETER_DOUBLE:
        value = (float(parameter.value) if kind == ParameterType.PARAMETER_INTEGER
                 else _number(parameter.value) if kind == ParameterType.PARAMETER_STRING
                 else None)
        if value is not None:
            return Parameter(parameter.name, Parameter.Type.DOUBLE, value)
    if declared_type in _ARRAY_TYPES and (
            (kind in _ARRAY_TYPES and len(parameter.value) == 0)
            or kind == ParameterType.PARAMETER_NOT_SET):  # ``-p name:=[]`` arrives untyped
        return Parameter(parameter.name, Parameter.Type(declared_type), [])
    return parameter


def _coerce_overrides(node: Node, descriptors: Mapping[str, ParameterDescriptor]) -> list[str]:
    """Coerce the node's overrides (params file, ``-p``) before they are declared. rclpy
    declares an override by its value alone, and an empty list has no type there: such
    overrides are taken out; returns their names (the caller sets them once declared)."""
    overrides = parameter_overrides(node)
    empty = []
    for name, descriptor in descriptors.items():
        if name in overrides:
            overrides[name] = coerce_parameter(overrides[name], descriptor.type)
            if descriptor.type in _ARRAY_TYPES and len(overrides[name].value) == 0:
                del overrides[name]
                empty.append(name)
    return empty


def install_type_coercion(node: Node) -> None:
    """Coerce what ``ros2 param set`` and ``set_parameters`` send to each declared type,
    before rclpy checks the type (a pre-set callback)."""
    def coerce(parameters: list[Parameter]) -> list[Parameter]:
        out = []
        for p in parameters:
            if node.has_parameter(p.name):
                p = coerce_parameter(p, node.describe_parameter(p.name).type)
            out.append(p)
        return out

    node.add_pre_set_parameters_callback(coerce)


def declare_settings(node: Node, settings: Mapping[str, Setting]) -> dict[str, Any]:
    """Declare every setting (default, descriptor) and return the values in effect."""
    descriptors = {name: setting_descriptor(name, s) for name, s in settings.items()}
    empty = _coerce_overrides(node, descriptors)
    for name, setting in settings.items():
        kind = Parameter.Type(descriptors[name].type)
        if setting.default == [] or name in empty and setting.default != ['']:
            # rclpy types a [] default as a byte array: declared by type, then set to [].
            # (An empty list where the default is [''] means the same: that default stays, as
            # a read-only setting could not be set now.)
            node.declare_parameter(name, kind, descriptors[name])
            if name in parameter_overrides(node) and name not in empty:
                continue  # declared with the override's value
            result = node.set_parameters([Parameter(name, kind, [])])[0]
            if not result.successful:
                raise ParameterError(f'{name}=[]: {result.reason}')
        else:
            node.declare_parameter(name, setting.default, descriptors[name])
    return {name: node.get_parameter(name).value for name in settings}


def declare_model_parameters(node: Node) -> dict[str, Any]:
    """Declare every :class:`InjectorParams` field (the paper's injector by default) and
    return the values in effect."""
    defaults = InjectorParams()
    descriptors = {name: model_descriptor(name) for name in PARAMETER_NAMES}
    _coerce_overrides(node, descriptors)
    overrides = parameter_overrides(node)
    mistyped = {name: overrides[name].value for name in descriptors
                if name in overrides and overrides[name].type_.value != descriptors[name].type}
    if mistyped:  # the project's message (names the field and what it expects), not rclpy's
        params_from_mapping(mistyped, base=defaults, where=f'parameters of {node.get_name()}')
    for name in PARAMETER_NAMES:
        default = getattr(defaults, name)
        if descriptors[name].type == ParameterType.PARAMETER_DOUBLE:
            default = float(default)
        node.declare_parameter(name, default, descriptors[name])
    return {name: node.get_parameter(name).value for name in PARAMETER_NAMES}


def _flat_names(values: object, prefix: str = '') -> set[str]:
    """The parameter names of a ``ros__parameters`` mapping (nested keys joined by '.')."""
    if not isinstance(values, dict):
        return set()
    names = set()
    for key, value in values.items():
        name = f'{prefix}{key}'
        names |= _flat_names(value, name + '.') if isinstance(value, dict) else {name}
    return names


def params_file_paths(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the ROS arguments of ``argv``."""
    paths, ros = [], False
    for arg, following in zip(argv, [*argv[1:], None], strict=True):
        if arg == '--ros-args':
            ros = True
        elif arg == '--':
            ros = False
        elif ros and arg == '--params-file' and following is not None:
            paths.append(following)
    return paths


def shared_section_names(argv: Sequence[str]) -> set[str]:
    """Parameter names that the params files of ``argv`` set only in shared sections (a
    wildcard node name: ``/**``, ``/*``, ``/ns/*``), never in a section naming a node."""
    shared: set[str] = set()
    named: set[str] = set()
    for path in params_file_paths(argv):
        try:
            with open(path, encoding='utf-8') as file:
                sections = yaml.safe_load(file)
        except (OSError, yaml.YAMLError):
            continue  # rcl read it already: nothing here to classify
        if not isinstance(sections, dict):
            continue
        for node_name, section in sections.items():
            names = _flat_names(section.get('ros__parameters') if isinstance(section, dict)
                                else None)
            (shared if '*' in str(node_name).rsplit('/', 1)[-1] else named).update(names)
    return shared - named


def reject_undeclared_overrides(node: Node, known: Iterable[str],
                                argv: Sequence[str] | None = None) -> None:
    """rclpy silently ignores params-file and ``-p`` values of undeclared parameters: a typo
    would leave the default in place unnoticed. Raise :class:`ParameterError` naming them
    (with the closest of ``known``), except a shared section's parameters that are not close
    to any of ``known`` (another node's: an info line). ``argv``: the process's command line
    (default ``sys.argv``, what ``rclpy.init`` reads), for its params files."""
    overrides = parameter_overrides(node)
    unknown = sorted(name for name in overrides if not node.has_parameter(name))
    if not unknown:
        return
    known = list(known)
    shared = shared_section_names(sys.argv if argv is None else argv)
    named, others = [], []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=1)
        if name in shared and not close:
            others.append(name)
            continue
        named.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ''))
    if others:
        node.get_logger().info(
            f"left alone: {', '.join(others)} (a shared params file section's, not parameters "
            'of this node)')
    if not named:
        return
    raise ParameterError(
        f"unknown parameter{'s' if len(named) > 1 else ''} {', '.join(named)}: not a "
        f'parameter of {node.get_fully_qualified_name()} (params file or -p); see '
        "'ros2 param list' for the known ones")
