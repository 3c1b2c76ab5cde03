"""The daemon's checks on live GCS missions and commands, in order, and that nothing refused burns its revision.

A command is checked: signature, key and fleet (the verifier), not a replay
(read, not recorded), of the type its key carries, addressed to this vehicle,
bound to the mission revision it flies (or to none), well formed (a zone it
may take); only then is its revision recorded in the replay guard. A refused
one leaves the guard as it was, so the operator's corrected resend, even with
the same or a lower revision, is taken. Every refusal counts in
``rejected_gcs`` and ``rejected_<reason>`` and is logged, rate-limited.
The multi-process version: tests/test_fleet_bound_commands.py.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest

from agentd import wire
from agentd.daemon.catchup import Catchup
from agentd.daemon.inbound import Inbound
from agentd.daemon.zones import ZoneCommands
from agentd.daemon.perceptions import MissionAccepted, OperatorCommand
from agentd.model.template import load_mission, mission_to_dict
from agentd.security import Verifier, generate_keypair, load_signing_key, load_verify_keys, sign
from agentd.store import StateStore

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "missions" / "example.yaml"
SQUARE = [[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]]
FLOWN = 3  # the mission revision the vehicle flies


@dataclass
class _Beliefs:
    revision: int = FLOWN
    mission: object | None = "a mission"


class Vehicle(Inbound, Catchup):
    """The agent attributes the GCS handlers read, around a real verifier and state store."""

    def __init__(self, verifier: Verifier, store: StateStore, *, vid: int = 2) -> None:
        self.vid, self.verifier, self.store = vid, verifier, store
        self.vehicle_key = None  # the missions here list no vehicle keys (tests/test_identity.py: those that do)
        self.beliefs = _Beliefs()
        self.counters: dict[str, int] = {"rejected_gcs": 0, "dropped_messages": 0}
        self.zone_commands = ZoneCommands(template={("nfz", "block-a")})
        self._mission_issued_at: float | None = None
        self.zones: list[str] = []
        self.perceptions: list[object] = []
        self.queue = self

    def put_nowait(self, perception: object) -> None:
        self.perceptions.append(perception)

    def _add_constraint(self, kind: str, args: dict[str, Any]) -> None:
        self.zones.append(args["id"])

    def refusals(self) -> dict[str, int]:
        return {k: v for k, v in self.counters.items() if k.startswith("rejected_") and k != "rejected_gcs" and v}


@pytest.fixture
def key(tmp_path):
    priv, _ = generate_keypair(tmp_path / "keys")
    return load_signing_key(priv), load_verify_keys(tmp_path / "keys")


@pytest.fixture
def vehicle(key, tmp_path):
    return Vehicle(Verifier(key[1], fleet="demo"), StateStore(tmp_path / "state"))


def command(key, revision: int, *, kind: str = "rtl", target: int | str = "all", mission_revision: int | None = FLOWN,
            args: dict[str, Any] | None = None, fleet: str = "demo") -> bytes:
    return sign("command", {"revision": revision, "target_vehicle": target, "kind": kind, "args": args or {},
                            "issued_at": 2000.0, "fleet": fleet, "mission_revision": mission_revision}, key)


def offer(key, revision: int, *, vehicles: tuple[int, ...] = (1, 2, 3, 4)) -> bytes:
    m = load_mission(EXAMPLE)
    m = replace(m, vehicles=tuple(v for v in m.vehicles if v.id in vehicles))
    return sign("mission", {"revision": revision, "mission": mission_to_dict(replace(m, revision=revision)),
                            "issued_at": 3000.0, "fleet": "demo"}, key)


def guard(vehicle: Vehicle, key, type_: str = "command") -> int | None:
    return vehicle.verifier.last_revision(key[0].id, type_)


def test_a_command_for_another_mission_revision_is_refused_and_does_not_burn_its_revision(vehicle, key, caplog):
    sk = key[0]
    with caplog.at_level(logging.WARNING):
        vehicle._on_cmd("k", command(sk, 100, mission_revision=FLOWN + 1))
    assert vehicle.perceptions == [] and guard(vehicle, key) is None
    assert vehicle.refusals() == {"rejected_wrong_revision": 1} and vehicle.counters["rejected_gcs"] == 1
    assert "command.rejected kind=rtl reason=wrong_revision" in caplog.text
    assert "bound to mission revision 4, this vehicle flies 3" in caplog.text
    # the operator's corrected resend carries the same revision (or, from a GCS clock behind, a lower one)
    vehicle._on_cmd("k", command(sk, 100))
    assert [type(p) for p in vehicle.perceptions] == [OperatorCommand] and guard(vehicle, key) == 100
    vehicle._on_cmd("k", command(sk, 99, kind="hold"))  # now a replay: 100 was taken
    assert vehicle.refusals() == {"rejected_wrong_revision": 1, "rejected_replay": 1}
    assert vehicle.store.load_replay_guard()[sk.id]["command"]["revision"] == 100  # kept across restarts


def test_a_bound_command_is_refused_by_a_vehicle_without_a_mission(vehicle, key):
    vehicle.beliefs.mission = None
    vehicle._on_cmd("k", command(key[0], 5))
    assert vehicle.refusals() == {"rejected_wrong_revision": 1} and guard(vehicle, key) is None
    vehicle._on_cmd("k", command(key[0], 5, mission_revision=None))  # unbound: whichever it flies (here none)
    assert len(vehicle.perceptions) == 1 and guard(vehicle, key) == 5


def test_a_command_for_another_vehicle_is_refused_whatever_key_it_came_on(vehicle, key):
    vehicle._on_cmd("uav/demo/gcs/cmd/all", command(key[0], 7, target=4))  # vehicle 4's, republished on cmd/all
    assert vehicle.refusals() == {"rejected_not_addressed": 1} and guard(vehicle, key) is None
    assert vehicle.perceptions == []
    vehicle._on_cmd("k", command(key[0], 7, target=2))
    assert len(vehicle.perceptions) == 1 and guard(vehicle, key) == 7


def test_a_zone_the_vehicle_cannot_take_is_refused_without_burning_its_revision(vehicle, key):
    template = {"id": "block-a", "polygon": SQUARE}
    vehicle._on_cmd("k", command(key[0], 10, kind="nfz_add", args=template))
    assert vehicle.refusals() == {"rejected_invalid": 1} and guard(vehicle, key) is None and vehicle.zones == []
    vehicle._on_cmd("k", command(key[0], 10, kind="nfz_add", args={"id": "crane", "polygon": SQUARE}))
    assert vehicle.zones == ["crane"] and guard(vehicle, key) == 10


@pytest.mark.parametrize("args, problem", [
    ({"kind": "fastest"}, "goal.kind: expected one of"),  # no such goal: it used to pass, burn 20, then fail
    ({"kind": "min_eci", "w_time": 1.0}, "weights apply only to kind: weighted"),
    ({"kind": "weighted", "w_eci": 0.0}, "expected at least one weight > 0"),
    ({"kind": "weighted", "w_eci": "1"}, "expected a number"),
])
def test_a_goal_the_vehicle_cannot_take_is_refused_without_burning_its_revision(vehicle, key, caplog, args, problem):
    with caplog.at_level(logging.WARNING):
        vehicle._on_cmd("k", command(key[0], 20, kind="goal", args=args))
    assert vehicle.refusals() == {"rejected_invalid": 1} and guard(vehicle, key) is None and vehicle.perceptions == []
    assert "command.rejected kind=goal reason=invalid" in caplog.text and problem in caplog.text
    vehicle._on_cmd("k", command(key[0], 20, kind="goal", args={"kind": "weighted", "w_eci": 1.0, "w_time": 0.5}))
    assert [type(p) for p in vehicle.perceptions] == [OperatorCommand] and guard(vehicle, key) == 20


def test_forgeries_and_other_fleets_are_refused_before_anything_else_and_counted(vehicle, key, tmp_path):
    stranger = load_signing_key(generate_keypair(tmp_path / "stranger")[0])
    vehicle._on_cmd("k", command(stranger, 1, mission_revision=FLOWN + 1))  # unknown key wins over wrong revision
    vehicle._on_cmd("k", command(key[0], 1, fleet="alpha", target=4))
    vehicle._on_cmd("k", b"\xc1 garbage")
    assert vehicle.refusals() == {"rejected_unknown_key": 1, "rejected_wrong_fleet": 1, "rejected_malformed": 1}
    assert vehicle.verifier.counters["unknown_key"] == 1 and guard(vehicle, key) is None


def test_a_signed_message_on_the_other_key_is_refused_and_leaves_both_guards_alone(vehicle, key):
    mission = offer(key[0], 50)
    vehicle._on_cmd("uav/demo/gcs/cmd/all", mission)  # a mission replayed on the command key
    vehicle._on_mission("uav/demo/gcs/mission", command(key[0], 60))  # and a command on the mission key
    assert vehicle.refusals() == {"rejected_wrong_type": 2}
    assert guard(vehicle, key, "mission") is None and guard(vehicle, key, "command") is None
    vehicle._on_mission("uav/demo/gcs/mission", mission)  # the real upload is not taken for a duplicate
    assert [type(p) for p in vehicle.perceptions] == [MissionAccepted] and guard(vehicle, key, "mission") == 50
    vehicle._on_cmd("k", command(key[0], 60))  # (the fake keeps flying revision 3)
    assert len(vehicle.perceptions) == 2 and guard(vehicle, key) == 60


def test_a_mission_the_vehicle_refuses_does_not_burn_its_revision(vehicle, key, caplog):
    with caplog.at_level(logging.WARNING):
        vehicle._on_mission("k", offer(key[0], 20, vehicles=(1, 3)))  # does not list vehicle 2
    assert vehicle.refusals() == {"rejected_invalid": 1} and guard(vehicle, key, "mission") is None
    assert "mission.rejected kind=revision-20 reason=invalid" in caplog.text
    vehicle._on_mission("k", offer(key[0], 20))  # the fixed template, same revision
    assert [type(p) for p in vehicle.perceptions] == [MissionAccepted] and guard(vehicle, key, "mission") == 20


def test_refusal_warnings_are_rate_limited_and_the_reasons_sum_to_the_total(vehicle, key, caplog):
    with caplog.at_level(logging.WARNING):
        for r in range(200):
            vehicle._on_cmd("k", command(key[0], 1000 + r, mission_revision=FLOWN + 1))
            vehicle._on_cmd("k", command(key[0], 2000 + r, target=9))
    lines = [r.getMessage() for r in caplog.records]
    assert len([m for m in lines if "reason=wrong_revision" in m]) == 1
    assert len([m for m in lines if "reason=not_addressed" in m]) == 1
    assert vehicle.refusals() == {"rejected_wrong_revision": 200, "rejected_not_addressed": 200}
    assert vehicle.counters["rejected_gcs"] == sum(vehicle.refusals().values()) and guard(vehicle, key) is None
