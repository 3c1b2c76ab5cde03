"""Timing verification of the intention network (section 4): one description, SPIN, UPPAAL, monitor.

A flying daemon needs the network, the exact (pure Python) analysis and the
monitor; the model-checker side (SPIN with its Promela generator, the budget
search over it, the UPPAAL export) is for ``agentd verify`` and the benches, and
pulls in subprocess, tempfile, shutil (with bz2 and lzma) and xml. Those names
are still importable from here, but their modules load on first use
(``__getattr__``, PEP 562), so the daemon does not carry them.
"""

from __future__ import annotations

import importlib
from typing import Any

from agentd.timing.errors import TimingError
from agentd.timing.exact import WorstPath, is_safe, max_safe_planning_exact, require_safe_exact, worst_path
from agentd.timing.monitor import Histogram, TimingMonitor
from agentd.timing.network import (
    COMPLETED,
    PERCEPTOR,
    STIMULUS,
    Guard,
    Handoff,
    Intention,
    IntentionNetwork,
    default_network,
)

#: name -> the submodule that defines it, loaded when the name is first asked for
_LAZY = {
    **dict.fromkeys(("SearchResult", "max_safe_planning", "require_safe", "search_planning"), "search"),
    **dict.fromkeys(("TraceStep", "Verdict", "check", "render_trace"), "spin"),
    **dict.fromkeys(("to_uppaal", "write_uppaal"), "uppaal"),
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # asked once: later lookups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "COMPLETED", "PERCEPTOR", "STIMULUS", "Guard", "Handoff", "Histogram", "Intention",
    "IntentionNetwork", "SearchResult", "TimingError", "TimingMonitor", "TraceStep", "Verdict",
    "check", "default_network", "max_safe_planning", "render_trace", "require_safe",
    "search_planning", "to_uppaal", "write_uppaal", "WorstPath", "is_safe", "max_safe_planning_exact",
    "require_safe_exact", "worst_path",
]
