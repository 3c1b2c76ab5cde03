"""Field links: how much the fleet observes over delayed, lossy links and at 8 and 16 vehicles.

Each condition is one fleet (N sitl + N agentd, each vehicle in its own
network namespace on a bridge, ``sitl/fleet/netns.py``) flying the example mission
(extra vehicles added next to the first four for 8 and 16) for a short window
of wall time after a warm-up. Reported per condition, from the daemons' own
records: observations per wall minute (and per vehicle-minute), epochs that
ended incomplete, DSA rounds timed out, ``timing.assumption_violated`` log
lines (runs over budget even with a CPU) and ``host_preempted`` runs (over budget
only by the time the host kept the daemon off a CPU, from the daemons' status);
and the ratio of the observation rate to the clean 4-vehicle run
measured first in the same invocation (per vehicle for fleet sizes).

Run (as root: namespaces and iptables):
    .venv/bin/python bench/bench_field_links.py                          # every condition, 45 s each
    .venv/bin/python bench/bench_field_links.py --conditions clean,delay50,loss10 --seconds 30
    .venv/bin/python bench/bench_field_links.py --list
Writes bench/results/field_links.json (merged with the conditions already there, so it can run in parts;
each condition records the window it was measured with, the top-level fields are the latest invocation's).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd.model.template import load_mission, mission_to_dict  # noqa: E402
from sitl.fleet import Fleet  # noqa: E402
from sitl.fleet.fieldrun import measure, wait_flying  # noqa: E402
from sitl.fleet.netns import GCS, Netns, available  # noqa: E402

OUT = ROOT / "bench" / "results" / "field_links.json"
MISSION = ROOT / "deploy" / "missions" / "example.yaml"


@dataclass(frozen=True, kw_only=True)
class Condition:
    """One run: fleet size and what every vehicle-to-vehicle link does."""

    name: str
    vehicles: int = 4
    delay_ms: float = 0.0
    loss: float = 0.0


CONDITIONS = {c.name: c for c in (
    Condition(name="clean"),
    Condition(name="delay20", delay_ms=20),
    Condition(name="delay50", delay_ms=50),
    Condition(name="delay100", delay_ms=100),
    Condition(name="delay200", delay_ms=200),
    Condition(name="loss10", loss=0.10),
    Condition(name="loss30", loss=0.30),
    Condition(name="loss10_delay50", loss=0.10, delay_ms=50),
    Condition(name="size8", vehicles=8),
    Condition(name="size16", vehicles=16),
)}


def mission_for(n: int, workdir: Path) -> Path:
    """The example mission with ``n`` vehicles (homes on a 30 m grid from the south-west corner)."""
    if n == len(load_mission(MISSION).vehicles):
        return MISSION
    d = mission_to_dict(load_mission(MISSION))
    d["vehicles"] = [{"id": i + 1, "home": [30.0 + 30.0 * (i % 4), 30.0 + 30.0 * (i // 4)]} for i in range(n)]
    path = workdir / f"example-{n}.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def run(cond: Condition, *, seconds: float, warmup: float, speedup: float, keep: bool = False) -> dict[str, Any]:
    """Fly one condition; its summary figures."""
    ids = list(range(1, cond.vehicles + 1))
    work = Path(tempfile.mkdtemp(prefix=f"bench-field-{cond.name}-"))
    try:
        mission = mission_for(cond.vehicles, work)
        with Netns(hosts=[*ids, GCS]) as net:
            net.set_links(delay_ms=cond.delay_ms, loss=cond.loss, among=ids)
            with Fleet(mission=mission, workdir=work, vehicles=ids, speedup=speedup, netns=net) as fleet:
                t0 = time.monotonic()
                if not wait_flying(fleet, 90, line="agent.started"):
                    print(f"  {cond.name}: not every daemon started within 90 s; measuring anyway", flush=True)
                time.sleep(max(0.0, warmup - (time.monotonic() - t0)))

                def alive() -> None:
                    dead = [v for v in ids if fleet.agents[v].poll() is not None]
                    if dead:
                        raise RuntimeError(f"agentd {dead} exited: {fleet.log(f'agentd-{dead[0]}')[-1500:]}")

                window = measure(fleet, seconds, progress=lambda s: print(f"  {cond.name}: {s}", flush=True),
                                 alive=alive)
        out = window.summary(cond.vehicles)
        out.update(vehicles=cond.vehicles, delay_ms=cond.delay_ms, loss=cond.loss,
                   violations_by_intention=violations_by_intention(work))
        return out
    finally:
        if keep:
            print(f"  {cond.name}: logs and state kept in {work}", flush=True)
        else:
            shutil.rmtree(work, ignore_errors=True)


def violations_by_intention(work: Path) -> dict[str, int]:
    """How many ``timing.assumption_violated`` lines each intention wrote, over every daemon's whole log."""
    counts: dict[str, int] = {}
    for log in sorted((work / "logs").glob("agentd-*.log")):
        for name in re.findall(r"timing\.assumption_violated intention=(\S+)", log.read_text(errors="replace")):
            counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def table(results: dict[str, dict[str, Any]]) -> str:
    head = (f"{'condition':<16} {'N':>3} {'delay':>6} {'loss':>5} {'obs/min':>8} {'/veh-min':>8} {'ratio':>6} "
            f"{'incompl%':>8} {'timedout%':>9} {'viol':>5} {'preempt':>7}")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        ratio = r.get("ratio")
        lines.append(f"{name:<16} {r['vehicles']:>3} {r['delay_ms']:>4.0f}ms {r['loss'] * 100:>4.0f}% "
                     f"{r['obs_per_min']:>8.1f} {r['obs_per_vehicle_min']:>8.2f} "
                     f"{'-' if ratio is None else f'{ratio:.2f}':>6} "
                     f"{'-' if r['incomplete_pct'] is None else r['incomplete_pct']:>8} "
                     f"{'-' if r['timed_out_pct'] is None else r['timed_out_pct']:>9} {r['assumption_violated']:>5} "
                     f"{r.get('host_preempted', '-'):>7}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--conditions", default=",".join(CONDITIONS),
                   help="comma-separated conditions to run (default: all); 'clean' is always run first as the baseline")
    p.add_argument("--seconds", type=float, default=45.0, help="measurement window per condition, wall s (default 45)")
    p.add_argument("--warmup", type=float, default=10.0, help="wall s after start before measuring (default 10)")
    p.add_argument("--speedup", type=float, default=5.0, help="mission seconds per wall second (default 5, the demo's)")
    p.add_argument("--list", action="store_true", help="list the conditions and exit")
    p.add_argument("--keep", action="store_true", help="keep each condition's logs and state dirs (path printed)")
    args = p.parse_args(argv)
    if args.list:
        for c in CONDITIONS.values():
            print(f"{c.name:<16} vehicles={c.vehicles} delay_ms={c.delay_ms:g} loss={c.loss:g}")
        return 0
    names = [n.strip() for n in args.conditions.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONDITIONS]
    if unknown:
        p.error(f"unknown condition(s) {', '.join(unknown)}; --list shows them")
    if not 5 <= args.seconds <= 600 or not 0 <= args.warmup <= 120 or not 0.5 <= args.speedup <= 20:
        p.error("--seconds must be 5..600, --warmup 0..120, --speedup 0.5..20")
    why = available()
    if why is not None:
        print(f"bench_field_links: {why}", file=sys.stderr)
        return 2
    names = ["clean"] + [n for n in names if n != "clean"]
    results: dict[str, dict[str, Any]] = {}
    for name in names:
        print(f"{name}: {CONDITIONS[name]}", flush=True)
        results[name] = run(CONDITIONS[name], seconds=args.seconds, warmup=args.warmup, speedup=args.speedup,
                            keep=args.keep)
        # the file merges the conditions of earlier invocations: each says the window it was measured with
        results[name].update(seconds=args.seconds, warmup=args.warmup, speedup=args.speedup)
    base = results["clean"]
    for r in results.values():
        r["baseline_obs_per_min"] = base["obs_per_min"]
        if r["vehicles"] == base["vehicles"]:
            r["ratio"] = round(r["obs_per_min"] / base["obs_per_min"], 3) if base["obs_per_min"] else None
        else:  # fleet sizes compare per vehicle
            r["ratio"] = (round(r["obs_per_vehicle_min"] / base["obs_per_vehicle_min"], 3)
                          if base["obs_per_vehicle_min"] else None)
    previous = json.loads(OUT.read_text()) if OUT.exists() else {}
    merged = dict(previous.get("conditions", {}))
    merged.update(results)
    doc = {
        "bench": "field_links",
        "seconds": args.seconds,
        "warmup": args.warmup,
        "speedup": args.speedup,
        "baseline": "clean (4 vehicles, no delay, no loss), measured first in the same run",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]},
        "conditions": merged,
    }
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(doc, indent=2) + "\n")
    print(table(results))
    for name, r in results.items():
        if r.get("violations_by_intention"):
            print(f"  {name}: timing.assumption_violated by intention (whole run, start-up included): "
                  f"{r['violations_by_intention']}")
        if r.get("host_preempted_by_intention"):
            print(f"  {name}: host_preempted by intention (the window): {r['host_preempted_by_intention']}")
    print(f"ratio: obs/min over the clean run of this invocation (per vehicle for other fleet sizes); wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
