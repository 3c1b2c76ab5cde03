"""``agentd --id N``: the onboard daemon's command line."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

from agentd.errors import AgentError, MissionError

log = logging.getLogger("agentd")

HELP = """\
Run the onboard agent of vehicle N: find the peers, take the mission, negotiate
each decision epoch with the fleet over Zenoh (peer to peer, no router) and fly
the agreed visits by uploading MAVLink missions to the autopilot.

Examples:
  agentd --id 1 --mission deploy/missions/example.yaml --state-dir /var/lib/agentd
  agentd --id 2 --zenoh-config deploy/zenoh/peer.json5 --mavlink udpin:127.0.0.1:14542
  agentd --id 3 --mission site.yaml --vehicle-key keys/vehicle-3.key   (the mission lists vehicle keys)
  agentd verify --deadline 10 --planning 4     (timing verification, see agentd verify --help)
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agentd", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--id", type=int, required=True, help="vehicle id = the autopilot's MAVLink system id (1..255)")
    p.add_argument("--fleet", default="demo", help="fleet name: the Zenoh key space uav/<fleet>/… (default: demo)")
    p.add_argument("--mission", type=Path, help="mission template preloaded on the vehicle, used until a newer revision arrives")
    p.add_argument("--state-dir", type=Path, default=None,
                   help="durable state: accepted mission, counters, observation log (default: ./state/vehicle-N)")
    p.add_argument("--mavlink", default=None,
                   help="autopilot link URL: udpin:HOST:PORT (listen) or udpout:HOST:PORT (default: udpin:127.0.0.1:14540+N)")
    p.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 config file (peer mode and scouting off unless it says otherwise)")
    p.add_argument("--zenoh-acl", type=Path,
                   help="Zenoh access-control block (python -m agentd.transport.acl writes one) replacing the config's; "
                        "needs mTLS links to identify peers (deploy/zenoh/README.md)")
    p.add_argument("--listen", action="append", default=[], help="Zenoh listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint of a peer to connect to (repeatable)")
    p.add_argument("--trusted-keys", action="append", type=Path, default=[],
                   help="GCS public key file or directory; GCS missions/commands signed by others are rejected")
    p.add_argument("--vehicle-key", type=Path, default=None,
                   help="this vehicle's Ed25519 private key (gcs keygen --vehicle N): signs its proposals, states and "
                        "observations; required when the mission lists vehicle keys")
    p.add_argument("--speedup", type=float, default=1.0, help="mission clock speed (SITL faster than real time); 1 on a real vehicle")
    p.add_argument("--clock-epoch", type=float, default=0.0,
                   help="UNIX time at which mission time is 0; every process of a fleet must use the same (default 0: UTC)")
    p.add_argument("--on-exit", choices=("hold", "rtl"), default="hold", help="what the vehicle does when the daemon stops")
    p.add_argument("--deadline", type=float, default=0.5, help="reaction deadline, wall seconds (default 0.5)")
    p.add_argument("--br-time", type=float, default=0.02, help="belief revision (Reactive) budget, seconds")
    p.add_argument("--safe-path-time", type=float, default=0.02, help="Safe-Path budget, seconds")
    p.add_argument("--broker-time", type=float, default=0.02, help="Broker budget, seconds")
    p.add_argument("--planning-budget", type=float, default=None,
                   help="Planning budget, seconds; default: the largest the timing analysis (SPIN) proves safe. "
                        "An unsafe value is refused at startup.")
    p.add_argument("--tick", type=float, default=0.01, help="time granularity of the timing model, seconds")
    p.add_argument("--round-timeout", type=float, default=None,
                   help="longest wait for the peers' proposals of a round, seconds (default: the mission's dsa.round_timeout_s)")
    p.add_argument("--max-expansions", type=int, default=48, help="node budget of one planning call")
    p.add_argument("--seed", type=int, default=0, help="seed of the negotiation's random choices")
    p.add_argument("--planner-slowdown", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.add_argument("--log-format", default="text", choices=("text", "json"), help="text lines or one JSON object per line")
    return p


class JsonFormatter(logging.Formatter):
    def __init__(self, vehicle: int) -> None:
        super().__init__()
        self.vehicle = vehicle

    def format(self, record: logging.LogRecord) -> str:
        event, _, rest = record.getMessage().partition(" ")
        doc: dict[str, object] = {"t": round(record.created, 3), "level": record.levelname.lower(),
                                  "logger": record.name, "vehicle": self.vehicle, "event": event}
        for part in rest.split(" "):
            k, eq, v = part.partition("=")
            if eq:
                doc[k] = v
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc)


