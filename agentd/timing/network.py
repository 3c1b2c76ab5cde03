"""The intention network of section 4: the one description the scheduler and the verifier read.

Theory of operation. A *Perceptor* emits one stimulus at a time on ``stimulus``
and waits for ``reaction_completed``; if the deadline passes first it enters
``Error`` (a hard deadline miss). Each intention waits on its trigger channel,
runs for its declared budget, then picks one of its *outcomes* and hands the
token on over a channel (table ``DEFAULT_HANDOFFS``). Exactly one intention holds
the token at a time, so a reaction is a path through the table. The Broker may
send the token back to Planning at most ``max_replans`` times per stimulus.

The daemon's scheduler routes with :meth:`IntentionNetwork.route` and runs each
intention under :meth:`IntentionNetwork.budget_s`; ``promela.py`` and
``uppaal.py`` generate their models from the very same object, so the verified
model cannot drift from the code that flies.

Time. Budgets and the deadline are seconds; the model checker works in integer
ticks of ``tick_s``. Budgets round *up* to ticks and the deadline rounds *down*,
so the tick model is never more optimistic than the seconds it stands for.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from agentd.timing.errors import TimingError

PERCEPTOR = "Perceptor"
STIMULUS = "stimulus"
COMPLETED = "reaction_completed"
MAX_TICKS = 5000  # keeps every check in well under a second of pan time


def _non_negative(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    if value < 0:
        raise ValueError(f"{name} must be >= 0 s, got {value}")


class Guard(enum.Enum):
    """When a handoff is allowed, with respect to the Broker's replan allowance."""

    ALWAYS = "always"
    REPLAN_LEFT = "replan_left"  # takes one replan: replans < max_replans, then replans += 1
    NO_REPLAN_LEFT = "no_replan_left"  # replans >= max_replans


@dataclass(frozen=True, kw_only=True)
class Intention:
    """One intention process: its name, the channel that starts it, its budget."""

    name: str  # an identifier, used as process/template name: "SafePath" stands for Safe-Path
    trigger: str  # channel whose message starts it
    budget_s: float  # declared worst-case duration; the scheduler cuts it there
    parameter: str  # constant name in the UPPAAL export (the paper's BR_time for Reactive)
    label: str = ""  # human name in traces and logs; defaults to ``name``

    def __post_init__(self) -> None:
        for field_name in ("name", "trigger", "parameter"):
            value = getattr(self, field_name)
            if not (isinstance(value, str) and value.isidentifier()):
                raise ValueError(f"intention {field_name} must be an identifier, got {value!r}")
        _non_negative(f"{self.name} budget", self.budget_s)
        if not self.label:
            object.__setattr__(self, "label", self.name)


@dataclass(frozen=True, kw_only=True)
class Handoff:
    """One row of the routing table: ``source`` ends with ``outcome`` and sends on ``channel``."""

    source: str
    outcome: str
    channel: str
    guard: Guard = Guard.ALWAYS
    why: str = ""  # one line for the docs and the UPPAAL comments


DEFAULT_INTENTIONS: tuple[Intention, ...] = (
    Intention(name="Reactive", trigger=STIMULUS, budget_s=1.0, parameter="BR_time"),
    Intention(name="SafePath", trigger="safe_path", budget_s=1.0, parameter="SP_time", label="Safe-Path"),
    Intention(name="Planning", trigger="planning", budget_s=2.0, parameter="PL_time"),
    Intention(name="Broker", trigger="broker", budget_s=1.0, parameter="BK_time"),
)

