"""What per-vehicle identity costs: signing and checking every peer message, identity on against off in one run.

Three measurements, each printed with the on/off ratio (the machine is shared
and noisy: the ratio of figures taken side by side is what holds):

1. **Per message** (the codec alone): ``wire.encode`` against
   ``security.sign_peer`` (Ed25519 sign; "tagged": plus a link-key tag for
   each of 3 peers) and ``wire.decode_envelope`` against the same plus
   ``PeerKeys.verify`` (Ed25519 verify; "tagged": ``LinkKeys.check`` of our
   tag instead, what a peer holding the pair key does), for a patrol proposal,
   a state echoing 3 peers and an observation. Median of interleaved blocks.
2. **In the daemon's handler**: one real ``Agent`` (in process, the example
   mission, with and without vehicle keys; "tagged": with keys, and vehicle
   2's link key learnt) takes pre-built peer states and proposals through
   ``_on_state`` / ``_on_proposal``: decode, plausibility, signature or tag,
   replay guard, beliefs, inbox.
3. **On the negotiation** (``--seconds`` > 0): a real 4-daemon fleet
   (bench_negotiation.fly: sitl + agentd processes, Zenoh on 127.0.0.1) flown
   with identity off and on, ``--rounds`` times each in alternating order; the
   epoch traces' ``handler``, ``exchange`` and ``epoch`` p50/p99, and the ratio
   of their means.

Writes bench/results/identity.json.

    .venv/bin/python bench/bench_identity.py [--n 2000] [--seconds 25] [--speedup 5] [--rounds 2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey  # noqa: E402

from agentd import wire  # noqa: E402
from agentd.security import LinkKeys, PeerKeys, SigningKey, public_raw, sign_peer  # noqa: E402
from machine import machine  # noqa: E402  bench/machine.py (bench/ is a folder of scripts)

RESULTS = ROOT / "bench" / "results"
EXAMPLE = ROOT / "deploy" / "missions" / "example.yaml"
BLOCKS = 7  # interleaved blocks per figure: the median of them is reported


def _keys() -> dict[int, SigningKey]:
    return {v: SigningKey.from_private(Ed25519PrivateKey.generate()) for v in (1, 2, 3, 4)}


def _messages(t: float = 1200.5) -> dict[str, wire.Message]:
    visits = (wire.Visit(target="north-end", eta=t + 30), wire.Visit(target="market", eta=t + 86))
    return {
        "proposal": wire.Proposal(vehicle=2, epoch=600, round=1, revision=1, committed="north-end", itinerary=visits,
                                  utility=0.0123, sent_at=t, taking=True, plan=123456),
        "state": wire.VehicleState(vehicle=2, t=t, position=(120.5, 480.25), alt=65.0, fuel=88.5, mode="AUTO.MISSION",
                                   intention="Planning", committed="pier", epoch=600, revision=1, constraints="",
                                   echo=((1, t - 0.4, 0.01), (3, t - 0.3, 0.02), (4, t - 0.2, 0.015))),
        "observation": wire.Observation(vehicle=2, target="gate", t=t, seq=42),
    }


def _per_op_us(fn: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def _interleaved(off: Callable[[], object], on: Callable[[], object], n: int) -> dict[str, float]:
    """Median per-op microseconds of ``off`` and ``on``, measured in alternating blocks."""
    a, b = [], []
    for _ in range(BLOCKS):
        a.append(_per_op_us(off, n))
        b.append(_per_op_us(on, n))
    off_us, on_us = statistics.median(a), statistics.median(b)
    return {"off_us": round(off_us, 2), "on_us": round(on_us, 2), "added_us": round(on_us - off_us, 2),
            "ratio": round(on_us / off_us, 2)}


def _linked() -> tuple[LinkKeys, LinkKeys]:
    """Vehicle 2's link keys with 1, 3 and 4, and vehicle 1's with 2 (the reader of the tagged figures)."""
    two, one = LinkKeys(2, "demo"), LinkKeys(1, "demo")
    for v in (1, 3, 4):
        two.learn(v, one.public if v == 1 else LinkKeys(v, "demo").public)
    one.learn(2, two.public)
    return two, one


def per_message(n: int) -> dict[str, Any]:
    keys = _keys()
    mission_keys = PeerKeys({v: public_raw(k.public) for v, k in keys.items()})
    two, one = _linked()
    out: dict[str, Any] = {}
    for name, msg in _messages().items():
        plain, signed, tagged = wire.encode(msg), sign_peer(msg, keys[2]), sign_peer(msg, keys[2], two)

        def check() -> None:
            mission_keys.verify(wire.decode_envelope(signed))

        def check_tag() -> None:
            env = wire.decode_envelope(tagged)
            assert one.check(2, env.tagged_bytes, env.tags) is True  # type: ignore[arg-type]

        out[name] = {"bytes_off": len(plain), "bytes_on": len(signed), "bytes_tagged": len(tagged),
                     "publish": _interleaved(lambda: wire.encode(msg), lambda: sign_peer(msg, keys[2]), n),
                     "receive": _interleaved(lambda: wire.decode_envelope(plain), check, n),
                     "publish_tagged": _interleaved(lambda: wire.encode(msg), lambda: sign_peer(msg, keys[2], two), n),
                     "receive_tagged": _interleaved(lambda: wire.decode_envelope(plain), check_tag, n)}
    return out


def in_handler(n: int) -> dict[str, Any]:
    """Microseconds per peer message through the real agent's handler, with and without vehicle keys."""
    from agentd.clock import FleetClock
    from agentd.daemon.agent import Agent
    from agentd.daemon.cli import timing_network
    from agentd.daemon.config import DaemonConfig
    from agentd.model.template import load_mission
    from agentd.security import Verifier
    from agentd.store import StateStore
    from agentd.testing import MemoryHub

    keys = _keys()
    plain_mission = load_mission(EXAMPLE)
    keyed_mission = replace(plain_mission, vehicles=tuple(replace(v, key=public_raw(keys[v.id].public))
                                                          for v in plain_mission.vehicles))

    class Parked:  # what the agent touches of an autopilot before it flies
        link_ok, origin, fuel_capacity = True, None, 100.0

        def on_reached(self, cb: object) -> None:
            pass

    async def run(tmp: Path) -> dict[str, Any]:
        agents = {}
        two, _ = _linked()
        for tag, mission in (("off", plain_mission), ("on", keyed_mission), ("tagged", keyed_mission)):
            cfg = DaemonConfig(vehicle_id=1, fleet="demo", mission=mission, state_dir=tmp / tag, speedup=5.0,
                               clock_epoch=time.time() - 1000, deadline_s=2.0, planning_s=0.4)
            agent = Agent(cfg, transport=MemoryHub().transport(1), autopilot=Parked(),  # type: ignore[arg-type]
                          store=StateStore(cfg.state_dir), clock=FleetClock(epoch=cfg.clock_epoch, speedup=5.0),
                          network=timing_network(cfg), verifier=Verifier([], fleet="demo"), vehicle_key=keys[1])
            agent._accept(1, mission)
            if tag == "tagged":
                agent.link_keys.learn(2, two.public)  # type: ignore[union-attr]  # as from 2's first state
                two.learn(1, agent.link_keys.public)  # type: ignore[union-attr]
            agents[tag] = agent
        results: dict[str, Any] = {}
        for name, handler, key in (("state", "_on_state", "uav/demo/v/2/state"),
                                   ("proposal", "_on_proposal", "uav/demo/v/2/proposal")):
            figures: dict[str, list[float]] = {"off": [], "on": [], "tagged": []}
            for _ in range(BLOCKS):
                for tag, agent in agents.items():
                    now = agent.clock.now()
                    msgs = [replace(_messages(now)[name], **({"t": now + i * 1e-4} if name == "state"
                                                              else {"sent_at": now + i * 1e-4,
                                                                    "epoch": int(now // 2),
                                                                    "itinerary": (wire.Visit(target="pier", eta=now + 30),)}))
                            for i in range(n)]
                    payloads = [wire.encode(m) if tag == "off" else sign_peer(m, keys[2], two if tag == "tagged" else None)
                                for m in msgs]
                    fn = getattr(agent, handler)
                    dropped = agent.counters["dropped_messages"]
                    t0 = time.perf_counter()
                    for p in payloads:
                        fn(key, p)
                    figures[tag].append((time.perf_counter() - t0) / n * 1e6)
                    assert agent.counters["dropped_messages"] == dropped, agent.counters  # every one was taken
                    while not agent.queue.empty():
                        agent.queue.get_nowait()
            off_us, on_us, tag_us = (statistics.median(figures[t]) for t in ("off", "on", "tagged"))
            results[name] = {"off_us": round(off_us, 2), "on_us": round(on_us, 2),
                             "added_us": round(on_us - off_us, 2), "ratio": round(on_us / off_us, 2),
                             "tagged_us": round(tag_us, 2), "tagged_ratio": round(tag_us / off_us, 2),
                             "tagged_over_signed": round(tag_us / on_us, 2)}
        for agent in agents.values():
            agent.store.close()
        return results

    with tempfile.TemporaryDirectory() as tmp:
        return asyncio.run(run(Path(tmp)))


def on_the_fleet(seconds: float, speedup: float, rounds: int) -> dict[str, Any]:
    """Fly 4 daemons ``rounds`` x (off, on), the order flipped every round (off on, on off, ...) against drift."""
    from bench_negotiation import fly, proposal_bytes

    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(rounds):
            order = (("off", False), ("on", True)) if i % 2 == 0 else (("on", True), ("off", False))
            for tag, identity in order:
                print(f"[fleet {i + 1}/{rounds}] 4 daemons, identity {tag}, {seconds:g} s ...", flush=True)
                res = fly(4, seconds, speedup, Path(tmp), 0, proposal_bytes(4), tag=f"-{tag}-{i}", identity=identity)
                run: dict[str, Any] = {"identity": tag, "round": i + 1}
                if "phases" not in res:
                    run["error"] = res.get("error", "no figures")
                else:
                    run.update(epochs=res["epochs_counted"], rounds_timed_out=res["rounds_timed_out_in_window"],
                               **{ph: {q: res["phases"][f"{ph}_ms"].get(f"{q}_ms") for q in ("p50", "p99")}
                                  for ph in FLEET_PHASES})
                runs.append(run)
    out: dict[str, Any] = {"runs": runs}
    ok = {tag: [r for r in runs if r["identity"] == tag and "error" not in r] for tag in ("off", "on")}
    if ok["off"] and ok["on"]:
        mean = {tag: {ph: {q: statistics.mean(r[ph][q] for r in rs) for q in ("p50", "p99")} for ph in FLEET_PHASES}
                for tag, rs in ok.items()}
        out["mean"] = {tag: {ph: {q: round(v, 3) for q, v in d.items()} for ph, d in m.items()} for tag, m in mean.items()}
        out["ratio"] = {ph: {q: round(mean["on"][ph][q] / mean["off"][ph][q], 2) for q in ("p50", "p99")}
                        for ph in FLEET_PHASES}
    return out


FLEET_PHASES = ("handler", "exchange", "epoch")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=2000, help="messages per block (codec and handler figures)")
    p.add_argument("--seconds", type=float, default=25.0, help="flight per fleet run; 0 skips the fleet")
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--rounds", type=int, default=2, help="fleet runs per condition (order alternated)")
    p.add_argument("--json", type=Path, default=RESULTS / "identity.json")
    args = p.parse_args()
    load = os.getloadavg()
    report: dict[str, Any] = {"per_message": per_message(args.n)}
    print("per message (us, median of interleaved blocks; on = Ed25519 sign / decode + verify; "
          "tagged = sign + 3 link-key tags / decode + our tag checked):")
    for name, r in report["per_message"].items():
        for side in ("publish", "receive", "publish_tagged", "receive_tagged"):
            f = r[side]
            size = r["bytes_tagged"] if side.endswith("tagged") else r["bytes_on"]
            print(f"  {name:12s} {side:15s} off {f['off_us']:7.2f}  on {f['on_us']:7.2f}  +{f['added_us']:6.2f}  "
                  f"x{f['ratio']:.2f}   ({r['bytes_off']} -> {size} B)")
    report["handler"] = in_handler(max(200, args.n // 4))
    print("through the agent's handler (us per message):")
    for name, f in report["handler"].items():
        print(f"  {name:12s} off {f['off_us']:7.2f}  signed {f['on_us']:7.2f} (x{f['ratio']:.2f})  "
              f"tagged {f['tagged_us']:7.2f} (x{f['tagged_ratio']:.2f}; tagged/signed x{f['tagged_over_signed']:.2f})")
    if args.seconds > 0:
        report["fleet"] = fl = on_the_fleet(args.seconds, args.speedup, args.rounds)
        for r in fl["runs"]:
            if "error" in r:
                print(f"  fleet run {r['round']} identity {r['identity']}: {r['error']}")
                continue
            print(f"  fleet run {r['round']} identity {r['identity']:3s}: {r['epochs']} epochs, timed out "
                  f"{r['rounds_timed_out']}; " + ", ".join(f"{ph} p50 {r[ph]['p50']:.3f} p99 {r[ph]['p99']:.3f} ms"
                                                           for ph in FLEET_PHASES))
        if "ratio" in fl:
            print("  on/off (mean of the runs): " + ", ".join(f"{ph} p50 x{v['p50']:.2f} p99 x{v['p99']:.2f}"
                                                            for ph, v in fl["ratio"].items()))
    report["machine"] = machine(load)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
