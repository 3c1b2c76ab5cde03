"""The planning problem in the planning core's units: integer steps and target indices.

``Problem`` is built once per mission revision (and again when a no-fly zone or
threat is added) from a ``Mission`` and a geometry. It precomputes what every
planning call needs: leg times between targets in whole steps, leg lengths,
threat exposure per leg, and the distance from each target to each home
(and, per target, the others ordered by leg time, for the micro planner's
reachability test).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

from agentd.model.eci import UtilityModel, event_models
from agentd.model.mission import Mission, Point

_LEGS_FROM_LIMIT = 256  # points remembered by Problem.legs_from before the memo is dropped


def reach_order(steps: Sequence[int]) -> tuple[list[int], list[int]]:
    """The targets ordered by ``steps`` (ties by index) and their steps in that order.

    The targets reachable within ``b`` steps are then ``order[:bisect_right(sorted_steps, b)]``.
    """
    order = sorted(range(len(steps)), key=steps.__getitem__)
    return order, [steps[k] for k in order]


def prefix_masks(order: Sequence[int]) -> list[int]:
    """``masks[i]``: the bit set of ``order[:i]`` (bit ``k`` for target ``k``), for ``i = 0..len(order)``.

    With ``reach_order``'s bisection this names every target within reach as one
    integer, so the micro planner intersects it with its candidates and its
    visited set in two ``&`` instead of testing every candidate of a node.
    """
    masks, mask = [0], 0
    for k in order:
        mask |= 1 << k
        masks.append(mask)
    return masks


class GeometryLike(Protocol):
    """What the planning core needs from ``agentd.model.geometry.Geometry``."""

    def distance(self, a: Point, b: Point) -> float: ...

    def path(self, a: Point, b: Point) -> tuple[Point, ...]: ...

    def exposure(self, path: Sequence[Point]) -> float: ...

    def legs(self, pairs: Sequence[tuple[Point, Point]]) -> list[tuple[tuple[Point, ...], float]]: ...

    def exposures(self, paths: Sequence[Sequence[Point]]) -> list[float]: ...


class FreeSpace:
    """Geometry of an empty plane: straight legs, no threats (unit tests, the paper scenario)."""

    def distance(self, a: Point, b: Point) -> float:
        return math.hypot(b[0] - a[0], b[1] - a[1])

    def path(self, a: Point, b: Point) -> tuple[Point, ...]:
        return (a, b)

    def exposure(self, path: Sequence[Point]) -> float:
        return 0.0

    def legs(self, pairs: Sequence[tuple[Point, Point]]) -> list[tuple[tuple[Point, ...], float]]:
        """Every pair's straight leg and its length."""
        return [((a, b), math.hypot(b[0] - a[0], b[1] - a[1])) for a, b in pairs]

    def exposures(self, paths: Sequence[Sequence[Point]]) -> list[float]:
        """No threats: nothing is exposed."""
        return [0.0] * len(paths)


@dataclass(frozen=True, kw_only=True)
class FuelModel:
    capacity: float
    burn_per_m: float
    f_min: float

    @property
    def enabled(self) -> bool:
        return self.burn_per_m > 0


class Problem:
    """Everything static the planners need, indexed by target number."""

    def __init__(self, mission: Mission, geometry: GeometryLike) -> None:
        self.mission = mission
        self.geometry = geometry
        self.ids: tuple[str, ...] = tuple(t.id for t in mission.targets)
        self.index: dict[str, int] = {tid: k for k, tid in enumerate(self.ids)}
        self.positions: tuple[Point, ...] = tuple(t.position for t in mission.targets)
        self.n = len(self.ids)
        self.all_targets: frozenset[int] = frozenset(range(self.n))  # every target index, for the conflict checks
        self.v_step = mission.v0 * mission.step_s
        self.t_obs = mission.steps(mission.t_obs)
        self.t_w = mission.steps(mission.t_w)
        self.epoch_steps = max(1, mission.steps(mission.epoch_s))
        self.rank = mission.planner.rank
        self.utility = UtilityModel(event_models(mission), mission.beta)
        self.fuel = FuelModel(capacity=mission.fuel.capacity, burn_per_m=mission.fuel.burn_per_m, f_min=mission.fuel.f_min)
        self.homes: dict[int, Point] = {v.id: v.home for v in mission.vehicles}
        n = self.n
        self.leg_m = [[0.0] * n for _ in range(n)]
        self.leg_steps = [[0] * n for _ in range(n)]
        self.leg_exposure = [[0.0] * n for _ in range(n)]
        # every leg in one batch (legs of target pairs, then of targets to homes, as a loop would ask them)
        index = [(a, b) for a in range(n) for b in range(a + 1, n)]
        homes = list(self.homes.items())
        pairs = [(self.positions[a], self.positions[b]) for a, b in index]
        pairs += [(p, home) for _, home in homes for p in self.positions]
        legs = geometry.legs(pairs)
        exposure = geometry.exposures([path for path, _ in legs[:len(index)]]) if mission.threats else None
        for i, (a, b) in enumerate(index):
            d = legs[i][1]
            self.leg_m[a][b] = self.leg_m[b][a] = d
            self.leg_steps[a][b] = self.leg_steps[b][a] = self.steps_for(d)
            if exposure is not None:
                self.leg_exposure[a][b] = self.leg_exposure[b][a] = exposure[i]
        # per target, every target ordered by leg time from it: the micro planner bisects a row to
        # find the targets a node can still reach inside the window instead of testing each one
        rows = [reach_order(row) for row in self.leg_steps]
        self.reach_order: list[list[int]] = [order for order, _ in rows]
        self.reach_steps: list[list[int]] = [steps for _, steps in rows]
        self.reach_masks: list[list[int]] = [prefix_masks(order) for order in self.reach_order]
        # what the micro planner reads of row ``a`` to expand a node at target ``a``, in one tuple:
        # (leg_m[a], leg_steps[a], leg_exposure[a], reach_steps[a], reach_masks[a])
        self.rows = [(self.leg_m[a], self.leg_steps[a], self.leg_exposure[a], self.reach_steps[a], self.reach_masks[a])
                     for a in range(n)]
        self._legs_from: dict[tuple[float, float], tuple[list[float], list[int], list[float]]] = {}
        self.home_m: dict[int, list[float]] = {}
        at = len(index)
        for vid, _ in homes:
            self.home_m[vid] = [d for _, d in legs[at:at + n]]
            at += n

    def steps_for(self, metres: float) -> int:
        """Whole steps to fly ``metres`` at cruise speed (a partial step counts as one)."""
        return int(math.ceil(metres / self.v_step - 1e-9))

    def legs_from(self, point: Point) -> tuple[list[float], list[int], list[float]]:
        """Lengths, step counts and threat exposure from an arbitrary point to every target (read-only lists).

        Remembered for the last few hundred points: a vehicle that waits somewhere
        is planned from there round after round, epoch after epoch (the 16 x 200
        batch run asks 16 points 119 times in 300 steps), and each answer costs
        a row of paths and, with threats, their exposure.
        """
        key = (point[0], point[1])
        hit = self._legs_from.get(key)
        if hit is None:
            legs = self.geometry.legs([(point, p) for p in self.positions])
            metres = [d for _, d in legs]
            steps = [self.steps_for(d) for d in metres]
            exposure = self.geometry.exposures([path for path, _ in legs]) if self.mission.threats else [0.0] * self.n
            if len(self._legs_from) >= _LEGS_FROM_LIMIT:
                self._legs_from.clear()
            hit = self._legs_from[key] = (metres, steps, exposure)
        return hit
