"""The ``~/schedule`` topic on the wire: its QoS, a rolling horizon as one JointTrajectory, and
a recording of what arrives (each injection once, however many copies carried it).

The format is :data:`injector_sim.interface.SCHEDULE_TOPIC`'s; the node knows an injection by
its intended start (:meth:`injector_sim.serving.injector.ServedInjector.repeat_of`), so a
sender may repeat every upcoming injection in each message (docs/node.md "Rolling horizon").
rclpy and the message types are imported where used: the pytest plugin imports this module
before it has applied the network rule.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from injector_sim import stamps
from injector_sim.ecu.link import MAX_INJECTIONS_PER_MESSAGE
from injector_sim.interface import SINGLE_INJECTOR_JOINT

if TYPE_CHECKING:
    from diagnostic_msgs.msg import KeyValue
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription
    from trajectory_msgs.msg import JointTrajectory

SCHEDULE_DEPTH = 1000
"""Messages a ``~/schedule`` reader queues while its executor is busy: the ECU sends one per
injection (67 Hz at 2000 rpm and 4 cylinders), so 100 held 1.5 s, and a node starved longer
(late by up to 1.7 s on a loaded machine) lost the oldest messages, with them every copy of
the injections that had started meanwhile; 1000 hold 15 s (5 s at 6000 rpm)."""
MATCHED_PUBLISHERS_KEY = 'schedule_publishers'
"""The node's status value: publishers its ``~/schedule`` subscription has matched. A
best-effort reader drops what a writer sends before the reader matched it, and the two sides
match apart (on a lossy link seconds apart): the ECU starts once this counts its publisher."""


def schedule_qos(depth: int = SCHEDULE_DEPTH) -> QoSProfile:
    """The ``~/schedule`` QoS of the node's subscription and the ECU's publisher: best effort,
    ``depth`` deep (a reader in a busy process may want more), volatile. Redundancy instead
    of retransmission: a reliable reader holds every message behind a lost one until its
    repair (hundreds of ms on a lossy link, and the injections behind it start late), while a
    rolling horizon repeats each injection in the next messages, so one lost message costs
    nothing. A best-effort subscription takes a reliable publisher's messages too (a one-off
    sender's default)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def take_pending(subscription: Subscription, limit: int = SCHEDULE_DEPTH) -> list:
    """The messages waiting in ``subscription``'s history (beyond the one its callback got),
    oldest first, taken as rclpy's executor takes them: a node starved of CPU finds a backlog
    of rolling-horizon copies, one executor wake-up each (seconds of them on a loaded machine,
    each injection behind them late), and handles it in one callback instead."""
    taken = []
    with subscription.handle:
        take = subscription.handle.take_message
        while len(taken) < limit:
            got = take(subscription.msg_type, subscription.raw)
            if got is None:
                break
            taken.append(got[0])
    return taken


def matched_publishers(values: Iterable[KeyValue]) -> int:
    """The :data:`MATCHED_PUBLISHERS_KEY` of a node's status values (0 without it)."""
    found = [kv.value for kv in values if kv.key == MATCHED_PUBLISHERS_KEY]
    return int(found[0]) if found else 0


@dataclass(frozen=True, slots=True)
class Injection:
    """One injection of a ``~/schedule`` message: its injector (joint name, '' for a node's
    single unnamed one), intended start on the node's clock (None for a message stamped 0:
    "on receipt"), width [s]."""

    injector: str
    intended_ns: int | None
    width_s: float


def horizon_message(joints: Sequence[str], injections: Sequence[Injection]) -> JointTrajectory:
    """One message with every injection of ``injections`` (intended starts > 0; their
    ``injector`` among ``joints``): ``header.stamp`` the earliest intended start, a point per
    injection at its offset with its width in its joint's column (0 in the others)."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=list(joints))
    if not injections:
        return msg
    column = {joint: k for k, joint in enumerate(joints)}
    reference_ns = min(i.intended_ns for i in injections)
    stamps.set_stamp(msg.header.stamp, reference_ns)
    for injection in injections:
        positions = [0.0] * len(joints)
        positions[column[injection.injector]] = injection.width_s
        point = JointTrajectoryPoint(positions=positions)
        stamps.set_stamp(point.time_from_start, injection.intended_ns - reference_ns)
        msg.points.append(point)
    return msg


def horizon_messages(joints: Sequence[str], injections: Sequence[Injection]
                     ) -> list[JointTrajectory]:
    """``injections`` in :func:`horizon_message` s of at most
    :data:`~injector_sim.ecu.link.MAX_INJECTIONS_PER_MESSAGE` each (one datagram), in order."""
    step = MAX_INJECTIONS_PER_MESSAGE
    return [horizon_message(joints, injections[k:k + step])
            for k in range(0, len(injections), step)]


def message_injections(msg: JointTrajectory) -> list[Injection]:
    """The injections of a ``~/schedule`` message (widths 0 or not finite: none)."""
    stamp_ns = stamps.stamp_ns(msg.header.stamp)
    joints = ['' if j == SINGLE_INJECTOR_JOINT else j for j in msg.joint_names]
    found = []
    for point in msg.points:
        offset_ns = stamps.stamp_ns(point.time_from_start)
        for joint, width in zip(joints, point.positions, strict=False):
            if math.isfinite(width) and width > 0.0:
                found.append(Injection(joint, stamp_ns + offset_ns if stamp_ns else None,
                                       float(width)))
    return found


class ScheduleRecording:
    """The injections sent on a node's ``~/schedule`` (by your ECU, or anyone), as received:
    each once (by injector and intended start, as the node dedups them), in order of arrival;
    ``copies`` counts every copy received, the first included."""

    def __init__(self) -> None:
        self.injections: list[Injection] = []
        self.copies = 0
        self.messages = 0
        self.subscription = None
        self._seen: set[tuple[str, int]] = set()
        self._lock = threading.Lock()

    def publishers(self) -> int:
        """Publishers matched with this recording's subscription."""
        return self.subscription.get_publisher_count()

    def of(self, name: str) -> list[Injection]:
        """The injections of injector ``name`` ('' for a node's single unnamed one)."""
        with self._lock:
            return [i for i in self.injections if i.injector == name]

    def add(self, msg: JointTrajectory) -> None:
        found = message_injections(msg)
        with self._lock:
            self.messages += 1
            self.copies += len(found)
            for injection in found:
                if injection.intended_ns is None:
                    self.injections.append(injection)
                    continue
                key = (injection.injector, injection.intended_ns)
                if key not in self._seen:
                    self._seen.add(key)
                    self.injections.append(injection)
