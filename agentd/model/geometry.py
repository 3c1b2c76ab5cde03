"""Where a vehicle may fly, how far apart two points are, and what a path risks.

Theory of operation. The *free space* is the ROI minus its holes minus every
no-fly zone grown by the safety margin (mitred corners, so every point of the
grown zone boundary is at least ``margin_m`` from the zone; touching or
overlapping zones merge). Free space is closed: its boundary is flyable. A
shortest obstacle-avoiding path bends only at reflex vertices of free space
(convex corners of grown zones and holes, reflex corners of the ROI), so those
vertices and the straight segments between them that stay in free space form a
visibility graph; a query joins its two endpoints to the graph and runs
Dijkstra. Every containment test is made against free space grown by
``EPSILON`` metres, so points computed onto a boundary (and a hair past it) still
count as free.

Fast path: with no zones, no holes and a convex ROI every straight segment
between ROI points is free, so ``distance`` is ``math.hypot`` and ``path`` is
``(a, b)`` without touching shapely; endpoints are then not checked (the
template validates targets and homes, callers keep their own points inside).
Off the fast path, ``path``/``distance`` raise ``UnreachableError`` for an
endpoint outside free space or when no path exists.
"""

from __future__ import annotations

import copy
import heapq
import math
from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point as ShapelyPoint, Polygon as ShapelyPolygon
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from agentd.errors import UnreachableError
from agentd.model.legs import LegMemo, exposures as batch_exposures, legs as batch_legs
from agentd.model.mission import Mission, NoFlyZone, Point, Polygon, Threat

EPSILON = 1e-6  # metres of tolerance around free space (float noise, not a safety margin)
MITRE_LIMIT = 2.0  # grown squares keep square corners; sharp spikes are bevelled
# memo entries (a leg and its reverse count two) before the memo is dropped (moving vehicles keep making new keys)
_CACHE_LIMIT = 50_000


def _pt(p: Sequence[float]) -> Point:
    """``p`` as a pair of floats: ``p`` itself when it is one already.

    Not a copy: the memo's keys and paths then share the mission's points
    (a new pair for both ends of each of the 200-target mission's 23 000 legs
    was 2.5 MB).
    """
    if type(p) is tuple and len(p) == 2 and type(p[0]) is float and type(p[1]) is float:
        return p  # type: ignore[return-value]
    return (float(p[0]), float(p[1]))


def _is_convex(ring: Polygon) -> bool:
    """True when the simple polygon ``ring`` turns the same way at every vertex."""
    n, sign = len(ring), 0
    for i in range(n):
        (ax, ay), (bx, by), (cx, cy) = ring[i - 1], ring[i], ring[(i + 1) % n]
        cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
        if cross:
            if sign and (cross > 0) != (sign > 0):
                return False
            sign = 1 if cross > 0 else -1
    return True


def _polygons(geom: object) -> list[ShapelyPolygon]:
    if isinstance(geom, ShapelyPolygon):
        return [] if geom.is_empty else [geom]
    if isinstance(geom, MultiPolygon):
        return [g for g in geom.geoms if not g.is_empty]
    return [g for g in getattr(geom, "geoms", ()) if isinstance(g, ShapelyPolygon) and not g.is_empty]


def _reflex_vertices(free: Iterable[ShapelyPolygon]) -> list[Point]:
    """Vertices where free space turns right when walked with free space on the left."""
    out: list[Point] = []
    for poly in free:
        poly = orient(poly, 1.0)  # exterior CCW, holes CW: free space is always on the left
        for ring in (poly.exterior, *poly.interiors):
            pts = list(ring.coords)[:-1]
            n = len(pts)
            for i in range(n):
                (ax, ay), (bx, by), (cx, cy) = pts[i - 1], pts[i], pts[(i + 1) % n]
                if (bx - ax) * (cy - by) - (by - ay) * (cx - bx) < 0:
                    out.append((bx, by))
    return out


