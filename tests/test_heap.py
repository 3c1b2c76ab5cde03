"""agentd.daemon.heap: malloc_trim where the C library is glibc, nothing elsewhere."""

import ctypes
import threading

from agentd.daemon import heap


def test_release_trims_on_glibc_and_is_harmless_elsewhere():
    has_trim = hasattr(ctypes.CDLL(None), "malloc_trim")
    blocks = [bytearray(200) for _ in range(100_000)]  # small blocks from malloc's arenas, then freed
    del blocks
    assert heap.release() is has_trim


def test_release_runs_on_a_worker_thread():  # where the patrol plan is built
    out: list[bool] = []
    t = threading.Thread(target=lambda: out.append(heap.release()))
    t.start()
    t.join(5)
    assert out == [hasattr(ctypes.CDLL(None), "malloc_trim")]
