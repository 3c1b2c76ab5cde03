"""What a well-formed peer message must also be to be believed (the drop log a flood cannot fill: agentd.ratelimit).

``wire.decode`` checks a message on its own (types, finite numbers, bounded
sizes). What it cannot check needs the mission and the clock: that the sender
is a vehicle of the current mission, that the key it came on names that
vehicle, and that its times are within the mission's span and the clock skew
allowed. Those checks are pure functions here (time passed in); the handlers in
``inbound.py`` apply them and count each refusal by reason.
"""

from __future__ import annotations

import math
from collections.abc import Collection

from agentd.ratelimit import WARN_EVERY_S, RateLimitedLog  # noqa: F401 - re-exported: the handlers' drop log

MAX_SKEW_WALL_S = 5.0  # how far ahead of our clock a peer's clock may run, wall seconds (NTP/PTP does far better)
MAX_EPOCHS_AHEAD = 2  # a proposal for an epoch further ahead than this is not from a synchronised peer

# every reason a handler drops a decoded message for (the codec's own reasons come from MessageRejected)
WRONG_SENDER = "wrong_sender"  # the body names another vehicle than the key it came on
UNKNOWN_VEHICLE = "unknown_vehicle"  # not a vehicle of the current mission
IMPLAUSIBLE_TIME = "implausible_time"  # before mission time 0, or ahead of our clock by more than the skew
FUTURE_EPOCH = "future_epoch"
UNKNOWN_TARGET = "unknown_target"  # a proposal naming targets the mission does not have


def time_problem(t: float, now: float, speedup: float) -> str | None:
    """Why mission time ``t`` cannot be a peer's reading of the shared clock at our ``now``, or None."""
    skew = MAX_SKEW_WALL_S * speedup
    if not math.isfinite(t) or t < -skew:
        return f"time {t:g} s is before the mission clock started"
    if t > now + skew:
        return f"time {t:g} s is {t - now:.3g} s ahead of ours ({now:.3f} s), over the {skew:g} s skew allowed"
    return None


def epoch_problem(epoch: int, now: float, epoch_s: float, speedup: float) -> str | None:
    """Why a proposal for ``epoch`` cannot come from a peer on our clock, or None."""
    ours = math.floor((now + MAX_SKEW_WALL_S * speedup) / epoch_s)
    if epoch > ours + MAX_EPOCHS_AHEAD:
        return f"epoch {epoch} is more than {MAX_EPOCHS_AHEAD} ahead of ours ({math.floor(now / epoch_s)})"
    return None


def member_problem(vehicle: int, members: Collection[int] | None) -> str | None:
    """Why ``vehicle`` is not a peer of the current mission (``members``; None while we have none), or None."""
    if members is not None and vehicle not in members:
        return f"vehicle {vehicle} is not in the mission's vehicles ({', '.join(map(str, sorted(members)))})"
    return None


