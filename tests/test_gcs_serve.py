"""gcs serve without a fleet: the live view (pure), the page's actions, and the server over the in-memory hub.

The server tests run the real aiohttp server on 127.0.0.1 (an ephemeral port)
with the in-memory transport and fake vehicles that verify every signature, so
what is checked is what a browser would see and what a vehicle would receive.
"""

from __future__ import annotations

import asyncio
import functools
import io
import json
import re
from dataclasses import replace
from pathlib import Path

import aiohttp
import pytest

from agentd import wire
from agentd.model.mission import Mission
from agentd.model.template import load_mission
from agentd.security import (SigningKey, Verifier, generate_keypair, load_signing_key, load_verify_keys, public_raw,
                             sign_message, sign_peer)
from agentd.testing import MemoryHub
from agentd.transport.keys import Keys
from gcs import actions, commands, messages
from gcs.errors import ActionRefused
from gcs.link import Link
from gcs.live import FleetView
from gcs.serve import run_server
from gcs.serve_cli import ServeOptions
from gcs.config import GcsConfig
from gcs.testing import FakeVehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "missions" / "example.yaml"
MISSION = load_mission(EXAMPLE)
K = Keys("demo")
TOKEN = "0123456789abcdef-token"


def sync(fn):  # type: ignore[no-untyped-def]
    """Run an async test on a fresh event loop (the suite has no asyncio plugin)."""
    @functools.wraps(fn)
    def run(*args, **kwargs):  # type: ignore[no-untyped-def]
        return asyncio.run(fn(*args, **kwargs))
    return run


def state(vid: int, x: float, y: float, t: float = 10.0) -> wire.VehicleState:
    return wire.VehicleState(vehicle=vid, t=t, position=(x, y), alt=60.0, fuel=90.0, mode="AUTO.MISSION",
                             intention="planning", committed="gate", epoch=5, revision=1, constraints="")


# ---------------------------------------------------------------- the view


def test_frame_shows_vehicles_with_heading_trail_and_lost_after_silence() -> None:
    view = FleetView(MISSION)
    view.on_state(state(1, 0.0, 0.0), wall=100.0)
    view.on_state(state(1, 0.0, 10.0), wall=100.5)  # flying north
    view.on_state(state(2, 50.0, 50.0), wall=100.5)
    f = view.frame(wall=100.6)
    v1, v2 = f["vehicles"]
    assert (v1["id"], v1["position"], v1["heading"], v1["lost"]) == (1, [0.0, 10.0], 0.0, False)
    assert v1["trail"] == [[0.0, 0.0], [0.0, 10.0]]
    assert v2["lost"] is False
    later = view.frame(wall=100.5 + view.lost_after_s() + 0.1)
    assert [v["lost"] for v in later["vehicles"]] == [True, True]  # silent vehicles are kept, shown lost
    view.on_state(state(2, 51.0, 50.0), wall=102.5)
    view.on_alive(1, False)
    assert [(v["id"], v["lost"]) for v in view.frame(wall=102.6)["vehicles"]] == [(1, True), (2, False)]


def test_a_large_fleet_is_lost_after_its_longer_state_period() -> None:
    """16 vehicles publish a state every 1.07 s (wire.state_period_s): one missed state is no LOST."""
    homes = [replace(MISSION.vehicles[0], id=i, home=(30.0 * i, 30.0)) for i in range(1, 17)]
    view = FleetView(replace(MISSION, vehicles=tuple(homes)))
    assert view.lost_after_s() == pytest.approx(3 * 15 / 14)
    view.on_state(state(1, 0.0, 0.0), wall=100.0)
    assert view.frame(wall=102.2)["vehicles"][0]["lost"] is False  # two periods without a state
    assert view.frame(wall=103.3)["vehicles"][0]["lost"] is True


def test_observation_drops_idleness_and_eci_of_that_target_only() -> None:
    view = FleetView(MISSION)
    view.on_state(state(1, 0.0, 0.0, t=100.0), wall=1.0)
    before = {t["id"]: t for t in view.frame(wall=1.0)["targets"]}
    assert before["gate"]["idleness"] == 100.0 and before["gate"]["known"] is False
    view.on_observation(wire.Observation(vehicle=1, target="gate", t=95.0, seq=0))
    after = {t["id"]: t for t in view.frame(wall=1.0)["targets"]}
    assert after["gate"]["idleness"] == 5.0 and after["gate"]["known"] is True
    assert after["gate"]["eci"] < before["gate"]["eci"]
    assert after["depot"] == before["depot"]
    view.on_observation(wire.Observation(vehicle=1, target="nowhere", t=95.0, seq=1))
    assert view.counters["dropped"] == 1


