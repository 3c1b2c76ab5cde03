"""One real ``Agent`` in process: the in-memory hub for Zenoh, a fake autopilot for MAVLink, the example mission.

What a peer and an operator see of it: it publishes proposals, takes a
commitment and uploads that visit to its autopilot, answers a status query,
takes a signed no-fly zone and serves it to peers, and drops (and counts) a
malformed message. Also: the intentions and the message handlers use only the
members of the agent that ``agentd.daemon.view`` declares, and a real agent
has every one of them.
"""

from __future__ import annotations

import ast
import asyncio
import contextlib
import inspect
import time
from pathlib import Path

import pytest

from agentd import wire
from agentd.autopilot import MAV_CMD_NAV_WAYPOINT, AutopilotError, MissionItem, Telemetry
from agentd.clock import FleetClock
from agentd.daemon import catchup, inbound, view
from agentd.daemon.agent import Agent
from agentd.daemon.cli import timing_network
from agentd.daemon.config import DaemonConfig
from agentd.model.template import load_mission
from agentd.security import Verifier, generate_keypair, load_signing_key, load_verify_keys, sign
from agentd.store import StateStore
from agentd.testing import MemoryHub, until
from agentd.transport.keys import Keys

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "missions" / "example.yaml"
SPEEDUP = 4.0  # a 2 s epoch every 0.5 s of wall time
HOME = (30.0, 30.0)  # vehicle 1's home in the example mission


class FakeAutopilot:
    """What the agent and its flight director use of ``agentd.autopilot.Autopilot``: records missions, reports a position."""

    def __init__(self, position: tuple[float, float] = HOME, *, upload_fails: bool = False) -> None:
        self.position = position
        self.upload_fails = upload_fails
        self.link_ok = True
        self.origin = None
        self.fuel_capacity = 100.0
        self.uploads: list[list[MissionItem]] = []
        self.commands: list[str] = []
        self._telemetry_cbs: list = []
        self._reached_cbs: list = []

    def on_telemetry(self, cb) -> None:  # type: ignore[no-untyped-def]
        self._telemetry_cbs.append(cb)

    def on_reached(self, cb) -> None:  # type: ignore[no-untyped-def]
        self._reached_cbs.append(cb)

    async def upload_mission(self, items) -> None:  # type: ignore[no-untyped-def]
        if self.upload_fails:
            raise AutopilotError("upload timed out (test)")
        self.uploads.append(list(items))

    async def start_mission(self, seq: int | None = None) -> None:
        self.commands.append(f"start {seq}")

    async def hold(self) -> None:
        self.commands.append("hold")

    async def return_to_launch(self) -> None:
        self.commands.append("rtl")

    async def report(self) -> None:
        """Telemetry at 10 Hz: parked at home, full, with a 3D fix."""
        while True:
            tel = Telemetry(east=self.position[0], north=self.position[1], alt=60.0, fuel=100.0, battery_pct=100.0, mode="AUTO.LOITER",
                            armed=True, gps_fix=3)
            for cb in self._telemetry_cbs:
                cb(tel)
            await asyncio.sleep(0.1)


def _agent(tmp_path: Path, hub: MemoryHub, verifier: Verifier, autopilot: FakeAutopilot) -> tuple[Agent, StateStore]:
    mission = load_mission(EXAMPLE)
    cfg = DaemonConfig(vehicle_id=1, fleet="demo", mission=mission, mission_path=EXAMPLE, state_dir=tmp_path / "state",
                       speedup=SPEEDUP, clock_epoch=time.time(), deadline_s=2.0, planning_s=0.4, seed=7,
                       state_period_s=0.2)
    store = StateStore(cfg.state_dir)
    agent = Agent(cfg, transport=hub.transport(1), autopilot=autopilot, store=store,  # type: ignore[arg-type]
                  clock=FleetClock(epoch=cfg.clock_epoch, speedup=cfg.speedup), network=timing_network(cfg),
                  verifier=verifier)
    return agent, store


@contextlib.asynccontextmanager
async def _flying(tmp_path: Path, hub: MemoryHub, verifier: Verifier,  # type: ignore[no-untyped-def]
                  autopilot: FakeAutopilot | None = None):
    """One agent running on ``hub`` with a reporting fake autopilot; stopped, and its store closed, on the way out."""
    autopilot = autopilot or FakeAutopilot()
    agent, store = _agent(tmp_path, hub, verifier, autopilot)
    reporting = asyncio.create_task(autopilot.report())
    running = asyncio.create_task(agent.run())  # starts at the first await inside the block
    try:
        yield agent, store, autopilot
    finally:
        agent.stop()
        await asyncio.wait_for(running, 5.0)
        reporting.cancel()
        store.close()


