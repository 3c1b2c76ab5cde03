"""What the vehicle does in the air: modes, mission execution and the point-mass motion.

Pure: ``Flight.step(dt)`` integrates ``dt`` seconds of mission time and returns
what happened (items reached, mode changes, touchdown) as events; the MAVLink
side (``sitl.vehicle.vehicle``) turns those into messages. Horizontal motion uses the
shared ``sitl.kinematics.PointMass`` (constant cruise speed, fuel burnt per
metre flown), so the MAVLink vehicle and the batch simulator fly alike.
Vertical motion is a constant climb/descent rate; a vehicle on the ground
climbs straight up before it flies anywhere. Time left over when a waypoint
is reached inside a step is carried on to the next leg, so results do not
depend on the tick rate.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl.kinematics import Point, PointMass, distance
from sitl.vehicle.px4_modes import FlightMode

_EPS = 1e-9


class Landed(enum.Enum):
    """EXTENDED_SYS_STATE.landed_state values."""

    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


class NavKind(enum.Enum):
    GOTO = "goto"  # NAV_WAYPOINT, NAV_LOITER_TIME
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    SPEED = "speed"  # DO_CHANGE_SPEED


@dataclass(frozen=True, kw_only=True)
class NavItem:
    """A mission item in the local frame: metres east/north of the origin, altitude above home."""

    seq: int
    kind: NavKind
    east: float = 0.0
    north: float = 0.0
    alt: float = 0.0
    here: bool = False  # no position given: act where the vehicle is
    hold_s: float = 0.0
    speed: float = 0.0  # for SPEED; <= 0 keeps the current speed
    autocontinue: bool = True


@dataclass(frozen=True, kw_only=True)
class FlightConfig:
    home: Point
    cruise_speed: float = 15.0
    altitude: float = 50.0  # default takeoff and minimum RTL altitude above home
    climb_rate: float = 3.0
    fuel_capacity: float = 100.0
    burn_per_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("cruise_speed", "climb_rate", "fuel_capacity"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        if not (self.burn_per_m >= 0 and math.isfinite(self.burn_per_m)):
            raise ValueError(f"burn_per_m must be a finite number >= 0, got {self.burn_per_m}")
        if not (self.altitude > 0 and math.isfinite(self.altitude)):
            raise ValueError(f"altitude must be a finite number > 0, got {self.altitude}")


@dataclass(frozen=True, kw_only=True)
class ItemReached:
    seq: int


@dataclass(frozen=True, kw_only=True)
class CurrentChanged:
    seq: int


@dataclass(frozen=True, kw_only=True)
class ModeChanged:
    mode: FlightMode
    reason: str


@dataclass(frozen=True, kw_only=True)
class MissionComplete:
    pass


@dataclass(frozen=True, kw_only=True)
class Touchdown:
    pass


FlightEvent = ItemReached | CurrentChanged | ModeChanged | MissionComplete | Touchdown


class Flight:
    """Mutable flight state of one vehicle; every change goes through its methods."""

    def __init__(self, config: FlightConfig) -> None:
        self.config = config
        self.body = PointMass(position=config.home, speed=config.cruise_speed,
                              fuel=config.fuel_capacity, burn_per_m=config.burn_per_m)
        self.alt = 0.0
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed = Landed.ON_GROUND
        self.items: tuple[NavItem, ...] = ()
        self.current = 0
        self.phase = "go"  # within the current item: go, descend, hold, paused
        self.started = False
        self.velocity = (0.0, 0.0, 0.0)  # east, north, up (m/s)
        self.heading = 0.0
        self._hold_left = 0.0
        self._takeoff_alt = config.altitude
        self._rtl_phase = "climb"
        self._events: list[FlightEvent] = []

    # -- commands (the vehicle checks preconditions before calling) -------------------

    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def set_mode(self, mode: FlightMode, reason: str = "command", *, takeoff_alt: float | None = None) -> None:
        """Enter ``mode``; entering MISSION resumes at the current item."""
        if mode is FlightMode.TAKEOFF:
            self._takeoff_alt = takeoff_alt if takeoff_alt is not None else self.config.altitude
        if mode is FlightMode.RTL:
            self._rtl_phase = "climb"
        if mode is FlightMode.MISSION:
            self.started = True
            if self.phase == "paused":
                self.phase = "go"
        if mode is not self.mode:
            self.mode = mode
            self._events.append(ModeChanged(mode=mode, reason=reason))

    def set_mission(self, items: tuple[NavItem, ...]) -> None:
        """Replace the mission; execution (if in MISSION mode) restarts at item 0."""
        self.items = items
        self.started = self.mode is FlightMode.MISSION
        self._goto_item(0)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False if there is no such item."""
        if not 0 <= seq < len(self.items):
            return False
        self._goto_item(seq)
        return True

    @property
    def complete(self) -> bool:
        return bool(self.items) and self.current >= len(self.items)

    @property
    def current_seq(self) -> int:
        """The current item as MISSION_CURRENT reports it (the last one once complete)."""
        return min(self.current, max(0, len(self.items) - 1))

    @property
    def mission_state(self) -> int:
        """MISSION_CURRENT.mission_state (a MISSION_STATE value)."""
        state: int
        if not self.items:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif self.complete:
            state = mavlink.MISSION_STATE_COMPLETE
        elif self.mode is FlightMode.MISSION and self.armed and self.phase != "paused":
            state = mavlink.MISSION_STATE_ACTIVE
        else:
            state = mavlink.MISSION_STATE_PAUSED if self.started else mavlink.MISSION_STATE_NOT_STARTED
        return state

    # -- integration -------------------------------------------------------------------

    def step(self, dt: float) -> list[FlightEvent]:
        """Fly ``dt`` seconds of mission time; the events say what happened on the way."""
        events: list[FlightEvent] = []
        remaining = dt
        while True:
            batch, flown = self.step_until_event(remaining)
            events.extend(batch)
            remaining -= flown
            if not batch or remaining <= _EPS:
                return events

    def step_until_event(self, dt: float) -> tuple[list[FlightEvent], float]:
        """Fly up to ``dt`` seconds but stop at the first event: (events, seconds flown).

        Stopping there lets the caller report the state at the very moment an
        item is reached or a mode changes, whatever its tick size.
        """
        if dt < 0 or not math.isfinite(dt):
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        start, start_alt = self.body.position, self.alt
        remaining = dt
        for _ in range(64):  # bounded: each pass either uses time or makes an event
            if self._events or remaining <= _EPS:
                break
            used = self._advance(remaining)
            if used is None:  # nothing to do: the time passes idle
                remaining = 0.0
                break
            remaining -= used
        flown = dt - remaining if self._events else dt
        if flown > 0:
            pos = self.body.position
            self.velocity = ((pos[0] - start[0]) / flown, (pos[1] - start[1]) / flown,
                             (self.alt - start_alt) / flown)
        events, self._events = self._events, []
        return events, flown

    def _advance(self, dt: float) -> float | None:
        """Spend up to ``dt`` seconds; None when there is nothing to do until a command."""
        if not self.armed:
            return None
        if self.body.fuel <= 0 and self.landed is not Landed.ON_GROUND and self.mode is not FlightMode.LAND:
            self.set_mode(FlightMode.LAND, "fuel exhausted")
        mode = self.mode
        if mode is FlightMode.TAKEOFF:
            used, arrived = self._move(self.body.position, self._takeoff_alt, dt)
            if arrived:
                self.set_mode(FlightMode.HOLD, "takeoff complete")
            return used
        if mode is FlightMode.LAND:
            return self._descend(dt)
        if mode is FlightMode.RTL:
            return self._rtl(dt)
        if mode is FlightMode.MISSION:
            return self._mission(dt)
        return None  # HOLD: hover (or sit) where we are

    def _mission(self, dt: float) -> float | None:
        if not self.items or self.complete or self.phase == "paused":
            return None
        item = self.items[self.current]
        if self.phase == "hold":
            used = min(dt, self._hold_left)
            self._hold_left -= used
            if self._hold_left <= _EPS:
                self._next_item(item)
            return used
        if item.kind is NavKind.SPEED:
            if item.speed > 0:
                self.body.speed = item.speed
            self._events.append(ItemReached(seq=item.seq))
            self._next_item(item)
            return 0.0
        if item.kind is NavKind.RTL:
            self._events.append(ItemReached(seq=item.seq))
            self._next_item(item)
            self.set_mode(FlightMode.RTL, "mission item")
            return 0.0
        target = self.body.position if item.here else (item.east, item.north)
        if item.kind is NavKind.LAND:
            if self.phase == "go":
                used, arrived = self._move(target, max(self.alt, 0.0), dt)
                if arrived:
                    self.phase = "descend"
                return used
            used = self._descend(dt)
            if not self.armed:  # touched down
                self._events.append(ItemReached(seq=item.seq))
                self._next_item(item)
            return used
        used, arrived = self._move(target, item.alt, dt)
        if arrived:
            self._events.append(ItemReached(seq=item.seq))
            if item.hold_s > 0:
                self.phase, self._hold_left = "hold", item.hold_s
            else:
                self._next_item(item)
        return used

    def _rtl(self, dt: float) -> float | None:
        if self.landed is Landed.ON_GROUND:
            return None
        home = self.config.home
        rtl_alt = max(self.alt, self.config.altitude)
        if self._rtl_phase == "climb":
            used, arrived = self._move(self.body.position, rtl_alt, dt)
            if arrived:
                self._rtl_phase = "return"
            return used
        if self._rtl_phase == "return":
            used, arrived = self._move(home, self.alt, dt)
            if arrived:
                self._rtl_phase = "descend"
            return used
        return self._descend(dt)

    # -- motion primitives ---------------------------------------------------------------

    def _move(self, target: Point, target_alt: float, dt: float) -> tuple[float, bool]:
        """Fly towards ``target`` at ``target_alt``; climbs straight up first when on the ground."""
        climb = self.config.climb_rate
        climbed = 0.0
        if self.landed in (Landed.ON_GROUND, Landed.TAKEOFF) and target_alt > self.alt + _EPS:
            self.landed = Landed.TAKEOFF
            climbed = min(dt, (target_alt - self.alt) / climb)
            self.alt = min(target_alt, self.alt + climbed * climb)
            if self.alt < target_alt - _EPS:
                return climbed, False
            self.alt = target_alt
            dt -= climbed
        if self.landed is Landed.TAKEOFF:
            self.landed = Landed.IN_AIR
        dist = distance(self.body.position, target)
        t_h = dist / self.body.speed
        t_v = abs(target_alt - self.alt) / climb
        used = max(0.0, min(dt, max(t_h, t_v)))
        if dist > 0:
            self.heading = self.body.heading_deg(target)
            self.body.fly_towards(target, min(used, t_h))
        step_v = min(used * climb, abs(target_alt - self.alt))
        self.alt += math.copysign(step_v, target_alt - self.alt)
        arrived = used >= max(t_h, t_v) - _EPS
        if arrived:
            self.body.position, self.alt = target, target_alt
        return climbed + used, arrived

    def _descend(self, dt: float) -> float:
        """Descend where we are; on touchdown disarm."""
        if self.landed is Landed.ON_GROUND:
            return dt
        self.landed = Landed.LANDING
        used = min(dt, self.alt / self.config.climb_rate)
        self.alt = max(0.0, self.alt - used * self.config.climb_rate)
        if self.alt <= _EPS:
            self.alt, self.landed = 0.0, Landed.ON_GROUND
            self.armed = False
            self._events.append(Touchdown())
        return used

    # -- mission bookkeeping ---------------------------------------------------------------

    def _goto_item(self, seq: int) -> None:
        self.current, self.phase, self._hold_left = seq, "go", 0.0
        if self.items:
            self._events.append(CurrentChanged(seq=seq))

    def _next_item(self, item: NavItem) -> None:
        self.current = item.seq + 1
        self.phase, self._hold_left = "go", 0.0
        if self.current >= len(self.items):
            self._events.append(MissionComplete())
            return
        self._events.append(CurrentChanged(seq=self.current))
        if not item.autocontinue:
            self.phase = "paused"
