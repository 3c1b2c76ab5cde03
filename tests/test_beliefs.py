"""Belief revision: the lookup table maps each perception to its belief change and its Table 4-2 event."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from agentd.autopilot import Telemetry
from agentd.daemon.beliefs import REVISION_TABLE, Beliefs, install_mission, revise
from agentd.daemon.perceptions import (EpochTick, EventKind, MissionAccepted, NewNoFlyZone, NewThreat, OperatorCommand,
                                       PeerObservation, PeerPresence, Perception, TelemetryUpdate, ZonesLifted)
from agentd.model.mission import FuelConfig, NoFlyZone, Threat
from agentd.model.template import load_mission
from agentd.wire import Command, Observation

MISSION = load_mission(Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml")


def beliefs() -> Beliefs:
    b = Beliefs(vehicle=1)
    install_mission(b, 1, MISSION, now=10.0)
    b.position = (30.0, 30.0)
    return b


def test_every_perception_type_has_a_rule() -> None:
    assert set(REVISION_TABLE) == set(Perception.__args__)  # type: ignore[attr-defined]


def test_mission_installs_a_fresh_idleness_picture() -> None:
    b = Beliefs(vehicle=1)
    events = revise(b, MissionAccepted(revision=3, mission=MISSION), 42.0)
    assert [e.kind for e in events] == [EventKind.COMMAND]
    assert b.revision == 3 and b.last_obs == [42] * len(MISSION.targets)


def test_the_fuel_threshold_is_computed_again_once_the_vehicle_has_moved_or_the_zones_changed() -> None:
    b = beliefs()
    b.mission = replace(MISSION, fuel=FuelConfig(capacity=100.0, burn_per_m=0.1, f_min=10.0))
    first = b.fuel_threshold()
    assert first == b._fuel_threshold_now()
    b.position = (32.0, 31.0)  # 2.2 m on: the last value still holds
    assert b.fuel_threshold() == first
    b.position = (300.0, 300.0)  # far: computed anew, and exact again
    moved = b.fuel_threshold()
    assert moved == b._fuel_threshold_now() and moved != first
    revise(b, NewNoFlyZone(zone=NoFlyZone(id="wall", polygon=((250.0, 250.0), (350.0, 250.0), (350.0, 290.0)))), 20.0)
    old_problem = b._fuel_at[0]
    assert b.problem is not old_problem
    assert b.fuel_threshold() == b._fuel_threshold_now()  # new legs, new threshold: not the old problem's value
    assert b._fuel_at[0] is b.problem


def test_telemetry_updates_position_and_raises_fuel_level_once() -> None:
    b = beliefs()
    b.mission = replace(MISSION, fuel=FuelConfig(capacity=100.0, burn_per_m=0.1, f_min=10.0))
    events = revise(b, TelemetryUpdate(telemetry=Telemetry(east=30.0, north=30.0, fuel=90.0)), 11.0)
    assert b.position == (30.0, 30.0) and b.fuel == 90.0 and events == []
    events = revise(b, TelemetryUpdate(telemetry=Telemetry(east=30.0, north=30.0, fuel=20.0)), 12.0)
    assert [e.kind for e in events] == [EventKind.FUEL_LEVEL] and b.low_fuel
    assert revise(b, TelemetryUpdate(telemetry=Telemetry(east=30.0, north=30.0, fuel=19.0)), 13.0) == []


def test_new_no_fly_zone_and_threat_rebuild_the_geometry_and_keep_idleness() -> None:
    b = beliefs()
    b.last_obs[0] = 99
    zone = NoFlyZone(id="z", polygon=((300.0, 430.0), (380.0, 430.0), (380.0, 470.0), (300.0, 470.0)))
    events = revise(b, NewNoFlyZone(zone=zone), 20.0)
    assert [e.kind for e in events] == [EventKind.NO_FLY_ZONE]
    assert not b.geometry.is_free((340.0, 450.0)) and b.last_obs[0] == 99
    threat = Threat(id="h", polygon=((0.0, 0.0), (50.0, 0.0), (50.0, 50.0), (0.0, 50.0)), penalty=1.0)
    assert [e.kind for e in revise(b, NewThreat(threat=threat), 21.0)] == [EventKind.THREAT]
    assert b.geometry.exposure(((10.0, 10.0), (40.0, 10.0))) == pytest.approx(30.0)


def test_lifted_zones_free_their_space_and_leave_the_template_alone() -> None:
    b = beliefs()
    b.last_obs[2] = 77
    zone = NoFlyZone(id="z", polygon=((300.0, 430.0), (380.0, 430.0), (380.0, 470.0), (300.0, 470.0)))
    threat = Threat(id="h", polygon=((0.0, 0.0), (50.0, 0.0), (50.0, 50.0), (0.0, 50.0)), penalty=1.0)
    revise(b, NewNoFlyZone(zone=zone), 20.0)
    revise(b, NewThreat(threat=threat), 21.0)
    events = revise(b, ZonesLifted(no_fly_zones=frozenset({"z"}), threats=frozenset({"h"})), 22.0)
    assert [e.kind for e in events] == [EventKind.COMMAND]
    assert b.geometry.is_free((340.0, 450.0)) and b.geometry.exposure(((10.0, 10.0), (40.0, 10.0))) == 0.0
    assert [z.id for z in b.mission.no_fly_zones] == ["block-a"] and [t.id for t in b.mission.threats] == ["crowd"]
    assert not b.geometry.is_free((320.0, 300.0))  # the template's block is still there
    assert b.last_obs[2] == 77 and b.problem.geometry is b.geometry


def test_commands_change_the_desires() -> None:
    b = beliefs()

    def cmd(what: str, **args) -> OperatorCommand:
        return OperatorCommand(command=Command(revision=1, target_vehicle="all", kind=what, args=args, issued_at=0.0,
                                               fleet="demo", mission_revision=None))

    revise(b, cmd("rtl"), 1.0)
    assert b.recalled
    revise(b, cmd("resume"), 2.0)
    assert not b.recalled
    revise(b, cmd("goal", kind="min_threat"), 3.0)
    assert b.goal.kind.value == "min_threat"


def test_observations_from_peers_only_move_idleness_forward() -> None:
    b = beliefs()
    k = 2
    tid = MISSION.targets[k].id
    revise(b, PeerObservation(observation=Observation(vehicle=2, target=tid, t=50.0, seq=0)), 50.0)
    assert b.last_obs[k] == 50
    revise(b, PeerObservation(observation=Observation(vehicle=3, target=tid, t=40.0, seq=0)), 51.0)
    assert b.last_obs[k] == 50
    assert not b.observe("no-such-target", 60.0)


def test_a_peer_state_brings_the_observations_whose_messages_were_missed() -> None:
    """After a cut each half knows only its own observations; the peers' states carry theirs (0: none yet)."""
    from agentd.daemon.perceptions import PeerState
    from agentd.wire import VehicleState

    b = beliefs()  # took the mission at step 10: "not observed yet" is 10 here, 0 on the wire
    n = len(MISSION.targets)
    b.observe(MISSION.targets[0].id, 60.0)
    assert b.seen() == (60,) + (0,) * (n - 1)

    def state(seen, revision=1, t=70.0):
        return PeerState(state=VehicleState(vehicle=2, t=t, position=(0.0, 0.0), alt=60.0, fuel=50.0, mode="AUTO",
                                            intention="idle", committed=None, epoch=3, revision=revision,
                                            constraints="", seen=tuple(seen)))

    peer = [0] * n
    peer[0], peer[1], peer[2] = 55, 64, 5  # older than mine; news; before I took the mission (stays "not yet")
    revise(b, state(peer), 70.0)
    assert b.last_obs[:3] == [60, 64, 10] and b.seen_caught_up == 1 and b.seen_refused == 0
    assert b.seen()[:3] == (60, 64, 0)
    later = list(peer)
    later[3] = 69
    for refused in (state(later, revision=2), state(later[:-1]), state([*later[:-1], 90])):  # other mission, count, future
        revise(b, refused, 70.0)
    assert b.last_obs[3] == 10 and b.seen_refused == 3
    revise(b, state([0] * n), 70.0)  # an older sender's empty list, or a peer that saw nothing: nothing changes
    assert b.last_obs[:3] == [60, 64, 10]


