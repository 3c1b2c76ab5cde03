"""The daemon's configuration: built once from flags (and files) into a frozen object."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from agentd.model.mission import Mission
from agentd.wire import STATE_PERIOD_S


@dataclass(frozen=True, kw_only=True)
class DaemonConfig:
    vehicle_id: int
    fleet: str = "demo"
    mission: Mission | None = None  # preloaded template, used until a newer revision arrives
    mission_path: Path | None = None
    state_dir: Path = Path("state")
    mavlink_url: str = ""
    zenoh_config: Path | None = None
    zenoh_acl: Path | None = None  # an access_control block replacing the config's
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    trusted_keys: tuple[Path, ...] = ()
    vehicle_key: Path | None = None  # this vehicle's Ed25519 private key: signs its messages when the mission lists keys
    speedup: float = 1.0
    clock_epoch: float = 0.0
    on_exit: str = "hold"  # what the vehicle does when the daemon stops: hold or rtl
    # timing figures of the intention network (seconds of wall time)
    deadline_s: float = 2.0
    br_time_s: float = 0.05
    safe_path_s: float = 0.05
    broker_s: float = 0.05
    planning_s: float | None = None  # None: the largest budget the timing analysis proves safe
    tick_s: float = 0.05
    # negotiation and planning
    round_timeout_s: float | None = None  # None: the mission's dsa.round_timeout_s
    plan_cut_s: float = 0.05
    max_expansions: int = 48
    margin_s: float = 0.01  # head-room kept before an intention's deadline
    planner_slowdown_s: float = 0.0  # test hook: seconds slept per planner expansion
    seed: int = 0
    state_period_s: float = STATE_PERIOD_S  # a fleet of more than 8 stretches it (wire.state_period_s)
    # wall s a peer out of sight stays a member of the patrol plan: a lossy radio link drops the Zenoh lease (1 s)
    # for 0.3-2.4 s at a time (measured at 10% loss + 50 ms), and each drop re-planned the fleet (slots joined anew)
    member_grace_s: float = 3.0
    log_level: str = "info"
    log_format: str = "text"
    extra: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 1 <= self.vehicle_id <= 255:
            raise ValueError(f"--id must be a MAVLink system id in 1..255, got {self.vehicle_id}")
        for name in ("speedup", "deadline_s", "plan_cut_s", "tick_s", "state_period_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("br_time_s", "safe_path_s", "broker_s", "margin_s", "planner_slowdown_s", "member_grace_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.round_timeout_s is not None and not (math.isfinite(self.round_timeout_s) and self.round_timeout_s > 0):
            raise ValueError(f"--round-timeout must be > 0 s, got {self.round_timeout_s}")
        if self.planning_s is not None and not (math.isfinite(self.planning_s) and self.planning_s > 0):
            raise ValueError(f"planning budget must be > 0 s, got {self.planning_s}")
        if self.on_exit not in ("hold", "rtl"):
            raise ValueError(f"--on-exit must be 'hold' or 'rtl', got {self.on_exit!r}")
        if self.max_expansions < 1:
            raise ValueError(f"--max-expansions must be >= 1, got {self.max_expansions}")
