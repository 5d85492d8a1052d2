"""One cylinder of the ECU demo (ROS-free): its injector, characteristic, fault detector,
command ledger and link state, its status values, and what went wrong on the link since the
last warning and the last status."""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass, field

from injector_sim.ecu.accounting import CommandLedger
from injector_sim.ecu.controller import FaultDetector, InjectorCharacteristic

WARN_PERIOD_S = 1.0
"""At most one lost or late warning per cylinder in this time (the first at once)."""


def percentile(values, q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


@dataclass
class Cylinder:
    number: int
    topic: str  # injector topic prefix, also its hardware_id on /diagnostics
    characteristic: InjectorCharacteristic
    detector: FaultDetector
    ledger: CommandLedger = field(default_factory=CommandLedger)
    schedule_topic: str | None = None  # the serving node's ~/schedule, once it is known
    joint: str = ''  # the injector's name on that node ('' for a node's single one)
    node_schedule_publishers: int = 0  # matched by that node's ~/schedule, as it last said
    openings: int = 0
    unconfirmed: int = 0
    """Injections without their report ``report_timeout_s`` after their end, as last watched."""
    warned: dict = field(default_factory=lambda: {'lost': 0, 'late': 0, 'at_s': -1e9})
    """Lost (given up + unconfirmed) and late counts at the last warning, and its time [s]."""
    at_status: dict = field(default_factory=lambda: {'lost': 0, 'late': 0})
    """The same counts at the previous status (a rise since makes the status WARN)."""
    delayed_commands: int = 0
    busy_until_ns: int = 0
    last_width_s: float | None = None
    last_target_kg: float | None = None
    last_mass_kg: float | None = None
    last_error: float | None = None
    errors: deque = field(default_factory=lambda: deque(maxlen=20))

    @property
    def lost(self) -> int:
        """Injections without their report: given up (``missing_reports``) or unconfirmed."""
        return self.ledger.missing_reports + self.unconfirmed

    def link_problems(self) -> str:
        """What went wrong between ECU and injector since the previous status ('' nothing):
        injections unconfirmed now, lost (or unconfirmed) and late ones since."""
        lost = self.lost - self.at_status['lost']
        late = self.ledger.late - self.at_status['late']
        return ', '.join(f'{n} {what}' for n, what in (
            (self.unconfirmed, 'unconfirmed now'),
            (lost, 'lost or unconfirmed since the last status'),
            (late, 'late since the last status')) if n > 0)

    def mark_status(self) -> None:
        """A status was published: the next one's rises count from here."""
        self.at_status.update(lost=self.lost, late=self.ledger.late)

    def lost_late_warning(self, now_s: float, report_timeout_s: float,
                          warn_period_s: float = WARN_PERIOD_S) -> str | None:
        """The warning to log now, if injections were lost (or are unconfirmed) or started late
        since the last one, and the last one is ``warn_period_s`` old (the first at once)."""
        warned, ledger = self.warned, self.ledger
        lost, late = self.lost, ledger.late
        warned['lost'] = min(warned['lost'], lost)  # a late report confirmed one
        if (lost <= warned['lost'] and late <= warned['late']) or (
                now_s - warned['at_s'] < warn_period_s):
            return None
        parts = []
        if lost > warned['lost']:
            parts.append(f'{lost - warned["lost"]} injection(s) without a pulse report '
                         f'{report_timeout_s:g} s after their end (lost, or their reports: '
                         f'{ledger.missing_reports} given up so far, {self.unconfirmed} '
                         'awaited)')
        if late > warned['late']:
            lateness = list(ledger.lateness_s)[-(late - warned['late']):]
            parts.append(f'{late - warned["late"]} started late (up to '
                         f'{max(lateness, default=0.0) * 1e3:.3f} ms; {late} so far)')
        warned.update(lost=lost, late=late, at_s=now_s)
        return f'cylinder {self.number} ({self.topic}): ' + '; '.join(parts)

    def status_values(self) -> dict[str, object]:
        """The cylinder's status key/values."""
        recent = [abs(e) for e in self.errors]
        ledger = self.ledger
        starts = ledger.start_errors_s
        return {
            'injector': self.topic, 'target_mass_kg': self.last_target_kg,
            'last_mass_kg': self.last_mass_kg, 'error': self.last_error,
            'max_abs_error_last_20': max(recent) if recent else None,
            'last_width_s': self.last_width_s,
            'dead_time_s': self.characteristic.dead_time_s,
            'flow_kg_per_s': self.characteristic.flow_kg_per_s,
            'adaptation_updates': self.characteristic.updates,
            'fault': self.detector.fault or 'none', 'commands': ledger.commands,
            'reports': ledger.reports, 'in_time': ledger.in_time, 'late': ledger.late,
            'openings': self.openings, 'missing_reports': ledger.missing_reports,
            'unconfirmed': self.unconfirmed, 'awaiting_reports': len(ledger.pending),
            'matched_reports': ledger.matched,
            'unmatched_reports': ledger.unmatched_reports,
            'merged_reports': ledger.merged_reports, 'delayed_commands': self.delayed_commands,
            'start_error_median_s': statistics.median(starts) if starts else None,
            'start_error_p99_s': percentile(starts, 0.99),
            'start_error_max_s': max(starts) if starts else None,
            'lateness_max_s': max(ledger.lateness_s) if ledger.lateness_s else None,
        }

    def summary_text(self) -> str:
        """The cylinder's part of the ECU's periodic log line."""
        error = 'n/a' if self.last_error is None else f'{100 * self.last_error:+.2f} %'
        c = self.characteristic
        return (f'cyl {self.number}: error {error}, dead time {c.dead_time_s * 1e3:.3f} ms, '
                f'flow {c.flow_kg_per_s * 1e3:.3f} mg/ms, {self.ledger.in_time} in time, '
                f'{self.ledger.late} late' + (f', {self.lost} lost' if self.lost else '')
                + (f', FAULT {self.detector.fault}' if self.detector.fault else ''))
