"""Negotiation of one decision epoch across 4 real daemons (N_neg = 3 rounds + the commit round).

Starts 4 sitl + 4 agentd processes on 127.0.0.1 (real Zenoh, real MAVLink),
lets them fly the example mission, then reads every daemon's measured
negotiation times (wall time from the first proposal published to the agreed
outcome, all rounds) from its status queryable. Prints p50/p90/p99/max and
writes bench/results/negotiation.json.

    .venv/bin/python bench/bench_negotiation.py [--seconds 40] [--speedup 5]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd.daemon.negotiation import percentiles  # noqa: E402
from sitl.fleet import Fleet, query_status  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=40.0)
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "negotiation.json")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fleet = Fleet(mission=ROOT / "deploy" / "missions" / "example.yaml", workdir=Path(tmp),
                      vehicles=[1, 2, 3, 4], speedup=args.speedup)
        with fleet:
            time.sleep(args.seconds)
            status = asyncio.run(query_status(fleet, timeout=2.0))
    samples = {vid: st.get("negotiation_ms_samples", []) for vid, st in status.items()}
    pooled = [x for s in samples.values() for x in s[5:]]  # skip each daemon's first epochs (start-up)
    result = {
        "daemons": len(status),
        "epochs_per_daemon": {vid: st["counters"].get("epochs") for vid, st in status.items()},
        "rounds_timed_out": {vid: st["counters"].get("rounds_timed_out") for vid, st in status.items()},
        "negotiation_ms": percentiles(pooled),
        "per_daemon_ms": {vid: percentiles(s[5:]) for vid, s in samples.items()},
        "seconds": args.seconds,
        "speedup": args.speedup,
    }
    n = result["negotiation_ms"]
    print(f"negotiation of one epoch, 4 daemons, N_neg=3 (+ commit round): n={n.get('n')} "
          f"p50={n.get('p50', float('nan')):.2f} ms p90={n.get('p90', float('nan')):.2f} ms "
          f"p99={n.get('p99', float('nan')):.2f} ms max={n.get('max', float('nan')):.2f} ms")
    print(f"rounds timed out per daemon: {result['rounds_timed_out']}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    return 0 if len(status) == 4 else 1


if __name__ == "__main__":
    sys.exit(main())
