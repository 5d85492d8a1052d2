"""Log lines of the serving core, to whatever sink the host gives (the node: its rclpy logger).

A per-key rate limit keeps a command storm from spending the node's time on suppressed
warnings: rclpy's own throttling (``throttle_duration_sec``) inspects the caller's stack on
every call, about 0.5 ms here.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

LogSink = Callable[[str, str], None]
"""``sink(level, text)`` with level one of debug, info, warning, error."""

_LEVELS = {'debug': logging.DEBUG, 'info': logging.INFO, 'warning': logging.WARNING,
           'error': logging.ERROR}


def python_logging_sink(level: str, text: str) -> None:
    logging.getLogger('injector_sim.serving').log(_LEVELS[level], text)


class RateLimitedLog:
    """``log(level, text)`` always; :meth:`throttled` at most once per ``interval_s`` per key,
    formatting the message only then."""

    def __init__(self, sink: LogSink | None = None, interval_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.sink = sink or python_logging_sink
        self.interval_s = interval_s
        self._clock = clock
        self._logged_at: dict[str, float] = {}

    def __call__(self, level: str, text: str) -> None:
        self.sink(level, text)

    def throttled(self, key: str, message: Callable[[], str], level: str = 'warning') -> None:
        now = self._clock()
        if now - self._logged_at.get(key, -math.inf) < self.interval_s:
            return
        self._logged_at[key] = now
        self.sink(level, message())