def test_one_agent_proposes_commits_uploads_answers_and_drops_garbage(tmp_path: Path) -> None:
    priv, _ = generate_keypair(tmp_path / "keys")
    gcs_key = load_signing_key(priv)
    verifier = Verifier(load_verify_keys(tmp_path / "keys"), fleet="demo")
    keys = Keys("demo")

    async def go() -> None:
        hub = MemoryHub()
        gcs = hub.transport("gcs")
        proposals: list[wire.Proposal] = []

        def heard(key: str, payload: bytes) -> None:
            msg = wire.decode(payload)
            if isinstance(msg, wire.Proposal):
                proposals.append(msg)

        gcs.subscribe(keys.proposal(), heard)
        async with _flying(tmp_path, hub, verifier) as (agent, store, autopilot):
            for name in view.HandlerHost.__annotations__:  # the state the handlers were declared to need is there
                assert hasattr(agent, name), name
            # it negotiates on the hub, commits to a visit and flies it
            await until(lambda: any(p.vehicle == 1 for p in proposals), 5.0, what="a proposal from vehicle 1")
            await until(lambda: autopilot.uploads, 6.0, what="a mission uploaded to the autopilot")
            committed = agent.status()["committed"]
            assert committed is not None
            items = autopilot.uploads[0]
            target = next(t for t in agent.beliefs.mission.targets if t.id == agent.status()["mavlink_target"])
            last = [i for i in items if i.command == MAV_CMD_NAV_WAYPOINT][-1]
            assert last.param1 == agent.beliefs.mission.t_obs  # the target, with its observation hold
            assert target.id == committed and "start 0" in autopilot.commands
            assert all(p.revision == 1 and p.epoch >= 0 for p in proposals)

            # an operator's status query is answered with what it flies
            replies = await gcs.query(keys.status(1), timeout=1.0)
            assert len(replies) == 1
            reply = wire.decode(replies[0][1])
            assert isinstance(reply, wire.StatusReply) and reply.vehicle == 1
            assert reply.status["mission"] == "example" and reply.status["revision"] == 1
            assert reply.status["position"] == list(HOME) and reply.status["negotiator"] == "patrol"
            assert reply.status["counters"]["flight_uploads"] >= 1 and reply.status["counters"]["epochs"] >= 1

            # a signed no-fly zone is taken, in force, and served to a peer that asks
            zone = sign("command", {"revision": 1, "target_vehicle": "all", "kind": "nfz_add", "issued_at": 10.0,
                                    "args": {"id": "crane", "polygon": [[500, 500], [520, 500], [520, 520]]},
                                    "fleet": "demo", "mission_revision": None}, gcs_key)
            await gcs.publish(keys.cmd("all"), zone)
            await until(lambda: agent.constraint_ids() == ["crane"], 2.0, what="the zone taken")
            await until(lambda: any(z.id == "crane" for z in agent.beliefs.mission.no_fly_zones), 2.0,
                        what="the zone in the beliefs")
            served = wire.decode((await gcs.query(keys.constraints(1), timeout=1.0))[0][1])
            assert isinstance(served, wire.ConstraintSet) and served.commands == (zone,)
            assert store.load_constraints(1)[0]["envelope"] == zone.hex()

            # a malformed message on the hub is dropped and counted, and the agent carries on
            before = agent.counters["dropped_messages"]
            await gcs.publish(keys.state(2), b"\xc1 not msgpack")
            await until(lambda: agent.counters["dropped_messages"] == before + 1, 2.0, what="the drop counted")
            assert agent.counters["dropped_not_msgpack"] == 1  # and by reason
            epochs = agent.driver.counters["epochs"]
            await until(lambda: agent.driver.counters["epochs"] > epochs, 3.0, what="another epoch negotiated")
            assert agent.counters["loop_restarts"] == 0 and agent.counters["belief_revision_errors"] == 0
        assert autopilot.commands[-1] == "hold"  # left the vehicle holding, as configured

    asyncio.run(asyncio.wait_for(go(), 30.0))


