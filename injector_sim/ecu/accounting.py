"""Per-injector accounting of scheduled injections against the injector's pulse reports (ROS-free).

The ECU sends each injection ahead with its intended start on the node's clock. The node starts
one that arrived in time exactly at that instant (its report's ``start_stamp`` is the intended
instant to the nanosecond, ``lateness_s`` 0) and a late one at receipt (``lateness_s`` > 0, so
intended = start - lateness). A report is matched to its command by that intended instant, so
the error is computed against the target that command was meant for, and the ledger counts how
many arrived in time and how many late.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from injector_sim.stamps import NS_PER_S

MATCH_TOLERANCE_NS = 1_000
"""A late report's intended start (start - lateness, the lateness a 9-digit decimal) is within
this of the command's."""
WIDTH_MATCH_S = 1e-7
"""A report whose width differs from its command's by more was merged with another pulse (or
cut by a fault or a reset)."""
MAX_PENDING = 200
"""Commands kept waiting for their report (1 s at 12000 rpm); older ones count as missing
(reports stopped)."""


@dataclass(frozen=True)
class Sent:
    """A command as sent: intended start on the node clock, width, the target it was meant for."""

    intended_ns: int
    width_s: float
    target_kg: float


@dataclass
class CommandLedger:
    """Commands of one injector waiting for their pulse reports, and what the reports said."""

    pending: deque = field(default_factory=deque)
    commands: int = 0
    reports: int = 0
    matched: int = 0
    """Reports matched to their command: ``commands == matched + missing_reports +
    len(pending)`` always (nothing sent is unaccounted)."""
    in_time: int = 0
    late: int = 0
    missing_reports: int = 0
    unmatched_reports: int = 0
    merged_reports: int = 0
    start_errors_s: deque = field(default_factory=lambda: deque(maxlen=200))
    """Modelled start minus intended start of the matched reports (0 for in-time ones)."""
    lateness_s: deque = field(default_factory=lambda: deque(maxlen=200))
    """The node's ``lateness_s`` of the matched late reports."""

    def sent(self, intended_ns: int, width_s: float, target_kg: float) -> None:
        self.commands += 1
        self.pending.append(Sent(intended_ns, width_s, target_kg))
        while len(self.pending) > MAX_PENDING:
            self.pending.popleft()
            self.missing_reports += 1

    def _take(self, start_ns: int, lateness_s: float | None) -> Sent | None:
        """The pending command the report belongs to (removed, with the older ones, which
        lost their report): the one whose intended start is the report's (start - lateness),
        else the last one intended before the pulse started."""
        pending = self.pending
        intended_ns = start_ns - round((lateness_s or 0.0) * NS_PER_S)
        index = next((i for i, s in enumerate(pending)
                      if abs(s.intended_ns - intended_ns) <= MATCH_TOLERANCE_NS), None)
        if index is None:
            earlier = [i for i, s in enumerate(pending) if s.intended_ns <= start_ns]
            if not earlier:
                return None
            index = earlier[-1]
        for _ in range(index):
            pending.popleft()
            self.missing_reports += 1
        return pending.popleft()

    def overdue(self, now_ns: int, timeout_ns: int) -> int:
        """Commands still without a report ``timeout_ns`` after their pulse should have ended
        (unconfirmed: the injection or its report lost, or late; a report may still come)."""
        count = 0
        for sent in self.pending:
            if sent.intended_ns + timeout_ns >= now_ns:
                break
            count += sent.intended_ns + round(sent.width_s * NS_PER_S) + timeout_ns < now_ns
        return count

    def report(self, start_ns: int | None, width_s: float | None,
               lateness_s: float | None) -> Sent | None:
        """Account one pulse report; returns its command when it is that command's own pulse
        (not merged with another), else None."""
        self.reports += 1
        sent = None if start_ns is None else self._take(start_ns, lateness_s)
        if sent is None:
            self.unmatched_reports += 1
            return None
        self.matched += 1
        if lateness_s is not None and lateness_s > 0.0:
            self.late += 1
            self.lateness_s.append(lateness_s)
        elif lateness_s is not None:
            self.in_time += 1
        if width_s is not None and abs(width_s - sent.width_s) > WIDTH_MATCH_S:
            self.merged_reports += 1
            return None
        self.start_errors_s.append((start_ns - sent.intended_ns) / NS_PER_S)
        return sent
