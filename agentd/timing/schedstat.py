"""How long this thread waited for a CPU: Linux's per-thread scheduler statistics, read cheaply.

The timing model assumes each intention ends within its budget *when it has a
CPU*. On the test rig many daemons share a few cores, so a run can take longer
in wall time only because the host did not run the thread. Linux counts that
time per thread in ``/proc/thread-self/schedstat``: three numbers, nanoseconds
on a CPU, nanoseconds waiting on a run queue (runnable, not running), and
timeslices run (``Documentation/scheduler/sched-stats.rst``; kept by
``CONFIG_SCHED_INFO``, on in every distribution kernel). The difference of the
second number around a run is the time the host pre-empted it.

``/proc/thread-self`` names the thread that *opens* it, so :class:`ThreadSchedstat`
opens one descriptor per thread, on the thread's first read, and re-reads it with
``os.pread`` (no open, no path lookup: 3-6 µs a sample with the parse, on the
2-core development machine under load). Where the file is missing (another OS,
a container hiding it) or unreadable, a sample says ``known=False``: the wait is
taken as 0 (every overrun counts as the daemon's own) and the CPU time comes
from ``time.thread_time``. Nothing here raises.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

PATH = "/proc/thread-self/schedstat"


@dataclass(frozen=True)
class Sample:
    """Cumulative figures of the calling thread at one instant (differences of two samples are what counts)."""

    cpu_s: float  # time on a CPU
    wait_s: float  # time runnable but waiting on a run queue (0 when not known)
    known: bool  # False: no schedstat here, ``wait_s`` is 0 and ``cpu_s`` is ``time.thread_time()``


def parse(data: bytes | str) -> tuple[float, float] | None:
    """(seconds on CPU, seconds waiting on a run queue) from a schedstat line, or None if it is not one."""
    fields = data.split()
    if len(fields) < 2:
        return None
    try:
        on_cpu, waiting = int(fields[0]), int(fields[1])
    except ValueError:
        return None
    if on_cpu < 0 or waiting < 0:
        return None
    return on_cpu / 1e9, waiting / 1e9


class _Descriptor:
    """One thread's open schedstat file; closed when the thread (and its thread-local data) goes."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def __del__(self) -> None:
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:
                pass


class ThreadSchedstat:
    """Samples of the calling thread's CPU and run-queue time (one open file per thread, re-read with pread)."""

    def __init__(self, path: str = PATH) -> None:
        self.path = path
        self._local = threading.local()

    def _fd(self) -> int:
        held: _Descriptor | None = getattr(self._local, "file", None)
        if held is None:
            fd = -1
            if hasattr(os, "pread"):
                try:
                    fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
                except OSError:
                    fd = -1
            held = self._local.file = _Descriptor(fd)
        return held.fd

    def sample(self) -> Sample:
        """This thread's cumulative CPU and run-queue time now; ``known=False`` (wait 0) without schedstat."""
        fd = self._fd()
        if fd >= 0:
            try:
                parsed = parse(os.pread(fd, 128, 0))
            except OSError:
                parsed = None
            if parsed is not None:
                return Sample(cpu_s=parsed[0], wait_s=parsed[1], known=True)
        return Sample(cpu_s=time.thread_time(), wait_s=0.0, known=False)

    @property
    def available(self) -> bool:
        """Does this thread get run-queue figures (schedstat readable here)?"""
        return self.sample().known


#: the process's reader: one descriptor per thread that samples
THREAD = ThreadSchedstat()
