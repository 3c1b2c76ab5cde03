"""How fast a vehicle that missed a no-fly zone gets it from its peers, and what catching up costs.

Starts 4 sitl + 4 agentd processes on 127.0.0.1 (real Zenoh, real MAVLink)
flying the example mission. Each trial freezes one daemon (SIGSTOP) past the
Zenoh lease so its links drop, adds a signed no-fly zone with `gcs nfz add`
while it is away, resumes it (SIGCONT) and measures the wall time until its
status lists the zone. Then it counts the catch-up queries the fleet sends
once every vehicle holds the same zones (should be none). Prints the numbers
and writes bench/results/catchup.json.

    .venv/bin/python bench/bench_catchup.py [--trials 3] [--speedup 5]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd.daemon.negotiation import percentiles  # noqa: E402
from agentd.security import generate_keypair  # noqa: E402
from sitl.fleet import Fleet, query_status  # noqa: E402

SQUARES = [(40 + 60 * i, 560) for i in range(8)]  # small zones along the north edge, clear of every target


def _status(fleet: Fleet) -> dict[int, dict]:  # type: ignore[type-arg]
    return asyncio.run(query_status(fleet, timeout=1.0))


def _gcs(fleet: Fleet, *args: str) -> None:
    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect, "--timeout", "3", *args],
                   capture_output=True, text=True, timeout=60, check=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "catchup.json")
    args = p.parse_args()
    recovered_s: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        generate_keypair(work / "keys", "gcs")
        fleet = Fleet(mission=ROOT / "deploy" / "missions" / "example.yaml", workdir=work, vehicles=[1, 2, 3, 4],
                      speedup=args.speedup, trusted_keys=work / "keys" / "gcs.pub")
        with fleet:
            time.sleep(8.0)
            for trial in range(args.trials):
                vid = 1 + trial % len(fleet.vehicles)
                x, y = SQUARES[trial % len(SQUARES)]
                zone = f"bench-{trial}"
                proc = fleet.agents[vid]
                os.killpg(proc.pid, signal.SIGSTOP)
                try:
                    time.sleep(3.0)  # three Zenoh leases: its peers have dropped it
                    _gcs(fleet, "nfz", "add", "--id", zone, "--polygon", f"{x},{y} {x + 20},{y} {x + 20},{y + 20} {x},{y + 20}",
                         "--key", str(work / "keys" / "gcs.key"))
                finally:
                    os.killpg(proc.pid, signal.SIGCONT)
                resumed = time.monotonic()
                while time.monotonic() - resumed < 30:
                    if zone in (_status(fleet).get(vid, {}).get("constraints") or []):
                        recovered_s.append(time.monotonic() - resumed)
                        break
                    time.sleep(0.05)
                else:
                    print(f"trial {trial}: vehicle {vid} never recovered {zone}", file=sys.stderr)
                    return 1
            time.sleep(3.0)
            before = {v: s["counters"].get("catchup_queries", 0) for v, s in _status(fleet).items()}
            time.sleep(10.0)
            after = _status(fleet)
    steady = {v: after[v]["counters"].get("catchup_queries", 0) - before.get(v, 0) for v in after}
    result = {
        "trials": args.trials,
        "speedup": args.speedup,
        "recovered_after_resume_ms": percentiles([1000 * s for s in recovered_s]),
        "recovered_after_resume_s_samples": [round(s, 3) for s in recovered_s],
        "steady_state_queries_in_10s": steady,
        "zones_held": {v: after[v].get("constraints") for v in after},
    }
    ms = {k: round(v, 1) for k, v in percentiles([1000 * s for s in recovered_s]).items()}
    print(f"zone recovered {ms} ms after the frozen daemon resumed "
          f"({args.trials} trials); catch-up queries in 10 s once converged: {steady}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
