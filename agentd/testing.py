"""Helpers that ship with agentd, so tests of the daemon are fast, deterministic and bounded.

- :class:`FakeClock`: mission time that only moves when told to.
- :class:`MemoryHub`: a linked in-memory network; ``MemoryHub().transport(vehicle_id)``
  gives one endpoint with the same semantics as the Zenoh transport, plus
  drop/delay hooks and link cuts (``disconnect``, ``partition``, ``heal``).
- :func:`until`: poll a condition on the event loop with a deadline.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Literal, overload

from agentd.clock import FakeClock
from agentd.transport.memory import MemoryHub, MemoryTransport

__all__ = ["FakeClock", "MemoryHub", "MemoryTransport", "until"]


@overload
async def until(cond: Callable[[], object], timeout: float, *, every: float = ..., what: str = ...,
                fail: Literal[True] = ...) -> float: ...


@overload
async def until(cond: Callable[[], object], timeout: float, *, every: float = ..., what: str = ...,
                fail: Literal[False]) -> float | None: ...


async def until(cond: Callable[[], object], timeout: float, *, every: float = 0.01, what: str = "condition",
                fail: bool = True) -> float | None:
    """Wait until ``cond()`` is true; the seconds it took.

    After ``timeout`` seconds: AssertionError naming ``what``, or None with ``fail=False``
    (for a test that expects the condition never to hold).
    """
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            if fail:
                raise AssertionError(f"{what} not met within {timeout:g} s")
            return None
        await asyncio.sleep(every)
    return time.monotonic() - t0
