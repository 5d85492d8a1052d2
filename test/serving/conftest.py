"""Fixtures of the serving-core tests (no rclpy): ``feed(params=None, **settings)`` makes a
:class:`Feed`, a serving core on a clock the test sets plus everything it asked to publish."""

from __future__ import annotations

import pytest

from injector_sim.model.params import InjectorParams
from injector_sim.serving import Batch, InjectorServer, InputOutcome, RateLimitedLog

MS = 1_000_000
T0_NS = 1_000_000_000  # first clock reading: 1 s


class Clock:
    """The host's clock: integer nanoseconds, set by the test (0: not started)."""

    def __init__(self) -> None:
        self.t_ns = 0

    def __call__(self) -> int:
        return self.t_ns


class Feed:
    def __init__(self, params: InjectorParams | None = None, **settings) -> None:
        self.clock = Clock()
        self.logs: list[tuple[str, str]] = []
        self.log_time_s = 0.0
        log = RateLimitedLog(lambda level, text: self.logs.append((level, text)),
                             clock=lambda: self.log_time_s)
        self.server = InjectorServer(params, settings, clock=self.clock, log=log)
        names = [i.name for i in self.server.injectors]
        self.samples: dict[str, list] = {n: [] for n in names}
        """(stamp_ns, Sample) as published, per injector."""
        self.reports: dict[str, list] = {n: [] for n in names}
        """ServedReport as published, per injector."""

    def injector(self, name: str = ''):
        return self.server.injector(name)

    def take(self, batches: list[Batch]) -> list[Batch]:
        for batch in batches:
            assert len(batch.samples) == len(batch.stamps_ns)
            self.samples[batch.injector.name] += zip(batch.stamps_ns, batch.samples, strict=True)
            self.reports[batch.injector.name] += batch.reports
        return batches

    def at(self, t_ns: int) -> list[Batch]:
        """Set the clock and let the sampler run once."""
        self.clock.t_ns = t_ns
        return self.take(self.server.catch_up())

    def run_to(self, t_ns: int, step_ns: int = MS // 2) -> None:
        """Advance the started clock in steps, the sampler running at each."""
        assert self.clock.t_ns > 0, 'start the clock with at() first'
        while self.clock.t_ns + step_ns <= t_ns:
            self.at(self.clock.t_ns + step_ns)
        if self.clock.t_ns < t_ns:
            self.at(t_ns)

    def command(self, width_s: float, name: str = '') -> InputOutcome:
        outcome = self.server.command(name, width_s)
        self.take(outcome.batches)
        return outcome

    def gate(self, on: bool, name: str = '') -> InputOutcome:
        outcome = self.server.gate(name, on)
        self.take(outcome.batches)
        return outcome

    def reconfigure(self, **changes) -> list[Batch]:
        return self.take(self.server.reconfigure(changes))

    def stamps(self, name: str = '') -> list[int]:
        return [t for t, _ in self.samples[name]]

    def values(self, field: str, name: str = '') -> list[float]:
        return [getattr(s, field) for _, s in self.samples[name]]

    def counters(self, name: str = '') -> dict[str, int]:
        return self.injector(name).counters


@pytest.fixture
def feed():
    return Feed