def test_status_fields_are_read_defensively() -> None:
    view = FleetView(MISSION)
    view.on_status(3, {"mode": 7, "fuel": "lots", "counters": {"deadline_misses": 2, "rounds_timed_out": "x"},
                       "constraints": "not a list", "mavlink_mission": [[408500000, 142700000, 60, 0], "junk"],
                       "some_future_field": {"per_peer_delay_ms": {"2": 4.0}}})
    (v,) = view.frame(wall=0.0)["vehicles"]
    assert v["lost"] is True and v["mode"] == "7" and v["fuel"] is None and v["zones"] is None
    assert v["counters"] == {"deadline_misses": 2}
    view.on_status(3, {"counters": {"rounds_timed_out": 1, "peer_delay_ms_max": 40, "zeta": True}})
    assert list(view.frame(wall=0.0)["vehicles"][0]["counters"]) == ["rounds_timed_out", "peer_delay_ms_max"]
    assert v["path"] == [[0.0, 0.0]]  # the origin, in metres
    json.dumps(view.frame(wall=0.0))


# ---------------------------------------------------------------- actions

KNOWN = [1, 2, 3, 4]
SQUARE = [[300, 430], [380, 430], [380, 470], [300, 470]]


def parse(body: object, zones: list[dict] | None = None) -> actions.Action:
    return actions.parse_action(body, known_vehicles=KNOWN, flight_zones=zones or [], template_zones=["block-a", "crowd"])


def test_actions_build_the_cli_commands() -> None:
    a = parse({"action": "nfz_add", "id": "crane", "polygon": SQUARE, "vehicle": "all"})
    assert (a.kind, a.target, a.args["id"], len(a.args["polygon"])) == ("nfz_add", "all", "crane", 4)
    assert parse({"action": "rtl", "vehicle": 2}) == actions.Action(kind="rtl", target=2, args={})
    t = parse({"action": "threat_add", "id": "smoke", "polygon": SQUARE, "penalty": 0.5, "vehicle": "3"})
    assert (t.target, t.args["penalty"]) == (3, 0.5)
    r = parse({"action": "nfz_remove", "id": "crane"}, zones=[{"kind": "nfz", "id": "crane"}])
    assert (r.kind, r.target, r.args) == ("nfz_remove", "all", {"id": "crane"})


@pytest.mark.parametrize("body, words", [
    ({"action": "rtl", "vehicle": 9}, "vehicle 9 is not in this fleet"),
    ({"action": "rtl", "vehicle": "two"}, "expected a vehicle id"),
    ({"action": "launch"}, "unknown action"),
    ({"action": "nfz_add", "id": "z", "polygon": SQUARE[:2]}, "expected 3 to 64 points, got 2"),
    ({"action": "nfz_add", "id": "z", "polygon": [[0, 0], [1, "a"], [2, 2]]}, "point 2"),
    ({"action": "nfz_add", "id": "z", "polygon": [[0, 0], [100, 100], [100, 0], [0, 100]]}, "polygon"),  # a bow tie
    ({"action": "nfz_add", "id": "z", "polygon": [[0, 0]] * 65}, "expected 3 to 64 points"),
    ({"action": "nfz_add", "id": "", "polygon": SQUARE}, "zone id"),
    ({"action": "nfz_add", "id": "block-a", "polygon": SQUARE}, "taken by the mission template"),
    ({"action": "nfz_remove", "id": "block-a"}, "zone of the mission template"),
    ({"action": "nfz_remove", "id": "ghost"}, "no nfz 'ghost' was added in flight"),
    ({"action": "threat_add", "id": "z", "polygon": SQUARE, "penalty": "high"}, "penalty"),
    ([1, 2], "expected a JSON object"),
])
def test_bad_actions_are_refused_with_a_reason(body: object, words: str) -> None:
    with pytest.raises(ActionRefused, match=re.escape(words) if words != "polygon" else "polygon"):
        parse(body)


