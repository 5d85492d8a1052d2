"""The QoS profiles of the node's topics, built in one place.

The node's outputs, inputs and diagnostics (and their test and bench clients) are reliable (a
lost sample, command or report is a fault, not noise) and volatile (a late joiner gets no
history); only the depth differs, and the outputs' depth is the ``qos_depth`` setting. The
``~/schedule`` profile is :func:`injector_sim.ros.schedule.schedule_qos` (best effort, with
copies).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from injector_sim.serving.settings import SERVING_SETTINGS

OUTPUT_QOS_DEPTH: int = SERVING_SETTINGS['qos_depth'].default
"""The outputs' history depth by default: the ``qos_depth`` setting's default."""


def reliable_qos(depth: int) -> QoSProfile:
    """Reliable, volatile, keep the last ``depth`` messages."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def output_qos(depth: int = OUTPUT_QOS_DEPTH) -> QoSProfile:
    """Samples: a recorder must lose nothing; ``depth`` is the node's ``qos_depth``."""
    return reliable_qos(depth)


INPUT_QOS = reliable_qos(100)
"""Commands and gate: a lost message is a lost injection. Depth 100: a burst (the executor busy
for a few ms, a command storm) is queued, not dropped; deeper would only let a flood beyond
what the node can take delay every command (an input takes effect on receipt)."""

DIAGNOSTICS_QOS = reliable_qos(100)
"""100 arrays deep: at 4 injectors x 50 Hz 0.5 s of slack (with 10 a briefly starved ECU lost
1-2 % of its reports); the ECU subscribes with it too (200 reports/s at 6000 rpm)."""
