"""The flight director: turns the committed visit into a MAVLink mission and watches it flown.

Only the *committed* visit is uploaded: the obstacle-avoiding path from where
the vehicle is to the target, the target waypoint with a hold of ``t_obs``.
When the hold is over the autopilot holds at the target until the next
decision epoch commits the next visit (exactly the batch simulator's rule, and
what keeps commitments unambiguous). A mission is re-uploaded only when the
committed visit or its path changes. ``MISSION_ITEM_REACHED`` of the target
waypoint starts the observation; it completes ``t_obs`` later (mission time)
and is then reported through ``on_observed``.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from typing import Callable

from agentd.autopilot import Autopilot, AutopilotError, MissionItem, home_items, itinerary_to_items, waypoint_seqs
from agentd.clock import FleetClock
from agentd.errors import UnreachableError
from agentd.model.mission import GeoOrigin, Point

log = logging.getLogger("agentd.flight")


@dataclass(frozen=True, kw_only=True)
class Leg:
    """What is loaded on the autopilot: the committed target and the path to it."""

    target: str
    path: tuple[Point, ...]
    items: tuple[MissionItem, ...]
    target_seq: int


class FlightDirector:
    """Owns what the autopilot flies; the agent tells it the committed target."""

    def __init__(self, autopilot: Autopilot, clock: FleetClock, *, altitude_m: float, speed_mps: float,
                 on_observed: Callable[[str, float], None]) -> None:
        self.autopilot = autopilot
        self.clock = clock
        self.altitude_m = altitude_m
        self.speed_mps = speed_mps
        self.on_observed = on_observed
        self.leg: Leg | None = None
        self.observing: str | None = None
        self.home_bound = False
        self.counters = {"uploads": 0, "upload_failures": 0, "observations": 0}
        self._observation_task: asyncio.Task[None] | None = None
        autopilot.on_reached(self._reached)

    async def fly_to(self, target: str, path: tuple[Point, ...], t_obs: float, origin: GeoOrigin) -> bool:
        """Load and start the leg to ``target`` unless it is already what the vehicle flies."""
        if self.leg is not None and self.leg.target == target and self.leg.path == path:
            return False
        if self.observing == target or not self.autopilot.link_ok:
            return False
        waypoints = [(p, 0.0) for p in path[1:-1]] + [(path[-1], float(t_obs))]
        items = itinerary_to_items(waypoints, origin=origin, altitude_m=self.altitude_m, speed_mps=self.speed_mps)
        seq = waypoint_seqs(items)[-1]
        leg = Leg(target=target, path=path, items=tuple(items), target_seq=seq)
        try:
            await self.autopilot.upload_mission(items)
            # Known before the start: a vehicle already at the target reports it reached at once.
            self.leg = leg
            await self.autopilot.start_mission(0)
        except AutopilotError as e:
            self.counters["upload_failures"] += 1
            if self.leg is leg:
                self.leg = None
            log.warning("mission.upload_failed target=%s error=%s", target, e)
            return False
        self.counters["uploads"] += 1
        self.home_bound = False
        log.info("mission.uploaded target=%s waypoints=%d", target, len(waypoints))
        return True

    def _reached(self, seq: int) -> None:
        leg = self.leg
        if leg is None or seq != leg.target_seq or self.observing == leg.target:
            return
        hold = leg.items[seq].param1
        self.observing = leg.target
        self._observation_task = asyncio.get_running_loop().create_task(self._observe(leg.target, hold))

    async def _observe(self, target: str, hold_s: float) -> None:
        await asyncio.sleep(self.clock.wall_delay(hold_s))
        t = self.clock.now()
        self.counters["observations"] += 1
        self.leg = None
        self.observing = None
        self.on_observed(target, t)

    async def hold(self) -> None:
        try:
            await self.autopilot.hold()
        except AutopilotError as e:
            log.warning("command.hold_failed error=%s", e)

    async def return_home(self, path: tuple[Point, ...] | None = None, origin: GeoOrigin | None = None) -> None:
        """Fly home: along ``path`` (around the zones, on this vehicle's layer) then RTL; RTL alone without one.

        The autopilot's RTL flies straight home at its own RTL altitude, across
        any no-fly zone in the way and at the same altitude as every other
        vehicle coming home; so with a path the vehicle flies a mission of its
        waypoints ending in RETURN_TO_LAUNCH. If that upload fails (the link is
        poor) it is sent home by RTL all the same: getting home comes first.
        """
        if self.home_bound:
            return
        self.leg = None
        if path is not None and origin is not None and len(path) >= 2:
            items = home_items(path, origin=origin, altitude_m=self.altitude_m, speed_mps=self.speed_mps)
            try:
                await self.autopilot.upload_mission(items)
                await self.autopilot.start_mission(0)
                self.home_bound = True
                self.counters["uploads"] += 1
                log.info("mission.home_uploaded waypoints=%d (around the zones, then RTL)", len(path) - 1)
                return
            except AutopilotError as e:
                self.counters["upload_failures"] += 1
                log.warning("mission.home_upload_failed error=%s (RTL straight home instead)", e)
        try:
            await self.autopilot.return_to_launch()
            self.home_bound = True
        except AutopilotError as e:
            log.warning("command.rtl_failed error=%s", e)

    def cancel(self) -> None:
        if self._observation_task is not None:
            self._observation_task.cancel()


def safe_path(geometry, start: Point, goal: Point) -> tuple[Point, ...] | None:  # type: ignore[no-untyped-def]
    """The obstacle-avoiding path, or None when the goal cannot be reached any more."""
    try:
        return tuple(geometry.path(geometry.nearest_free(start), goal))
    except UnreachableError:
        return None
