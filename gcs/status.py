"""Rendering vehicle status dicts as a table (pure; a missing or odd field shows as ``-``).

The status dict is what ``agentd`` answers on ``uav/<fleet>/v/<id>/status``:
vehicle, t, mission, revision, position, alt, fuel, mode, active_intention,
epoch, committed, itinerary, counters {deadline_misses, assumption_violated,
host_preempted, dropped_messages, rounds_timed_out, incomplete, ...}, peers_alive, links {peer: {delay_ms_p99,
rtt_ms_p50, ...}}, stalled, failures, link_ok, recalled, low_fuel, ...
Nothing here trusts a field to exist or to have the expected type.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

MISSING = "-"
Status = Mapping[str, Any]


def _num(v: Any, fmt: str = "{:.1f}") -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return MISSING if v is None else str(v)
    return fmt.format(v)


def _text(v: Any) -> str:
    return MISSING if v is None or v == "" else str(v)


def _int(v: Any) -> str:
    return str(v) if type(v) is int else _text(v)


def _counter(name: str) -> Callable[[Status], str]:
    def get(s: Status) -> str:
        counters = s.get("counters")
        return _int(counters.get(name) if isinstance(counters, Mapping) else None)
    return get


def _position(s: Status) -> str:
    p = s.get("position")
    if not isinstance(p, (list, tuple)) or len(p) != 2:
        return MISSING
    text = f"{_num(p[0], '{:.0f}')},{_num(p[1], '{:.0f}')}"
    alt = s.get("alt")
    return text + (f" @{_num(alt, '{:.0f}')}m" if isinstance(alt, (int, float)) and not isinstance(alt, bool) else "")


def _worst(s: Status, field: str) -> str:
    """The worst ``field`` (ms) over the vehicle's peer links: what a stalled negotiation waits for."""
    links = s.get("links")
    if not isinstance(links, Mapping):
        return MISSING
    values = [v.get(field) for v in links.values() if isinstance(v, Mapping)]
    nums = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    return f"{max(nums):.0f}ms" if nums else MISSING


def _flags(s: Status) -> str:
    flags = []
    if s.get("stalled") is True:
        flags.append("STALLED")
    if s.get("recalled") is True:
        flags.append("RTL")
    if s.get("low_fuel") is True:
        flags.append("LOW-FUEL")
    if s.get("link_ok") is False:
        flags.append("NO-LINK")
    failures = s.get("failures")
    if isinstance(failures, (list, tuple)) and failures:
        flags.append("lost:" + ",".join(str(f) for f in failures))
    return " ".join(flags) or MISSING


def _zones(s: Status) -> str:
    """The no-fly zones and threats added in flight that this vehicle holds (a laggard shows fewer)."""
    zones = s.get("constraints")
    if not isinstance(zones, (list, tuple)) or not zones:
        return MISSING
    return ",".join(str(z) for z in zones)


COLUMNS: tuple[tuple[str, Callable[[Status], str]], ...] = (
    ("VEHICLE", lambda s: _text(s.get("vehicle"))),
    ("MODE", lambda s: _text(s.get("mode"))),
    ("INTENTION", lambda s: _text(s.get("active_intention"))),
    ("COMMITTED", lambda s: _text(s.get("committed"))),
    ("FUEL", lambda s: _num(s.get("fuel"))),
    ("POSITION", _position),
    ("EPOCH", lambda s: _int(s.get("epoch"))),
    ("DL-MISSES", _counter("deadline_misses")),
    ("VIOL", _counter("assumption_violated")),  # intention runs over budget even with a CPU: the model broke
    ("PREEMPT", _counter("host_preempted")),  # runs over budget only by the host's run-queue wait
    ("DROPPED", _counter("dropped_messages")),
    ("RND-TIMEOUTS", _counter("rounds_timed_out")),
    ("INCOMPLETE", _counter("incomplete")),
    ("LINK", lambda s: _worst(s, "delay_ms_p99")),  # worst one-way delay p99 over the peers
    ("RTT", lambda s: _worst(s, "rtt_ms_p50")),  # worst median round trip over the peers
    ("ZONES", _zones),
    ("FLAGS", _flags),
)


def _sort_key(s: Status) -> tuple[int, str]:
    v = s.get("vehicle")
    return (v, "") if isinstance(v, int) and not isinstance(v, bool) else (1 << 30, str(v))


def render_table(statuses: Sequence[Status]) -> str:
    """The status table, one row per vehicle sorted by id, columns padded to fit."""
    rows = [[name for name, _ in COLUMNS]]
    rows += [[get(s) for _, get in COLUMNS] for s in sorted(statuses, key=_sort_key)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(COLUMNS))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows)


def _mission(s: Status) -> str:
    name = s.get("mission")
    return f"mission {name} rev {_text(s.get('revision'))}" if name else "no mission"


def headline(statuses: Sequence[Status], fleet: str) -> str:
    """One line above the table: how many answered and which mission revisions they run."""
    if not statuses:
        return f"fleet {fleet}: no vehicle answered"
    runs = Counter(_mission(s) for s in statuses)
    noun = "vehicle" if len(statuses) == 1 else "vehicles"
    return f"fleet {fleet}: {len(statuses)} {noun}; " + ", ".join(f"{m} ×{n}" for m, n in sorted(runs.items()))