def _shape(polygon: Polygon, what: str) -> ShapelyPolygon:
    shape = ShapelyPolygon(polygon)
    if len(polygon) < 3 or not shape.is_valid or shape.area <= 0:
        raise ValueError(f"{what} is not a valid polygon: {polygon!r}")
    return shape


class Geometry:
    """Free space, shortest paths, distances and threat exposure of one mission's map."""

    @classmethod
    def from_mission(cls, mission: Mission) -> Geometry:
        """The geometry of ``mission``'s ROI, holes, no-fly zones and threats."""
        return cls(
            roi=mission.roi,
            roi_holes=mission.roi_holes,
            no_fly_zones=mission.no_fly_zones,
            threats=mission.threats,
            margin_m=mission.nfz_margin_m,
        )

    def __init__(
        self,
        *,
        roi: Polygon,
        roi_holes: Sequence[Polygon] = (),
        no_fly_zones: Sequence[NoFlyZone] = (),
        threats: Sequence[Threat] = (),
        margin_m: float = 0.0,
    ) -> None:
        if not math.isfinite(margin_m) or margin_m < 0:
            raise ValueError(f"margin_m must be finite and >= 0, got {margin_m}")
        self.roi: Polygon = tuple(_pt(p) for p in roi)
        self.roi_holes: tuple[Polygon, ...] = tuple(tuple(_pt(p) for p in h) for h in roi_holes)
        self.no_fly_zones: tuple[NoFlyZone, ...] = tuple(no_fly_zones)
        self.threats: tuple[Threat, ...] = tuple(threats)
        self.margin_m = float(margin_m)
        _shape(self.roi, "roi")
        area = ShapelyPolygon(self.roi, [_shape(h, "roi hole").exterior.coords for h in self.roi_holes])
        if not area.is_valid:
            raise ValueError("roi holes must lie inside the roi without overlapping")
        nfz = [_shape(z.polygon, f"no-fly zone {z.id!r}") for z in self.no_fly_zones]
        self._nfz = shapely.unary_union(nfz) if nfz else None  # unbuffered, merged: what violates() checks
        grown = [s.buffer(self.margin_m, join_style="mitre", mitre_limit=MITRE_LIMIT) for s in nfz]
        self._forbidden = shapely.unary_union(grown) if grown else None
        self._threats = [(t, _shape(t.polygon, f"threat {t.id!r}")) for t in self.threats]
        self._fast = not nfz and not self.roi_holes and _is_convex(self.roi)
        free = area if self._forbidden is None else area.difference(self._forbidden)
        self._free_parts = _polygons(free)
        self._free = free
        self._tol = free.buffer(EPSILON, join_style="mitre")
        self._components = _polygons(self._tol)
        self._roi_tol = area.buffer(EPSILON, join_style="mitre")
        self._nfz_core = None if self._nfz is None else self._nfz.buffer(-EPSILON, join_style="mitre")
        self._prepare()
        self._graph: tuple[np.ndarray, list[list[tuple[int, float]]]] | None = None
        self._legs = LegMemo()

    def _prepare(self) -> None:
        """Index the shapes queried many times (preparation does not survive pickling)."""
        for g in (self._tol, self._roi_tol, self._nfz_core, *self._components, *(s for _, s in self._threats)):
            if g is not None:
                shapely.prepare(g)

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._prepare()

    # -- free space ---------------------------------------------------------------

    def is_free(self, p: Sequence[float]) -> bool:
        """Inside the ROI, not in a hole, outside every no-fly zone grown by the margin."""
        x, y = _pt(p)
        # a point covered by a polygon is one that intersects it (its closure); the _xy form builds no Point
        return bool(shapely.intersects_xy(self._tol, x, y))

    def segment_free(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """True when the straight segment from ``a`` to ``b`` lies in free space."""
        a, b = _pt(a), _pt(b)
        geom = ShapelyPoint(a) if a == b else LineString((a, b))
        return bool(self._tol.covers(geom))

    def reachable(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """True when both points are free and lie in the same connected part of free space."""
        pa, pb = ShapelyPoint(_pt(a)), ShapelyPoint(_pt(b))
        return any(c.covers(pa) and c.covers(pb) for c in self._components)

    def nearest_free(self, p: Sequence[float]) -> Point:
        """``p`` itself when free, otherwise the closest point of free space."""
        p = _pt(p)
        if not self._free_parts:
            raise UnreachableError("the map has no free space", source="geometry")
        if self.is_free(p):
            return p
        q = nearest_points(self._free, ShapelyPoint(p))[0]
        return (q.x, q.y)

    # -- paths ---------------------------------------------------------------------

    def path(self, a: Sequence[float], b: Sequence[float]) -> tuple[Point, ...]:
        """Shortest free polyline from ``a`` to ``b``, both included; straight when free."""
        if self._fast:
            return (_pt(a), _pt(b))
        return self._leg(_pt(a), _pt(b))[0]

    def distance(self, a: Sequence[float], b: Sequence[float]) -> float:
        """Length in metres of ``path(a, b)`` (memoised off the fast path)."""
        if self._fast:
            return math.hypot(b[0] - a[0], b[1] - a[1])
        return self._leg(_pt(a), _pt(b))[1]

    def distance_matrix(self, points: Sequence[Sequence[float]]) -> np.ndarray:
        """``D[i, j] = distance(points[i], points[j])``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if self._fast:
            diff = pts[:, None, :] - pts[None, :, :]
            return np.hypot(diff[..., 0], diff[..., 1])
        n = len(pts)
        out = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1, n):
                out[i, j] = out[j, i] = self.distance(pts[i], pts[j])
        return out

    def legs(self, pairs: Sequence[tuple[Point, Point]]) -> list[tuple[tuple[Point, ...], float]]:
        """``(path(a, b), distance(a, b))`` for every pair, in batch (``agentd.model.legs``): same numbers."""
        if self._fast:
            return [((_pt(a), _pt(b)), math.hypot(b[0] - a[0], b[1] - a[1])) for a, b in pairs]
        return batch_legs(self, [(_pt(a), _pt(b)) for a, b in pairs], _CACHE_LIMIT)

    def exposures(self, paths: Sequence[Sequence[Point]]) -> list[float]:
        """``exposure(path)`` for every path, in batch: same numbers."""
        return batch_exposures(self, paths)

    def _leg(self, a: Point, b: Point) -> tuple[tuple[Point, ...], float]:
        hit = self._legs.get((a, b))
        if hit is not None:
            return hit
        for p in (a, b):
            if not self.is_free(p):
                raise UnreachableError(
                    f"{p} is not in free space (outside the ROI, in a hole or within a no-fly zone's margin)",
                    source="geometry",
                )
        key = (a, b)
        if self.segment_free(a, b):
            leg = (key, math.hypot(b[0] - a[0], b[1] - a[1]))
        else:
            leg = self._dijkstra(a, b)
        if len(self._legs) >= _CACHE_LIMIT:
            self._legs.clear()
        self._legs.add(key, leg)
        return leg

    def _visible(self, p: Point, nodes: np.ndarray) -> np.ndarray:
        """Mask of the graph nodes that ``p`` sees along a free straight segment."""
        if len(nodes) == 0:
            return np.zeros(0, dtype=bool)
        coords = np.empty((len(nodes), 2, 2))
        coords[:, 0] = p
        coords[:, 1] = nodes
        return np.asarray(shapely.covers(self._tol, shapely.linestrings(coords)), dtype=bool)

    def _visibility_graph(self) -> tuple[np.ndarray, list[list[tuple[int, float]]]]:
        if self._graph is None:
            nodes = np.array(sorted(set(_reflex_vertices(self._free_parts))), dtype=float).reshape(-1, 2)
            adj: list[list[tuple[int, float]]] = [[] for _ in range(len(nodes))]
            i_idx, j_idx = np.triu_indices(len(nodes), k=1)
            if len(i_idx):
                lines = shapely.linestrings(np.stack([nodes[i_idx], nodes[j_idx]], axis=1))
                ok = np.asarray(shapely.covers(self._tol, lines), dtype=bool)
                for i, j in zip(i_idx[ok].tolist(), j_idx[ok].tolist()):
                    w = math.hypot(*(nodes[j] - nodes[i]))
                    adj[i].append((j, w))
                    adj[j].append((i, w))
            self._graph = (nodes, adj)
        return self._graph

    def _dijkstra(self, a: Point, b: Point) -> tuple[tuple[Point, ...], float]:
        nodes, adj = self._visibility_graph()
        n = len(nodes)
        to_b = self._visible(b, nodes)
        src, dst = n, n + 1  # virtual node ids for the endpoints
        dist = {src: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, src)]
        while heap:
            d, k = heapq.heappop(heap)
            if k == dst:
                break
            if d > dist.get(k, math.inf):
                continue
            if k == src:
                seen = self._visible(a, nodes)
                edges = [(j, math.hypot(nodes[j][0] - a[0], nodes[j][1] - a[1])) for j in np.flatnonzero(seen).tolist()]
            else:
                edges = list(adj[k])
                if to_b[k]:
                    edges.append((dst, math.hypot(b[0] - nodes[k][0], b[1] - nodes[k][1])))
            for j, w in edges:
                nd = d + w
                if nd < dist.get(j, math.inf):
                    dist[j], prev[j] = nd, k
                    heapq.heappush(heap, (nd, j))
        if dst not in dist:
            raise UnreachableError(f"no path from {a} to {b} avoids the no-fly zones", source="geometry")
        chain = [dst]
        while chain[-1] != src:
            chain.append(prev[chain[-1]])
        inner = tuple(_pt(nodes[k]) for k in reversed(chain[1:-1]))
        return (a, *inner, b), dist[dst]

    # -- risk and constraint checks ------------------------------------------------

    def exposure(self, path: Sequence[Sequence[float]]) -> float:
        """Sum over threats of penalty × metres of ``path`` inside the threat polygon."""
        if not self._threats or len(path) < 2:
            return 0.0
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        segments = shapely.linestrings(np.stack([pts[:-1], pts[1:]], axis=1))
        total = 0.0
        for threat, shape in self._threats:
            if threat.penalty:
                # per segment, so a path that doubles back is charged for both passes
                total += threat.penalty * float(shapely.length(shapely.intersection(segments, shape)).sum())
        return total

    def violates(self, path: Sequence[Sequence[float]]) -> bool:
        """True when ``path`` enters a no-fly zone (unbuffered) or leaves the ROI."""
        pts = [_pt(p) for p in path]
        if not pts:
            return False
        geom = ShapelyPoint(pts[0]) if len(set(pts)) == 1 else LineString(pts)
        if not self._roi_tol.covers(geom):
            return True
        return self._nfz_core is not None and bool(self._nfz_core.intersects(geom))

    # -- changes (new instances; a Geometry never changes) -------------------------

    def with_no_fly_zone(self, z: NoFlyZone) -> Geometry:
        """A new geometry with ``z`` added; ``self`` is unchanged."""
        return self._replace(no_fly_zones=(*self.no_fly_zones, z))

    def with_threat(self, t: Threat) -> Geometry:
        """A new geometry with ``t`` added; ``self`` is unchanged."""
        new = copy.copy(self)  # threats do not change free space: share it and the leg cache
        new.threats = (*self.threats, t)
        new._threats = [*self._threats, (t, _shape(t.polygon, f"threat {t.id!r}"))]
        shapely.prepare(new._threats[-1][1])
        return new

    def _replace(self, **changes: object) -> Geometry:
        args: dict[str, object] = dict(
            roi=self.roi,
            roi_holes=self.roi_holes,
            no_fly_zones=self.no_fly_zones,
            threats=self.threats,
            margin_m=self.margin_m,
        )
        args.update(changes)
        return Geometry(**args)  # type: ignore[arg-type]