def test_presence_and_epochs() -> None:
    b = beliefs()
    revise(b, PeerPresence(vehicle=2, alive=True), 1.0)
    revise(b, PeerPresence(vehicle=3, alive=True), 1.0)
    revise(b, PeerPresence(vehicle=3, alive=False), 2.0)
    assert b.alive_peers() == {2}
    assert [e.kind for e in revise(b, EpochTick(epoch=7), 14.0)] == [EventKind.EPOCH] and b.epoch == 7


def test_a_peer_out_of_sight_a_moment_ago_is_still_a_member_within_the_grace() -> None:
    """The plan's members keep a peer whose token dropped less than ``grace`` ago; presence itself does not."""
    b = beliefs()
    revise(b, PeerPresence(vehicle=2, alive=True), 1.0)
    revise(b, PeerPresence(vehicle=2, alive=False), 10.0)
    assert b.alive_peers(11.0) == set()
    assert b.alive_peers(11.0, grace=5.0) == {2} and b.alive_peers(15.0, grace=5.0) == {2}
    assert b.alive_peers(15.5, grace=5.0) == set()  # gone longer than the grace
    revise(b, PeerPresence(vehicle=2, alive=False), 14.0)  # a repeated "down" does not restart the grace
    assert b.alive_peers(15.5, grace=5.0) == set()
    revise(b, PeerPresence(vehicle=3, alive=False), 12.0)  # never up: never a member
    assert 3 not in b.alive_peers(12.5, grace=5.0)
