"""A log that a flood cannot fill: one line per (kind, reason) every few seconds, saying how many were suppressed.

Used for every refusal of something received (``message.dropped`` in the
daemon's handlers, ``command.rejected`` / ``mission.rejected`` for GCS
messages, ``security.rejected`` in the verifier): a peer on a plain link can
send as fast as the link allows, and each refusal used to write one line.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Hashable

WARN_EVERY_S = 5.0  # at most one line per (kind, reason) per this many wall seconds


class RateLimiter:
    """Lets one event per key through every ``every_s`` seconds and counts the ones it holds back."""

    def __init__(self, every_s: float = WARN_EVERY_S, clock: Callable[[], float] = time.monotonic) -> None:
        self._every = every_s
        self._clock = clock
        self._last: dict[Hashable, float] = {}
        self._suppressed: dict[Hashable, int] = {}

    def allow(self, key: Hashable) -> int | None:
        """None while a line for ``key`` went out recently (this one is counted); else how many were held back."""
        now = self._clock()
        if now - self._last.get(key, -math.inf) < self._every:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return None
        self._last[key] = now
        return self._suppressed.pop(key, 0)


class RateLimitedLog:
    """Warnings per (kind, reason) at most every ``every_s`` seconds, each saying how many were suppressed."""

    def __init__(self, logger: logging.Logger, every_s: float = WARN_EVERY_S,
                 clock: Callable[[], float] = time.monotonic, *, event: str = "message.dropped") -> None:
        self._log = logger
        self._event = event
        self._limit = RateLimiter(every_s, clock)

    def warning(self, kind: str, reason: str, detail: str) -> bool:
        """Log one ``<event> kind=… reason=…`` line unless one for (kind, reason) went out recently; True if logged."""
        suppressed = self._limit.allow((kind, reason))
        if suppressed is None:
            return False
        self._log.warning("%s kind=%s reason=%s suppressed=%d detail=%s", self._event, kind, reason, suppressed,
                          detail[:300], extra={"event": self._event, "reason": reason})
        return True
