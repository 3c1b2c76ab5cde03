"""Transports for the fleet network: the interface, key space, in-memory and Zenoh implementations.

``agentd.transport.zenoh_transport`` is imported lazily (it loads the Zenoh
native library); everything else here is pure Python.
"""

from agentd.transport.base import Closeable, Declaration, Transport, TransportError
from agentd.transport.keys import KeyInfo, Keys, check_keyexpr, intersects, is_concrete
from agentd.transport.memory import MemoryHub, MemoryTransport

__all__ = [
    "Closeable", "Declaration", "KeyInfo", "Keys", "MemoryHub", "MemoryTransport", "Transport", "TransportError",
    "check_keyexpr", "intersects", "is_concrete",
]
