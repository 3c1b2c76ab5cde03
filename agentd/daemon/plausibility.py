"""What a well-formed peer message must also be to be believed, and a log that a flood cannot fill.

``wire.decode`` checks a message on its own (types, finite numbers, bounded
sizes). What it cannot check needs the mission and the clock: that the sender
is a vehicle of the current mission, that the key it came on names that
vehicle, and that its times are within the mission's span and the clock skew
allowed. Those checks are pure functions here (time passed in); the handlers in
``inbound.py`` apply them and count each refusal by reason.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Collection

MAX_SKEW_WALL_S = 5.0  # how far ahead of our clock a peer's clock may run, wall seconds (NTP/PTP does far better)
MAX_EPOCHS_AHEAD = 2  # a proposal for an epoch further ahead than this is not from a synchronised peer
WARN_EVERY_S = 5.0  # at most one warning per (kind, reason) per this many wall seconds

# every reason a handler drops a decoded message for (the codec's own reasons come from MessageRejected)
WRONG_SENDER = "wrong_sender"  # the body names another vehicle than the key it came on
UNKNOWN_VEHICLE = "unknown_vehicle"  # not a vehicle of the current mission
IMPLAUSIBLE_TIME = "implausible_time"  # before mission time 0, or ahead of our clock by more than the skew
FUTURE_EPOCH = "future_epoch"
UNKNOWN_TARGET = "unknown_target"  # a proposal naming targets the mission does not have


def time_problem(t: float, now: float, speedup: float) -> str | None:
    """Why mission time ``t`` cannot be a peer's reading of the shared clock at our ``now``, or None."""
    skew = MAX_SKEW_WALL_S * speedup
    if not math.isfinite(t) or t < -skew:
        return f"time {t:g} s is before the mission clock started"
    if t > now + skew:
        return f"time {t:g} s is {t - now:.3g} s ahead of ours ({now:.3f} s), over the {skew:g} s skew allowed"
    return None


def epoch_problem(epoch: int, now: float, epoch_s: float, speedup: float) -> str | None:
    """Why a proposal for ``epoch`` cannot come from a peer on our clock, or None."""
    ours = math.floor((now + MAX_SKEW_WALL_S * speedup) / epoch_s)
    if epoch > ours + MAX_EPOCHS_AHEAD:
        return f"epoch {epoch} is more than {MAX_EPOCHS_AHEAD} ahead of ours ({math.floor(now / epoch_s)})"
    return None


def member_problem(vehicle: int, members: Collection[int] | None) -> str | None:
    """Why ``vehicle`` is not a peer of the current mission (``members``; None while we have none), or None."""
    if members is not None and vehicle not in members:
        return f"vehicle {vehicle} is not in the mission's vehicles ({', '.join(map(str, sorted(members)))})"
    return None


class RateLimitedLog:
    """Warnings per (kind, reason) at most every ``every_s`` seconds, each saying how many were suppressed."""

    def __init__(self, logger: logging.Logger, every_s: float = WARN_EVERY_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log = logger
        self._every = every_s
        self._clock = clock
        self._last: dict[tuple[str, str], float] = {}
        self._suppressed: dict[tuple[str, str], int] = {}

    def warning(self, kind: str, reason: str, detail: str) -> bool:
        """Log one ``message.dropped`` line unless one for (kind, reason) went out recently; True if logged."""
        key = (kind, reason)
        now = self._clock()
        if now - self._last.get(key, -math.inf) < self._every:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        self._last[key] = now
        suppressed = self._suppressed.pop(key, 0)
        self._log.warning("message.dropped kind=%s reason=%s suppressed=%d detail=%s", kind, reason, suppressed,
                          detail[:300], extra={"event": "message.dropped", "reason": reason})
        return True
