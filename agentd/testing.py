"""Fakes that ship with agentd, so tests of the daemon are fast and deterministic.

- :class:`FakeClock`: mission time that only moves when told to.
- :class:`MemoryHub`: a linked in-memory network; ``MemoryHub().transport(vehicle_id)``
  gives one endpoint with the same semantics as the Zenoh transport, plus
  drop/delay hooks and link cuts (``disconnect``, ``partition``, ``heal``).
"""

from agentd.clock import FakeClock
from agentd.transport.memory import MemoryHub, MemoryTransport

__all__ = ["FakeClock", "MemoryHub", "MemoryTransport"]
