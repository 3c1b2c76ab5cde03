"""``agentd verify``: model-check the intention network's reaction deadline with SPIN.

Exit codes: 0 the property holds (or the search/export succeeded), 1 it is
violated or the checker could not run, 2 bad usage.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from typing import Any

from agentd.timing.errors import TimingError
from agentd.timing.network import IntentionNetwork, default_network
from agentd.timing.search import SearchResult, search_planning
from agentd.timing.spin import Verdict, check, render_trace
from agentd.timing.uppaal import QUERY, write_uppaal


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="agentd verify",
        description="Check with SPIN that every stimulus gets its reaction within the deadline "
                    f"({QUERY}), for the given durations in seconds.")
    p.add_argument("--deadline", type=float, default=10.0, help="reaction deadline, s (default 10)")
    p.add_argument("--br-time", type=float, default=1.0, help="Reactive's belief revision time, s (default 1)")
    p.add_argument("--safe-path", type=float, default=1.0, help="Safe-Path budget, s (default 1)")
    p.add_argument("--broker", type=float, default=1.0, help="Broker budget, s (default 1)")
    p.add_argument("--planning", type=float, default=2.0, help="Planning budget, s (default 2)")
    p.add_argument("--tick", type=float, default=1.0, help="model time granularity, s (default 1)")
    p.add_argument("--max-replans", type=int, default=1, help="Planning re-triggers by the Broker (default 1)")
    strict = p.add_mutually_exclusive_group()
    strict.add_argument("--strict", dest="strict", action="store_true", default=True,
                        help="a reaction completing exactly at the deadline is a miss (default; the paper's result)")
    strict.add_argument("--non-strict", dest="strict", action="store_false",
                        help="a reaction completing exactly at the deadline is in time")
    urgent = p.add_mutually_exclusive_group()
    urgent.add_argument("--urgent", dest="urgent", action="store_true", default=True,
                        help="a finished intention hands on at once (default)")
    urgent.add_argument("--non-urgent", dest="urgent", action="store_false",
                        help="a finished intention may wait before handing on (section 3.3's asynchrony)")
    p.add_argument("--search", action="store_true", help="find the largest safe Planning budget instead")
    p.add_argument("--uppaal", metavar="FILE", help="write the network as UPPAAL 4.x XML with the query, and stop")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def _network(args: argparse.Namespace) -> IntentionNetwork:
    return default_network(deadline=args.deadline, br_time=args.br_time, safe_path=args.safe_path,
                           planning=args.planning, broker=args.broker, tick_s=args.tick,
                           max_replans=args.max_replans, strict=args.strict, urgent=args.urgent)


def _verdict_data(v: Verdict) -> dict[str, Any]:
    data = asdict(v)
    data["trace"] = None if v.trace is None else [asdict(s) for s in v.trace]
    return data


def _summary(v: Verdict) -> str:
    holds = "holds" if v.safe else "VIOLATED"
    return (f"{QUERY}: {holds} (SPIN: {v.states} states, {v.transitions} transitions, "
            f"depth {v.depth}, {v.seconds:.2f} s)")


def _print_check(net: IntentionNetwork, v: Verdict) -> None:
    print(f"network: {net.describe()}")
    print(_summary(v))
    if v.trace:
        print("counterexample (timed trace):")
        print(render_trace(net, v.trace))


def _print_search(net: IntentionNetwork, r: SearchResult) -> None:
    print(f"network: {net.describe()} (Planning searched)")
    if math.isinf(r.budget_s):
        print("Planning is on no path that can miss the deadline: this analysis sets no bound")
        return
    print(f"largest safe Planning budget: {r.budget_s:g} s ({r.budget_ticks} ticks; "
          f"{r.checks} checks, {r.seconds:.2f} s, {r.safe.states} states at the answer)")
    if r.boundary is not None and r.boundary.trace:
        above = net.seconds((r.budget_ticks or 0) + 1)
        print(f"with Planning = {above:g} s the deadline can be missed:")
        print(render_trace(net.with_planning(above), r.boundary.trace))


def main(argv: list[str] | None = None) -> int:
    """Run ``agentd verify`` with ``argv`` (without the ``verify`` word); returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        net = _network(args)
    except ValueError as exc:
        parser.print_usage(sys.stderr)
        print(f"agentd verify: error: {exc}", file=sys.stderr)
        return 2
    try:
        if args.uppaal:
            path = write_uppaal(net, args.uppaal)
            print(json.dumps({"uppaal": str(path), "query": QUERY}) if args.json
                  else f"wrote {path} (UPPAAL 4.x XML; query: {QUERY})")
            return 0
        if args.search:
            result = search_planning(net)
            if args.json:
                print(json.dumps({"network": net.describe(), "max_safe_planning_s": None if math.isinf(result.budget_s) else result.budget_s,
                                  "ticks": result.budget_ticks, "checks": result.checks,
                                  "seconds": result.seconds, "at_answer": _verdict_data(result.safe),
                                  "above": None if result.boundary is None else _verdict_data(result.boundary)}))
            else:
                _print_search(net, result)
            return 0
        verdict = check(net)
    except (TimingError, OSError) as exc:
        print(f"agentd verify: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({"network": net.describe(), **_verdict_data(verdict)}))
    else:
        _print_check(net, verdict)
    return 0 if verdict.safe else 1
