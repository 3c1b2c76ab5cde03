"""A dependency-free text progress bar for long batch runs.

On a terminal it redraws one line in place (``\\r``); anywhere else (a pipe, a
log file, CI) it prints a plain line at every 10% so the log stays readable.
The clock is injected so tests need not sleep.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Runs done out of ``total``, elapsed time and ETA, on ``stream``."""

    def __init__(self, total: int, *, label: str = "runs", stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, tty: bool | None = None, width: int = 30) -> None:
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = total
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.tty = tty if tty is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.done = 0
        self.start = clock()
        self._decile = 0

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
        self.done = min(self.total, self.done + n)
        if self.tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()
            return
        decile = (10 * self.done) // self.total if self.total else 10
        if decile > self._decile:
            self._decile = decile
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
