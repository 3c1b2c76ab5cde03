"""What every benchmark writes of the machine it ran on (these machines are shared and noisy: read ratios, not ms)."""

from __future__ import annotations

import os
import platform
from typing import Any


def machine(load_before: tuple[float, float, float]) -> dict[str, Any]:
    """Python, CPUs and the load averages before (as measured by the caller) and now, for a result's JSON."""
    return {"python": platform.python_version(), "cpus": os.cpu_count(), "load_avg_before": load_before,
            "load_avg_after": os.getloadavg()}