def test_confirmation_lists_each_vehicle_affected() -> None:
    vehicles = [{"id": 1, "lost": False, "mode": "AUTO.MISSION", "committed": "gate"}, {"id": 2, "lost": True}]
    rows = actions.affected(parse({"action": "hold", "vehicle": "all"}), vehicles)
    assert [(r["vehicle"], r["lost"], r["does"]) for r in rows] == [(1, False, "holds position"), (2, True, "holds position")]
    assert [r["vehicle"] for r in actions.affected(parse({"action": "rtl", "vehicle": 2}), vehicles)] == [2]
    silent = actions.affected(parse({"action": "resume", "vehicle": "all"}), vehicles, known=[1, 2, 3])
    assert [(r["vehicle"], r["lost"], r["now"]) for r in silent][2] == (3, True, "never heard from")


# ---------------------------------------------------------------- the server over the in-memory hub


class Served:
    """gcs serve on 127.0.0.1:<ephemeral> over a MemoryHub with two fake vehicles."""

    def __init__(self, tmp: Path, *, token: str | None, key: bool = True, mission: bool = True) -> None:
        self.priv, self.pub = generate_keypair(tmp / "keys")
        self.hub = MemoryHub()
        self.vehicles = [FakeVehicle(self.hub.transport(v), K, v, Verifier(load_verify_keys(self.pub), fleet="demo")).start()
                         for v in (1, 2)]
        self.opts = ServeOptions(host="127.0.0.1", port=0, token=token, rate_hz=10.0,
                                 key=load_signing_key(self.priv) if key else None)
        self.out, self.stop = io.StringIO(), asyncio.Event()
        self.url = ""
        self.view = FleetView(MISSION if mission else None)

    async def __aenter__(self) -> "Served":
        link = Link(self.hub.transport("gcs"), K)
        self.task = asyncio.create_task(run_server(GcsConfig(), self.opts, self.view, link,
                                                   fetch_mission=self.view.mission is None, out=self.out,
                                                   stop=self.stop))
        for _ in range(200):
            if m := re.search(r"live map at (http://\S+/)", self.out.getvalue()):
                self.url = m.group(1).split("?")[0]
                return self
            await asyncio.sleep(0.02)
        raise AssertionError(f"gcs serve did not start: {self.out.getvalue()}")

    async def __aexit__(self, *exc: object) -> None:
        self.stop.set()
        assert await asyncio.wait_for(self.task, 10) == 0

    def publish_state(self, vid: int, x: float) -> None:
        asyncio.get_running_loop().create_task(
            self.hub.transport(f"pub-{vid}").publish(K.state(vid), wire.encode(state(vid, x, 100.0))))


@sync
async def test_page_and_frames_need_the_token_and_show_the_fleet(tmp_path: Path) -> None:
    async with Served(tmp_path, token=TOKEN) as s, aiohttp.ClientSession() as http:
        for path in ("", "app.js", "ws", "api/action"):
            async with http.get(s.url + path) as r:
                assert r.status == 401, path
        async with http.get(s.url + "?token=wrong-token-0123456") as r:
            assert r.status == 401
        async with http.get(s.url, headers={"Authorization": f"Bearer {TOKEN}"}) as r:
            assert r.status == 200 and "gcs serve" in await r.text()
        s.publish_state(1, 10.0)
        async with http.ws_connect(s.url + f"ws?token={TOKEN}") as ws:
            hello = json.loads((await ws.receive(5)).data)
            assert hello["type"] == "hello" and hello["geometry"]["name"] == "example" and hello["actions"] is True
            frame: dict = {}
            for _ in range(50):
                frame = json.loads((await ws.receive(5)).data)
                if len(frame["vehicles"]) == 2 and frame["vehicles"][0]["position"]:
                    break
            assert frame["vehicles"][0]["position"] == [10.0, 100.0]
            assert frame["vehicles"][1]["zones"] == ["crane", "fence"]  # from the fake's status reply


