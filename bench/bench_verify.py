"""Time and state-space size of the timing checks (`agentd verify`); writes bench/results/verify.json.

Run: .venv/bin/python bench/bench_verify.py
Every check runs uncached: spin -a, gcc, pan, and the trail replay when unsafe.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from agentd.timing import check, default_network, search_planning
from agentd.timing import spin as spin_module

OUT = Path(__file__).resolve().parent / "results" / "verify.json"

CHECKS: list[tuple[str, dict[str, Any]]] = [
    ("paper, Planning 2 (safe)", dict(planning=2)),
    ("paper, Planning 3 (strict miss)", dict(planning=3)),
    ("paper, Planning 4 (Figure 4-2)", dict(planning=4)),
    ("non-strict, Planning 3 (safe)", dict(planning=3, strict=False)),
    ("non-urgent, Planning 0 (miss)", dict(planning=0, urgent=False)),
    ("tick 0.01 s, Planning 2.99 (safe)", dict(planning=2.99, tick_s=0.01)),
    ("tick 0.002 s, Planning 2.99 (safe)", dict(planning=2.99, tick_s=0.002)),
]
SEARCHES: list[tuple[str, dict[str, Any]]] = [
    ("paper, strict", {}),
    ("paper, non-strict", dict(strict=False)),
    ("tick 0.01 s, strict", dict(tick_s=0.01)),
]


def _spin_version() -> str:
    done = subprocess.run(["spin", "-V"], capture_output=True, text=True, timeout=10)
    return done.stdout.strip()


def main() -> int:
    rows: list[dict[str, Any]] = []
    for name, kwargs in CHECKS:
        net = default_network(**kwargs)
        v = check(net, cache=False)
        rows.append({"case": name, "network": net.describe(), "safe": v.safe, "states": v.states,
                     "transitions": v.transitions, "depth": v.depth, "seconds": round(v.seconds, 3),
                     "pan_seconds": round(v.pan_seconds, 4), "trace_steps": len(v.trace or [])})
        print(f"{name:<38} safe={v.safe!s:<5} states={v.states:>6} transitions={v.transitions:>6} "
              f"{v.seconds:.2f} s (pan {v.pan_seconds * 1000:.1f} ms)")
    searches: list[dict[str, Any]] = []
    for name, kwargs in SEARCHES:
        spin_module._CACHE.clear()
        net = default_network(**kwargs)
        started = time.perf_counter()
        r = search_planning(net)
        wall = time.perf_counter() - started
        searches.append({"case": name, "network": net.describe(), "max_safe_planning_s": r.budget_s,
                         "checks": r.checks, "seconds": round(wall, 3), "states_at_answer": r.safe.states})
        print(f"search {name:<31} max Planning {r.budget_s:g} s, {r.checks} checks, {wall:.2f} s")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"spin": _spin_version(), "python": sys.version.split()[0],
                               "machine": platform.machine(), "checks": rows, "searches": searches},
                              indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
