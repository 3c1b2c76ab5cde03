"""The per-thread schedstat reader: real figures on Linux, "unknown" (never an error) without the file."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from agentd.timing.schedstat import PATH, ThreadSchedstat, parse

SPIN = "import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n"
linux_schedstat = pytest.mark.skipif(not os.path.exists(PATH), reason="no /proc/thread-self/schedstat here")


def test_parse_reads_nanoseconds_as_seconds() -> None:
    assert parse(b"1500000000 250000000 42\n") == (1.5, 0.25)
    assert parse("7 0 1") == (7e-9, 0.0)
    for bad in (b"", b"12\n", b"a b c", b"-1 5 3"):
        assert parse(bad) is None


@linux_schedstat
def test_the_real_file_parses_and_counts_this_threads_cpu_time() -> None:
    reader = ThreadSchedstat()
    first = reader.sample()
    assert first.known and first.cpu_s > 0 and first.wait_s >= 0
    spin_until = time.thread_time() + 0.05
    while time.thread_time() < spin_until:
        pass
    second = reader.sample()
    assert second.cpu_s - first.cpu_s >= 0.04  # the 50 ms spun, on a CPU
    assert second.wait_s >= first.wait_s  # cumulative


@linux_schedstat
def test_each_thread_reads_its_own_figures() -> None:
    reader = ThreadSchedstat()
    spin_until = time.thread_time() + 0.05
    while time.thread_time() < spin_until:
        pass
    mine = reader.sample()
    theirs = []
    thread = threading.Thread(target=lambda: theirs.append(reader.sample()))
    thread.start()
    thread.join()
    assert theirs[0].known and theirs[0].cpu_s < mine.cpu_s  # a fresh thread has spun far less than we did


@linux_schedstat
def test_a_run_queue_wait_is_seen_when_two_spinners_share_one_cpu() -> None:
    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("no CPU affinity here")
    reader = ThreadSchedstat()
    saved = os.sched_getaffinity(0)
    cpu = min(saved)
    competitor = subprocess.Popen([sys.executable, "-c", SPIN.format(seconds=1.0)])
    try:
        os.sched_setaffinity(competitor.pid, {cpu})
        os.sched_setaffinity(0, {cpu})  # this thread and the competitor: one CPU, both runnable
        before = reader.sample()
        exec(SPIN.format(seconds=0.3))
        waited = reader.sample().wait_s - before.wait_s
    finally:
        os.sched_setaffinity(0, saved)
        competitor.kill()
        competitor.wait()
    assert waited > 0.05, f"waited {waited:.3f} s of 0.3 s spun on a CPU shared with another spinner"


def test_a_missing_file_gives_unknown_never_an_error(tmp_path: Path) -> None:
    reader = ThreadSchedstat(str(tmp_path / "no-such-schedstat"))
    s = reader.sample()
    assert not s.known and s.wait_s == 0.0 and s.cpu_s >= 0.0
    assert not reader.available


def test_an_unparsable_file_gives_unknown(tmp_path: Path) -> None:
    path = tmp_path / "schedstat"
    path.write_text("not numbers\n")
    s = ThreadSchedstat(str(path)).sample()
    assert not s.known and s.wait_s == 0.0


def test_the_file_is_opened_once_per_thread_and_reread(tmp_path: Path) -> None:
    path = tmp_path / "schedstat"
    path.write_text("1000000000 2000000000 3\n")
    reader = ThreadSchedstat(str(path))
    assert reader.sample().wait_s == 2.0
    path.write_text("1000000000 3000000000 4\n")  # same inode, rewritten: pread sees the new figures
    assert reader.sample().wait_s == 3.0
    path.unlink()  # the descriptor is open: still readable, no second open
    assert reader.sample().known


@linux_schedstat
def test_a_read_costs_microseconds() -> None:
    reader = ThreadSchedstat()
    reader.sample()
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        reader.sample()
    per_read = (time.perf_counter() - t0) / n
    assert per_read < 50e-6, f"{per_read * 1e6:.1f} µs per sample"  # ~3 µs idle; generous for a loaded machine