def setup_logging(level: str, fmt: str, vehicle: int) -> None:
    handler = logging.StreamHandler(sys.stderr)
    if fmt == "json":
        handler.setFormatter(JsonFormatter(vehicle))
    else:
        handler.setFormatter(logging.Formatter(f"%(asctime)s v{vehicle} %(levelname)s %(name)s %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def main(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from agentd.daemon.config import DaemonConfig
    from agentd.model.template import load_mission
    from agentd.security import identity_problem, load_signing_key

    setup_logging(args.log_level, args.log_format, args.id)
    try:
        mission = load_mission(args.mission) if args.mission else None
        if mission is not None and args.id not in {v.id for v in mission.vehicles}:
            raise MissionError(f"vehicle {args.id} is not in the vehicles list (it has "
                               f"{', '.join(str(v.id) for v in mission.vehicles)})", source=str(args.mission), path="vehicles")
        vehicle_key = load_signing_key(args.vehicle_key) if args.vehicle_key else None
        problem = identity_problem(mission.vehicle_keys(), args.id, vehicle_key) if mission is not None else None
        if problem is not None:  # flying deaf and unheard is worse than not flying: refuse before anything starts
            raise MissionError(problem, source=str(args.mission), path="vehicles")
        cfg = DaemonConfig(
            vehicle_id=args.id, fleet=args.fleet, mission=mission, mission_path=args.mission,
            state_dir=args.state_dir or Path("state") / f"vehicle-{args.id}",
            mavlink_url=args.mavlink or f"udpin:127.0.0.1:{14540 + args.id}",
            zenoh_config=args.zenoh_config, zenoh_acl=args.zenoh_acl, listen=tuple(args.listen), connect=tuple(args.connect),
            trusted_keys=tuple(args.trusted_keys), vehicle_key=args.vehicle_key, speedup=args.speedup, clock_epoch=args.clock_epoch,
            on_exit=args.on_exit, deadline_s=args.deadline, br_time_s=args.br_time, safe_path_s=args.safe_path_time,
            broker_s=args.broker_time, planning_s=args.planning_budget, tick_s=args.tick,
            round_timeout_s=args.round_timeout, max_expansions=args.max_expansions, seed=args.seed,
            planner_slowdown_s=args.planner_slowdown, log_level=args.log_level, log_format=args.log_format)
    except MissionError as e:
        print(f"agentd: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        parser.error(str(e))
    try:
        network = timing_network(cfg)
    except AgentError as e:
        print(f"agentd: {e}", file=sys.stderr)
        return 1
    try:
        return asyncio.run(run(cfg, network))
    except AgentError as e:
        print(f"agentd: {e}", file=sys.stderr)
        return 1


def timing_network(cfg):  # type: ignore[no-untyped-def]
    """The intention network with its Planning budget from the exact analysis, or checked against it.

    Pure Python (agentd.timing.exact): a companion computer needs no model checker
    and no C compiler to boot. SPIN stays the verifier in `agentd verify` and the tests.
    """
    from agentd.timing import TimingError, default_network, max_safe_planning_exact, require_safe_exact

    net = default_network(deadline=cfg.deadline_s, br_time=cfg.br_time_s, safe_path=cfg.safe_path_s,
                          broker=cfg.broker_s, planning=cfg.planning_s or cfg.tick_s, tick_s=cfg.tick_s)
    if cfg.planning_s is None:
        budget = max_safe_planning_exact(net)
        if not math.isfinite(budget) or budget <= 0:
            raise TimingError(f"no Planning budget is safe with {net.describe()}")
        net = net.with_planning(budget)
        log.info("timing.planning_budget source=analysis budget_s=%.3f %s", budget, net.describe().replace(" ", "_"))
    else:
        require_safe_exact(net)
        log.info("timing.planning_budget source=config budget_s=%.3f verified=safe", cfg.planning_s)
    return net


async def run(cfg, network) -> int:  # type: ignore[no-untyped-def]
    from agentd.autopilot import Autopilot, companion_system_id
    from agentd.clock import FleetClock
    from agentd.daemon.agent import Agent
    from agentd.model.mission import GeoOrigin
    from agentd.security import Verifier, load_signing_key, load_verify_keys
    from agentd.store import StateStore
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    keys: dict = {}
    for source in cfg.trusted_keys:
        keys.update(load_verify_keys(source))
    if not keys:
        log.warning("security.no_trusted_keys every GCS mission and command will be rejected")
    verifier = Verifier(keys, fleet=cfg.fleet)
    clock = FleetClock(epoch=cfg.clock_epoch, speedup=cfg.speedup)
    store = StateStore(cfg.state_dir)
    origin = cfg.mission.origin if cfg.mission is not None else GeoOrigin(lat=0.0, lon=0.0)
    stored = store.load_mission()
    if stored is not None and cfg.mission is None:
        o = stored.mission.get("origin", {})
        origin = GeoOrigin(lat=float(o.get("lat", 0.0)), lon=float(o.get("lon", 0.0)), alt=float(o.get("alt", 0.0)))
    transport = await ZenohTransport.open(make_config(cfg.zenoh_config, listen=cfg.listen, connect=cfg.connect,
                                                      acl_file=cfg.zenoh_acl),
                                          loopback=False)  # the daemon never reads back what it publishes
    autopilot = Autopilot(cfg.mavlink_url, origin=origin, source_system=companion_system_id(cfg.vehicle_id),
                          target_system=cfg.vehicle_id)
    vehicle_key = load_signing_key(cfg.vehicle_key) if cfg.vehicle_key is not None else None
    if vehicle_key is not None:
        log.info("security.vehicle_key id=%s", vehicle_key.id)
    agent = Agent(cfg, transport=transport, autopilot=autopilot, store=store, clock=clock, network=network,
                  verifier=verifier, vehicle_key=vehicle_key)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, agent.stop)
    connect = asyncio.create_task(_connect(autopilot))
    try:
        await agent.run()
    finally:
        connect.cancel()
        await autopilot.close()
        await transport.close()
        store.close()
    return 0


async def _connect(autopilot) -> None:  # type: ignore[no-untyped-def]
    """Wait for the autopilot's heartbeat, as long as it takes (it may boot after us)."""
    started = time.monotonic()
    while True:
        try:
            await autopilot.connect(timeout=5.0)
            log.info("autopilot.connected after_s=%.1f", time.monotonic() - started)
            return
        except AgentError as e:
            log.info("autopilot.waiting error=%s", e)
