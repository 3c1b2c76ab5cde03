"""The async Autopilot over real UDP on 127.0.0.1, against a small scripted fake vehicle."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agentd.autopilot import (
    Autopilot,
    AutopilotError,
    CommandError,
    MissionTransferError,
    itinerary_to_items,
)
from agentd.model.mission import GeoOrigin

ORIGIN = GeoOrigin(lat=40.85, lon=14.27, alt=100.0)
PX4, ARDUPILOT = mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
LOITER = 4 << 16 | 3 << 24
ACCEPTED, UNSUPPORTED, DENIED = 0, 3, 2


class FakeVehicle(asyncio.DatagramProtocol):
    """A scripted vehicle: the mission and command protocols by the book, flight by decree."""

    def __init__(self, *, sysid: int = 7, autopilot: int = PX4, drop_counts: int = 0, nack: int | None = None,
                 mute_missions: bool = False, unsupported: tuple[int, ...] = (), refuse: int | None = None,
                 legacy: bool = False, tamper: bool = False, mute_commands: bool = False) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.autopilot, self.drop_counts, self.nack = autopilot, drop_counts, nack
        self.mute_missions, self.unsupported, self.refuse = mute_missions, unsupported, refuse
        self.legacy, self.tamper, self.mute_commands = legacy, tamper, mute_commands
        self.peer: tuple[str, int] | None = None
        self.transport: Any = None
        self.mission: list[Any] = []
        self.incoming: list[Any] = []
        self.count = 0
        self.commands: list[tuple[int, tuple[float, ...]]] = []
        self.received: list[Any] = []
        self.armed, self.custom_mode, self.landed, self.alt = False, LOITER if autopilot == PX4 else 5, 1, 0.0
        self.beating = True
        self._tasks: list[asyncio.Task[None]] = []

    @classmethod
    async def start(cls, companion: tuple[str, int] | None = None, **kw: Any) -> FakeVehicle:
        v = cls(**kw)
        await asyncio.get_running_loop().create_datagram_endpoint(lambda: v, local_addr=("127.0.0.1", 0))
        v.peer = companion
        v._tasks.append(asyncio.create_task(v._beat()))
        return v

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.get_extra_info("sockname")[:2]

    def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        self.transport.close()

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.transport.sendto(msg.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256

    async def _beat(self) -> None:
        while True:
            if self.beating:
                base = 1 | (128 if self.armed else 0)
                self.send(mavlink.MAVLink_heartbeat_message(2, self.autopilot, base, self.custom_mode, 4, 3))
                self.send(mavlink.MAVLink_extended_sys_state_message(0, self.landed))
                self.send(mavlink.MAVLink_global_position_int_message(
                    0, 408500000, 142700000, int((ORIGIN.alt + self.alt) * 1000), int(self.alt * 1000), 0, 0, 0, 0))
            await asyncio.sleep(0.05)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        for m in self.mav.parse_buffer(data) or []:
            self.received.append(m)
            getattr(self, "on_" + m.get_type(), lambda m: None)(m)

    def on_MISSION_COUNT(self, m: Any) -> None:
        if self.mute_missions:
            return
        if self.drop_counts:  # as if the datagram had been lost
            self.drop_counts -= 1
            return
        if self.nack is not None:
            return self.send(mavlink.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(), self.nack, 0))
        self.count, self.incoming = m.count, []
        self._next(m)

    def on_MISSION_ITEM_INT(self, m: Any) -> None:
        if m.seq == len(self.incoming):
            self.incoming.append(m)
        self._next(m)

    def _next(self, m: Any) -> None:
        src = m.get_srcSystem(), m.get_srcComponent()
        if len(self.incoming) < self.count:
            request = mavlink.MAVLink_mission_request_message if self.legacy else mavlink.MAVLink_mission_request_int_message
            return self.send(request(*src, len(self.incoming), 0))
        self.mission = self.incoming
        self.send(mavlink.MAVLink_mission_ack_message(*src, 0, 0))

    def on_MISSION_REQUEST_LIST(self, m: Any) -> None:
        self.send(mavlink.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), len(self.mission), 0))

    def on_MISSION_REQUEST_INT(self, m: Any) -> None:
        i = self.mission[m.seq]
        self.send(mavlink.MAVLink_mission_item_int_message(
            m.get_srcSystem(), m.get_srcComponent(), i.seq, i.frame, i.command, 0, i.autocontinue,
            i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z + (5 if self.tamper else 0), 0))

    def on_COMMAND_LONG(self, m: Any) -> None:
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        if m.confirmation == 0:  # first transmissions only: a resend on a slow machine is not a new command
            self.commands.append((m.command, p))
        if self.mute_commands:
            return
        result = UNSUPPORTED if m.command in self.unsupported else (self.refuse or ACCEPTED)
        if result == DENIED:
            self.send(mavlink.MAVLink_statustext_message(4, b"Denied: not today", 0, 0))
        self.send(mavlink.MAVLink_command_ack_message(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        if result != ACCEPTED:
            return
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 == 1
        elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.landed, self.alt = 3, 2.0
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(m.param2) << 16 | int(m.param3) << 24 if self.autopilot == PX4 else int(m.param2)
        elif m.command == mavlink.MAV_CMD_MISSION_START:
            self._tasks.append(asyncio.create_task(self._fly(int(m.param1))))
        elif m.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            self.send(mavlink.MAVLink_mission_current_message(int(m.param1), len(self.mission), 2, 1))

    async def _fly(self, first: int) -> None:
        for seq in range(first, len(self.mission)):
            await asyncio.sleep(0.02)
            self.send(mavlink.MAVLink_mission_current_message(seq, len(self.mission), 2, 1))
            self.send(mavlink.MAVLink_mission_item_reached_message(seq))


def run(body: Callable[..., Awaitable[None]], **vehicle: Any) -> None:
    """Run ``body(ap, vehicle)`` with a connected Autopilot and a fake vehicle; always cleans up."""

    async def main() -> None:
        ap = Autopilot("udpin:127.0.0.1:0", origin=ORIGIN, source_system=vehicle.get("sysid", 7),
                       command_timeout=1.0, command_retries=2)
        await ap.open()
        v = await FakeVehicle.start(companion=ap.local_address, **vehicle)
        try:
            await ap.connect(timeout=2.0)
            await body(ap, v)
        finally:
            await ap.close()
            v.close()

    asyncio.run(asyncio.wait_for(main(), 20))


WAYPOINTS = [((100.0, 0.0), 0.0), ((100.0, 100.0), 2.0), ((0.0, 100.0), 0.0)]
ITEMS = itinerary_to_items(WAYPOINTS, origin=ORIGIN, altitude_m=30.0)


def test_px4_upload_with_a_lost_count_verify_start_reach_and_rtl() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        assert ap.target_system == 7 and ap.flavour.value == "px4"
        await ap.upload_mission(ITEMS, timeout=0.1, retries=3, verify=True)
        assert ap.counters["retries"] >= 1 and ap.counters["timeouts"] >= 1
        assert [m.seq for m in v.mission] == [0, 1, 2] and v.mission[1].param1 == 2.0
        reached: list[int] = []
        ap.on_reached(reached.append)
        await ap.start_mission()
        await ap.wait_for(lambda t: t.last_reached == 2, timeout=2.0)
        assert reached == [0, 1, 2]
        await ap.return_to_launch()
        cmds = [c for c, _ in v.commands]
        assert cmds == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                        mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH]
        takeoff = v.commands[1][1]
        assert takeoff[6] == pytest.approx(ORIGIN.alt + 30.0)  # PX4: AMSL
        beats = [m for m in v.received if m.get_type() == "HEARTBEAT"]
        assert beats and beats[0].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert (beats[0].get_srcSystem(), beats[0].get_srcComponent()) == (7, 191)
        assert all(m.get_type() != "MISSION_COUNT" or m.target_system == 7 for m in v.received)
        assert ap.link_ok and ap.telemetry.mode == "AUTO.LOITER"

    run(body, drop_counts=1)


def test_upload_nack_raises_naming_the_result() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        with pytest.raises(MissionTransferError, match="MAV_MISSION_NO_SPACE") as err:
            await ap.upload_mission(ITEMS, timeout=1.0, retries=2)
        assert err.value.result == "MAV_MISSION_NO_SPACE" and ap.counters["nacks"] == 1
        assert ap.uploaded is None
        v.nack = None
        assert await ap.ensure_mission(ITEMS, timeout=1.0)  # the failed plan is retried, not skipped

    run(body, nack=mavlink.MAV_MISSION_NO_SPACE)


def test_a_mute_vehicle_makes_the_upload_fail_after_its_retries_not_hang() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        t0 = time.monotonic()
        with pytest.raises(MissionTransferError, match="no MISSION_REQUEST for MISSION_COUNT after 2 retries"):
            await ap.upload_mission(ITEMS, timeout=0.1, retries=2)
        assert 0.25 <= time.monotonic() - t0 < 1.0
        await asyncio.sleep(0.05)  # let the last datagram arrive
        counts = [m for m in v.received if m.get_type() == "MISSION_COUNT"]
        acks = [m for m in v.received if m.get_type() == "MISSION_ACK"]
        assert len(counts) == 3 and acks[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED

    run(body, mute_missions=True)


def test_ensure_mission_uploads_only_a_changed_plan() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        assert await ap.ensure_mission(ITEMS, timeout=1.0)
        assert not await ap.ensure_mission(list(ITEMS), timeout=1.0)
        changed = itinerary_to_items(WAYPOINTS[:2], origin=ORIGIN, altitude_m=30.0)
        assert await ap.ensure_mission(changed, timeout=1.0)
        assert sum(m.get_type() == "MISSION_COUNT" for m in v.received) == 2 and len(v.mission) == 2

    run(body)


def test_ardupilot_gets_a_home_item_guided_arming_relative_takeoff_and_auto() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        assert ap.flavour.value == "ardupilot" and ap.seq_offset == 1
        await ap.upload_mission(ITEMS, timeout=1.0)
        assert len(v.mission) == 4 and v.mission[0].frame == 0  # home placeholder
        assert [m.x for m in v.mission[1:]] == [it.x for it in ITEMS]
        assert await ap.download_mission(timeout=1.0) == ITEMS
        reached: list[int] = []
        ap.on_reached(reached.append)
        await ap.start_mission()
        await ap.wait_for(lambda t: t.last_reached == 2, timeout=2.0)
        assert reached == [0, 1, 2]
        modes = [int(p[1]) for c, p in v.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
        assert modes == [4, 3]  # copter GUIDED to arm, then AUTO
        takeoff = next(p for c, p in v.commands if c == mavlink.MAV_CMD_NAV_TAKEOFF)
        assert takeoff[6] == 30.0  # ArduPilot: above home
        start = next(p for c, p in v.commands if c == mavlink.MAV_CMD_MISSION_START)
        assert start[:2] == (1.0, 3.0)
        await ap.set_current(1)
        assert v.commands[-1] == (mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, (2.0, 0, 0, 0, 0, 0, 0))
        await ap.hold()
        assert v.commands[-1][0] == mavlink.MAV_CMD_DO_SET_MODE and v.commands[-1][1][1] == 5.0  # LOITER

    run(body, autopilot=ARDUPILOT)


def test_hold_is_px4_loiter_and_unsupported_rtl_falls_back_to_the_rtl_mode() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        await ap.hold()
        assert v.commands[-1] == (mavlink.MAV_CMD_DO_SET_MODE, (1.0, 4.0, 3.0, 0, 0, 0, 0))
        await ap.return_to_launch()
        assert [c for c, _ in v.commands[-2:]] == [mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_SET_MODE]
        assert v.commands[-1][1][:3] == (1.0, 4.0, 5.0)
        await ap.wait_for(lambda t: t.mode == "AUTO.RTL", timeout=1.0)

    run(body, unsupported=(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,))


def test_refused_command_raises_with_the_result_and_the_vehicles_reason() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        with pytest.raises(CommandError, match="MAV_CMD_NAV_LAND refused: MAV_RESULT_DENIED") as err:
            await ap.land()
        assert err.value.result == DENIED and err.value.command == mavlink.MAV_CMD_NAV_LAND
        assert str(err.value).endswith("(vehicle says: Denied: not today)")
        assert ap.counters["nacks"] == 1

    run(body, refuse=DENIED)


def test_unacknowledged_command_is_resent_with_rising_confirmation_then_fails() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        ap.command_timeout = 0.1
        with pytest.raises(CommandError, match="no COMMAND_ACK for MAV_CMD_NAV_RETURN_TO_LAUNCH after 2 retries") as err:
            await ap.return_to_launch()
        assert err.value.result is None
        confirmations = [m.confirmation for m in v.received if m.get_type() == "COMMAND_LONG"]
        assert confirmations == [0, 1, 2] and ap.counters["timeouts"] == 3

    run(body, mute_commands=True)


def test_legacy_mission_request_is_answered_with_mission_item_int() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        await ap.upload_mission(ITEMS, timeout=1.0)
        assert ap.counters["legacy_requests"] == 3
        assert {m.get_type() for m in v.received if m.get_type().startswith("MISSION_ITEM")} == {"MISSION_ITEM_INT"}

    run(body, legacy=True)


def test_verify_catches_a_vehicle_that_holds_something_else() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        with pytest.raises(MissionTransferError, match="verification failed: item 0: z is 35.0, expected 30.0"):
            await ap.upload_mission(ITEMS, timeout=1.0, verify=True)

    run(body, tamper=True)


def test_a_cancelled_upload_tells_the_vehicle() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        task = asyncio.create_task(ap.upload_mission(ITEMS, timeout=5.0))
        await asyncio.sleep(0.1)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        await asyncio.sleep(0.05)
        acks = [m for m in v.received if m.get_type() == "MISSION_ACK"]
        assert [a.type for a in acks] == [mavlink.MAV_MISSION_OPERATION_CANCELLED]
        v.mute_missions = False
        await ap.upload_mission(ITEMS, timeout=1.0)  # the slot is free again
        assert len(v.mission) == 3

    run(body, mute_missions=True)


def test_a_vehicle_that_comes_back_on_another_port_is_followed() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        v.close()  # "reboot": same system id, new socket
        v2 = await FakeVehicle.start(companion=ap.local_address)
        try:
            await ap.wait_for(lambda t: ap.vehicle_address == v2.address, timeout=1.0)
            await ap.upload_mission(ITEMS, timeout=1.0)
            assert len(v2.mission) == 3
        finally:
            v2.close()

    run(body)


def test_link_health_counters_and_malformed_datagrams() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        ap.link_timeout = 0.3
        assert ap.link_ok
        v.transport.sendto(b"\xfd\x09\x00\x00garbage", v.peer)
        v.transport.sendto(b"not mavlink at all", v.peer)
        v.beating = False
        await asyncio.sleep(0.5)
        assert not ap.link_ok
        assert ap.counters["malformed"] == 2
        v.beating = True
        await ap.wait_for(lambda t: ap.link_ok, timeout=1.0)

    run(body)


def test_connect_without_a_vehicle_times_out_naming_the_link() -> None:
    async def main() -> None:
        ap = Autopilot("udpin:127.0.0.1:0", origin=ORIGIN, source_system=9, target_system=9)
        try:
            with pytest.raises(AutopilotError, match="no HEARTBEAT from system 9 component 1 within 0.2 s"):
                await ap.connect(timeout=0.2)
            with pytest.raises(AutopilotError, match="not connected"):
                await ap.upload_mission(ITEMS)
        finally:
            await ap.close()

    asyncio.run(asyncio.wait_for(main(), 10))


def test_udpout_speaks_first_to_a_vehicle_that_waits() -> None:
    async def main() -> None:
        v = await FakeVehicle.start(companion=None)  # knows no one until our heartbeat arrives
        host, port = v.address
        ap = Autopilot(f"udpout:{host}:{port}", origin=ORIGIN, source_system=7)
        try:
            await ap.connect(timeout=3.0)
            await ap.upload_mission(ITEMS, timeout=1.0)
            assert len(v.mission) == 3
        finally:
            await ap.close()
            v.close()

    asyncio.run(asyncio.wait_for(main(), 10))


def test_close_abandons_a_pending_upload() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        task = asyncio.create_task(ap.upload_mission(ITEMS, timeout=5.0, retries=5))
        await asyncio.sleep(0.1)
        await ap.close()
        with pytest.raises(MissionTransferError, match="cancelled"):
            await task
        await asyncio.sleep(0.05)
        acks = [m.type for m in v.received if m.get_type() == "MISSION_ACK"]
        assert acks == [mavlink.MAV_MISSION_OPERATION_CANCELLED]  # the vehicle was told before the socket closed

    run(body, mute_missions=True)


def test_messages_from_other_systems_are_ignored() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        hb = mavlink.MAVLink_heartbeat_message(2, PX4, 1 | 128, 0, 4, 3).pack(stranger)
        before = ap.counters["foreign"]
        v.transport.sendto(hb, v.peer)
        await asyncio.sleep(0.1)
        assert ap.counters["foreign"] > before and ap.target_system == 7 and not ap.telemetry.armed

    run(body)
