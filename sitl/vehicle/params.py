"""The small parameter set the vehicle exposes (PARAM_REQUEST_LIST / _READ / PARAM_SET).

Every value is a REAL32, so no int-encoding convention (bytewise or C-cast) is
needed. Names follow PX4 where PX4 has one; the SIM_* ones are ours. Only
MPC_XY_CRUISE is writable; a PARAM_SET of any other parameter is answered with
its unchanged value, which is how PX4 says no.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

if TYPE_CHECKING:
    from sitl.vehicle.vehicle import Vehicle


@dataclass(frozen=True, kw_only=True)
class Param:
    name: str
    get: Callable[[Vehicle], float]
    set: Callable[[Vehicle, float], bool] | None = None  # returns False when the value is refused


def _set_cruise(v: Vehicle, value: float) -> bool:
    if not (value > 0 and math.isfinite(value)):
        return False
    v.flight.body.speed = value
    return True


PARAMS: tuple[Param, ...] = (
    Param(name="MAV_SYS_ID", get=lambda v: float(v.config.system_id)),
    Param(name="MAV_TYPE", get=lambda v: float(mavlink.MAV_TYPE_QUADROTOR)),
    Param(name="MPC_XY_CRUISE", get=lambda v: v.flight.body.speed, set=_set_cruise),
    Param(name="MPC_Z_VEL_MAX_UP", get=lambda v: v.config.flight.climb_rate),
    Param(name="MIS_TAKEOFF_ALT", get=lambda v: v.config.flight.altitude),
    Param(name="RTL_RETURN_ALT", get=lambda v: v.config.flight.altitude),
    Param(name="SIM_FUEL_CAP", get=lambda v: v.config.flight.fuel_capacity),
    Param(name="SIM_BURN_PER_M", get=lambda v: v.config.flight.burn_per_m),
    Param(name="SIM_SPEEDUP", get=lambda v: v.config.speedup),
)
_BY_NAME = {p.name: i for i, p in enumerate(PARAMS)}


def _name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def value_message(v: Vehicle, index: int) -> mavlink.MAVLink_message:
    p = PARAMS[index]
    return mavlink.MAVLink_param_value_message(p.name.encode(), float(p.get(v)), mavlink.MAV_PARAM_TYPE_REAL32,
                                               len(PARAMS), index)


def all_values(v: Vehicle) -> list[mavlink.MAVLink_message]:
    return [value_message(v, i) for i in range(len(PARAMS))]


def lookup(name: str | bytes, index: int) -> int | None:
    """Index of the parameter named ``name`` (or at ``index`` when it is >= 0), None if unknown."""
    if index >= 0:
        return index if index < len(PARAMS) else None
    return _BY_NAME.get(_name(name))


def set_value(v: Vehicle, name: str | bytes, value: float) -> int | None:
    """Apply a PARAM_SET; the index to echo back, or None for an unknown name (no answer)."""
    index = _BY_NAME.get(_name(name))
    if index is None:
        return None
    setter = PARAMS[index].set
    if setter is not None:
        setter(v, value)
    return index
