"""The fleet clock: one shared notion of mission time, injected everywhere.

Mission time is ``speedup × (wall − epoch)`` seconds, where ``epoch`` is the
wall-clock instant (UNIX seconds) at which the mission clock reads 0. Every
process of a fleet (each ``sitl`` and each ``agentd``) is given the same epoch
and speedup, so they agree on time and on decision-epoch numbers without
exchanging messages. On a real vehicle the wall clock is GPS-disciplined UTC and
the speedup is 1.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol


class Clock(Protocol):
    """Anything that tells mission time in seconds and how fast it runs."""

    def now(self) -> float: ...

    @property
    def speedup(self) -> float: ...

    def wall_delay(self, mission_seconds: float) -> float:
        """Wall-clock seconds that ``mission_seconds`` of mission time take."""
        ...


@dataclass(frozen=True)
class FleetClock:
    """The real clock: mission time from the wall clock, an epoch and a speedup."""

    epoch: float
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.epoch)):
            raise ValueError(f"clock epoch must be finite, got {self.epoch}")
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be a finite number > 0, got {self.speedup}")

    def now(self) -> float:
        return (time.time() - self.epoch) * self.speedup

    def wall_delay(self, mission_seconds: float) -> float:
        return max(0.0, mission_seconds) / self.speedup

    def loop_time_at(self, mission_time: float, loop_now: float) -> float:
        """The event-loop time (``loop.time()`` base) at which mission time reaches ``mission_time``."""
        return loop_now + (mission_time - self.now()) / self.speedup


class FakeClock:
    """A clock that only moves when told to (tests, batch simulation)."""

    def __init__(self, start: float = 0.0, speedup: float = 1.0) -> None:
        self._t = float(start)
        self._speedup = float(speedup)

    @property
    def speedup(self) -> float:
        return self._speedup

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> None:
        if seconds < 0 or not math.isfinite(seconds):
            raise ValueError(f"cannot advance a clock by {seconds}")
        self._t += seconds

    def wall_delay(self, mission_seconds: float) -> float:
        return max(0.0, mission_seconds) / self._speedup
