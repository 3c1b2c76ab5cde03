"""A dependency-free text progress bar for long batch runs.

On a terminal it redraws one line in place (``\\r``); anywhere else (a pipe, a
log file, CI) it prints a plain line at every 10% so the log stays readable,
and, with ``every_s``, also whenever that many seconds passed since the last
line (a long run shows it is alive). ``StepProgress`` wraps a batch strategy
so the steps *inside* one run are shown. The clock is injected so tests need
not sleep.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable, Mapping, Sequence, TextIO


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Runs done out of ``total``, elapsed time and ETA, on ``stream``."""

    def __init__(self, total: int, *, label: str = "runs", stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, tty: bool | None = None, width: int = 30,
                 every_s: float | None = None) -> None:
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        if every_s is not None and not every_s > 0:
            raise ValueError(f"every_s must be > 0, got {every_s}")
        self.every_s = every_s
        self.total = total
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.tty = tty if tty is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.done = 0
        self.start = clock()
        self._decile = 0
        self._last_line = self.start

    def line(self) -> str:
        """The current status line (no newline)."""
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        elapsed = self.clock() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else None
        bar = "#" * filled + "." * (self.width - filled)
        return (f"{self.label} [{bar}] {self.done}/{self.total} {frac:4.0%} elapsed {_clock(elapsed)}"
                f" eta {_clock(eta) if eta is not None else '?'}")

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more runs done and show it."""
        self.update(self.done + n)

    def update(self, done: int) -> None:
        """Set how much is done (never backwards) and show it."""
        self.done = max(self.done, min(self.total, done))
        if self.tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()
            return
        decile = (10 * self.done) // self.total if self.total else 10
        now = self.clock()
        due = self.every_s is not None and now - self._last_line >= self.every_s
        if decile > self._decile or due:
            self._decile = decile
            self._last_line = now
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


class StepProgress:
    """A batch strategy that reports the step of each decision epoch to a ``Progress`` (same decisions)."""

    def __init__(self, strategy: Any, progress: Progress) -> None:
        self.strategy = strategy
        self.progress = progress
        self.name = strategy.name

    def decide(self, now: int, situations: Mapping[int, Any], previous: Mapping[int, Any],
               last_obs: Sequence[int]) -> Any:
        """Show ``now``, then let the wrapped strategy decide."""
        self.progress.update(now)
        return self.strategy.decide(now, situations, previous, last_obs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.strategy, name)  # stats, exchanges: the wrapped strategy's own