# Order matters only for readability of counterexamples: SPIN explores the
# first-listed outcome first, so the worst path (Safe-Path fails, Broker replans)
# is listed first and is the trace a violation usually shows.
DEFAULT_HANDOFFS: tuple[Handoff, ...] = (
    Handoff(source="Reactive", outcome="critical", channel="safe_path",
            why="new threat/NFZ violates the current itinerary"),
    Handoff(source="Reactive", outcome="replan", channel="planning",
            why="any other belief change: plan anew"),
    Handoff(source="Reactive", outcome="go_home", channel=COMPLETED,
            why="fuel below the safety threshold: the home itinerary is activated"),
    Handoff(source="SafePath", outcome="none_safe", channel="planning",
            why="no safe itinerary in the library"),
    Handoff(source="SafePath", outcome="found", channel=COMPLETED,
            why="a safe itinerary from the library is activated"),
    Handoff(source="Planning", outcome="done", channel="broker",
            why="library filled (or Planning cut at its budget, partial itineraries kept)"),
    Handoff(source="Broker", outcome="invalid", channel="planning", guard=Guard.REPLAN_LEFT,
            why="no valid itinerary: replan, at most max_replans times"),
    Handoff(source="Broker", outcome="valid", channel=COMPLETED,
            why="best valid itinerary enabled"),
    Handoff(source="Broker", outcome="invalid", channel=COMPLETED, guard=Guard.NO_REPLAN_LEFT,
            why="no valid itinerary and no replan left: keep the current itinerary"),
)


def _key(name: str) -> str:
    return name.replace("-", "").replace("_", "").lower()


