"""Many legs at once: the batch form of ``Geometry.path``/``distance``/``exposure``, same numbers.

Theory of operation. Building a ``Problem`` asks for every pair of targets and
every target-home pair: 20 000 legs for 200 targets. One at a time, each leg
makes its own shapely objects, and each leg a zone blocks runs its own
Dijkstra with two visibility scans; that took tens of seconds. Here:

* every endpoint is checked for free space, and every pair for a free straight
  segment, in one vectorised shapely call each; straight legs are ``math.hypot``
  (the same function as one at a time, so the same float);
* the blocked legs are grouped by source point and each source runs **one**
  Dijkstra over the visibility graph with all its destinations as virtual
  nodes. Graph nodes settle exactly as in the one-destination search (a
  destination has no outgoing edge, and relaxations are strict), so each
  destination gets the same length, summed in the same order from the same
  source, and the same corner sequence;
* the leg memo of the geometry is filled in the same order, with the same
  reversed entries and the same clearing at its limit, as the one-at-a-time
  loop, so any later single query answers exactly as it did (the memo,
  :class:`LegMemo`, stores each leg once and answers its reverse);
* exposure intersects all the segments of all the paths with each threat in
  one vectorised call, only for segments whose bounding box meets the
  threat's and that touch it (otherwise the intersection is empty and adds
  0.0), and sums
  each path's lengths with the same numpy reduction as ``exposure``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import shapely

from agentd.errors import UnreachableError
from agentd.model.mission import Point

if TYPE_CHECKING:
    from agentd.model.geometry import Geometry

Leg = tuple[tuple[Point, ...], float]


class LegMemo:
    """The geometry's memo of legs: ``(a, b) -> (path, length)``, and ``(b, a)`` answered by the reverse.

    It behaves as the dict it replaces, which held every leg under both orders
    (``(b, a)`` mapped to the reversed path and the same length): the same hits,
    the same answers, the same :meth:`items` in the same order, and a length
    that counts each leg twice (once when ``a == b``), so the memo is cleared at
    the same point. A leg is stored once: the dict's second entry (key, reversed
    path, value) was half of its memory, about 4 MB of the 200-target mission's
    46 000 entries.
    """

    __slots__ = ("_legs", "_size")

    def __init__(self) -> None:
        self._legs: dict[tuple[Point, Point], Leg] = {}  # one entry per leg, in the order they were added
        self._size = 0  # entries of the two-way dict

    def __len__(self) -> int:
        return self._size

    def __contains__(self, key: tuple[Point, Point]) -> bool:
        return key in self._legs or (key[1], key[0]) in self._legs

    def get(self, key: tuple[Point, Point]) -> Leg | None:
        """The leg from ``key[0]`` to ``key[1]``, or ``None`` if neither order is held."""
        hit = self._legs.get(key)
        if hit is None:
            hit = self._legs.get((key[1], key[0]))
            if hit is not None:
                return (hit[0][::-1], hit[1])
        return hit

    def add(self, key: tuple[Point, Point], leg: Leg) -> None:
        """Remember ``leg`` from ``key[0]`` to ``key[1]`` (and so its reverse); neither order may be held.

        A straight leg's path may be ``key`` itself: one tuple for both.
        """
        self._legs[key] = leg
        self._size += 1 if key[0] == key[1] else 2

    def clear(self) -> None:
        self._legs.clear()
        self._size = 0

    def items(self) -> list[tuple[tuple[Point, Point], Leg]]:
        """What the two-way dict held, in its order: each leg, then its reverse (unless ``a == b``)."""
        out: list[tuple[tuple[Point, Point], Leg]] = []
        for (a, b), leg in self._legs.items():
            out.append(((a, b), leg))
            if a != b:
                out.append(((b, a), (leg[0][::-1], leg[1])))
        return out


def _not_free(p: Point) -> UnreachableError:
    return UnreachableError(
        f"{p} is not in free space (outside the ROI, in a hole or within a no-fly zone's margin)",
        source="geometry",
    )


def legs(geo: Geometry, pairs: Sequence[tuple[Point, Point]], cache_limit: int) -> list[Leg]:
    """``geo._leg(a, b)`` for every pair, in order, computed in batch (off the fast path)."""
    memo = geo._legs
    # pass 1: which pairs the one-at-a-time loop would have to compute, replaying the memo's clears
    # on an overlay (the memo itself holds tens of thousands of legs: do not copy it per call)
    added: set[tuple[Point, Point]] = set()
    cleared = False
    misses: dict[tuple[Point, Point], None] = {}
    for pair in pairs:
        if pair in added or (not cleared and pair in memo):
            continue
        if len(added) + (0 if cleared else len(memo)) >= cache_limit:
            added.clear()
            cleared = True
        added.add(pair)
        added.add((pair[1], pair[0]))
        misses[pair] = None
    computed = _compute(geo, list(misses))
    # pass 2: the same memo updates, in the same order, with the computed legs
    out: list[Leg] = []
    for pair in pairs:
        hit = memo.get(pair)
        if hit is None:
            hit = computed[pair]
            if len(memo) >= cache_limit:
                memo.clear()
            memo.add(pair, hit)
        out.append(hit)
    return out


def _compute(geo: Geometry, pairs: list[tuple[Point, Point]]) -> dict[tuple[Point, Point], Leg]:
    """The legs of distinct pairs: endpoint checks, straight segments, one Dijkstra per source."""
    if not pairs:
        return {}
    points = list(dict.fromkeys(p for pair in pairs for p in pair))
    free = dict(zip(points, np.asarray(shapely.covers(geo._tol, shapely.points(np.array(points))), dtype=bool)))
    for a, b in pairs:  # the first bad endpoint in loop order, as one at a time would report it
        for p in (a, b):
            if not free[p]:
                raise _not_free(p)
    coords = np.array([(a, b) for a, b in pairs], dtype=float)  # (n, 2, 2)
    moving = np.array([a != b for a, b in pairs])
    straight = np.ones(len(pairs), dtype=bool)
    if moving.any():
        lines = shapely.linestrings(coords[moving])
        straight[moving] = np.asarray(shapely.covers(geo._tol, lines), dtype=bool)
    out: dict[tuple[Point, Point], Leg] = {}
    blocked: dict[Point, list[Point]] = {}
    for pair, ok in zip(pairs, straight.tolist()):
        a, b = pair
        if ok:
            out[pair] = (pair, math.hypot(b[0] - a[0], b[1] - a[1]))  # the pair is the path: one tuple for both
        else:
            blocked.setdefault(a, []).append(b)
    if blocked:
        nodes, adj = geo._visibility_graph()
        ends = list(dict.fromkeys([*blocked, *(b for bs in blocked.values() for b in bs)]))
        seen = _visibility(geo, ends, nodes)
        corners = [(float(x), float(y)) for x, y in nodes.tolist()]  # one tuple per corner, shared by the paths
        for a, dests in blocked.items():
            for b, leg in zip(dests, _dijkstra_many(a, dests, nodes, adj, seen, corners)):
                out[(a, b)] = leg
    return out


def _visibility(geo: Geometry, points: list[Point], nodes: np.ndarray) -> dict[Point, list[int]]:
    """For each point, the graph nodes it sees, ascending (``Geometry._visible`` for all points in one call)."""
    n = len(nodes)
    if n == 0:
        return {p: [] for p in points}
    coords = np.empty((len(points), n, 2, 2))
    coords[:, :, 0] = np.array(points, dtype=float)[:, None, :]
    coords[:, :, 1] = nodes[None, :, :]
    mask = np.asarray(shapely.covers(geo._tol, shapely.linestrings(coords.reshape(-1, 2, 2))), dtype=bool)
    return {p: np.flatnonzero(row).tolist() for p, row in zip(points, mask.reshape(len(points), n))}


def _dijkstra_many(a: Point, dests: list[Point], nodes: np.ndarray, adj: list[list[tuple[int, float]]],
                   seen: dict[Point, list[int]], corners: list[Point]) -> list[Leg]:
    """``Geometry._dijkstra(a, b)`` for every ``b`` in ``dests``, from one search (``corners[k]``: node ``k``)."""
    n = len(nodes)
    src = n
    dst0 = n + 1  # destination i is virtual node n + 1 + i
    into: list[list[int]] = [[] for _ in range(n)]  # graph node -> destinations it sees
    for i, b in enumerate(dests):
        for k in seen[b]:
            into[k].append(i)
    node_xy = nodes.tolist()
    dist = {src: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, src)]
    while heap:
        d, k = heapq.heappop(heap)
        if d > dist.get(k, math.inf) or k > src:
            continue  # stale, or a destination (no outgoing edges)
        if k == src:
            edges = [(j, math.hypot(node_xy[j][0] - a[0], node_xy[j][1] - a[1])) for j in seen[a]]
        else:
            x, y = node_xy[k]
            edges = list(adj[k])
            edges.extend((dst0 + i, math.hypot(dests[i][0] - x, dests[i][1] - y)) for i in into[k])
        for j, w in edges:
            nd = d + w
            if nd < dist.get(j, math.inf):
                dist[j], prev[j] = nd, k
                heapq.heappush(heap, (nd, j))
    out: list[Leg] = []
    for i, b in enumerate(dests):
        dst = dst0 + i
        if dst not in dist:
            raise UnreachableError(f"no path from {a} to {b} avoids the no-fly zones", source="geometry")
        chain = [dst]
        while chain[-1] != src:
            chain.append(prev[chain[-1]])
        out.append(((a, *(corners[k] for k in reversed(chain[1:-1])), b), dist[dst]))
    return out


def exposures(geo: Geometry, paths: Sequence[Sequence[Point]]) -> list[float]:
    """``geo.exposure(path)`` for every path, with one vectorised intersection per threat."""
    out = [0.0] * len(paths)
    if not geo._threats:
        return out
    bounds = np.zeros(len(paths) + 1, dtype=np.int64)  # path i owns segments bounds[i] .. bounds[i+1]-1
    bounds[1:] = np.cumsum([max(0, len(path) - 1) for path in paths])
    if bounds[-1] == 0:
        return out
    starts = np.empty((bounds[-1], 2))
    ends = np.empty((bounds[-1], 2))
    for i, path in enumerate(paths):
        if len(path) >= 2:
            pts = np.asarray(path, dtype=float).reshape(-1, 2)
            starts[bounds[i]:bounds[i + 1]] = pts[:-1]
            ends[bounds[i]:bounds[i + 1]] = pts[1:]
    lo, hi = np.minimum(starts, ends), np.maximum(starts, ends)
    segments = None
    for threat, shape in geo._threats:
        if not threat.penalty:
            continue
        x0, y0, x1, y1 = shape.bounds
        near = (hi[:, 0] >= x0) & (lo[:, 0] <= x1) & (hi[:, 1] >= y0) & (lo[:, 1] <= y1)
        if not near.any():
            continue  # every intersection is empty: each path's total gains 0.0
        if segments is None:
            segments = shapely.linestrings(np.stack([starts, ends], axis=1))
        near[near] = np.asarray(shapely.intersects(shape, segments[near]), dtype=bool)  # prepared: cheap
        lengths = np.zeros(bounds[-1])
        if near.any():
            lengths[near] = shapely.length(shapely.intersection(segments[near], shape))
        touched = np.zeros(bounds[-1] + 1, dtype=np.int64)
        touched[1:] = np.cumsum(near)
        for i in np.flatnonzero(touched[bounds[1:]] > touched[bounds[:-1]]).tolist():
            # the same per-path reduction as Geometry.exposure, so the same float
            out[i] += threat.penalty * float(lengths[bounds[i]:bounds[i + 1]].sum())
    return out
