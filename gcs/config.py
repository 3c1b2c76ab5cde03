"""The GCS's configuration, built once from the global options into a frozen object."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from agentd.transport.keys import Keys, check_fleet
from gcs.errors import UsageError

DEFAULT_FLEET = "demo"
DEFAULT_TIMEOUT_S = 5.0


@dataclass(frozen=True, kw_only=True)
class GcsConfig:
    """Where the fleet is and how long to wait for it."""

    fleet: str = DEFAULT_FLEET
    zenoh_config: Path | None = None
    connect: tuple[str, ...] = ()
    timeout_s: float = DEFAULT_TIMEOUT_S

    def __post_init__(self) -> None:
        try:
            check_fleet(self.fleet)
        except ValueError as e:
            raise UsageError("--fleet", str(e)) from None
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise UsageError("--timeout", f"expected a number of seconds > 0, got {self.timeout_s:g}")
        if self.zenoh_config is not None and not self.zenoh_config.is_file():
            raise UsageError("--zenoh-config", f"{self.zenoh_config} is not a readable file")
        for endpoint in self.connect:
            if "/" not in endpoint:
                raise UsageError("--connect", f"expected an endpoint like tcp/127.0.0.1:7447, got {endpoint!r}")

    @property
    def keys(self) -> Keys:
        return Keys(self.fleet)
