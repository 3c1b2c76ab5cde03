"""A fake vehicle for testing the GCS without agentd: it verifies what the GCS sends and answers status.

``FakeVehicle`` speaks the vehicle's side of the GCS protocol over any
transport (in-memory or Zenoh): it declares its subscriptions and status
queryable, then its liveliness token (the order agentd uses), checks every
mission and command with a real :class:`agentd.security.Verifier`, adopts the
revision of a verified mission and reports it in its status, and serves that
mission's signed bytes on the mission queryable (as agentd does). Given its
own ``key`` it signs its status replies (vehicle identity on).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from agentd import wire
from agentd.security import SigningKey, Verifier, sign_peer
from agentd.transport.base import Closeable, Transport
from agentd.transport.keys import Keys


class FakeVehicle:
    """Vehicle ``vehicle`` of ``keys.fleet`` as the GCS sees it."""

    def __init__(self, transport: Transport, keys: Keys, vehicle: int, verifier: Verifier, *,
                 revision: int = 0, status: Callable[[FakeVehicle], dict[str, Any]] | None = None,
                 key: SigningKey | None = None) -> None:
        self.transport = transport
        self.keys = keys
        self.vehicle = vehicle
        self.verifier = verifier
        self.revision = revision
        self.missions: list[wire.MissionOffer] = []
        self.commands: list[tuple[str, wire.Command]] = []  # (key it came on, command)
        self.rejected: list[str] = []  # reasons, as the verifier names them
        self._status = status
        self.key = key
        self.t = 0.0  # the mission time its status replies carry
        self.mission_envelope: bytes | None = None  # the last verified mission, as it came
        self._decls: list[Closeable] = []

    def start(self) -> FakeVehicle:
        k, t = self.keys, self.transport
        self._decls += [
            t.subscribe(k.mission(), self._on_mission),
            t.queryable(k.mission(), lambda key, payload: self.mission_envelope),
            t.subscribe(k.cmd(self.vehicle), self._on_cmd),
            t.subscribe(k.cmd("all"), self._on_cmd),
            t.queryable(k.status(self.vehicle), self._on_status),
            t.liveliness_token(k.alive(self.vehicle)),
        ]
        return self

    def _verify(self, payload: bytes) -> wire.Message | None:
        try:
            return self.verifier.verify(payload)
        except wire.MessageRejected as e:
            self.rejected.append(e.reason)
            return None

    def _on_mission(self, key: str, payload: bytes) -> None:
        msg = self._verify(payload)
        if isinstance(msg, wire.MissionOffer):
            self.missions.append(msg)
            self.mission_envelope = payload
            self.revision = max(self.revision, msg.revision)

    def _on_cmd(self, key: str, payload: bytes) -> None:
        msg = self._verify(payload)
        if isinstance(msg, wire.Command):
            self.commands.append((key, msg))

    def status(self) -> dict[str, Any]:
        if self._status is not None:
            return self._status(self)
        counters = {f"verifier_{k}": v for k, v in self.verifier.counters.items()}
        return {"vehicle": self.vehicle, "t": 0.0, "mission": "fake", "revision": self.revision,
                "position": [10.0 * self.vehicle, 5.0], "alt": 60.0, "fuel": 99.5, "mode": "AUTO.MISSION",
                "active_intention": "planning", "epoch": 7, "committed": "gate", "itinerary": [["gate", 12.0]],
                "link_ok": True, "recalled": False, "low_fuel": False, "failures": [], "constraints": ["crane", "fence"],
                "counters": {"deadline_misses": 1, "assumption_violated": 0, "host_preempted": 4, "dropped_messages": 2,
                             "rounds_timed_out": 3, **counters}}

    def _on_status(self, key: str, payload: bytes | None) -> bytes:
        reply = wire.StatusReply(vehicle=self.vehicle, t=self.t, status=self.status())
        return sign_peer(reply, self.key) if self.key is not None else wire.encode(reply)

    def close(self) -> None:
        for d in reversed(self._decls):
            d.close()
        self._decls.clear()
