"""When the daemon collects its garbage: between epochs, never in the middle of a reaction.

CPython's cyclic collector runs whenever allocations cross a threshold, on
whatever is executing at that instant. In a daemon of a 16-vehicle fleet a
second-generation pass over the ~50 000 objects the imports and the mission
leave took 30-280 ms, and it landed inside intentions whose budgets are 20 ms:
a ``timing.assumption_violated`` the intention did not cause. So, once the
daemon is up, the objects that live as long as it does are frozen out of the
collector's reach (``gc.freeze``), automatic collection is turned off, and
``Collector.run`` collects the young generations at the middle of every epoch
(the reaction to the epoch tick is long over, the next is half an epoch
away) and everything every ``FULL_EVERY`` passes. Reference counting still frees
everything that is not in a cycle at once; only cyclic garbage waits, for at
most one epoch. ``close`` gives the process its automatic collector back (the
in-process tests run agents inside pytest).
"""

from __future__ import annotations

import gc
import time

FULL_EVERY = 30  # passes between two full collections (one a minute at a 2 s epoch)


class Collector:
    """The daemon's garbage-collection policy: frozen long-lived objects, collections at chosen instants."""

    def __init__(self) -> None:
        self.passes = 0
        self.max_ms = 0.0
        self.last_ms = 0.0
        self._was_enabled: bool | None = None

    def take_over(self) -> None:
        """Freeze what exists now (modules, mission, tables) and stop automatic collection."""
        if self._was_enabled is not None:
            return
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()

    def run(self) -> float:
        """One scheduled pass (young generations, or all of them every ``FULL_EVERY``); its milliseconds."""
        t0 = time.perf_counter()
        gc.collect(2 if self.passes % FULL_EVERY == FULL_EVERY - 1 else 1)
        self.passes += 1
        self.last_ms = (time.perf_counter() - t0) * 1000.0
        self.max_ms = max(self.max_ms, self.last_ms)
        return self.last_ms

    def close(self) -> None:
        """Give the process back its automatic collector, as it was before ``take_over``."""
        if self._was_enabled is None:
            return
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self._was_enabled = None

    def snapshot(self) -> dict[str, float | int]:
        return {"passes": self.passes, "max_ms": round(self.max_ms, 3), "last_ms": round(self.last_ms, 3),
                "automatic": gc.isenabled()}
