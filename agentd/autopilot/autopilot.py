"""``Autopilot``: the async face of one MAVLink vehicle, as the daemon sees it.

A thin pump around the sans-IO pieces: datagrams from ``UdpLink`` go through the
``Codec``; telemetry is folded into a ``Telemetry`` snapshot; mission messages
feed the active ``MissionUpload``/``MissionDownload``; COMMAND_ACKs feed their
``CommandTransaction``. Each async operation starts a machine, sends what it
says, and sleeps until the vehicle answers or the machine's deadline passes.

Only standard common-dialect messages and commands are used, so the same code
flies the ``sitl`` stand-in, PX4 or ArduPilot. Where autopilots differ (custom
modes, item 0 being home on ArduPilot, what starting a mission takes) the
vehicle's ``Dialect`` decides; it is chosen from HEARTBEAT.autopilot when the
vehicle is found (``dialects/``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from agentd.autopilot import inbound, procedures
from agentd.autopilot.codec import MAV_COMP_ID_AUTOPILOT1, MAV_COMP_ID_ONBOARD_COMPUTER, Codec, action_to_message
from agentd.autopilot.command_client import Cmd, CommandTransaction
from agentd.autopilot.dialects import Dialect
from agentd.autopilot.errors import AutopilotError, CommandError, MissionTransferError
from agentd.autopilot.inbound import MAV_AUTOPILOT_INVALID, MAV_TYPE_ONBOARD_CONTROLLER
from agentd.autopilot.items import MissionItem, mission_difference
from agentd.autopilot.link import Address, UdpLink, parse_url
from agentd.autopilot.mission_client import MissionDownload, MissionUpload
from agentd.autopilot.modes import Flavour, Intent
from agentd.autopilot.telemetry import Telemetry
from agentd.model.mission import GeoOrigin

log = logging.getLogger("agentd.autopilot")

MAV_STATE_ACTIVE = 4


def companion_system_id(vehicle_id: int) -> int:
    """Our MAVLink system id on vehicle ``vehicle_id``: the vehicle's own (one vehicle, one system id)."""
    if not 1 <= vehicle_id <= 255:
        raise ValueError(f"vehicle id {vehicle_id} is not a MAVLink system id (1..255)")
    return vehicle_id


