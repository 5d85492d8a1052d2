"""ROS parameter descriptors from the project's declarations, for the node and the ECU node.

Two sources: :class:`injector_sim.settings.Setting` declarations (serving settings, ECU
settings) and the field metadata of :class:`InjectorParams`. Ranges become a
``FloatingPointRange``/``IntegerRange`` (inclusive, as rclpy checks them); an exclusive minimum
is spelled out in ``additional_constraints`` and enforced by the declaration's own validator,
so rclpy and the validator agree on every bound.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node

from injector_sim.model.params import (
    PARAMETER_FIELDS,
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
)
from injector_sim.settings import Setting, range_text

_INT64_MAX = 2**63 - 1


def _float_range(low: float | None, high: float | None) -> list[FloatingPointRange]:
    if low is None and high is None:
        return []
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
    """The descriptor of one :class:`InjectorParams` field, from its dataclass metadata;
    dynamically typed, so a params file may write ``12`` for ``12.0``."""
    meta = PARAMETER_FIELDS[name].metadata
    unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
    descriptor = ParameterDescriptor(
        name=name, description=f'{meta["description"]}{unit}; source: {meta["source"]}',
        dynamic_typing=True)
    if 'choices' in meta:
        descriptor.type = ParameterType.PARAMETER_STRING
        descriptor.additional_constraints = 'one of ' + ', '.join(meta['choices'])
        return descriptor
    descriptor.type = ParameterType.PARAMETER_DOUBLE
    low, high = meta.get('minimum'), meta.get('maximum')
    descriptor.floating_point_range = _float_range(low, high)
    descriptor.additional_constraints = _constraints(low, high, meta['exclusive_minimum'])
    return descriptor


def declare_settings(node: Node, settings: Mapping[str, Setting]) -> dict[str, Any]:
    """Declare every setting (default, descriptor) and return the values in effect."""
    for name, setting in settings.items():
        node.declare_parameter(name, setting.default, setting_descriptor(name, setting))
    return {name: node.get_parameter(name).value for name in settings}


def declare_model_parameters(node: Node) -> dict[str, Any]:
    """Declare every :class:`InjectorParams` field (the paper's injector by default) and
    return the values in effect."""
    defaults = InjectorParams()
    for name in PARAMETER_NAMES:
        node.declare_parameter(name, getattr(defaults, name), model_descriptor(name))
    return {name: node.get_parameter(name).value for name in PARAMETER_NAMES}


def reject_undeclared_overrides(node: Node, known: Iterable[str]) -> None:
    """rclpy silently ignores params-file and ``-p`` values of undeclared parameters: a typo
    would leave the default in place unnoticed. Raise :class:`ParameterError` naming them
    (with the closest of ``known``)."""
    overrides = getattr(node, '_parameter_overrides', None) or {}
    unknown = sorted(name for name in overrides if not node.has_parameter(name))
    if not unknown:
        return
    known = list(known)
    named = []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=1)
        named.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ''))
    raise ParameterError(
        f"unknown parameter{'s' if len(named) > 1 else ''} {', '.join(named)}: not a "
        f'parameter of {node.get_fully_qualified_name()} (params file or -p); see '
        "'ros2 param list' for the known ones")
