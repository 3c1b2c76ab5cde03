"""The live picture of the fleet behind ``gcs serve`` (pure: wall times come in as arguments).

Theory of operation. :class:`FleetView` is fed what the GCS hears (vehicle
``state`` messages, observations, status replies, liveliness changes, the
mission and the zones in force) and renders one JSON-ready *frame* on demand.
A vehicle once seen is never dropped: it is shown ``lost`` when its liveliness
token went away or its last state is older than :data:`LOST_AFTER_PERIODS` state periods.

Idleness and ECI. A target's idleness is mission time since its last
completed observation heard by the GCS. Observations before the server started
are not heard, so until a target's first one its last observation is taken as
mission time 0 and the frame says ``known: false`` (the value is an upper
bound). ECI is the model's own (``agentd.model.eci``, eq. 2) over that gap.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from agentd import wire
from agentd.model.eci import EventModel
from agentd.model.mission import Mission
from agentd.geo import _DEG_PER_M, geo_to_enu

LOST_AFTER_PERIODS = 3  # state periods without a state (wire.state_period_s: 0.5 s, longer in a fleet of more than 8)
TRAIL_POINTS = 20  # positions kept per vehicle for its trail (at most one per state: 10 s or more at 2 Hz)
TRAIL_MIN_STEP_M = 2.0  # a new trail point only after the vehicle moved this far
MAX_VEHICLES = 255  # MAVLink system ids
COUNTERS = ("deadline_misses", "assumption_violated", "host_preempted", "rounds_timed_out", "rejected_gcs",
            "dropped_messages", "loop_restarts")
MAX_COUNTERS = 96  # per vehicle in a frame: agentd has about 60


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _text(v: Any, limit: int = 64) -> str | None:
    return None if v is None else str(v)[:limit]


def mission_geometry(m: Mission) -> dict[str, Any]:
    """The mission's static layers for the page: ROI, template zones, homes, targets, the geodetic origin."""
    def poly(p: Any) -> list[list[float]]:
        return [[float(x), float(y)] for x, y in p]
    return {
        "name": m.name, "revision": m.revision,
        "origin": {"lat": m.origin.lat, "lon": m.origin.lon, "deg_per_m": _DEG_PER_M},
        "roi": poly(m.roi), "holes": [poly(h) for h in m.roi_holes],
        "nfz_margin_m": m.nfz_margin_m,
        "zones": [{"kind": "nfz", "id": z.id, "polygon": poly(z.polygon), "template": True} for z in m.no_fly_zones]
        + [{"kind": "threat", "id": z.id, "polygon": poly(z.polygon), "penalty": z.penalty, "template": True}
           for z in m.threats],
        "homes": [{"vehicle": v.id, "position": [float(v.home[0]), float(v.home[1])]} for v in m.vehicles],
        "targets": [{"id": t.id, "position": [float(t.position[0]), float(t.position[1])]} for t in m.targets],
    }


@dataclass
class VehicleTrack:
    """What the GCS knows of one vehicle: its last state, last status, trail and liveliness."""

    vid: int
    state: wire.VehicleState | None = None
    state_wall: float | None = None
    status: dict[str, Any] = field(default_factory=dict)
    alive: bool = True
    heading_deg: float | None = None
    trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL_POINTS))

    def on_state(self, s: wire.VehicleState, wall: float) -> None:
        if self.trail:
            last = self.trail[-1]
            dx, dy = s.position[0] - last[0], s.position[1] - last[1]
            if math.hypot(dx, dy) >= TRAIL_MIN_STEP_M:
                # heading from the track: the state message carries none, and a kinematic track is what an operator reads
                self.heading_deg = math.degrees(math.atan2(dx, dy)) % 360.0
                self.trail.append(s.position)
        else:
            self.trail.append(s.position)
        self.state, self.state_wall, self.alive = s, wall, True