@dataclass(frozen=True, kw_only=True)
class IntentionNetwork:
    """Perceptor, intentions, routing table, deadline and the semantics of the check."""

    deadline_s: float
    tick_s: float = 1.0
    intentions: tuple[Intention, ...] = DEFAULT_INTENTIONS
    handoffs: tuple[Handoff, ...] = DEFAULT_HANDOFFS
    max_replans: int = 1
    strict: bool = True  # a reaction completing exactly at the deadline is a miss
    urgent: bool = True  # an enabled handoff fires at once; time passes only when nothing can move

    def __post_init__(self) -> None:
        _non_negative("deadline", self.deadline_s)
        _non_negative("tick", self.tick_s)
        if self.tick_s == 0 or self.deadline_s == 0:
            raise ValueError("deadline and tick must be > 0 s")
        if isinstance(self.max_replans, bool) or not isinstance(self.max_replans, int) or not 0 <= self.max_replans <= 100:
            raise ValueError(f"max_replans must be an integer in [0, 100], got {self.max_replans!r}")
        names = [i.name for i in self.intentions]
        triggers = [i.trigger for i in self.intentions]
        if len({_key(n) for n in names}) != len(names) or PERCEPTOR in names:
            raise ValueError(f"intention names must be distinct and not {PERCEPTOR!r}: {names}")
        if len(set(triggers)) != len(triggers) or COMPLETED in triggers:
            raise ValueError(f"trigger channels must be distinct and not {COMPLETED!r}: {triggers}")
        if STIMULUS not in triggers:
            raise ValueError(f"one intention must be triggered by {STIMULUS!r}")
        for h in self.handoffs:
            if h.source not in names:
                raise ValueError(f"handoff from unknown intention {h.source!r}")
            if h.channel not in triggers and h.channel != COMPLETED:
                raise ValueError(f"handoff {h.source}.{h.outcome} sends on unknown channel {h.channel!r}")
            if h.channel == STIMULUS:
                raise ValueError(f"handoff {h.source}.{h.outcome}: only the Perceptor sends stimuli")
            if h.channel != COMPLETED and self.target(h.channel) == h.source:
                # a process cannot rendezvous with itself: the verified model would hold the token forever
                raise ValueError(f"handoff {h.source}.{h.outcome} sends on its own trigger {h.channel!r}; "
                                 "route through another intention")
        for name in names:
            if not any(h.source == name for h in self.handoffs):
                raise ValueError(f"intention {name} has no outcome: it would hold the token forever")
        if self.deadline_ticks > MAX_TICKS or any(self.budget_ticks(n) > 2 * MAX_TICKS for n in names):
            raise ValueError(f"the deadline must be at most {MAX_TICKS} ticks (budgets {2 * MAX_TICKS}); "
                             "use a coarser tick")
        if self.deadline_ticks < 1:
            raise ValueError(f"deadline {self.deadline_s} s is shorter than one tick of {self.tick_s} s")

    # -- time -----------------------------------------------------------------
    def ticks_up(self, seconds: float) -> int:
        """Seconds as ticks, rounded up (budgets: never shorter in the model than in reality)."""
        return math.ceil(round(seconds / self.tick_s, 9))

    @property
    def deadline_ticks(self) -> int:
        """The deadline in ticks, rounded down (never later in the model than in reality)."""
        return math.floor(round(self.deadline_s / self.tick_s, 9))

    def seconds(self, ticks: int) -> float:
        """Ticks back to seconds."""
        return round(ticks * self.tick_s, 9)

    # -- intentions -----------------------------------------------------------
    def intention(self, name: str) -> Intention:
        """The intention called ``name`` ("Safe-Path", "safe_path" and "SafePath" are the same)."""
        for i in self.intentions:
            if _key(i.name) == _key(name) or _key(i.label) == _key(name):
                return i
        raise TimingError(f"no intention {name!r} in the network (have {', '.join(self.names)})")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.intentions)

    def budget_s(self, name: str) -> float:
        """Declared budget of an intention, seconds: the scheduler's cut-off."""
        return self.intention(name).budget_s

    def budget_ticks(self, name: str) -> int:
        return self.ticks_up(self.intention(name).budget_s)

    def with_budget(self, name: str, seconds: float) -> IntentionNetwork:
        """The same network with one intention's budget changed."""
        target = self.intention(name).name
        return replace(self, intentions=tuple(
            replace(i, budget_s=seconds) if i.name == target else i for i in self.intentions))

    def with_planning(self, seconds: float) -> IntentionNetwork:
        return self.with_budget("Planning", seconds)

    # -- routing (the scheduler's table) --------------------------------------
    def outcomes(self, source: str) -> tuple[Handoff, ...]:
        """Every row of the table leaving ``source``, in table order."""
        name = self.intention(source).name
        return tuple(h for h in self.handoffs if h.source == name)

    def target(self, channel: str) -> str:
        """Who receives on ``channel``: an intention name, or the Perceptor."""
        if channel == COMPLETED:
            return PERCEPTOR
        return next(i.name for i in self.intentions if i.trigger == channel)

    def route(self, source: str, outcome: str, *, replans_used: int) -> Handoff:
        """The handoff ``source`` takes on ``outcome`` after ``replans_used`` replans this reaction."""
        rows = [h for h in self.outcomes(source) if h.outcome == outcome]
        for h in rows:
            if (h.guard is Guard.ALWAYS
                    or (h.guard is Guard.REPLAN_LEFT and replans_used < self.max_replans)
                    or (h.guard is Guard.NO_REPLAN_LEFT and replans_used >= self.max_replans)):
                return h
        known = sorted({h.outcome for h in self.outcomes(source)})
        raise TimingError(f"intention {source} has no handoff for outcome {outcome!r} "
                          f"with {replans_used} replans used (outcomes: {', '.join(known)})")

    def describe(self) -> str:
        """One line naming every figure of the check, in seconds."""
        budgets = ", ".join(f"{i.label} {i.budget_s:g}" for i in self.intentions)
        reading = "strict" if self.strict else "non-strict"
        urgency = "urgent" if self.urgent else "non-urgent"
        return (f"deadline {self.deadline_s:g} s, {budgets} s, tick {self.tick_s:g} s, "
                f"max {self.max_replans} replan(s), {reading}, {urgency}")


def default_network(*, deadline: float = 10.0, br_time: float = 1.0, safe_path: float = 1.0,
                    planning: float = 2.0, broker: float = 1.0, tick_s: float = 1.0,
                    max_replans: int = 1, strict: bool = True, urgent: bool = True) -> IntentionNetwork:
    """The paper's network (section 4) with the given budgets, in seconds."""
    budgets = {"Reactive": br_time, "SafePath": safe_path, "Planning": planning, "Broker": broker}
    intentions = tuple(replace(i, budget_s=budgets[i.name]) for i in DEFAULT_INTENTIONS)
    return IntentionNetwork(deadline_s=deadline, tick_s=tick_s, intentions=intentions,
                            max_replans=max_replans, strict=strict, urgent=urgent)
