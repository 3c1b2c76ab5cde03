"""Vehicle identity over mutual TLS with real daemons: the certificate name binds every key, the key binds the body.

Two `agentd` daemons (vehicles 1 and 2) talk only over mTLS with the fleet ACL
(deploy/zenoh). A peer holding vehicle 3's genuine certificate (vehicle 3 is in
the mission but not flying) tries to speak for vehicle 2: on vehicle 2's keys
the ACL drops its puts, and on its own key the daemons see a body that names
another vehicle than the key and drop it (`dropped_wrong_sender`). None of its
observations reaches a state dir. This is the identity scheme docs/PROTOCOL.md
describes ("Vehicle identity").
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path

import pytest
from test_transport_zenoh_acl import free_port, make_pki

from agentd import wire
from agentd.transport.acl import fleet_acl
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport, make_config
from gcs.logs import read_observations
from sitl.fleet import Fleet
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
SPOOF_SEQ = 987_654


def tls_config(certs: Path, name: str, path: Path) -> Path:
    """A vehicle's Zenoh config: TLS links only, mutual authentication with the fleet CA."""
    tls = {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True, "verify_name_on_connect": True}
    for side in ("listen", "connect"):
        tls[f"{side}_certificate"] = str(certs / f"{name}.pem")
        tls[f"{side}_private_key"] = str(certs / f"{name}.key")
    path.write_text(json.dumps({"mode": "peer", "scouting": {"multicast": {"enabled": False}},
                                "transport": {"link": {"protocols": ["tls"], "tls": tls}}}))
    return path


def test_a_genuine_certificate_cannot_speak_for_another_vehicle(tmp_path: Path) -> None:
    certs = tmp_path / "pki"
    make_pki(certs, ["vehicle-1", "vehicle-2", "vehicle-3", "gcs"])
    acl = tmp_path / "acl.json5"
    acl.write_text(json.dumps(fleet_acl("demo", [1, 2, 3, 4])))
    ports = {v: free_port() for v in (1, 2, 3, 9)}
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1, 2], speedup=5.0)
    k = Keys(fleet.fleet)
    for vid in (1, 2):
        fleet.start_sitl(vid)
    for vid in (1, 2):
        other = 3 - vid
        argv = [sys.executable, "-m", "agentd.cli", "--id", str(vid), "--fleet", fleet.fleet, "--mission", str(MISSION),
                "--state-dir", str(fleet.state_dir(vid)), "--speedup", "5", "--clock-epoch", repr(fleet.clock_epoch),
                "--mavlink", f"udpin:127.0.0.1:{fleet.mav_ports[vid][1]}",
                "--zenoh-config", str(tls_config(certs, f"vehicle-{vid}", tmp_path / f"v{vid}.json5")),
                "--zenoh-acl", str(acl), "--listen", f"tls/127.0.0.1:{ports[vid]}",
                "--connect", f"tls/127.0.0.1:{ports[other]}"]
        fleet.agents[vid] = fleet._spawn(f"agentd-{vid}", argv)

    async def session(name: str, port: int) -> ZenohTransport:
        cfg = make_config(tls_config(certs, name, tmp_path / f"{name}.json5"), listen=[f"tls/127.0.0.1:{port}"],
                          connect=[f"tls/127.0.0.1:{ports[1]}", f"tls/127.0.0.1:{ports[2]}"], acl_file=acl)
        return await ZenohTransport.open(cfg)

    async def statuses() -> dict[int, dict]:  # type: ignore[type-arg]
        gcs = await session("gcs", ports[9])
        try:
            replies = await gcs.query(k.status(), timeout=1.5)
        finally:
            await gcs.close()
        out = {}
        for _, payload in replies:
            msg = wire.decode(payload)
            if isinstance(msg, wire.StatusReply):
                out[msg.vehicle] = msg.status
        return out

    async def attack() -> None:
        intruder = await session("vehicle-3", ports[3])
        try:
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline:
                now = fleet.mission_time()
                as_two = wire.encode(wire.Observation(vehicle=2, target="gate", t=now, seq=SPOOF_SEQ))
                await intruder.publish(k.obs(3), as_two)  # its own key, claiming vehicle 2
                await intruder.publish(k.obs(2), as_two)  # vehicle 2's key: the ACL refuses the put
                await intruder.publish(k.proposal(3), wire.encode(wire.Proposal(
                    vehicle=2, epoch=int(now // 2), round=0, revision=1, committed=None,
                    itinerary=(wire.Visit(target="gate", eta=now + 20),), utility=1.0, sent_at=now)))
                await intruder.publish(k.state(3), wire.encode(wire.VehicleState(
                    vehicle=1, t=now, position=(0.0, 0.0), alt=60.0, fuel=1.0, mode="AUTO", intention="Planning",
                    committed=None, epoch=1, revision=1, constraints="")))
                await asyncio.sleep(0.3)
        finally:
            await intruder.close()

    try:
        assert wait_until(lambda: len(asyncio.run(statuses())) == 2, 40), "the mTLS fleet did not come up"
        asyncio.run(attack())
        st = asyncio.run(statuses())
        assert set(st) == {1, 2}, st
        for vid, s in st.items():
            c = s["counters"]
            assert c.get("dropped_wrong_sender", 0) > 0, (vid, c)
            assert s["peers_alive"] == [3 - vid], s["peers_alive"]
            logged = read_observations(fleet.state_dir(vid)).observations
            assert not [o for o in logged if o.seq == SPOOF_SEQ], "a spoofed observation was persisted"
        assert all(p.poll() is None for p in fleet.agents.values())
    finally:
        fleet.stop()
