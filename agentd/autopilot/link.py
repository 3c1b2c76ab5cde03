"""The one module that owns the MAVLink UDP socket: an asyncio datagram pump.

It moves bytes and nothing else: every received datagram goes to the callback
unparsed, ``send`` writes one datagram. URLs follow pymavlink's spelling:

- ``udpin:HOST:PORT`` (or ``udp:HOST:PORT``): listen on HOST:PORT; the vehicle's
  address is learned from its first datagram (PX4 SITL style: the vehicle sends
  telemetry to a known port and listens elsewhere). Until then nothing can be
  sent and ``send`` returns False.
- ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port; we speak first
  (our heartbeat), for a vehicle that waits to be contacted.

``default_url(vehicle_id)`` is ``udpin:127.0.0.1:(14540 + id)``, the port the
vehicle stand-in ``sitl --id N`` sends to.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from agentd.autopilot.errors import LinkError

log = logging.getLogger("agentd.autopilot.link")

COMPANION_PORT_BASE = 14540  # agentd listens here + vehicle id (PX4's offboard API port)
VEHICLE_PORT_BASE = 14580  # sitl --id N listens here + N

Address = tuple[str, int]


@dataclass(frozen=True, kw_only=True)
class Endpoint:
    """A parsed MAVLink URL: listen (``in``) or connect (``out``) at host:port."""

    mode: Literal["in", "out"]
    host: str
    port: int

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("the host is empty")
        if not 0 <= self.port <= 65535 or (self.mode == "out" and self.port == 0):
            raise ValueError(f"port {self.port} is out of range")

    def __str__(self) -> str:
        return f"udp{self.mode}:{self.host}:{self.port}"


def default_url(vehicle_id: int) -> str:
    """The MAVLink URL agentd uses for vehicle ``vehicle_id`` unless told otherwise."""
    port = COMPANION_PORT_BASE + vehicle_id
    if not 0 < port <= 65535:
        raise ValueError(f"vehicle id {vehicle_id} gives no valid port")
    return f"udpin:127.0.0.1:{port}"


def parse_url(url: str) -> Endpoint:
    """``udpin:``/``udp:``/``udpout:`` HOST:PORT as an Endpoint; LinkError says what is wrong."""
    scheme, sep, rest = url.partition(":")
    modes = {"udpin": "in", "udp": "in", "udpout": "out"}
    if not sep or scheme not in modes:
        raise LinkError(f"MAVLink URL {url!r}: expected udpin:HOST:PORT, udp:HOST:PORT or udpout:HOST:PORT")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not port_text.isdigit():
        raise LinkError(f"MAVLink URL {url!r}: expected HOST:PORT after {scheme}:")
    try:
        return Endpoint(mode=modes[scheme], host=host, port=int(port_text))  # type: ignore[arg-type]
    except ValueError as exc:
        raise LinkError(f"MAVLink URL {url!r}: {exc}") from None


class UdpLink(asyncio.DatagramProtocol):
    """A UDP socket pumped by asyncio; see the module docstring."""

    def __init__(self, endpoint: Endpoint, on_datagram: Callable[[bytes, Address], None]) -> None:
        self.endpoint = endpoint
        self._on_datagram = on_datagram
        self._transport: asyncio.DatagramTransport | None = None
        self.peer: Address | None = (endpoint.host, endpoint.port) if endpoint.mode == "out" else None
        self.counters = {"datagrams_in": 0, "datagrams_out": 0, "send_errors": 0, "unsent_no_peer": 0}

    @classmethod
    async def open(cls, endpoint: Endpoint, on_datagram: Callable[[bytes, Address], None]) -> UdpLink:
        """Bind (``in``) or connect (``out``) the socket; LinkError if the OS refuses."""
        loop = asyncio.get_running_loop()
        link = cls(endpoint, on_datagram)
        try:
            if endpoint.mode == "in":
                await loop.create_datagram_endpoint(lambda: link, local_addr=(endpoint.host, endpoint.port))
            else:
                await loop.create_datagram_endpoint(lambda: link, remote_addr=(endpoint.host, endpoint.port))
        except OSError as exc:
            raise LinkError(f"cannot open {endpoint}: {exc.strerror or exc}") from None
        return link

    @property
    def local_address(self) -> Address:
        """Where our socket is bound (useful with port 0)."""
        assert self._transport is not None
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    def set_peer(self, address: Address) -> None:
        """Send to ``address`` from now on (``in`` mode: the vehicle moved, e.g. it restarted)."""
        if self.endpoint.mode == "in":
            self.peer = address

    def send(self, data: bytes) -> bool:
        """Send one datagram to the vehicle; False if there is nowhere to send it yet."""
        if self._transport is None or self._transport.is_closing():
            self.counters["send_errors"] += 1
            return False
        if self.peer is None:
            self.counters["unsent_no_peer"] += 1
            return False
        if self.endpoint.mode == "out":
            self._transport.sendto(data)
        else:
            self._transport.sendto(data, self.peer)
        self.counters["datagrams_out"] += 1
        return True

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()

    # -- asyncio.DatagramProtocol --------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.counters["datagrams_in"] += 1
        if self.peer is None:
            self.peer = (addr[0], addr[1])
            log.info("mavlink.peer_learned address=%s:%d", addr[0], addr[1])
        self._on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable and friends: the vehicle is not there (yet); keep going.
        self.counters["send_errors"] += 1
        log.debug("mavlink.socket_error error=%s", exc)
