"""A process a test starts (the injector node, your ECU): its output in a log file, its exit
code asserted at stop, the end of its log for failure messages.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

LOG_TAIL_LINES = 40
"""Lines of a process log shown in a failure message or attached to a failed test."""


class Process:
    """A process of the test (injector node, your ECU), output in a log file."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str], log_path: Path,
                 name: str | None = None) -> None:
        self.argv = list(argv)
        self.name = name or Path(self.argv[0]).name
        self.log_path = Path(log_path)
        self.started = time.monotonic()
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.argv, env=dict(env), stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.returncode: int | None = None
        self.killed = False
        """Killed with SIGKILL (by :meth:`kill` while it ran): any exit code is expected."""

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        """The last ``lines`` lines of its log."""
        text = self.output().splitlines()
        cut = text[-lines:]
        head = [f'[... {len(text) - len(cut)} earlier lines in {self.log_path}]'] if \
            len(text) > len(cut) else []
        return '\n'.join(head + cut)

    def exit_description(self) -> str | None:
        """'exited with code 1 after 5.2 s' once it has exited (None while it runs)."""
        rc = self.proc.poll()
        if rc is None:
            return None
        if self.returncode is None:
            self.returncode = rc
            self._ended = time.monotonic()
        ended = getattr(self, '_ended', time.monotonic())
        how = f'code {rc}' if rc >= 0 else f'signal {signal.Signals(-rc).name}'
        return f'exited with {how} after {ended - self.started:.1f} s'

    def describe(self) -> str:
        """Its name, whether and how it exited, and the end of its log (for failure messages)."""
        state = self.exit_description() or 'still running'
        return (f'{self.name} ({self.argv[0]}) {state}; last lines of its log '
                f'({self.log_path}):\n{self.tail()}')

    def stop(self, expected_rc: int | None = 0, timeout_s: float = 15.0,
             sig: int = signal.SIGINT) -> int:
        """Signal (SIGINT, like Ctrl-C), wait, SIGKILL after ``timeout_s``; asserts the exit
        code (``expected_rc`` None: any)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                self._log.close()
                raise AssertionError(f'{self.argv[0]} ignored {signal.Signals(sig).name} for '
                                     f'{timeout_s} s:\n{self.output()}') from None
        self.returncode = self.proc.returncode
        self._log.close()
        if expected_rc is not None:
            assert self.returncode == expected_rc, (
                f'{self.argv[0]} exited with {self.returncode}, expected {expected_rc}:\n'
                f'{self.output()}')
        return self.returncode

    def kill(self) -> None:
        """SIGKILL (no cleanup, no goodbye on DDS: a crash, a power loss)."""
        if self.proc.poll() is None:
            self.killed = True
            self.proc.kill()
            self.proc.wait()
        if not self._log.closed:
            self._log.close()