@sync
async def test_actions_are_signed_and_sent_and_bad_ones_send_nothing(tmp_path: Path) -> None:
    async with Served(tmp_path, token=None) as s, aiohttp.ClientSession() as http:
        body = {"action": "nfz_add", "id": "crane-2", "polygon": SQUARE, "vehicle": "all"}
        async with http.post(s.url + "api/preview", json=body) as r:
            rows = (await r.json())["affected"]
            assert r.status == 200 and [a["vehicle"] for a in rows] == [1, 2, 3, 4]  # the mission's 3 and 4 too
            assert [a["now"] for a in rows][2:] == ["never heard from"] * 2
        assert not any(v.commands for v in s.vehicles)  # a preview sends nothing
        s.vehicles[1].revision = 4  # the fleet's current mission revision, as the status polls say
        for _ in range(200):
            if all(t.status.get("revision") is not None for t in s.view.vehicles.values()) and len(s.view.vehicles) == 2 \
                    and s.view.vehicles[2].status.get("revision") == 4:
                break
            await asyncio.sleep(0.02)
        async with http.post(s.url + "api/action", json=body) as r:
            assert r.status == 200 and (await r.json())["ok"] is True
        for _ in range(100):
            if all(v.commands for v in s.vehicles):
                break
            await asyncio.sleep(0.02)
        for v in s.vehicles:
            ((key, cmd),) = v.commands
            assert (key, cmd.kind, cmd.args["id"]) == (K.cmd("all"), "nfz_add", "crane-2")
            assert cmd.mission_revision == 4  # bound to the highest revision the fleet flies
        bad = [{"action": "nfz_add", "id": "x", "polygon": [[0, 0], [1, 1]]}, {"action": "rtl", "vehicle": 7}]
        for b in bad:
            async with http.post(s.url + "api/action", json=b) as r:
                assert r.status == 400 and (await r.json())["error"]
        async with http.post(s.url + "api/action", data=b"{not json", headers={"Content-Type": "application/json"}) as r:
            assert r.status == 400 and "not JSON" in (await r.json())["error"]
        # what another site's page could send through the operator's browser
        hold = json.dumps({"action": "hold", "vehicle": "all"})
        async with http.post(s.url + "api/action", data=hold, headers={"Content-Type": "text/plain"}) as r:
            assert r.status == 415
        async with http.post(s.url + "api/action", json={"action": "hold", "vehicle": "all"},
                             headers={"Origin": "http://evil.example"}) as r:
            assert r.status == 403 and "cross-origin" in (await r.json())["error"]
        async with http.post(s.url + "api/action", json={"action": "hold", "vehicle": "all"},
                             headers={"Host": "evil.example:8080"}) as r:
            assert r.status == 403 and "Host" in (await r.json())["error"]
        with pytest.raises(aiohttp.WSServerHandshakeError):
            await http.ws_connect(s.url + "ws", headers={"Origin": "http://evil.example"})
        await asyncio.sleep(0.3)
        assert [len(v.commands) for v in s.vehicles] == [1, 1] and not any(v.rejected for v in s.vehicles)


@sync
async def test_without_a_key_the_map_is_read_only(tmp_path: Path) -> None:
    async with Served(tmp_path, token=None, key=False) as s, aiohttp.ClientSession() as http:
        async with http.post(s.url + "api/action", json={"action": "hold", "vehicle": "all"}) as r:
            assert r.status == 403 and "without --key" in (await r.json())["error"]


@sync
async def test_malformed_vehicle_messages_are_dropped_and_counted(tmp_path: Path) -> None:
    async with Served(tmp_path, token=None) as s:
        t = s.hub.transport("rogue")
        await t.publish(K.state(1), b"\x93garbage")
        await t.publish(K.state(2), wire.encode(state(1, 0.0, 0.0)))  # vehicle 1's state on vehicle 2's key
        await t.publish(K.obs(1), wire.encode(state(1, 0.0, 0.0)))
        for _ in range(100):
            if s.view.counters["dropped"] >= 3:
                break
            await asyncio.sleep(0.02)
        assert s.view.counters["dropped"] == 3 and not s.task.done()
        assert s.view.vehicles[1].state is None  # nothing of the forged state was taken


def keyed(tmp_path: Path) -> tuple[dict[int, SigningKey], Mission]:
    """Vehicle keys 1..4, and the example mission listing them."""
    keys = {v: load_signing_key(generate_keypair(tmp_path / "ids", f"vehicle-{v}")[0]) for v in (1, 2, 3, 4)}
    listed = tuple(replace(v, key=public_raw(keys[v.id].public)) for v in MISSION.vehicles)
    return keys, replace(MISSION, vehicles=listed)


def forged_status(vid: int, key: SigningKey | None = None) -> bytes:
    msg = wire.StatusReply(vehicle=vid, t=0.0, status={"vehicle": vid, "mode": "FORGED", "revision": 99})
    return sign_peer(msg, key) if key is not None else wire.encode(msg)


def statuses_shown(view: FleetView) -> list[dict]:  # type: ignore[type-arg]
    """Every status reply the view takes from now on, in order."""
    shown: list[dict] = []  # type: ignore[type-arg]
    taken = view.on_status
    view.on_status = lambda vid, status: (shown.append(dict(status)), taken(vid, status))  # type: ignore[method-assign]
    return shown


