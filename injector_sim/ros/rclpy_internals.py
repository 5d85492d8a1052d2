"""The private rclpy attributes injector_sim relies on, read in this one place.

rclpy has no public API for a node's parameter overrides: the values from params files, ``-p``
and the constructor's ``parameter_overrides`` that ``declare_parameter`` will apply. The node
reads them to name an unknown parameter (rclpy ignores it silently) and to coerce a loosely
typed value before rclpy refuses it (:mod:`injector_sim.ros.parameters`). Should rclpy rename
or reshape the attribute, :func:`parameter_overrides` raises :class:`RclpyInternalsError`
at node start instead of those checks switching off unnoticed; test/ros/test_parameters_yaml.py
holds the installed rclpy to what is read here.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.parameter import Parameter

OVERRIDES_ATTRIBUTE = '_parameter_overrides'
"""``rclpy.node.Node._parameter_overrides``: parameter name -> :class:`Parameter`, filled in
``Node.__init__`` and read by ``declare_parameter`` (rclpy 3 to 7 at least)."""


class RclpyInternalsError(RuntimeError):
    """The installed rclpy no longer has a private attribute in the form relied on."""


def parameter_overrides(node: Node) -> dict[str, Parameter]:
    """The node's parameter overrides, the very dict ``declare_parameter`` reads: an entry
    replaced or deleted here changes what a later declaration takes."""
    overrides = getattr(node, OVERRIDES_ATTRIBUTE, None)
    if not isinstance(overrides, dict) or not all(
            isinstance(p, Parameter) for p in overrides.values()):
        raise RclpyInternalsError(
            f'rclpy.node.Node.{OVERRIDES_ATTRIBUTE} is not a dict of Parameters in this rclpy '
            f'({type(overrides).__name__}); injector_sim cannot check its parameter overrides')
    return overrides
