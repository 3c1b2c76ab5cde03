"""Scenario generators for the batch simulator, each deterministic from its seed.

- ``paper_mission``: the paper's section 5.3 random scenario;
- ``priority_mission``: the same layout, a few targets (chosen by the seed) ten
  times as likely to see an event, the case the ECI model is made for;
- ``clustered_mission``: four far-apart clusters of five targets, four
  vehicles, where one loop over every target is clearly bad (each vehicle
  should keep to a cluster).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from agentd.model.mission import (
    CostModel,
    DsaConfig,
    FuelConfig,
    GeoOrigin,
    GoalConfig,
    Mission,
    PiecewiseRate,
    Point,
    Target,
    Vehicle,
)

PAPER_SIDE = 40.0
PAPER_P_E = 1e-4  # events per step (speed 1, step 1 s)
PRIORITY_HIGH = 3  # targets with the high P_E in ``priority``
PRIORITY_FACTOR = 10.0
CLUSTER_SIDE = 140.0  # the clustered scenario's square; cluster centres at its quarter points
CLUSTER_RADIUS = 6.0  # targets of a cluster lie within this many metres of its centre


def _target(k: int, xy: Point, p_e: float) -> Target:
    return Target(id=f"t{k + 1}", position=(float(xy[0]), float(xy[1])),
                  p_e=PiecewiseRate(starts=(0.0,), values=(p_e,)), cost=CostModel(kind="constant", c=1.0))


def _square_mission(name: str, side: float, targets: tuple[Target, ...], homes: list[Point], *, t_w: float,
                    p: float, n_neg: int, beta: float) -> Mission:
    """A section 5.3-style mission on the square ``[0, side]²``: speed 1 per step, no constraints."""
    return Mission(
        name=name,
        revision=1,
        origin=GeoOrigin(lat=40.85, lon=14.27, alt=0.0),
        altitude_m=50.0,
        roi=((0.0, 0.0), (side, 0.0), (side, side), (0.0, side)),
        roi_holes=(),
        targets=targets,
        no_fly_zones=(),
        threats=(),
        vehicles=tuple(Vehicle(id=i + 1, home=home) for i, home in enumerate(homes)),
        t_obs=1.0,
        v0=1.0,
        step_s=1.0,
        t_w=t_w,
        epoch_s=1.0,
        beta=beta,
        dsa=DsaConfig(p=p, n_neg=n_neg),
        fuel=FuelConfig(capacity=100.0, burn_per_m=0.0, f_min=0.0),
        goal=GoalConfig(),
    )


def paper_mission(seed: int, *, n_targets: int = 20, n_vehicles: int = 4, t_w: float = 60.0,
                  p: float = 0.3, n_neg: int = 3, beta: float = 0.8) -> Mission:
    """Section 5.3: targets U(0,40)^2, speed 1 per step, P_E 1e-4/step, unit cost, no constraints.

    The paper does not say where the vehicles start; they start together at the
    centre of the square (docs/MODEL.md discusses the choice).
    """
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, PAPER_SIDE, size=(n_targets, 2))
    targets = tuple(_target(k, p_xy, PAPER_P_E) for k, p_xy in enumerate(xy))
    centre = (PAPER_SIDE / 2, PAPER_SIDE / 2)
    return _square_mission(f"paper-5.3-seed{seed}", PAPER_SIDE, targets, [centre] * n_vehicles, t_w=t_w, p=p,
                           n_neg=n_neg, beta=beta)


def priority_mission(seed: int, *, n_high: int = PRIORITY_HIGH, factor: float = PRIORITY_FACTOR) -> Mission:
    """``paper_mission(seed)``'s layout with ``n_high`` targets (chosen by the seed) at ``factor`` × P_E."""
    base = paper_mission(seed)
    if not 0 <= n_high <= len(base.targets):
        raise ValueError(f"n_high must be in [0, {len(base.targets)}], got {n_high}")
    # a stream of its own, so the layout is exactly paper-5.3's for the same seed
    high = set(np.random.default_rng([seed, 9]).choice(len(base.targets), size=n_high, replace=False).tolist())
    targets = tuple(replace(t, p_e=PiecewiseRate(starts=(0.0,), values=(PAPER_P_E * factor,))) if k in high else t
                    for k, t in enumerate(base.targets))
    return replace(base, name=f"priority-seed{seed}", targets=targets)


def clustered_mission(seed: int, *, n_clusters: int = 4, per_cluster: int = 5, n_vehicles: int = 4) -> Mission:
    """Clusters of targets around the quarter points of a 140 m square, the vehicles starting at its centre.

    Adjacent clusters are 70 m apart: a cluster's own loop takes a few tens of
    steps, one loop over every cluster about 340, so the fleet does best with
    a vehicle per cluster (a single loop's mean ECI is about twice as high).
    From the centre every cluster is 49 m away, inside the 60-step window.
    """
    if not 1 <= n_clusters <= 4 or per_cluster < 1:
        raise ValueError(f"need 1-4 clusters of at least one target, got {n_clusters} x {per_cluster}")
    rng = np.random.default_rng(seed)
    q = CLUSTER_SIDE / 4
    centres = [(q, q), (3 * q, q), (3 * q, 3 * q), (q, 3 * q)][:n_clusters]
    points: list[Point] = []
    for cx, cy in centres:
        r = CLUSTER_RADIUS * np.sqrt(rng.uniform(0.0, 1.0, per_cluster))  # uniform over the disc
        a = rng.uniform(0.0, 2 * np.pi, per_cluster)
        points += [(cx + float(ri * np.cos(ai)), cy + float(ri * np.sin(ai))) for ri, ai in zip(r, a)]
    targets = tuple(_target(k, xy, PAPER_P_E) for k, xy in enumerate(points))
    centre = (CLUSTER_SIDE / 2, CLUSTER_SIDE / 2)
    return _square_mission(f"clustered-seed{seed}", CLUSTER_SIDE, targets, [centre] * n_vehicles, t_w=60.0,
                           p=0.3, n_neg=3, beta=0.8)
