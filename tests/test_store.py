"""Durable state: atomic documents, an append-only observation log that survives torn writes and real crashes."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time

import pytest

from agentd.store import OBS_FILE, StateStore, StoreError, atomic_write, read_observation_log
from agentd.wire import Observation


def obs(i: int, vehicle: int = 1) -> Observation:
    return Observation(vehicle=vehicle, target=f"t{i % 5}", t=float(i) * 1.5, seq=i)


@pytest.fixture
def store(tmp_path):
    s = StateStore(tmp_path / "state")
    yield s
    s.close()


def test_mission_round_trip(store, tmp_path):
    assert store.load_mission() is None
    mission = {"name": "m", "targets": [{"id": "t1", "position": [1.0, 2.0]}]}
    store.save_mission(3, mission, envelope=b"\x81signed")
    store.save_mission(4, dict(mission, name="m2"))
    store.close()
    with StateStore(tmp_path / "state") as again:
        m = again.load_mission()
        assert (m.revision, m.mission["name"], m.envelope) == (4, "m2", None)
    with pytest.raises(ValueError):
        store.save_mission(-1, mission)


def test_counters_and_replay_guard_round_trip(store, tmp_path):
    assert store.load_counters() == {} and store.load_replay_guard() == {}
    store.save_counters({"deadline_misses": 2, "dropped_messages": 7, "rounds_timed_out": 1})
    guard = {"ab12": {"mission": {"revision": 4, "digest": "ff"}}}
    store.save_replay_guard(guard)
    store.close()
    with StateStore(tmp_path / "state") as again:
        assert again.load_counters() == {"deadline_misses": 2, "dropped_messages": 7, "rounds_timed_out": 1}
        assert again.load_replay_guard() == guard


def test_state_dir_is_private_and_single_owner(tmp_path):
    with StateStore(tmp_path / "new") as s:
        assert (tmp_path / "new").stat().st_mode & 0o077 == 0
        with pytest.raises(StoreError, match="in use"):
            StateStore(tmp_path / "new")
        s.save_counters({"x": 1})
    with StateStore(tmp_path / "new") as s:  # free again once closed
        assert s.load_counters() == {"x": 1}


def test_corrupt_documents_are_logged_not_fatal(store, caplog):
    (store.dir / "counters.json").write_text("{not json")
    (store.dir / "mission.msgpack").write_bytes(b"\xc1\xc1")
    with caplog.at_level(logging.ERROR, logger="agentd.store"):
        assert store.load_counters() == {}
        assert store.load_mission() is None
    assert [r.event for r in caplog.records] == ["store.corrupt", "store.corrupt"]


def test_a_crash_during_replacement_keeps_the_old_document(store, monkeypatch):
    store.save_counters({"v": 1})

    def crash(*args):
        raise OSError("power cut")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        store.save_counters({"v": 2})
    monkeypatch.undo()
    assert store.load_counters() == {"v": 1}  # the half-done temporary file is never read
    store.save_counters({"v": 3})
    assert store.load_counters() == {"v": 3}


def test_atomic_write_replaces_whole_content(tmp_path):
    p = tmp_path / "doc"
    atomic_write(p, b"a" * 10_000)
    atomic_write(p, b"b")
    assert p.read_bytes() == b"b"
    assert [f.name for f in tmp_path.iterdir()] == ["doc"]


def test_observation_log_appends_and_reloads(store, tmp_path):
    for i in range(10):
        store.append_observation(obs(i))
    assert store.load_observations() == [obs(i) for i in range(10)]
    store.close()
    with StateStore(tmp_path / "state") as again:
        assert again.load_observations() == [obs(i) for i in range(10)]
        again.append_observation(obs(10))
        assert again.load_observations()[-1] == obs(10)


def test_torn_last_line_is_ignored_then_cut_before_the_next_append(store, caplog):
    for i in range(3):
        store.append_observation(obs(i))
    store.close()
    path = store.dir / OBS_FILE
    with open(path, "ab") as f:  # what a crash in the middle of write() leaves
        f.write(b'{"vehicle":1,"target":"t3","t":4.')
    with StateStore(store.dir) as again, caplog.at_level(logging.WARNING, logger="agentd.store"):
        assert again.load_observations() == [obs(0), obs(1), obs(2)]
        assert again.last_scan.torn_tail and again.last_scan.corrupt == 0
        assert any(r.event == "store.torn_record" for r in caplog.records)
        again.append_observation(obs(3))
        assert again.load_observations() == [obs(0), obs(1), obs(2), obs(3)]
        assert not again.last_scan.torn_tail
    assert path.read_bytes().count(b"\n") == 4 and path.read_bytes().endswith(b"\n")


def test_every_truncation_keeps_exactly_the_complete_records(tmp_path):
    with StateStore(tmp_path / "full") as s:
        for i in range(6):
            s.append_observation(obs(i))
        data = (s.dir / OBS_FILE).read_bytes()
    ends = [i + 1 for i, b in enumerate(data) if b == ord("\n")]
    for cut in range(len(data) + 1):
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / OBS_FILE).write_bytes(data[:cut])
        with StateStore(d) as s:
            assert s.load_observations() == [obs(i) for i in range(sum(e <= cut for e in ends))]


def test_a_corrupt_line_in_the_middle_is_skipped(store):
    store.append_observation(obs(0))
    store.close()
    with open(store.dir / OBS_FILE, "ab") as f:
        f.write(b"\x00\x00garbage\n")
    with StateStore(store.dir) as again:
        again.append_observation(obs(1))
        assert again.load_observations() == [obs(0), obs(1)]
        assert again.last_scan.corrupt == 1 and not again.last_scan.torn_tail


def test_the_log_can_be_read_without_the_lock(store):
    assert read_observation_log(store.dir).records == ()
    for i in range(3):
        store.append_observation(obs(i))
    with open(store.dir / OBS_FILE, "ab") as f:
        f.write(b'{"vehicle":1')  # an append under way in the owning daemon
    scan = read_observation_log(store.dir)  # while the store still holds its lock
    assert scan.records == (obs(0), obs(1), obs(2)) and scan.torn_tail and scan.corrupt == 0


def test_compaction_keeps_the_latest_per_vehicle_and_target(store):
    for i in range(20):
        store.append_observation(obs(i, vehicle=1 + i % 2))
    kept = store.compact_observations()
    latest = store.load_observations()
    assert kept == len(latest) == 10
    assert {(o.vehicle, o.target) for o in latest} == {(1 + i % 2, f"t{i % 5}") for i in range(20)}
    assert all(o.seq >= 10 for o in latest)
    store.append_observation(obs(20))
    assert store.load_observations()[-1] == obs(20)


WRITER = r"""
import sys
from agentd.store import StateStore
from agentd.wire import Observation
s = StateStore(sys.argv[1])
i = 0
while True:
    s.append_observation(Observation(vehicle=1, target="t%d" % (i % 7), t=float(i), seq=i))
    print(i, flush=True)  # acknowledged: append_observation returned
    i += 1