@pytest.mark.parametrize("upload_fails", [False, True])
def test_a_vehicle_sent_home_flies_around_the_no_fly_zone_on_its_layer(tmp_path: Path, upload_fails: bool) -> None:
    """Recalled beyond block-a: the way home goes around it at its own altitude, then RTL; RTL alone if no upload."""
    from shapely.geometry import LineString, Polygon

    from agentd.autopilot.items import MAV_CMD_NAV_RETURN_TO_LAUNCH
    from agentd.geo import geo_to_enu

    verifier = Verifier(load_verify_keys(generate_keypair(tmp_path / "keys")[1]), fleet="demo")
    far = (500.0, 500.0)  # the straight line home to (30, 30) crosses block-a

    async def go() -> None:
        autopilot = FakeAutopilot(far, upload_fails=upload_fails)
        async with _flying(tmp_path, MemoryHub(), verifier, autopilot) as (agent, _, _):
            await until(lambda: agent.beliefs.position == far and agent.beliefs.geometry is not None, 5.0,
                        what="the agent placed beyond the zone")
            await agent.go_home("recalled by the GCS")
            assert agent.status()["home_bound"]
            await until(lambda: agent._published is not None and agent._published.home_bound, 2.0,
                        what="a state saying it flies home")  # peers take it out of the patrol
            mission = agent.beliefs.mission
            if upload_fails:
                assert autopilot.commands[-1] == "rtl"  # getting home comes first
                return
            items = autopilot.uploads[-1]
            assert items[-1].command == MAV_CMD_NAV_RETURN_TO_LAUNCH and autopilot.commands[-1] == "start 0"
            wps = [i for i in items if i.command == MAV_CMD_NAV_WAYPOINT]
            assert {i.z for i in wps} == {mission.altitude_of(1)}  # its own layer, not the autopilot's RTL altitude
            track = [far] + [geo_to_enu(mission.origin, i.x / 1e7, i.y / 1e7) for i in wps]
            assert max(abs(a - b) for a, b in zip(track[-1], HOME)) < 0.5, track  # ends above home
            zone = next(z for z in mission.no_fly_zones if z.id == "block-a")
            assert LineString([far, HOME]).intersects(Polygon(zone.polygon))  # straight home would cross it
            assert not LineString(track).intersects(Polygon(zone.polygon)), track

    asyncio.run(asyncio.wait_for(go(), 30.0))


def test_a_commitment_observed_while_its_epoch_awaited_proposals_is_not_started_again(tmp_path: Path) -> None:
    """The epoch keeps the visit it began with; if that visit was observed meanwhile, it is done, not flown again."""
    from agentd.planning.itinerary import Itinerary, Visit

    verifier = Verifier(load_verify_keys(generate_keypair(tmp_path / "keys")[1]), fleet="demo")

    async def go() -> None:
        agent, store = _agent(tmp_path, MemoryHub(), verifier, FakeAutopilot())
        try:
            mission = load_mission(EXAMPLE)
            agent._accept(mission.revision, mission)
            b = agent.beliefs
            b.position = HOME
            for observed_meanwhile in (False, True):
                visit = Visit(target=2, arrive=agent.now_step() + 5, done=agent.now_step() + 7)
                agent._set_itinerary(Itinerary(vehicle=1, visits=(visit,), committed=True))
                assert agent.situation().committed == visit
                agent._negotiated_from = agent.situation().committed  # what negotiate() records as the epoch begins
                if observed_meanwhile:  # the observation completes while the proposals are awaited
                    agent._observed(b.problem.ids[2], agent.clock.now())
                await agent.enable(Itinerary(vehicle=1, visits=(visit,), committed=True))  # the epoch kept it
                committed = b.itinerary is not None and b.itinerary.committed
                assert committed is not observed_meanwhile, (observed_meanwhile, b.itinerary)
            await asyncio.sleep(0)  # the announcement task
        finally:
            store.close()

    asyncio.run(asyncio.wait_for(go(), 10.0))


# --- the declared views: what the intentions and the handlers use of the agent, and that Agent has it ---

def _members(protocol: type) -> set[str]:
    """The members a Protocol declares: its methods, properties and annotated attributes."""
    return ({n for n, v in vars(protocol).items()
             if (inspect.isfunction(v) or isinstance(v, property)) and not n.startswith("__")}
            | set(vars(protocol).get("__annotations__", {})))


