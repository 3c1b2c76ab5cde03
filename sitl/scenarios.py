"""Scenario generators for the batch simulator: the paper's section 5.3 random scenario."""

from __future__ import annotations

import numpy as np

from agentd.model.mission import (
    CostModel,
    DsaConfig,
    FuelConfig,
    GeoOrigin,
    GoalConfig,
    Mission,
    PiecewiseRate,
    Target,
    Vehicle,
)

PAPER_SIDE = 40.0


def paper_mission(seed: int, *, n_targets: int = 20, n_vehicles: int = 4, t_w: float = 60.0,
                  p: float = 0.3, n_neg: int = 3, beta: float = 0.8) -> Mission:
    """Section 5.3: targets U(0,40)^2, speed 1 per step, P_E 1e-4/step, unit cost, no constraints.

    The paper does not say where the vehicles start; they start together at the
    centre of the square (docs/MODEL.md discusses the choice).
    """
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, PAPER_SIDE, size=(n_targets, 2))
    targets = tuple(
        Target(id=f"t{k + 1}", position=(float(x), float(y)), p_e=PiecewiseRate(starts=(0.0,), values=(1e-4,)),
               cost=CostModel(kind="constant", c=1.0))
        for k, (x, y) in enumerate(xy)
    )
    centre = (PAPER_SIDE / 2, PAPER_SIDE / 2)
    side = PAPER_SIDE
    return Mission(
        name=f"paper-5.3-seed{seed}",
        revision=1,
        origin=GeoOrigin(lat=40.85, lon=14.27, alt=0.0),
        altitude_m=50.0,
        roi=((0.0, 0.0), (side, 0.0), (side, side), (0.0, side)),
        roi_holes=(),
        targets=targets,
        no_fly_zones=(),
        threats=(),
        vehicles=tuple(Vehicle(id=i + 1, home=centre) for i in range(n_vehicles)),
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