@sync
async def test_with_vehicle_keys_in_the_mission_the_map_shows_only_what_each_vehicle_signed(tmp_path: Path) -> None:
    keys, mission = keyed(tmp_path)
    s = Served(tmp_path, token=None)
    s.view = FleetView(mission)
    for v in s.vehicles:  # the genuine vehicles sign their status replies
        v.key = keys[v.vehicle]
    shown = statuses_shown(s.view)
    s.hub.transport("forger-1").queryable(K.status(1), lambda k, p: forged_status(1))  # unsigned
    s.hub.transport("forger-2").queryable(K.status(2), lambda k, p: forged_status(2, keys[3]))  # 3 speaking for 2
    s.hub.transport("forger-3").queryable(K.status(3), lambda k, p: forged_status(3, keys[4]))  # 3 is not flying
    async with s:
        for _ in range(100):
            if len(shown) >= 2:
                break
            await asyncio.sleep(0.02)
        assert sorted(st["vehicle"] for st in shown[:2]) == [1, 2]
        assert not [st for st in shown if st.get("mode") == "FORGED"]
        assert sorted(s.view.vehicles) == [1, 2]  # vehicle 3 is not shown as answering
        dropped = s.view.counters["dropped"]
        assert dropped >= 3  # the three forged replies of the first round
        t = s.hub.transport("rogue")
        await t.publish(K.state(1), wire.encode(state(1, 400.0, 400.0)))  # unsigned
        await t.publish(K.state(1), sign_peer(state(1, 400.0, 400.0), keys[2]))  # vehicle 2 speaking for 1
        for _ in range(100):
            if s.view.counters["dropped"] >= dropped + 2:
                break
            await asyncio.sleep(0.02)
        assert s.view.counters["dropped"] >= dropped + 2 and s.view.vehicles[1].state is None
        await t.publish(K.state(1), sign_peer(state(1, 10.0, 20.0), keys[1]))
        for _ in range(100):
            if s.view.vehicles[1].state is not None:
                break
            await asyncio.sleep(0.02)
        assert s.view.vehicles[1].state is not None and s.view.vehicles[1].state.position == (10.0, 20.0)
        assert not [st for st in shown if st.get("mode") == "FORGED"]


@sync
async def test_the_fetched_mission_checks_even_the_first_status_round(tmp_path: Path) -> None:
    keys, mission = keyed(tmp_path)
    s = Served(tmp_path, token=None, mission=False)
    for v in s.vehicles:
        v.key, v.mission_envelope = keys[v.vehicle], sign_message(messages.mission_offer(mission, 5, 0.0, "demo"),
                                                                 load_signing_key(s.priv))
    shown = statuses_shown(s.view)
    s.hub.transport("forger").queryable(K.status(2), lambda k, p: forged_status(2))
    async with s:
        for _ in range(200):
            if len(shown) >= 4:  # two rounds
                break
            await asyncio.sleep(0.02)
        assert s.view.mission is not None and s.view.mission.revision == 5
        assert len(shown) >= 4 and not [st for st in shown if st.get("mode") == "FORGED"], shown
        assert s.view.counters["dropped"] >= 2  # the forged reply of each round


@sync
async def test_a_fleet_rekeyed_by_a_newer_revision_is_followed_and_an_older_one_never_taken_back(tmp_path: Path) -> None:
    old_keys, rev5 = keyed(tmp_path / "old")
    new_keys, rev6 = keyed(tmp_path / "new")
    s = Served(tmp_path, token=None, mission=False)
    gcs = load_signing_key(s.priv)
    offer5 = sign_message(messages.mission_offer(rev5, 5, 0.0, "demo"), gcs)
    offer6 = sign_message(messages.mission_offer(rev6, 6, 0.0, "demo"), gcs)
    for v in s.vehicles:
        v.key, v.mission_envelope, v.revision = old_keys[v.vehicle], offer5, 5
    shown = statuses_shown(s.view)

    async def until_shown(vid: int, revision: int, seconds: float) -> None:
        for _ in range(int(seconds / 0.05)):
            if any(st["vehicle"] == vid and st.get("revision") == revision for st in shown):
                return
            await asyncio.sleep(0.05)
        raise AssertionError(f"no status of vehicle {vid} at revision {revision}: {s.view.counters}")

    async with s:
        await until_shown(1, 5, 5.0)
        # revision 6 lists new keys and both vehicles sign with them: every reply fails revision 5's keys, and
        # none says it flies a newer revision; the dropped replies make the feed fetch the mission again
        for v in s.vehicles:
            v.key, v.mission_envelope, v.revision = new_keys[v.vehicle], offer6, 6
        s.vehicles[1].mission_envelope = offer5  # a laggard still serves revision 5
        await until_shown(1, 6, 6.0)
        assert s.view.mission is not None and s.view.mission.revision == 6
        s.vehicles[0].mission_envelope = None  # now only the laggard's revision 5 is served
        s.hub.transport("forger").queryable(K.status(1), lambda k, p: forged_status(1))  # drops: fetches again
        fetched = s.view.counters["dropped"]
        for _ in range(100):
            if s.view.counters["dropped"] >= fetched + 4:  # > 2 s of rounds: at least one more fetch
                break
            await asyncio.sleep(0.05)
        assert s.view.mission.revision == 6  # not taken back to the older revision the laggard serves


