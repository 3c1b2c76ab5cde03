"""Reading vehicles' observation logs without disturbing the daemons that write them.

``agentd.store.StateStore`` takes an exclusive lock on its directory, so the GCS
never opens one; it reads ``observations.jsonl`` read-only instead (the format is
the store's: one JSON object per line, a record counts once its newline is
written). A line without its newline is an append in progress and is skipped
silently; a corrupt line is counted. Every vehicle logs its peers' observations
too, so merging several directories dedupes by ``(vehicle, target, t)``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from agentd.store import OBS_FILE, scan_observations
from agentd.wire import Observation
from gcs.errors import UsageError


@dataclass(frozen=True, kw_only=True)
class LogRead:
    """What one state directory's log held."""

    state_dir: Path
    observations: tuple[Observation, ...]
    corrupt: int  # lines that were not a valid record
    in_progress: bool  # the file ended in a partial line (an append under way)
    present: bool  # the log file exists (a vehicle that never observed has none)


def read_observations(state_dir: str | os.PathLike[str]) -> LogRead:
    """The observations logged in ``state_dir``, read-only and lock-free; UsageError if it is no directory."""
    d = Path(state_dir)
    if not d.is_dir():
        raise UsageError("--state-dir", f"{d} is not a directory")
    try:
        with open(d / OBS_FILE, "rb") as f:  # read-only: never the store's lock, never a truncation
            data = f.read()
    except FileNotFoundError:
        return LogRead(state_dir=d, observations=(), corrupt=0, in_progress=False, present=False)
    except OSError as e:
        raise UsageError("--state-dir", f"cannot read {d / OBS_FILE}: {e.strerror}") from None
    scan = scan_observations(data)  # the store's own parser: one format, one reader
    return LogRead(state_dir=d, observations=scan.records, corrupt=scan.corrupt, in_progress=scan.torn_tail,
                   present=True)


def merge(observations: Iterable[Observation]) -> tuple[list[Observation], int]:
    """Observations deduplicated by (vehicle, target, t), in time order; and how many were duplicates."""
    seen: dict[tuple[int, str, float], Observation] = {}
    total = 0
    for o in observations:
        total += 1
        seen.setdefault((o.vehicle, o.target, o.t), o)
    merged = sorted(seen.values(), key=lambda o: (o.t, o.vehicle, o.target))
    return merged, total - len(merged)
