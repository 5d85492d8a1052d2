"""The ECU's side of its link to one serving node (ROS-free): what it still has to send (a
rolling horizon) and whether the node still answers (a watch on its messages).

Rolling horizon: an injection is planned once, ``schedule_lead_s`` before its intended start,
and from then on travels in every schedule message to its node until it starts (and in at
least :data:`MIN_COPIES`): a message goes out at each planning and, while anything is
planned, at least every ``repeat_period``.
On a lossy link each injection so travels in about lead / min(spacing, period) copies; the
node keeps the first and counts the others as duplicates (docs/ecu.md "Rolling horizon").

Watch: an injector node that owes pulse reports (unconfirmed injections) and has said nothing
for ``timeout`` is silent; with nothing owed, after ``idle_timeout`` (its own status comes
every second by default). Any message of the node ends the silence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

NS = 1_000_000_000
MIN_COPIES = 3
"""Messages each injection travels in at least (the horizon gives more: lead / spacing)."""
MAX_INJECTIONS_PER_MESSAGE = 16
"""A message carries at most this many injections: the newly planned ones and the nearest
others. 1228 bytes of CDR for 4 injectors, one UDP datagram within an Ethernet MTU of 1500
bytes (beyond it IP fragments, and the loss of either loses the datagram); and the copies stay
bounded at high rpm (a 200 ms horizon at 6000 rpm holds 40: 8000 copies a second, a receiver
that deserializes them, such as a test's probe, fell behind)."""
WATCH_PERIOD_S = 0.02
"""How often the ECU looks for unconfirmed injections and silent nodes."""
IDLE_SILENCE_NS = 3 * NS
"""A serving node owed no report is silent after this without a message (its status comes
every ``diagnostics_period_s``, 1 s by default)."""


class PlannedInjection(NamedTuple):
    intended_ns: int
    joint: str
    width_s: float
    target_kg: float = 0.0
    """The dose it was planned for (the ECU's ledger keeps it)."""


@dataclass
class RollingHorizon:
    """The planned injections of one node still to be sent, and when a message last went."""

    planned: dict[PlannedInjection, int] = field(default_factory=dict)
    """Each planned injection still to be sent, with how often it was sent: until it starts,
    and at least :data:`MIN_COPIES` times (one planned late, or just before its start, still
    travels in several messages)."""
    last_sent_ns: int | None = None
    first_sent: list[PlannedInjection] = field(default_factory=list)
    """The injections the last :meth:`to_send` sent for the first time."""
    messages: int = 0
    copies: int = 0
    """Injections sent, every copy counted."""

    def plan(self, injection: PlannedInjection) -> None:
        self.planned[injection] = 0

    def to_send(self, now_ns: int, repeat_period_ns: int) -> list[PlannedInjection]:
        """The injections to send now: the newly planned ones, then the others that have not
        started or not yet been sent :data:`MIN_COPIES` times in planning order, at most
        :data:`MAX_INJECTIONS_PER_MESSAGE` in all (the nearest); empty when no message is due:
        nothing new since the last one, less than ``repeat_period_ns`` ago (one message per
        planning, as many as injections: a receiver wakes no more often than for one message
        per injection; the period only fills the gaps at low rpm). Counted."""
        planned = self.planned
        for injection, sent in list(planned.items()):
            if injection.intended_ns <= now_ns and sent >= MIN_COPIES:
                del planned[injection]
        fresh = any(sent == 0 for sent in planned.values())
        due = fresh or self.last_sent_ns is None or (
            now_ns - self.last_sent_ns >= repeat_period_ns)
        self.first_sent = []
        if not (due and planned):
            return []
        self.first_sent = [i for i, sent in planned.items() if sent == 0]
        others = [i for i, sent in planned.items() if sent > 0]
        chosen = (self.first_sent + others)[:max(MAX_INJECTIONS_PER_MESSAGE,
                                                 len(self.first_sent))]
        for injection in chosen:
            planned[injection] += 1
        self.last_sent_ns = now_ns
        self.messages += 1
        self.copies += len(chosen)
        return chosen


@dataclass
class NodeWatch:
    """When a serving node was last heard of, and whether it is silent now."""

    name: str
    last_heard_ns: int
    """Its last message's receipt (the watch's creation before the first)."""
    timeout_ns: int = NS // 4
    """Silent after this without a message while it owes reports."""
    idle_timeout_ns: int = IDLE_SILENCE_NS
    silent_since_ns: int | None = None
    """Its last message's receipt when it fell silent; None while it answers."""
    silences: int = 0

    def heard(self, now_ns: int) -> int | None:
        """A message of the node arrived; returns how long it had been silent [ns] when this
        ends a silence, else None."""
        ended = None if self.silent_since_ns is None else now_ns - self.silent_since_ns
        self.last_heard_ns = max(self.last_heard_ns, now_ns)
        self.silent_since_ns = None
        return ended

    def check(self, now_ns: int, owes_reports: bool) -> bool:
        """Whether the node fell silent just now (silent from then on until :meth:`heard`)."""
        if self.silent_since_ns is not None:
            return False
        quiet_ns = now_ns - self.last_heard_ns
        if quiet_ns > self.idle_timeout_ns or (owes_reports and quiet_ns > self.timeout_ns):
            self.silent_since_ns = self.last_heard_ns
            self.silences += 1
            return True
        return False

    def silent_for_ns(self, now_ns: int) -> int:
        return 0 if self.silent_since_ns is None else now_ns - self.silent_since_ns