@sync
async def test_without_a_mission_file_the_signed_mission_is_fetched_from_the_fleet(tmp_path: Path) -> None:
    s = Served(tmp_path, token=None, mission=False)
    forger = load_signing_key(generate_keypair(tmp_path / "forger")[0])
    offers = {"real": sign_message(messages.mission_offer(MISSION, 5, 0.0, "demo"), load_signing_key(s.priv)),
              "forged": sign_message(messages.mission_offer(replace(MISSION, name="forged"), 9, 0.0, "demo"), forger)}
    for i, envelope in enumerate(offers.values()):  # two vehicles serve it, as agentd does after an upload
        s.hub.transport(f"serving-{i}").queryable(K.mission(), lambda k, p, e=envelope: e)
    async with s:
        for _ in range(200):
            if s.view.mission is not None:
                break
            await asyncio.sleep(0.02)
        assert s.view.mission is not None and (s.view.mission.name, s.view.mission.revision) == ("example", 5)
        assert s.view.counters["dropped"] >= 1  # the forged one, refused by its signature


@sync
async def test_zones_in_force_come_from_the_vehicles_signed_constraint_sets_and_can_be_removed(tmp_path: Path) -> None:
    async with Served(tmp_path, token=None) as s, aiohttp.ClientSession() as http:
        key, forger = load_signing_key(s.priv), load_signing_key(generate_keypair(tmp_path / "forger")[0])
        crane = messages.command("nfz_add", "all", messages.nfz_args("crane", "300,430 380,430 380,470"), 10.0, "demo")
        lifted = messages.command("nfz_add", "all", messages.nfz_args("gone", "300,430 380,430 380,470"), 10.0, "demo")
        lift = messages.command("nfz_remove", "all", {"id": "gone"}, 11.0, "demo")
        fake = messages.command("nfz_add", "all", messages.nfz_args("fake", "0,0 50,0 50,50"), 12.0, "demo")
        held = (sign_message(crane, key), sign_message(lifted, key), sign_message(lift, key), sign_message(fake, forger))
        reply = wire.encode(wire.ConstraintSet(vehicle=1, revision=MISSION.revision, commands=held))
        s.hub.transport("holder").queryable(K.constraints(1), lambda k, p: reply)
        for _ in range(200):  # polled every 2 s
            if s.view.zones:
                break
            await asyncio.sleep(0.05)
        assert [(z["kind"], z["id"], z["template"]) for z in s.view.zones] == [("nfz", "crane", False)]
        assert s.view.counters["dropped"] >= 1  # the forged one
        body = {"action": "nfz_remove", "id": "crane", "vehicle": "all"}
        async with http.post(s.url + "api/action", json=body) as r:
            assert r.status == 200, await r.text()
        for _ in range(100):
            if all(v.commands for v in s.vehicles):
                break
            await asyncio.sleep(0.02)
        assert [(c.kind, c.args) for v in s.vehicles for _, c in v.commands] == [("nfz_remove", {"id": "crane"})] * 2


def test_serve_options_are_checked_before_anything_listens(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["--listen", "nowhere:80", "--mission", str(EXAMPLE)], "expected an IP address"),
                        (["--listen", "127.0.0.1:99999", "--mission", str(EXAMPLE)], "port must be 0..65535"),
                        (["--token", "short", "--mission", str(EXAMPLE)], "--token"),
                        (["--rate", "100", "--mission", str(EXAMPLE)], "--rate"),
                        ([], "--mission")):
        assert commands.main(["serve", *argv]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err
