"""Test support shipped with the package: a wire round trip, a small MAVLink client, a sitl process.

``wire`` packs a message as a given system/component would and decodes it
again, so sans-IO tests see exactly what a socket would deliver.
``MavClient`` is a minimal ground station on a UDP socket (pymavlink as a
codec, our own mission-protocol client side). ``SitlProcess`` starts
``python -m sitl.cli`` on 127.0.0.1 with its own ports and always stops it.
``wait_until`` polls a condition of a running fleet.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink

from sitl.fleet.launcher import die_with_parent, free_udp_ports

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout: float, every: float = 0.5) -> T:
    """Ask ``predicate`` every ``every`` s until it returns something true or ``timeout`` s pass; its last answer."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(every)
        value = predicate()
    return value

Address = tuple[str, int]


class _Frames:
    def __init__(self) -> None:
        self.frame = b""

    def write(self, data: bytes) -> None:
        self.frame = bytes(data)


def encode(msg: mavlink.MAVLink_message, system: int = 255, component: int = 190) -> bytes:
    """The MAVLink 2 frame of ``msg`` as sent by ``system``/``component``."""
    out = _Frames()
    mavlink.MAVLink(out, srcSystem=system, srcComponent=component).send(msg)
    return out.frame


def decode(data: bytes) -> list[mavlink.MAVLink_message]:
    """Every message in one datagram (bad frames come back as BAD_DATA)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(data) or []


def wire(msg: mavlink.MAVLink_message, system: int = 255, component: int = 190) -> mavlink.MAVLink_message:
    """``msg`` after a trip over the wire from ``system``/``component``."""
    (decoded,) = decode(encode(msg, system, component))
    return decoded


def _numbered(seq: int) -> Callable[[Any], bool]:
    return lambda m: bool(m.seq == seq)


class MavClient:
    """A minimal ground station: one UDP socket, pymavlink as codec, blocking waits with deadlines."""

    def __init__(self, *, bind_port: int = 0, vehicle: Address | None = None, system: int = 255,
                 component: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", bind_port))
        self.port = self.sock.getsockname()[1]
        self.vehicle = vehicle  # learned from the first datagram when None
        self.system, self.component = system, component
        self._out = _Frames()
        self._mav = mavlink.MAVLink(self._out, srcSystem=system, srcComponent=component)
        self.seen: list[mavlink.MAVLink_message] = []

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> MavClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        assert self.vehicle is not None, "no vehicle address yet"
        self._mav.send(msg)
        self.sock.sendto(self._out.frame, self.vehicle)

    def send_raw(self, data: bytes) -> None:
        assert self.vehicle is not None
        self.sock.sendto(data, self.vehicle)

    def recv(self, timeout: float) -> list[mavlink.MAVLink_message]:
        """Messages of one datagram, or [] after ``timeout`` seconds."""
        self.sock.settimeout(max(1e-3, timeout))
        try:
            data, addr = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        if self.vehicle is None:
            self.vehicle = addr
        msgs = [m for m in decode(data) if m.get_type() != "BAD_DATA"]
        self.seen.extend(msgs)
        return msgs

    def drain(self) -> list[mavlink.MAVLink_message]:
        """Every message already queued on the socket (does not wait)."""
        out: list[mavlink.MAVLink_message] = []
        self.sock.setblocking(False)
        try:
            while True:
                data, addr = self.sock.recvfrom(65536)
                if self.vehicle is None:
                    self.vehicle = addr
                out.extend(m for m in decode(data) if m.get_type() != "BAD_DATA")
        except BlockingIOError:
            pass
        finally:
            self.sock.setblocking(True)
        self.seen.extend(out)
        return out

    def wait(self, mtype: str | Iterable[str], timeout: float = 5.0,
             where: Callable[[Any], bool] = lambda m: True) -> Any:
        """The next message of ``mtype`` that satisfies ``where``; AssertionError after ``timeout``."""
        types = {mtype} if isinstance(mtype, str) else set(mtype)
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            for m in self.recv(left):
                if m.get_type() in types and where(m):
                    return m
        raise AssertionError(f"no {sorted(types)} within {timeout}s")

    def command(self, target: int, command: int, *params: float, timeout: float = 5.0) -> int:
        """Send COMMAND_LONG and return the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target, 1, command, 0, *p))
        return int(self.wait("COMMAND_ACK", timeout, lambda m: m.command == command).result)

    def upload(self, target: int, items: Sequence[mavlink.MAVLink_mission_item_int_message],
               timeout: float = 10.0) -> int:
        """Upload ``items`` the standard way; the final MISSION_ACK result."""
        self.send(mavlink.MAVLink_mission_count_message(target, 1, len(items), 0))
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), left)
            if m.get_type() == "MISSION_ACK":
                return int(m.type)
            self.send(items[m.seq])
        raise AssertionError("upload did not finish")

    def download(self, target: int, timeout: float = 10.0) -> list[Any]:
        """Download the vehicle's mission item by item (and ACK it)."""
        self.send(mavlink.MAVLink_mission_request_list_message(target, 1, 0))
        count = self.wait("MISSION_COUNT", timeout).count
        items = []
        for seq in range(count):
            self.send(mavlink.MAVLink_mission_request_int_message(target, 1, seq, 0))
            items.append(self.wait("MISSION_ITEM_INT", timeout, _numbered(seq)))
        self.send(mavlink.MAVLink_mission_ack_message(target, 1, mavlink.MAV_MISSION_ACCEPTED, 0))
        return items


class SitlProcess:
    """``python -m sitl.cli --id N …`` on 127.0.0.1 with chosen ports; stopped (SIGTERM, then kill) on exit."""

    def __init__(self, vehicle_id: int, *extra: str, port: int | None = None, onboard_port: int | None = None,
                 log_path: str | None = None) -> None:
        self.vehicle_id = vehicle_id
        self.port, self.onboard_port = (port, onboard_port) if port and onboard_port else free_udp_ports(2)
        self.argv = [sys.executable, "-m", "sitl.cli", "--id", str(vehicle_id), "--port", str(self.port),
                     "--onboard-port", str(self.onboard_port), *extra]
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def address(self) -> Address:
        return ("127.0.0.1", self.port)

    def __enter__(self) -> SitlProcess:
        log = open(self.log_path, "wb") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.DEVNULL, stderr=log,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=die_with_parent())
        return self

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, wait, kill if it will not go; the exit code."""
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                return self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        return self.proc.wait(timeout)

    def __exit__(self, *exc: object) -> None:
        self.stop()
