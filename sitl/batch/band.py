"""The default zone of a ``nfz`` / ``threat`` event: a thin band across the middle of the map, with a gap.

A band across the middle cuts every tour that crosses it, and the gap keeps
the two halves connected, so the fleet must re-route, not abandon targets.
"""

from __future__ import annotations

import numpy as np

from agentd.model.mission import Mission, Point
from sitl.batch.errors import ScenarioError

BAND_THICKNESS = 0.05  # of the ROI's extent across the band
BAND_GAP = 0.15  # of its extent along the band


def band(mission: Mission, rng: np.random.Generator) -> list[tuple[Point, ...]]:
    """A thin band across the middle of the ROI's bounding box with one gap: two rectangles.

    The seed picks the orientation (the other one is tried when the first has
    no room) and where the gap is; the band sits as close to the middle as it
    can while keeping clear of every target and home, so it cuts the tours
    that cross the middle without swallowing a target.
    """
    xs = [p[0] for p in mission.roi]
    ys = [p[1] for p in mission.roi]
    first = bool(rng.random() < 0.5)
    gap_at = float(rng.uniform(0.1, 0.75))  # where the gap starts, as a fraction along the band
    avoid = [t.position for t in mission.targets] + [v.home for v in mission.vehicles]
    for horizontal in (first, not first):
        (a0, a1), (c0, c1) = ((min(xs), max(xs)), (min(ys), max(ys))) if horizontal else ((min(ys), max(ys)), (min(xs), max(xs)))
        thick, gap = BAND_THICKNESS * (c1 - c0), BAND_GAP * (a1 - a0)
        g0 = a0 + gap_at * (a1 - a0)
        across = [p[1] if horizontal else p[0] for p in avoid]
        clear = thick / 2 + mission.nfz_margin_m + 0.01 * (c1 - c0)
        mid, step = (c0 + c1) / 2, (c1 - c0) / 400
        for j in range(241):  # up to 30% of the extent either side of the middle
            centre = mid + (j + 1) // 2 * step * (1 if j % 2 else -1)
            if all(abs(c - centre) > clear for c in across):
                lo, hi = centre - thick / 2, centre + thick / 2
                pieces = [((u0, lo), (u1, lo), (u1, hi), (u0, hi)) for u0, u1 in ((a0, g0), (g0 + gap, a1))]
                return [p if horizontal else tuple((y, x) for x, y in p) for p in pieces]
    raise ScenarioError("no room for a band across the middle clear of every target and home")