"""


def test_a_killed_writer_loses_nothing_it_acknowledged(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path / "state")], stdout=subprocess.PIPE, text=True)
    try:
        acked = -1
        deadline = time.monotonic() + 20
        while acked < 30 and time.monotonic() < deadline:
            acked = int(proc.stdout.readline())
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        for line in proc.stdout:  # acknowledgements still in the pipe count too
            acked = int(line)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert acked >= 30
    with StateStore(tmp_path / "state") as s:  # the lock died with the writer
        seqs = [o.seq for o in s.load_observations()]
    assert seqs[: acked + 1] == list(range(acked + 1))
    assert seqs == list(range(len(seqs)))  # nothing reordered or duplicated


def test_constraints_are_kept_per_mission_revision(tmp_path) -> None:
    from agentd.store import StateStore

    with StateStore(tmp_path) as store:
        zone = {"kind": "nfz_add", "args": {"id": "z", "polygon": [[0, 0], [1, 0], [1, 1]]}}
        store.save_constraints(3, [zone])
        assert store.load_constraints(3) == [zone]
        assert store.load_constraints(4) == []


def test_deferred_writes_land_in_order_and_close_waits_for_them(tmp_path) -> None:
    store = StateStore(tmp_path)
    futures = [store.later(store.append_observation, obs(i)) for i in range(50)]
    futures.append(store.later(store.save_counters, {"epochs": 7}))
    store.close()  # returns once every write handed over is on disk
    assert all(f.done() and f.exception() is None for f in futures)
    again = StateStore(tmp_path)
    assert [o.seq for o in again.load_observations()] == list(range(50))
    assert again.load_counters() == {"epochs": 7}
    again.close()


def test_a_deferred_write_that_fails_says_so_in_its_future(tmp_path) -> None:
    store = StateStore(tmp_path)
    bad = store.later(store.save_counters, {"epochs": float("nan")})  # not JSON: refused, nothing written
    assert isinstance(bad.exception(timeout=5.0), ValueError)
    assert store.load_counters() == {}
    store.close()