def _used_on(tree: ast.AST, base: str) -> set[str]:
    """Attribute names read on the name ``base`` (``a.x``) and on ``self.agent`` (``self.agent.x``)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            v = node.value
            if isinstance(v, ast.Name) and v.id == base:
                out.add(node.attr)
            elif isinstance(v, ast.Attribute) and v.attr == "agent" and isinstance(v.value, ast.Name) and v.value.id == "self":
                out.add(node.attr)
    return out


def test_the_intentions_use_only_the_declared_view_and_the_agent_provides_it() -> None:
    declared = _members(view.IntentionView)
    for path in sorted((ROOT / "agentd" / "daemon" / "intentions").glob("*.py")):
        source = path.read_text()
        assert "daemon.agent" not in source, f"{path.name} imports the agent"
        used = _used_on(ast.parse(source), "a")
        assert used <= declared, f"{path.name} uses {sorted(used - declared)} beyond view.IntentionView"
    for name in declared:
        assert hasattr(Agent, name) or name in ("beliefs", "library", "config"), name
        if inspect.isfunction(getattr(view.IntentionView, name, None)):
            want = inspect.signature(getattr(view.IntentionView, name))
            have = inspect.signature(getattr(Agent, name))
            assert list(have.parameters) == list(want.parameters), name
            assert inspect.iscoroutinefunction(getattr(Agent, name)) == inspect.iscoroutinefunction(
                getattr(view.IntentionView, name)), name


@pytest.mark.parametrize("module, cls", [(inbound, "Inbound"), (catchup, "Catchup")])
def test_the_handlers_use_only_their_own_members_and_the_declared_host(module, cls) -> None:
    tree = ast.parse(Path(module.__file__).read_text())
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls)
    own = {f.name for f in node.body if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))}
    own |= {t.target.id for t in node.body if isinstance(t, ast.AnnAssign) and isinstance(t.target, ast.Name)}
    own |= {"_refusal_logs", "__dict__"}  # Inbound's lazily made refusal logs
    used = _used_on(node, "self")
    undeclared = used - own - _members(view.HandlerHost)
    assert not undeclared, f"{cls} uses {sorted(undeclared)} of the agent without declaring it in view.HandlerHost"
    for name in _members(view.HandlerHost):
        if inspect.isfunction(getattr(view.HandlerHost, name, None)):
            assert inspect.isfunction(getattr(Agent, name, None)), f"the agent lacks {name}"


def test_the_loop_never_waits_for_the_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Counters, the replay guard and peers' observations reach the disk from the store's thread, not the loop.

    An fsync on the asyncio loop held every intention past its budget whenever
    the disk was slow (16 daemons on one machine; an SD card on a companion
    computer): the daemon must keep flying while the disk catches up.
    """
    import os
    import threading

    verifier = Verifier({}, fleet="demo")
    keys = Keys("demo")
    synced: list[str] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        synced.append(threading.current_thread().name)
        real_fsync(fd)

    async def go() -> None:
        hub = MemoryHub()
        peer = hub.transport(2)
        async with _flying(tmp_path, hub, verifier) as (agent, store, _):
            await until(lambda: agent.driver.counters["epochs"] >= 1, 5.0, what="a first epoch")
            monkeypatch.setattr(os, "fsync", fsync)  # from here on: steady flight
            obs = wire.Observation(vehicle=2, target=agent.beliefs.mission.targets[0].id, t=agent.clock.now() - 1.0,
                                   seq=0)
            await peer.publish(keys.obs(2), wire.encode(obs))
            await until(lambda: any(o.vehicle == 2 for o in StateStore.load_observations(store)), 3.0,
                        what="the peer's observation on disk")
            await until(lambda: (store.dir / "counters.json").exists(), 4.0, what="the counters saved")

    asyncio.run(asyncio.wait_for(go(), 30.0))
    assert synced, "nothing was written to disk"
    assert "MainThread" not in synced, f"fsync on the event loop's thread: {synced}"


def test_garbage_is_collected_between_epochs_and_the_collector_given_back(tmp_path: Path) -> None:
    """Automatic collection is off while the agent flies (collector.py); cyclic garbage still goes, every epoch."""
    import gc
    import weakref

    class Node:
        pass

    verifier = Verifier({}, fleet="demo")
    assert gc.isenabled()

    async def go() -> None:
        hub = MemoryHub()
        async with _flying(tmp_path, hub, verifier) as (agent, store, _):
            await until(lambda: agent.driver.counters["epochs"] >= 1, 5.0, what="a first epoch")
            assert not gc.isenabled()  # no collection lands inside an intention
            cycle = Node()
            cycle.me = cycle  # type: ignore[attr-defined]
            gone = weakref.ref(cycle)
            del cycle
            await until(lambda: gone() is None, 3.0, what="the cycle collected at an epoch's middle")
            assert agent.status()["gc"]["passes"] >= 1

    asyncio.run(asyncio.wait_for(go(), 30.0))
    assert gc.isenabled()  # given back to the process