class FleetView:
    """Everything ``gcs serve`` shows, kept up to date by the feed and rendered as frames."""

    def __init__(self, mission: Mission | None = None) -> None:
        self.mission: Mission | None = None
        self.geometry: dict[str, Any] | None = None
        self._models: dict[str, EventModel] = {}
        self.vehicles: dict[int, VehicleTrack] = {}
        self.last_obs: dict[str, float] = {}
        self.zones: list[dict[str, Any]] = []  # zones added in flight that are in force
        self.mission_t: float | None = None
        self.counters: dict[str, int] = {"states": 0, "observations": 0, "statuses": 0, "dropped": 0}
        if mission is not None:
            self.set_mission(mission)

    def set_mission(self, m: Mission) -> None:
        """Adopt a mission (a newer revision): its geometry and event models; observation history restarts."""
        if self.mission is not None and m.name == self.mission.name and m.revision == self.mission.revision:
            return
        self.mission, self.geometry = m, mission_geometry(m)
        self._models = {t.id: EventModel.from_target(t, m.step_s) for t in m.targets}
        self.last_obs = {k: v for k, v in self.last_obs.items() if k in self._models}

    def track(self, vid: int) -> VehicleTrack | None:
        if type(vid) is not int or not 0 < vid <= MAX_VEHICLES:
            self.counters["dropped"] += 1
            return None
        return self.vehicles.setdefault(vid, VehicleTrack(vid))

    def on_state(self, s: wire.VehicleState, wall: float) -> None:
        t = self.track(s.vehicle)
        if t is None:
            return
        t.on_state(s, wall)
        self.counters["states"] += 1
        self.mission_t = s.t if self.mission_t is None else max(self.mission_t, s.t)

    def on_observation(self, o: wire.Observation) -> None:
        if o.target not in self._models:
            self.counters["dropped"] += 1
            return
        self.counters["observations"] += 1
        self.last_obs[o.target] = max(self.last_obs.get(o.target, o.t), o.t)

    def on_status(self, vid: int, status: Mapping[str, Any]) -> None:
        t = self.track(vid)
        if t is not None:
            t.status = dict(status)
            self.counters["statuses"] += 1

    def on_alive(self, vid: int, alive: bool) -> None:
        t = self.track(vid) if alive else self.vehicles.get(vid)
        if t is not None:
            t.alive = alive

    def known_vehicles(self) -> list[int]:
        """Vehicles an operator may address: the mission's and every one heard from."""
        ids = set(self.vehicles)
        if self.mission is not None:
            ids |= {v.id for v in self.mission.vehicles}
        return sorted(ids)

    # ------------------------------------------------------------------ frames

    def _target(self, tid: str, t_now: float | None) -> dict[str, Any]:
        m = self.mission
        assert m is not None
        known = tid in self.last_obs
        last = self.last_obs.get(tid, 0.0)
        if t_now is None:
            return {"id": tid, "idleness": None, "eci": None, "known": known}
        idle = max(0.0, t_now - last)
        model = self._models[tid]
        eci = model.gap_eci(int(math.floor(last / m.step_s)), int(math.floor(t_now / m.step_s)))
        return {"id": tid, "idleness": round(idle, 1), "eci": round(eci, 5), "known": known}

    def _path(self, status: Mapping[str, Any]) -> list[list[float]]:
        """The waypoints the autopilot holds (MAVLink degE7) in metres east/north, when the status has them."""
        items = status.get("mavlink_mission")
        if self.mission is None or not isinstance(items, list):
            return []
        out = []
        for item in items[:64]:
            if isinstance(item, (list, tuple)) and len(item) >= 2:
                lat, lon = _finite(item[0]), _finite(item[1])
                if lat is not None and lon is not None:
                    e, n = geo_to_enu(self.mission.origin, lat / 1e7, lon / 1e7)
                    out.append([round(e, 1), round(n, 1)])
        return out

    def lost_after_s(self) -> float:
        """Wall seconds without a state before a vehicle shows LOST: a few of its fleet's state periods."""
        return LOST_AFTER_PERIODS * wire.state_period_s(len(self.mission.vehicles) if self.mission is not None else 1)

    def _vehicle(self, t: VehicleTrack, wall: float) -> dict[str, Any]:
        s, st = t.state, t.status
        age = None if t.state_wall is None else max(0.0, wall - t.state_wall)
        lost = not t.alive or age is None or age > self.lost_after_s()
        raw = st.get("counters")
        # the panel's columns first, then whatever else the vehicle counts (agentd gains counters over time)
        counters = {k: raw[k] for k in (*COUNTERS, *sorted(map(str, raw)))[:MAX_COUNTERS]
                    if k in raw and type(raw[k]) is int} if isinstance(raw, Mapping) else {}
        zones = st.get("constraints")
        return {
            "id": t.vid, "lost": lost, "alive": t.alive, "link_age": None if age is None else round(age, 2),
            "position": list(s.position) if s else None, "alt": s.alt if s else None,
            "heading": None if t.heading_deg is None else round(t.heading_deg, 1),
            "mode": _text(s.mode if s else st.get("mode")),
            "intention": _text(s.intention if s else st.get("active_intention")),
            "committed": _text(s.committed if s else st.get("committed")),
            "fuel": _finite(s.fuel if s else st.get("fuel")),
            "epoch": s.epoch if s else st.get("epoch") if type(st.get("epoch")) is int else None,
            "revision": s.revision if s else st.get("revision") if type(st.get("revision")) is int else None,
            "zones": [str(z)[:64] for z in zones[:64]] if isinstance(zones, list) else None,
            "counters": counters,
            "flags": [f for f, on in (("RTL", st.get("recalled") is True), ("LOW-FUEL", st.get("low_fuel") is True),
                                      ("NO-LINK", st.get("link_ok") is False)) if on],
            "path": self._path(st),
            "trail": [[round(x, 1), round(y, 1)] for x, y in t.trail],
        }

    def frame(self, wall: float) -> dict[str, Any]:
        """The whole live picture at wall time ``wall``, as plain JSON data."""
        targets = [self._target(tid, self.mission_t) for tid in self._models]
        ecis = [x["eci"] for x in targets if x["eci"] is not None]
        idles = [x["idleness"] for x in targets if x["idleness"] is not None]
        return {
            "type": "frame", "wall": wall, "t": self.mission_t,
            "mission": None if self.mission is None else {"name": self.mission.name, "revision": self.mission.revision},
            "vehicles": [self._vehicle(self.vehicles[v], wall) for v in sorted(self.vehicles)],
            "targets": targets, "zones": self.zones,
            "fleet": {"eci": round(sum(ecis), 5) if ecis else None, "idle_worst": max(idles) if idles else None},
            "counters": dict(self.counters),
        }