class Autopilot:
    """One vehicle over MAVLink 2 / UDP; see the module docstring and docs/AUTOPILOT.md."""

    def __init__(
        self,
        url: str,
        *,
        origin: GeoOrigin,
        source_system: int,
        source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int | None = None,
        target_component: int = MAV_COMP_ID_AUTOPILOT1,
        fuel_capacity: float = 100.0,
        takeoff_altitude_m: float = 30.0,
        takeoff_timeout: float = 30.0,
        heartbeat_period: float = 1.0,
        link_timeout: float = 3.0,
        command_timeout: float = 1.0,
        command_retries: int = 3,
    ) -> None:
        self.endpoint = parse_url(url)
        self.origin = origin
        self.codec = Codec(source_system=source_system, source_component=source_component)
        self.target_system = target_system
        self.target_component = target_component
        self.fuel_capacity = fuel_capacity
        self.takeoff_altitude_m = takeoff_altitude_m
        self.takeoff_timeout = takeoff_timeout
        self.heartbeat_period = heartbeat_period
        self.link_timeout = link_timeout
        self.command_timeout = command_timeout
        self.command_retries = command_retries
        self.telemetry = Telemetry()
        self.dialect: Dialect | None = None  # the vehicle's conventions, from its HEARTBEAT
        self.vehicle_type: int | None = None
        self.uploaded: tuple[MissionItem, ...] | None = None  # what the vehicle holds, as we numbered it
        self.last_statustext: tuple[float, str] = (-math.inf, "")  # (receive time, text) of the latest STATUSTEXT
        self._start_from: int | None = None  # where start_mission begins after a fresh upload
        self._link: UdpLink | None = None
        self._heartbeat_task: asyncio.Task[None] | None = None
        self._connected = asyncio.Event()
        self._transfer: MissionUpload | MissionDownload | None = None
        self._transfer_lock = asyncio.Lock()
        self._transfer_wake = asyncio.Event()
        self._commands: dict[int, tuple[CommandTransaction, asyncio.Event]] = {}
        self._command_locks: dict[int, asyncio.Lock] = {}
        self._waiters: list[tuple[Callable[[Telemetry], bool], asyncio.Future[None]]] = []
        self._reached_cbs: list[Callable[[int], None]] = []
        self._telemetry_cbs: list[Callable[[Telemetry], None]] = []
        self._closed = False
        self._heartbeat = mavlink.MAVLink_heartbeat_message(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                                            0, 0, MAV_STATE_ACTIVE, 3)
        self._counters = {k: 0 for k in ("retries", "timeouts", "nacks", "duplicates", "malformed", "foreign",
                                         "legacy_requests", "callback_errors")}

    # -- properties -----------------------------------------------------------------------

    @property
    def flavour(self) -> Flavour | None:
        """Which autopilot convention the vehicle follows (None until its first HEARTBEAT)."""
        return Flavour(self.dialect.name) if self.dialect is not None else None

    @property
    def seq_offset(self) -> int:
        """How far the vehicle's item numbers are from ours (1 on ArduPilot, where item 0 is home)."""
        return self.dialect.seq_offset if self.dialect is not None else 0

    @property
    def link_ok(self) -> bool:
        """True while the vehicle's last HEARTBEAT is at most ``link_timeout`` seconds old."""
        last = self.telemetry.last_heartbeat
        return last is not None and self._now() - last <= self.link_timeout

    @property
    def counters(self) -> dict[str, int]:
        """Retries, timeouts, NACKs, malformed datagrams and friends, plus the socket's counters."""
        link = self._link.counters if self._link is not None else {}
        return {**self._counters, **link}

    @property
    def local_address(self) -> Address:
        """Where our UDP socket is bound."""
        if self._link is None:
            raise AutopilotError("not connected")
        return self._link.local_address

    @property
    def vehicle_address(self) -> Address | None:
        """Where we send to: learned from the vehicle's datagrams (udpin) or configured (udpout)."""
        return self._link.peer if self._link is not None else None

    def on_reached(self, cb: Callable[[int], None]) -> None:
        """Call ``cb(seq)`` (on the loop) for each MISSION_ITEM_REACHED, in our numbering."""
        self._reached_cbs.append(cb)

    def on_telemetry(self, cb: Callable[[Telemetry], None]) -> None:
        """Call ``cb(snapshot)`` (on the loop) whenever the telemetry changes."""
        self._telemetry_cbs.append(cb)

    # -- connection -----------------------------------------------------------------------

    async def open(self) -> None:
        """Open the UDP socket and start our 1 Hz HEARTBEAT (``connect`` does this first)."""
        if self._closed:
            raise AutopilotError("the autopilot link is closed")
        if self._link is None:
            self._link = await UdpLink.open(self.endpoint, lambda data, addr: inbound.receive(self, data, addr))
            self._heartbeat_task = asyncio.create_task(self._heartbeat_loop(), name="mavlink-heartbeat")

    async def connect(self, timeout: float) -> None:
        """Open the link, start our heartbeat and wait for the autopilot's HEARTBEAT."""
        await self.open()
        try:
            async with asyncio.timeout(timeout):
                await self._connected.wait()
        except TimeoutError:
            who = f"system {self.target_system}" if self.target_system is not None else "any system"
            raise AutopilotError(f"no HEARTBEAT from {who} component {self.target_component} "
                                 f"within {timeout:g} s on {self.endpoint}") from None
        self.send(self._heartbeat)  # introduce ourselves now rather than at the next beat
        log.info("autopilot.connected system=%s dialect=%s", self.target_system, procedures.dialect(self).name)
        procedures.request_streams(self)

    async def close(self) -> None:
        """Stop the heartbeat, abandon pending operations (they raise AutopilotError) and close the socket."""
        if self._closed:
            return
        self._closed = True
        if self._heartbeat_task is not None:
            self._heartbeat_task.cancel()
            await asyncio.gather(self._heartbeat_task, return_exceptions=True)
        now = self._now()
        if self._transfer is not None:
            self.emit(self._transfer.cancel(now))
            self._transfer_wake.set()
        for machine, wake in list(self._commands.values()):
            machine.cancel(now)
            wake.set()
        for _, fut in self._waiters:
            if not fut.done():
                fut.set_exception(AutopilotError("the autopilot link was closed"))
        await asyncio.sleep(0)  # let the abandoned operations see it before the socket goes
        if self._link is not None:
            self._link.close()

    # -- missions -------------------------------------------------------------------------

    async def upload_mission(
        self, items: Sequence[MissionItem], *, timeout: float = 1.5, retries: int = 5, verify: bool = False
    ) -> None:
        """Upload ``items`` (seq 0..n-1); MissionTransferError names what failed. ``verify`` downloads it back."""
        self._require_connected()
        wire = procedures.to_vehicle_numbering(self, items)
        machine = MissionUpload(wire, timeout=timeout, retries=retries)
        self.uploaded = None  # unknown until the vehicle accepts (ensure_mission must not skip a retry)
        await self._run_transfer(machine)
        self.uploaded = tuple(items)
        self._start_from = 0
        self.telemetry = replace(self.telemetry, last_reached=None)
        log.info("mission.uploaded items=%d system=%s", len(items), self.target_system)
        if verify:
            held = await self.download_mission(timeout=timeout, retries=retries)
            diff = mission_difference(items, held)
            if diff is not None:
                self.uploaded = None
                raise MissionTransferError(f"mission verification failed: {diff}")

    async def ensure_mission(self, items: Sequence[MissionItem], **kw: Any) -> bool:
        """Upload ``items`` only if they differ from what we last uploaded; True if an upload happened."""
        if self.uploaded is not None and mission_difference(self.uploaded, items) is None:
            return False
        await self.upload_mission(items, **kw)
        return True

    async def download_mission(self, *, timeout: float = 1.5, retries: int = 5) -> list[MissionItem]:
        """The mission the vehicle holds, in our numbering (seq 0 = first item)."""
        self._require_connected()
        machine = MissionDownload(timeout=timeout, retries=retries)
        await self._run_transfer(machine)
        return procedures.from_vehicle_numbering(self, machine.items)

    async def _run_transfer(self, machine: MissionUpload | MissionDownload) -> None:
        async with self._transfer_lock:
            self._transfer = machine
            try:
                await self._drive(machine, self._transfer_wake, lambda: self.emit(machine.start(self._now())))
            finally:
                self._transfer = None
                for key in ("retries", "timeouts", "duplicates", "nacks"):
                    self._counters[key] += getattr(machine.stats, key)
        if machine.state.name == "FAILED":
            way = "to" if isinstance(machine, MissionUpload) else "from"
            raise MissionTransferError(f"{machine.NAME} {way} system {self.target_system} failed: {machine.failure}",
                                       result=machine.result)

    # -- commands -------------------------------------------------------------------------

    async def command(self, command: int, *params: float | None, timeout: float | None = None,
                      retries: int | None = None) -> None:
        """Send COMMAND_LONG and wait for COMMAND_ACK ACCEPTED; CommandError otherwise."""
        self._require_connected()
        lock = self._command_locks.setdefault(command, asyncio.Lock())
        async with lock:
            machine = CommandTransaction(
                command, params,
                timeout=timeout if timeout is not None else self.command_timeout,
                retries=retries if retries is not None else self.command_retries,
            )
            wake = asyncio.Event()
            self._commands[command] = (machine, wake)
            sent_at = self._now()
            try:
                await self._drive(machine, wake, lambda: self.emit(machine.start(self._now())))
            finally:
                del self._commands[command]
                self._counters["retries"] += machine.resends
                self._counters["timeouts"] += machine.timeouts
        if machine.state.name == "FAILED":
            why = machine.failure or "command failed"
            if machine.result is not None:
                self._counters["nacks"] += 1
                said_at, text = self.last_statustext
                if said_at >= sent_at and text:  # autopilots explain a refusal in a STATUSTEXT
                    why += f" (vehicle says: {text})"
            raise CommandError(why, command=command, result=machine.result)

    async def start_mission(self, seq: int | None = None) -> None:
        """Arm if needed, take off if on the ground, and run the mission.

        It starts from item ``seq``; by default from item 0 after an upload, and
        otherwise from the vehicle's current item (resuming after ``hold``).
        """
        self._require_connected()
        if seq is None:
            seq = self._start_from if self._start_from is not None else (self.telemetry.mission_current or 0)
        self.telemetry = replace(self.telemetry, last_reached=None)  # a re-run reports the same items again
        await procedures.start_mission(self, seq)
        self._start_from = None

    async def hold(self) -> None:
        """Stop and loiter where the vehicle is (resume with ``start_mission``)."""
        self._require_connected()
        await procedures.hold(self)

    async def return_to_launch(self) -> None:
        """Fly home (MAV_CMD_NAV_RETURN_TO_LAUNCH; the RTL mode if that command is unsupported)."""
        self._require_connected()
        await procedures.command_or_mode(self, Intent.RTL, Cmd.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    async def land(self) -> None:
        """Land where the vehicle is (MAV_CMD_NAV_LAND; the LAND mode if that command is unsupported)."""
        self._require_connected()
        await procedures.command_or_mode(self, Intent.LAND, Cmd.MAV_CMD_NAV_LAND, 0, 0, 0, None, None, None, 0)

    async def set_current(self, seq: int) -> None:
        """Make item ``seq`` (our numbering) the one the vehicle flies to next."""
        self._require_connected()
        await procedures.set_current(self, seq)

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout: float) -> Telemetry:
        """Wait until ``predicate(telemetry)`` holds; AutopilotError after ``timeout`` seconds."""
        if predicate(self.telemetry):
            return self.telemetry
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (predicate, fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(timeout):
                await fut
        except TimeoutError:
            raise AutopilotError(f"telemetry condition not met within {timeout:g} s "
                                 f"(mode {self.telemetry.mode}, alt {self.telemetry.alt})") from None
        finally:
            self._waiters.remove(entry)
        return self.telemetry

    # -- the pump -------------------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic()  # the clock of the loop's timers too; usable outside the loop

    def _require_connected(self) -> None:
        if self._closed:
            raise AutopilotError("the autopilot link is closed")
        if not self._connected.is_set():
            raise AutopilotError("not connected: call connect() first")

    async def _drive(self, machine: Any, wake: asyncio.Event, start: Callable[[], None]) -> None:
        """Run ``machine`` to DONE or FAILED: send, then sleep until an answer or its deadline."""
        try:
            start()
            while not machine.finished:
                wake.clear()
                delay = max(0.0, machine.deadline - self._now())
                try:
                    async with asyncio.timeout(delay):
                        await wake.wait()
                except TimeoutError:
                    pass
                if not machine.finished:
                    self.emit(machine.poll(self._now()))
        except asyncio.CancelledError:
            self.emit(machine.cancel(self._now()))
            raise

    def emit(self, actions: Sequence[Any]) -> None:
        """Send the messages a machine asked for."""
        assert self.target_system is not None
        for action in actions:
            self.send(action_to_message(action, self.target_system, self.target_component))

    def send(self, msg: mavlink.MAVLink_message) -> bool:
        """Encode and send one message to the vehicle; False if the link cannot send (yet, or any more)."""
        if self._link is None:
            return False
        return self._link.send(self.codec.encode(msg))

    async def _heartbeat_loop(self) -> None:
        while True:
            self.send(self._heartbeat)
            await asyncio.sleep(self.heartbeat_period)
