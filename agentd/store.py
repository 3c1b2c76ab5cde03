"""Durable state under ``--state-dir``: the accepted mission, counters, replay guard, observation log.

Theory of operation. Two kinds of files, each written so that a crash at any
instant loses nothing already acknowledged:

- small documents (``mission.msgpack``, ``counters.json``, ``replay_guard.json``)
  are replaced atomically: write a temporary file in the same directory, fsync
  it, ``os.replace`` it over the old one, fsync the directory. A reader sees
  the old version or the new one, never a mix.
- the observation log (``observations.jsonl``) is append-only, one JSON object
  per line; a record counts once its line, newline included, is written and
  fsynced, which is when :meth:`StateStore.append_observation` returns. A
  crash mid-append leaves a torn last line: loading ignores it (and logs
  ``store.torn_record``) and the next append first cuts it off, so it can never
  glue onto the next record.

One daemon per directory: the store holds an exclusive ``flock`` on ``lock``
while open, and a second ``StateStore`` on the same directory raises.

Writes that the flight loop must not wait for go through :meth:`StateStore.later`:
one writer thread runs them in submission order. An fsync can take tens of
milliseconds on a busy disk and hundreds on a companion computer's SD card;
done on the asyncio loop it held every intention past its budget (seen as
``timing.assumption_violated`` at 16 daemons on one machine). Every write
method holds the store's lock, so a direct call and a deferred one never
interleave; ``close`` waits for the writes already handed over.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import msgpack  # type: ignore[import-untyped]

from agentd.errors import AgentError
from agentd.wire import Observation

log = logging.getLogger(__name__)

MISSION_FILE = "mission.msgpack"
COUNTERS_FILE = "counters.json"
GUARD_FILE = "replay_guard.json"
CONSTRAINTS_FILE = "constraints.json"
OBS_FILE = "observations.jsonl"


class StoreError(AgentError):
    """The state directory cannot be used (locked by another daemon, not writable)."""


@dataclass(frozen=True, kw_only=True)
class StoredMission:
    """The accepted mission: its revision, template dict and, if kept, the signed envelope."""

    revision: int
    mission: dict[str, Any]
    envelope: bytes | None = None


@dataclass(frozen=True, kw_only=True)
class LogScan:
    """What an observation log holds: its records and what was not a record."""

    records: tuple[Observation, ...]
    intact_bytes: int  # length of the prefix made of complete lines
    torn_tail: bool  # the file ends in a partial line: a crash mid-append, or an append under way
    corrupt: int  # complete lines that are not valid records (skipped)


def scan_observations(data: bytes) -> LogScan:
    """Parse the bytes of an observation log; a record counts once its newline is there."""
    records: list[Observation] = []
    corrupt = 0
    end = data.rfind(b"\n") + 1  # everything after the last newline is an unfinished append
    for line in data[:end].split(b"\n")[:-1]:
        try:
            d = json.loads(line)
            records.append(Observation(vehicle=d["vehicle"], target=d["target"], t=d["t"], seq=d["seq"]))
        except (ValueError, KeyError, TypeError):
            corrupt += 1
    return LogScan(records=tuple(records), intact_bytes=end, torn_tail=end < len(data), corrupt=corrupt)


def read_observation_log(state_dir: str | os.PathLike[str]) -> LogScan:
    """Read another daemon's log without its lock (read-only; e.g. the GCS's report)."""
    try:
        return scan_observations((Path(state_dir) / OBS_FILE).read_bytes())
    except FileNotFoundError:
        return scan_observations(b"")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that a crash leaves the old or the new content."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    _fsync_dir(path.parent)


class StateStore:
    """The durable state of one agentd, in one directory it owns while open."""

    def __init__(self, state_dir: str | os.PathLike[str]) -> None:
        self.dir = Path(state_dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True, mode=0o700)
            self._lock_fd = os.open(self.dir / "lock", os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as e:
            raise StoreError(f"cannot use state directory {self.dir}: {e}") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            raise StoreError(f"state directory {self.dir} is in use by another agentd") from None
        self._obs_fd: int | None = None
        self.last_scan: LogScan | None = None  # what the last load of the log found
        self._lock = threading.RLock()  # one write at a time: a deferred one and a direct one
        self._writer: ThreadPoolExecutor | None = None  # made on the first ``later``

    def later(self, write: Callable[..., None], *args: Any) -> Future[None]:
        """Run ``write(*args)`` (one of this store's write methods) on the writer thread, in submission order.

        The future carries its outcome; nothing waits for it unless the caller
        does (``asyncio.wrap_future``), e.g. before announcing what was written.
        """
        if self._writer is None:
            self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="agentd-store")
        return self._writer.submit(write, *args)

    def close(self) -> None:
        """Release the directory (the log file and the lock), once the deferred writes are done."""
        if self._writer is not None:
            self._writer.shutdown(wait=True)
            self._writer = None
        if self._obs_fd is not None:
            os.close(self._obs_fd)
            self._obs_fd = None
        if self._lock_fd >= 0:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = -1

    def __enter__(self) -> StateStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- small documents ---

    def _read(self, name: str) -> bytes | None:
        try:
            return (self.dir / name).read_bytes()
        except FileNotFoundError:
            return None

    def save_mission(self, revision: int, mission: dict[str, Any], *, envelope: bytes | None = None) -> None:
        """Keep the accepted mission; ``envelope`` (the signed bytes) lets this vehicle serve it to peers."""
        if type(revision) is not int or revision < 0:
            raise ValueError(f"revision must be an integer >= 0, got {revision!r}")
        doc = {"revision": revision, "mission": mission, "envelope": envelope}
        with self._lock:
            atomic_write(self.dir / MISSION_FILE, msgpack.packb(doc, use_bin_type=True))

    def load_mission(self) -> StoredMission | None:
        """The last saved mission, or None (none saved, or the file is unreadable: logged)."""
        data = self._read(MISSION_FILE)
        if data is None:
            return None
        try:
            doc = msgpack.unpackb(data, raw=False)
            return StoredMission(revision=doc["revision"], mission=doc["mission"], envelope=doc.get("envelope"))
        except (ValueError, KeyError, TypeError, msgpack.UnpackException) as e:
            log.error("store.corrupt file=%s error=%s", self.dir / MISSION_FILE, e, extra={"event": "store.corrupt"})
            return None

    def _save_json(self, name: str, doc: dict[str, Any]) -> None:
        data = json.dumps(doc, sort_keys=True, allow_nan=False).encode() + b"\n"
        with self._lock:
            atomic_write(self.dir / name, data)

    def _load_json(self, name: str) -> dict[str, Any]:
        data = self._read(name)
        if data is None:
            return {}
        try:
            doc = json.loads(data)
            if not isinstance(doc, dict):
                raise ValueError("not a JSON object")
            return doc
        except ValueError as e:
            log.error("store.corrupt file=%s error=%s", self.dir / name, e, extra={"event": "store.corrupt"})
            return {}

    def save_counters(self, counters: dict[str, int]) -> None:
        self._save_json(COUNTERS_FILE, dict(counters))

    def load_counters(self) -> dict[str, int]:
        return {k: v for k, v in self._load_json(COUNTERS_FILE).items() if type(v) is int}

    def save_replay_guard(self, guard: dict[str, Any]) -> None:
        self._save_json(GUARD_FILE, dict(guard))

    def load_replay_guard(self) -> dict[str, Any]:
        return self._load_json(GUARD_FILE)

    def save_constraints(self, revision: int, constraints: list[dict[str, Any]]) -> None:
        """No-fly zones and threats the operator added in flight to mission ``revision`` (kind + args)."""
        self._save_json(CONSTRAINTS_FILE, {"revision": revision, "constraints": list(constraints)})

    def load_constraints(self, revision: int) -> list[dict[str, Any]]:
        """The in-flight additions to mission ``revision`` (none for another revision)."""
        doc = self._load_json(CONSTRAINTS_FILE)
        items = doc.get("constraints")
        if doc.get("revision") != revision or not isinstance(items, list):
            return []
        return [c for c in items if isinstance(c, dict)]

    # --- the observation log ---

    def _scan(self) -> LogScan:
        """Parse the log, logging what was ignored; remembered as ``last_scan``."""
        scan = scan_observations(self._read(OBS_FILE) or b"")
        path = self.dir / OBS_FILE
        if scan.torn_tail:
            log.warning("store.torn_record file=%s offset=%d (ignored)", path, scan.intact_bytes,
                        extra={"event": "store.torn_record"})
        if scan.corrupt:
            log.warning("store.corrupt_record file=%s lines=%d (skipped)", path, scan.corrupt,
                        extra={"event": "store.corrupt_record"})
        self.last_scan = scan
        return scan

    def load_observations(self) -> list[Observation]:
        """Every acknowledged observation, in append order; a torn last line is ignored and logged."""
        return list(self._scan().records)

    def _log_fd(self) -> int:
        if self._obs_fd is None:
            path = self.dir / OBS_FILE
            existed = path.exists()
            good_end = self._scan().intact_bytes
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
            if os.fstat(fd).st_size > good_end:  # cut a torn tail so the next record starts on a clean line
                os.ftruncate(fd, good_end)
                os.fsync(fd)
            os.lseek(fd, 0, os.SEEK_END)
            if not existed:
                _fsync_dir(self.dir)
            self._obs_fd = fd
        return self._obs_fd

    def append_observation(self, obs: Observation) -> None:
        """Append one record; when this returns it is on disk (written and fsynced)."""
        line = json.dumps({"vehicle": obs.vehicle, "target": obs.target, "t": obs.t, "seq": obs.seq},
                          separators=(",", ":"), allow_nan=False).encode() + b"\n"
        with self._lock:
            fd = self._log_fd()
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)

    def compact_observations(self) -> int:
        """Rewrite the log keeping the latest record per (vehicle, target); returns records kept."""
        with self._lock:
            latest: dict[tuple[int, str], Observation] = {}
            for o in self.load_observations():
                k = (o.vehicle, o.target)
                if k not in latest or (o.t, o.seq) >= (latest[k].t, latest[k].seq):
                    latest[k] = o
            kept = sorted(latest.values(), key=lambda o: (o.t, o.vehicle, o.seq))
            body = b"".join(json.dumps({"vehicle": o.vehicle, "target": o.target, "t": o.t, "seq": o.seq},
                                       separators=(",", ":")).encode() + b"\n" for o in kept)
            if self._obs_fd is not None:
                os.close(self._obs_fd)
                self._obs_fd = None
            atomic_write(self.dir / OBS_FILE, body)
            return len(kept)
