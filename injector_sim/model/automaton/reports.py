"""Pulse reports: the timing, peaks and mass of each injection, built while the model runs.

:class:`ReportTracker` holds the report of the pulse in progress. The stepper tells it what
happened (pulse start and end, lift-off, the stop reached, the plunger seated) and feeds it the
current and lift it passes through; a report is complete when the plunger seats after the pulse
or the next pulse starts. It knows nothing of the model: times and masses are handed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields


@dataclass
class PulseReport:
    """Timing of one pulse. Opening times are from the pulse start, ``full_close_s`` from the
    pulse end; ``None`` where the event did not happen."""

    start_s: float
    width_s: float | None = None
    opening_delay_s: float | None = None
    opening_time_s: float | None = None
    full_open_s: float | None = None
    full_close_s: float | None = None
    max_lift_m: float = 0.0
    peak_current_a: float = 0.0
    injected_mass_kg: float = 0.0
    warnings: list[str] = field(default_factory=list)
    stop_bounces: int = 0
    """Rebounds off the stop (extended model with restitution; 0 in the paper's model)."""
    seat_bounces: int = 0
    """Rebounds off the seat after the pulse; their flow is in ``injected_mass_kg``."""


REPORT_FIELDS = tuple(f.name for f in fields(PulseReport))
"""Every report field, in the dataclass's order (the wire form's and the compiled rows')."""
REPORT_NUMBER_FIELDS = tuple(name for name in REPORT_FIELDS if name != 'warnings')
"""The numeric fields: a compiled report row holds these in this order."""


class ReportTracker:
    """Bookkeeping of the open report and the completed ones not yet collected.

    ``mass_kg`` arguments are the run's injected total at that instant; the report's mass is
    the difference between its start and its completion."""

    __slots__ = ('report', 'in_pulse', 'lifted', 'mass_start_kg', 'model', '_completed')

    def __init__(self) -> None:
        self.report: PulseReport | None = None
        """The report in progress, None between reports. Read by the stepper's hot path."""
        self.in_pulse = False
        """Whether the drive is still on for the open report (its end not yet seen)."""
        self.lifted = False
        """Whether the plunger has been off the seat during the open report."""
        self.mass_start_kg = 0.0
        self.model = None
        """The model in force (set by the stepper): its ``can_open``, whether the drive's
        steady current can lift the plunger at all, read only when a pulse that never lifted
        completes (if not, it was not "too short" but held on the seat)."""
        self._completed: list[PulseReport] = []

    def start(self, t_s: float, mass_kg: float, *, lifted: bool) -> None:
        """A pulse starts at ``t_s``; ``lifted``: the plunger is off the seat already."""
        if self.report is not None:
            self.report.warnings.append('next pulse started before the plunger seated')
            self.finalize(mass_kg)
        self.report = PulseReport(start_s=t_s)
        self.mass_start_kg = mass_kg
        self.in_pulse = True
        self.lifted = lifted
        if lifted:
            self.report.warnings.append('pulse started with the plunger off the seat')

    def end(self, t_s: float, mass_kg: float, *, seated: bool) -> None:
        """The pulse ends at ``t_s``; the report completes now if the plunger is ``seated``."""
        report = self.report
        if report is None:
            return
        report.width_s = t_s - report.start_s
        self.in_pulse = False
        if seated:
            if self.lifted:
                report.warnings.append('plunger seated again before the pulse ended')
            self.finalize(mass_kg)

    def merged_command(self) -> None:
        """A command merged into the pulse in progress."""
        if self.report is not None and self.in_pulse:
            self.report.warnings.append('command merged with the active pulse')

    def lifted_off(self, t_s: float) -> None:
        """The plunger left the seat: the opening delay, if first and during the pulse."""
        report = self.report
        if report is None:
            return
        self.lifted = True
        if self.in_pulse and report.opening_delay_s is None and report.full_open_s is None:
            report.opening_delay_s = t_s - report.start_s

    def reached_stop(self, t_s: float) -> None:
        """The plunger reached the stop: full opening, if first. After the pulse end too: a
        plunger still rising then reaches the stop on its momentum."""
        report = self.report
        if report is None or report.full_open_s is not None or not self.lifted:
            return
        report.full_open_s = t_s - report.start_s
        if report.opening_delay_s is not None:
            report.opening_time_s = report.full_open_s - report.opening_delay_s

    def seated(self, t_s: float, mass_kg: float) -> None:
        """The plunger landed on the seat: after the pulse, the full close, and the report
        completes."""
        report = self.report
        if report is None or self.in_pulse:
            return
        report.full_close_s = t_s - (report.start_s + report.width_s)
        self.finalize(mass_kg)

    def track(self, current_a: float, lift_m: float) -> None:
        """A state the model passed through: peak current and maximum lift."""
        report = self.report
        if report is not None:
            if current_a > report.peak_current_a:
                report.peak_current_a = current_a
            if lift_m > report.max_lift_m:
                report.max_lift_m = lift_m

    def finalize(self, mass_kg: float) -> None:
        """Complete the open report (there must be one) with the run's mass total now."""
        report = self.report
        report.injected_mass_kg = mass_kg - self.mass_start_kg
        if not self.lifted:
            can_open = self.model is None or self.model.can_open
            report.warnings.append('pulse too short to open' if can_open else
                                   'plunger did not open: held on the seat beyond the full '
                                   'coil force')
        elif report.full_open_s is None:
            report.warnings.append('pulse too short to reach the stop')
        self._completed.append(report)
        self.report = None

    def pop_completed(self) -> list[PulseReport]:
        """Reports completed since the last call."""
        completed, self._completed = self._completed, []
        return completed
