"""Fuzzing a running daemon over real Zenoh: random and mutated payloads on every key it listens to.

A plain session publishes ``FUZZ_PAYLOADS`` payloads (default 15 000, about 20 s
here; the issue's 20 000 in 60 s is ``FUZZ_PAYLOADS=20000``) drawn from a seeded
generator: valid messages with one field replaced by anything, bit flips,
truncations, random bytes, envelopes of the wrong type for the key, forged
signatures. The daemon must not crash, must still answer status, and every
message it dropped must be counted under a reason.
"""

from __future__ import annotations

import asyncio
import os
import random
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest

from agentd import wire
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport, make_config
from sitl.fleet import Fleet, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
PAYLOADS = int(os.environ.get("FUZZ_PAYLOADS", "15000"))
ODD_VALUES: list[Any] = [None, True, -1, 0, 2**63, -(2**63), 1e300, -1e300, float("inf"), float("nan"), "", "x" * 300,
                         "\x00\n\u202e", b"\xff" * 70, [], [[1, 2]] * 600, {}, {"a": {"b": {"c": []}}}, [None, "t", -5.0]]


def valid_bodies(now: float) -> list[tuple[str, dict[str, Any], int]]:
    """(key leaf, envelope dict, claimed vehicle) of well-formed messages from vehicle 2."""
    msgs = [
        wire.Proposal(vehicle=2, epoch=int(now // 2), round=1, revision=1, committed="gate",
                      itinerary=(wire.Visit(target="gate", eta=now + 10),), utility=0.5, sent_at=now),
        wire.Observation(vehicle=2, target="pier", t=now, seq=7),
        wire.VehicleState(vehicle=2, t=now, position=(100.0, 100.0), alt=60.0, fuel=50.0, mode="AUTO",
                          intention="Planning", committed=None, epoch=1, revision=1, constraints=""),
        wire.ConstraintSet(vehicle=2, revision=1, commands=(b"\x80",)),
    ]
    leaf = {"proposal": "proposal", "observation": "obs", "state": "state", "constraints": "constraints"}
    return [(leaf[m.TYPE], msgpack.unpackb(wire.encode(m)), 2) for m in msgs]


def mutate(rng: random.Random, now: float) -> tuple[str, bytes]:
    """One fuzzed (key leaf or gcs key, payload)."""
    leaf, env, _ = rng.choice(valid_bodies(now))
    how = rng.randrange(7)
    if how == 0:  # one body field replaced by anything
        body = dict(env["body"])
        body[rng.choice(list(body))] = rng.choice(ODD_VALUES)
        env = dict(env, body=body)
    elif how == 1:  # an envelope field replaced by anything
        env = dict(env, **{rng.choice(["v", "type", "from", "body"]): rng.choice(ODD_VALUES)})
    elif how == 2:  # a signed type with a forged signature, on the GCS keys
        body = {"revision": rng.randrange(2**40), "mission": {"name": "x"}, "issued_at": now, "fleet": "demo"}
        payload = msgpack.packb({"v": 1, "type": "mission", "from": "gcs", "body": body, "sig": rng.randbytes(64),
                                 "key": "00" * 8}, use_bin_type=True)
        return rng.choice(["gcs/mission", "gcs/cmd/all"]), payload
    elif how == 3:  # the wrong type for the key
        leaf = rng.choice(["proposal", "obs", "state"])
    packed = msgpack.packb(env, use_bin_type=True)
    if how == 4:  # bit flips
        raw = bytearray(packed)
        for _ in range(rng.randrange(1, 4)):
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
        packed = bytes(raw)
    elif how == 5:  # truncation
        packed = packed[: rng.randrange(len(packed))]
    elif how == 6:  # random bytes
        packed = rng.randbytes(rng.randrange(1, 200))
    return leaf, packed


def test_fuzzed_payloads_never_crash_the_daemon_and_every_drop_is_counted_by_reason(tmp_path: Path) -> None:
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1], speedup=5.0)
    fleet.start_sitl(1)
    fleet.start_agent(1)
    k = Keys(fleet.fleet)
    rng = random.Random(20261217)
    try:
        assert wait_until(lambda: asyncio.run(query_status(fleet, timeout=1.0)).get(1), 30)

        async def fuzz() -> int:
            t = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"], connect=[fleet.endpoint(1)]))
            sent = 0
            try:
                await asyncio.sleep(1.0)  # let the session reach the daemon before the first put
                started = time.monotonic()
                while sent < PAYLOADS:
                    for _ in range(50):
                        leaf, payload = mutate(rng, fleet.mission_time())
                        key = f"{k.prefix}/{leaf}" if leaf.startswith("gcs/") else k.vehicle(2, leaf)
                        await t.publish(key, payload)
                        sent += 1
                    await asyncio.sleep(0.02)  # paced: the point is the daemon's handling, not Zenoh's queues
                    if sent % 1000 == 0:
                        print(f"fuzz: {sent}/{PAYLOADS} payloads in {time.monotonic() - started:.1f} s", flush=True)
            finally:
                await t.close()
            return sent

        sent = asyncio.run(fuzz())
        st = wait_until(lambda: asyncio.run(query_status(fleet, timeout=2.0)).get(1), 20)
        assert st, "the daemon no longer answers status"
        assert fleet.agents[1].poll() is None and fleet.sitl[1].poll() is None
        c = st["counters"]
        by_reason = {name: v for name, v in c.items() if name.startswith("dropped_") and name != "dropped_messages"}
        assert sum(by_reason.values()) == c["dropped_messages"], by_reason
        assert c["dropped_messages"] > sent // 4, (sent, by_reason)  # most fuzz is for the unsigned handlers
        assert c["verifier_bad_signature"] + c["verifier_unknown_key"] + c["verifier_malformed"] > 0, c
        assert c["loop_restarts"] == 0 and c["belief_revision_errors"] == 0, c
        log = fleet.log("agentd-1")
        assert "handler_error" not in log and "Traceback" not in log, log[-3000:]
        print(f"fuzz: {sent} payloads, dropped {c['dropped_messages']}: {by_reason}")
    finally:
        fleet.stop()
