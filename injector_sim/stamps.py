"""Instants as integer nanoseconds: the one unit factor and the ``sec``/``nanosec`` conversions.

The node clock, the sample grid, the bags and the pulse reports' stamps are integer
nanoseconds; a ROS ``builtin_interfaces`` Time or Duration (or a rosbags one: anything with
``sec`` and ``nanosec``) is converted here and nowhere else. ROS-free.
"""

from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000
"""Nanoseconds per second."""


def stamp_ns(stamp: Any) -> int:
    """The instant of a Time or Duration (``sec``, ``nanosec``) in integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def sec_nanosec(t_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of ``t_ns``, ``nanosec`` in [0, 1e9) (floor division, as ROS)."""
    return divmod(int(t_ns), NS_PER_S)


def set_stamp(stamp: Any, t_ns: int) -> None:
    """Write ``t_ns`` into a Time or Duration message's ``sec`` and ``nanosec``."""
    stamp.sec, stamp.nanosec = sec_nanosec(t_ns)


def seconds_to_ns(t_s: float) -> int:
    """``t_s`` seconds as the nearest whole nanosecond."""
    return round(t_s * NS_PER_S)
