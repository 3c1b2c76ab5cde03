"""The MAVLink vehicle, sans-IO: messages in, messages out, time passed in.

``Vehicle.handle(msg, peer, now)`` consumes one decoded pymavlink message from
``peer`` (an opaque, hashable transport address) and ``Vehicle.tick(now)``
advances the flight to ``now``; both return ``(message, peer)`` pairs, where a
peer of ``None`` means "broadcast on every link". ``now`` is mission time in
seconds (the fleet clock). Anything that must keep a wall-clock rhythm
(telemetry rates, mission-protocol timeouts) is scaled by ``config.speedup``,
so a vehicle at 10x still sends HEARTBEAT once per wall second and still
gives a ground station 250 ms of wall time to answer.

Nothing here touches a socket or a clock: ``sitl.vehicle.udp`` does that.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import GeoPoint, enu_to_geo
from sitl.vehicle import commands, params
from sitl.vehicle.flight import (CurrentChanged, Flight, FlightConfig, FlightEvent, ItemReached, Landed,
                                 MissionComplete, ModeChanged, Touchdown)
from sitl.vehicle.items import check_item, to_nav
from sitl.vehicle.mission_protocol import MESSAGE_TYPES as MISSION_MESSAGES
from sitl.vehicle.mission_protocol import MissionProtocol, Timing
from sitl.vehicle.px4_modes import FlightMode, decode_custom
from sitl.vehicle.telemetry import BUILDERS, DEFAULT_RATES_HZ, Streams

log = logging.getLogger("sitl.vehicle")

Peer = Hashable
Outgoing = tuple[mavlink.MAVLink_message, Peer | None]
BROADCAST = None


@dataclass(frozen=True, kw_only=True)
class Faults:
    """Scheduled faults, in mission-time seconds."""

    link_drops: tuple[tuple[float, float], ...] = ()  # (start, duration): the vehicle neither hears nor speaks
    gps_loss_at: float | None = None  # from then on: no GPS fix, GPS unhealthy, arming refused
    battery_failure_at: float | None = None  # from then on: battery FAILED, failsafe mode

    def __post_init__(self) -> None:
        for start, duration in self.link_drops:
            if not (math.isfinite(start) and math.isfinite(duration) and duration > 0):
                raise ValueError(f"a link drop needs a finite start and a duration > 0, got {start}:{duration}")

    def link_down(self, now: float) -> bool:
        return any(start <= now < start + duration for start, duration in self.link_drops)

    def gps_lost(self, now: float) -> bool:
        return self.gps_loss_at is not None and now >= self.gps_loss_at

    def battery_failed(self, now: float) -> bool:
        return self.battery_failure_at is not None and now >= self.battery_failure_at


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """Everything that defines one vehicle, built once (CLI or test) and passed in."""

    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    origin: GeoPoint = GeoPoint(lat=40.85, lon=14.27, alt=0.0)  # or an agentd GeoOrigin
    flight: FlightConfig = FlightConfig(home=(0.0, 0.0))
    speedup: float = 1.0
    mission_capacity: int = 500
    timing: Timing = Timing()  # wall-clock seconds
    rates_hz: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    faults: Faults = Faults()
    battery_failsafe: FlightMode | None = FlightMode.LAND

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"system id must be in 1..255, got {self.system_id}")
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be a finite number > 0, got {self.speedup}")
        if self.mission_capacity < 1:
            raise ValueError(f"mission capacity must be >= 1, got {self.mission_capacity}")


@dataclass(frozen=True, kw_only=True)
class VehicleStatus:
    """A snapshot of the vehicle for tests and the library API."""

    mode: FlightMode
    armed: bool
    landed: Landed
    east: float
    north: float
    alt: float
    lat: float
    lon: float
    fuel: float
    mission_count: int
    current_seq: int
    mission_state: int
    reached: tuple[int, ...]


class Vehicle:
    """One kinematic MAVLink vehicle (system ``config.system_id``, component 1)."""

    config: VehicleConfig
    faults: Faults
    flight: Flight
    protocol: MissionProtocol
    streams: Streams

    def __init__(self, config: VehicleConfig, *, now: float = 0.0) -> None:
        self.config = config
        self.faults = config.faults
        self.flight = Flight(config.flight)
        self.protocol = MissionProtocol(system=config.system_id, component=config.component_id,
                                        validator=check_item, capacity=config.mission_capacity,
                                        timing=config.timing.scaled(config.speedup))
        self.streams = Streams(config.rates_hz, speedup=config.speedup, now=now)
        self.home_geo = enu_to_geo(config.origin, *config.flight.home)
        self.reached: list[int] = []
        self.counters: Counter[str] = Counter()
        self._boot = now
        self._last = now
        self._recent_commands: dict[tuple[int, int, int], tuple[tuple[float, ...], int, float]] = {}
        self._gps_was_lost = False
        self._battery_was_failed = False

    # -- the sans-IO surface --------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
        """Consume one message from ``peer``; the replies (usually addressed to ``peer``)."""
        if self.faults.link_down(now):
            self.counters["rx_dropped_link_down"] += 1
            return []
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.counters["rx_bad_data"] += 1
            return []
        if getattr(msg, "target_system", 0) not in (0, self.config.system_id):
            return []
        if getattr(msg, "target_component", 0) not in (0, self.config.component_id):
            return []
        handler = _DISPATCH.get(mtype)
        if handler is None:
            self.counters["rx_ignored"] += 1
            return []
        self.counters["rx_handled"] += 1
        out = self._fly_to(now)  # a command acts at the moment it arrives, not at the last tick
        out.extend(handler(self, msg, peer, now))
        return out

    def tick(self, now: float) -> list[Outgoing]:
        """Fly up to ``now`` and emit what is due (nothing while the link is down)."""
        out = self._fly_to(now)
        out.extend(self.protocol.tick(now).out)
        out.extend((BUILDERS[msg_id](self, now), BROADCAST) for msg_id in self.streams.due(now))
        if self.faults.link_down(now):
            self.counters["tx_dropped_link_down"] += len(out)
            return []
        return out

    # -- library API -----------------------------------------------------------------------

    def set_faults(self, faults: Faults) -> None:
        """Replace the fault schedule (tests schedule faults at run time with this)."""
        self.faults = faults

    def status(self) -> VehicleStatus:
        f = self.flight
        lat, lon = self.position_geo()
        return VehicleStatus(mode=f.mode, armed=f.armed, landed=f.landed, east=f.body.position[0],
                             north=f.body.position[1], alt=f.alt, lat=lat, lon=lon, fuel=f.body.fuel,
                             mission_count=len(f.items), current_seq=f.current_seq,
                             mission_state=f.mission_state, reached=tuple(self.reached))

    # -- helpers used by telemetry, commands and params -------------------------------------

    def position_geo(self) -> tuple[float, float]:
        return enu_to_geo(self.config.origin, *self.flight.body.position)

    def boot_ms(self, now: float) -> int:
        return int(max(0.0, now - self._boot) * 1000) & 0xFFFFFFFF

    def gps_ok(self, now: float) -> bool:
        return not self.faults.gps_lost(now)

    def battery_ok(self, now: float) -> bool:
        return not self.faults.battery_failed(now)

    def default_interval(self, msg_id: int) -> float | None:
        hz = self.config.rates_hz.get(msg_id, 0.0)
        return 1.0 / hz if hz > 0 else None

    def prearm_failure(self, now: float) -> str | None:
        if not self.gps_ok(now):
            return "no GPS fix"
        if not self.battery_ok(now):
            return "battery failure"
        if self.flight.body.fuel <= 0:
            return "no fuel"
        return None

    def request_mode(self, mode: FlightMode, now: float) -> int:
        """Switch mode on a ground station's request; the MAV_RESULT."""
        f = self.flight
        on_ground = f.landed is Landed.ON_GROUND
        rejected: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is FlightMode.TAKEOFF and (not f.armed or not on_ground):
            return rejected
        if mode is FlightMode.MISSION and not f.items:
            return rejected
        if mode in (FlightMode.RTL, FlightMode.LAND) and on_ground:
            return rejected
        f.set_mode(mode)
        accepted: int = mavlink.MAV_RESULT_ACCEPTED
        return accepted

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0)

    # -- internals -----------------------------------------------------------------------

    def _fly_to(self, now: float) -> list[Outgoing]:
        """Integrate the flight up to ``now``; the messages its events call for."""
        out = self._check_faults(now)
        remaining = max(0.0, now - self._last)
        self._last = max(self._last, now)
        while True:  # stop at each event, so its messages carry the state of that moment
            events, flown = self.flight.step_until_event(remaining)
            remaining -= flown
            for event in events:
                out.extend(self._on_event(event, now - remaining))
            if not events or remaining <= 1e-9:
                break
        self.protocol.current_seq = self.flight.current_seq
        return out

    def _check_faults(self, now: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        if not self.gps_ok(now) and not self._gps_was_lost:
            self._gps_was_lost = True
            log.warning("fault.gps_lost vehicle=%d t=%.1f", self.config.system_id, now)
            out.append((self.statustext("GPS lost", mavlink.MAV_SEVERITY_CRITICAL), BROADCAST))
        if not self.battery_ok(now) and not self._battery_was_failed:
            self._battery_was_failed = True
            log.warning("fault.battery_failed vehicle=%d t=%.1f", self.config.system_id, now)
            out.append((self.statustext("Battery failure", mavlink.MAV_SEVERITY_EMERGENCY), BROADCAST))
            failsafe = self.config.battery_failsafe
            if failsafe is not None and self.flight.armed and self.flight.landed is not Landed.ON_GROUND:
                self.flight.set_mode(failsafe, "battery failsafe")
        return out

    def _on_event(self, event: FlightEvent, now: float) -> list[Outgoing]:
        sysid = self.config.system_id
        if isinstance(event, ItemReached):
            self.reached.append(event.seq)
            log.info("mission.item_reached vehicle=%d seq=%d t=%.1f", sysid, event.seq, now)
            # the position first, so a listener sees where the item was reached when it hears of it
            return [(BUILDERS[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT](self, now), BROADCAST),
                    (mavlink.MAVLink_mission_item_reached_message(event.seq), BROADCAST)]
        if isinstance(event, CurrentChanged):
            return [(BUILDERS[mavlink.MAVLINK_MSG_ID_MISSION_CURRENT](self, now), BROADCAST)]
        if isinstance(event, ModeChanged):
            log.info("flight.mode vehicle=%d mode=%s reason=%s t=%.1f", sysid, event.mode.name, event.reason, now)
            out: list[Outgoing] = [(BUILDERS[mavlink.MAVLINK_MSG_ID_HEARTBEAT](self, now), BROADCAST)]
            if event.reason != "command":
                out.append((self.statustext(f"{event.mode.name}: {event.reason}"), BROADCAST))
            return out
        if isinstance(event, MissionComplete):
            log.info("mission.complete vehicle=%d t=%.1f", sysid, now)
            return [(self.statustext("Mission finished"), BROADCAST),
                    (BUILDERS[mavlink.MAVLINK_MSG_ID_MISSION_CURRENT](self, now), BROADCAST)]
        if isinstance(event, Touchdown):
            log.info("flight.landed vehicle=%d t=%.1f", sysid, now)
            return [(self.statustext("Landed, disarmed"), BROADCAST),
                    (BUILDERS[mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE](self, now), BROADCAST),
                    (BUILDERS[mavlink.MAVLINK_MSG_ID_HEARTBEAT](self, now), BROADCAST)]
        return []


def _on_mission(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    outcome = v.protocol.handle(msg, peer, now)
    if outcome.mission_changed:
        cfg = v.config
        navs = tuple(to_nav(item, cfg.origin, home_amsl=cfg.origin.alt, default_alt=cfg.flight.altitude)
                     for item in v.protocol.mission)
        v.flight.set_mission(navs)
    return list(outcome.out)


def _on_set_current(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    if v.flight.set_current(int(msg.seq)):
        return []
    return [(v.statustext(f"Mission item {msg.seq} does not exist", mavlink.MAV_SEVERITY_WARNING), BROADCAST)]


def _on_command(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    command = commands.from_message(msg, peer)
    key = (command.system, command.component, command.command)
    previous = v._recent_commands.get(key)
    if (command.confirmation > 0 and previous is not None and now - previous[2] <= 3.0 * v.config.speedup
            and commands.same_params(previous[0], command.params)):
        v.counters["command_duplicates"] += 1  # our ACK was lost: say it again, do not do it twice
        return [commands.ack(command, previous[1])]
    out = commands.execute(v, command, now)
    result = out[0][0].result
    v._recent_commands[key] = (command.params, result, now)
    log.debug("command vehicle=%d cmd=%d result=%d", v.config.system_id, command.command, result)
    return out


def _on_set_mode(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    mode = decode_custom(int(msg.custom_mode)) if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    if mode is not None:
        v.request_mode(mode, now)
    return []


def _on_param_list(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    return [(m, peer) for m in params.all_values(v)]


def _on_param_read(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    index = params.lookup(msg.param_id, int(msg.param_index))
    return [] if index is None else [(params.value_message(v, index), peer)]


def _on_param_set(v: Vehicle, msg: mavlink.MAVLink_message, peer: Peer, now: float) -> list[Outgoing]:
    index = params.set_value(v, msg.param_id, msg.param_value)
    return [] if index is None else [(params.value_message(v, index), BROADCAST)]


_Handler = Callable[[Vehicle, mavlink.MAVLink_message, Peer, float], list[Outgoing]]
_DISPATCH: dict[str, _Handler] = {
    **{name: _on_mission for name in MISSION_MESSAGES},
    "MISSION_SET_CURRENT": _on_set_current,
    "COMMAND_LONG": _on_command,
    "COMMAND_INT": _on_command,
    "SET_MODE": _on_set_mode,
    "PARAM_REQUEST_LIST": _on_param_list,
    "PARAM_REQUEST_READ": _on_param_read,
    "PARAM_SET": _on_param_set,
}
