"""The daemon's boot-time timing analysis: exact (pure Python) against SPIN; writes bench/results/timing_exact.json.

Run: .venv/bin/python bench/bench_timing_exact.py
For each network, the largest safe Planning budget found by the exact analysis
(agentd.timing.exact, what agentd boots with) and by the SPIN search (what
`agentd verify --search` runs, uncached: spin -a, gcc, pan), the time of each and
the ratio. The two budgets must agree.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

from agentd.timing import default_network, max_safe_planning_exact, search_planning
from agentd.timing import spin as spin_module

OUT = Path(__file__).resolve().parent / "results" / "timing_exact.json"
CASES: list[tuple[str, dict[str, Any]]] = [
    ("paper, strict", {}),
    ("paper, non-strict", dict(strict=False)),
    ("tick 0.01 s, strict", dict(tick_s=0.01)),
    ("tick 0.002 s, strict", dict(tick_s=0.002)),
    ("deadline 30 s, 3 replans", dict(deadline=30.0, max_replans=3)),
]


def main() -> int:
    rows = []
    print(f"{'network':<28} {'exact s':>8} {'exact ms':>9} {'SPIN s':>7} {'SPIN ms':>9} {'SPIN/exact':>11}")
    for name, kwargs in CASES:
        net = default_network(**kwargs)
        started = time.perf_counter()
        for _ in range(10):
            exact = max_safe_planning_exact(net)
        exact_s = (time.perf_counter() - started) / 10
        spin_module._CACHE.clear()
        started = time.perf_counter()
        spin = search_planning(net).budget_s
        spin_s = time.perf_counter() - started
        rows.append({"network": net.describe(), "case": name, "exact_budget_s": exact, "spin_budget_s": spin,
                     "exact_ms": round(exact_s * 1000, 3), "spin_ms": round(spin_s * 1000, 1),
                     "ratio": round(spin_s / exact_s, 1), "agree": exact == spin})
        print(f"{name:<28} {exact:>8g} {exact_s * 1000:>9.3f} {spin:>7g} {spin_s * 1000:>9.1f} "
              f"{spin_s / exact_s:>10.0f}x", flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"python": sys.version.split()[0], "machine": platform.machine(), "cases": rows},
                              indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0 if all(r["agree"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
