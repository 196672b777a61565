"""Where the boat may go: the survey area, its keep-out zones, lines clipped to them and
transits routed around them (shapely). Coordinates are site ENU metres (x east, y north)."""

import heapq
from dataclasses import dataclass

import numpy as np
from shapely import LineString, Point, Polygon, unary_union

from .errors import InputError

CLEARANCE_M = 2.0  # transits keep this far from a keep-out zone
EDGE_M = 1e-3  # lines cut at a keep-out zone end this far outside it


class SurveyArea:
    """A polygon the boat may use (``boundary`` (N, 2)) minus keep-out polygons (holes: piers,
    moorings, shallow water). Without a boundary the area is unbounded."""

    def __init__(self, boundary=None, keep_outs=(), names=None):
        self.boundary = Polygon(boundary) if boundary is not None else None
        self.keep_outs = [Polygon(k) for k in keep_outs]
        self.names = list(names or [f"keep-out {i + 1}" for i in range(len(self.keep_outs))])
        for poly, name in zip([self.boundary, *self.keep_outs], ["area", *self.names]):
            if poly is not None and (not poly.is_valid or poly.area <= 0):
                raise InputError(f"{name}: the polygon is not valid (self-crossing or empty)")
        self.blocked = unary_union(self.keep_outs) if self.keep_outs else Polygon()
        self._cut = self.blocked.buffer(EDGE_M, join_style="mitre")  # where ``clip`` cuts a line
        self._nodes = None

    def contains(self, xy):
        """True where the point (x, y) is inside the area and outside every keep-out zone."""
        p = Point(xy)
        inside = self.boundary is None or self.boundary.covers(p)
        return bool(inside and not self.blocked.contains(p))

    def keep_out_of(self, xy):
        """The name of the keep-out zone that contains (x, y), or None."""
        p = Point(xy)
        return next((n for k, n in zip(self.keep_outs, self.names) if k.contains(p)), None)

    def clip(self, line, min_length_m=10.0):
        """The pieces of ``line`` ((x0, y0), (x1, y1)) inside the area and clear of the keep-out
        zones, each in the line's direction, shorter pieces dropped."""
        (x0, y0), (x1, y1) = line
        seg = LineString([(x0, y0), (x1, y1)])
        free = seg if self.boundary is None else seg.intersection(self.boundary)
        if not self.blocked.is_empty:  # ends just clear of a zone: on its edge, a slanted
            # edge's intersection fell inside by the last digits, and no transit left it
            free = free.difference(self._cut)
        d = np.array([x1 - x0, y1 - y0])
        pieces = []
        for g in getattr(free, "geoms", [free]):
            if g.geom_type != "LineString" or g.length < min_length_m:
                continue
            a, b = np.array(g.coords[0]), np.array(g.coords[-1])
            if np.dot(b - a, d) < 0:
                a, b = b, a
            pieces.append((tuple(a), tuple(b)))
        pieces.sort(key=lambda p: np.dot(np.array(p[0]) - (x0, y0), d))
        return pieces

    def is_clear(self, a, b):
        """True if the straight run from a to b stays in the area and out of every keep-out."""
        seg = LineString([a, b])
        if self.boundary is not None and not self.boundary.buffer(1e-6).covers(seg):
            return False
        return not seg.intersects(self.blocked) or seg.touches(self.blocked)

    def route(self, a, b):
        """Shortest way from a to b (waypoints (M, 2), a and b included) that stays in the area
        and keeps ``CLEARANCE_M`` from keep-out zones: straight where clear, otherwise through
        the corners of the enlarged zones (visibility graph)."""
        if self.is_clear(a, b):
            return np.array([a, b], float)
        nodes, edges = self._graph()
        pts = [np.asarray(a, float), np.asarray(b, float)] + nodes
        n = len(pts)
        adj = {i: [] for i in range(n)}
        for i, j, w in edges:
            adj[i + 2].append((j + 2, w))
            adj[j + 2].append((i + 2, w))
        for end in (0, 1):
            for i in range(2, n):
                if self.is_clear(pts[end], pts[i]):
                    w = float(np.linalg.norm(pts[end] - pts[i]))
                    adj[end].append((i, w))
                    adj[i].append((end, w))
        dist, prev, heap = {0: 0.0}, {}, [(0.0, 0)]
        while heap:
            d, i = heapq.heappop(heap)
            if i == 1:
                break
            if d > dist.get(i, np.inf):
                continue
            for j, w in adj[i]:
                if d + w < dist.get(j, np.inf):
                    dist[j], prev[j] = d + w, i
                    heapq.heappush(heap, (d + w, j))
        if 1 not in dist:
            raise InputError(
                f"no way from ({a[0]:.0f}, {a[1]:.0f}) to ({b[0]:.0f}, {b[1]:.0f}) m inside the "
                "survey area around its keep-out zones"
            )
        path, i = [1], 1
        while i != 0:
            i = prev[i]
            path.append(i)
        return np.array([pts[i] for i in reversed(path)])

    def _graph(self):
        """Corners of the keep-out zones enlarged by the clearance, and the clear runs between
        them (made once)."""
        if self._nodes is None:
            nodes = []
            if self.boundary is not None:  # a concave area is sailed round its inner corners
                inner = self.boundary.buffer(-CLEARANCE_M, join_style="mitre")
                for g in getattr(inner, "geoms", [inner]):
                    nodes += [np.array(c) for c in g.exterior.coords[:-1] if self.contains(c)]
            for k in self.keep_outs:
                ring = k.buffer(CLEARANCE_M, join_style="mitre").exterior.coords[:-1]
                nodes += [np.array(c) for c in ring if self.contains(c)]
            edges = [
                (i, j, float(np.linalg.norm(nodes[i] - nodes[j])))
                for i in range(len(nodes))
                for j in range(i + 1, len(nodes))
                if self.is_clear(nodes[i], nodes[j])
            ]
            self._nodes = (nodes, edges)
        return self._nodes


@dataclass
class PlanLine:
    """One straight coil-on line, start to end (x, y) m, and what it is for."""

    track_id: str
    start: tuple
    end: tuple
    purpose: str = "initial"

    @property
    def length_m(self):
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def xy(self):
        return (tuple(self.start), tuple(self.end))
