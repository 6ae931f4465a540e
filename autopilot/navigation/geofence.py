"""The geofence without MAVLink: polygons and circles in local NED, and where the vehicle stands against them.

As PX4's geofence (``src/modules/navigator/geofence.cpp``): the vehicle is inside the fence when it is inside at
least one inclusion shape (if there is any) and outside every exclusion shape. Beside the shapes, PX4's two
distance limits from home: ``GF_MAX_HOR_DIST`` horizontally and ``GF_MAX_VER_DIST`` above home (0 = off). Inside
that emergency geofence, PX4's contingency geofence: the same limits moved in by ``GF_CONT_H_MARGIN``.

Everything is in local NED metres (x north, y east, z down); the MAVLink edge converts the uploaded latitudes
and longitudes with the vehicle's ``GeoOrigin`` before building a ``Geofence``. Pure: no clock, no I/O.
A breach says how far past the boundary the vehicle is (``Breach.distance_m``), which the commander reports.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from typing import NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

Point = tuple[float, float]  # (north, east), m


class Polygon(NamedTuple):
    """A simple polygon, its vertices (north, east) in m in order (either direction); at least 3."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool = True

    def contains(self, x_m: float, y_m: float) -> bool:
        """Even-odd rule (a ray to the north); a point on an edge may count either way."""
        inside = False
        v = self.vertices
        xj, yj = v[-1]
        for xi, yi in v:
            if (yi > y_m) != (yj > y_m) and x_m < (xj - xi) * (y_m - yi) / (yj - yi) + xi:
                inside = not inside
            xj, yj = xi, yi
        return inside

    def edge_distance_m(self, x_m: float, y_m: float) -> float:
        """Horizontal distance to the nearest edge (unsigned)."""
        v = self.vertices
        best = math.inf
        ax, ay = v[-1]
        for bx, by in v:
            best = min(best, _segment_distance(x_m, y_m, ax, ay, bx, by))
            ax, ay = bx, by
        return best


class Circle(NamedTuple):
    """A circle, its centre (north, east) in m and its radius (> 0)."""

    x_m: float
    y_m: float
    radius_m: float
    inclusion: bool = True

    def contains(self, x_m: float, y_m: float) -> bool:
        return math.hypot(x_m - self.x_m, y_m - self.y_m) <= self.radius_m

    def edge_distance_m(self, x_m: float, y_m: float) -> float:
        return abs(math.hypot(x_m - self.x_m, y_m - self.y_m) - self.radius_m)


Shape = Polygon | Circle


class Breach(NamedTuple):
    """Why the vehicle is outside the fence, and how far past the boundary (m, > 0)."""

    kind: str  # "inclusion", "exclusion", "horizontal", "vertical"; "contingency": in GF_CONT_H_MARGIN
    distance_m: float

    def describe(self) -> str:
        """In PX4's words ("Geofence exceeded max horizontal distance ...")."""
        d = self.distance_m
        if self.kind == "horizontal":
            return f"Geofence exceeded max horizontal distance by {d:.1f} m"
        if self.kind == "vertical":
            return f"Geofence exceeded max vertical distance by {d:.1f} m"
        if self.kind == "exclusion":
            return f"Geofence exceeded: {d:.1f} m inside an exclusion zone"
        if self.kind == "contingency":
            return f"Contingency geofence: {d:.1f} m into the margin (GF_CONT_H_MARGIN)"
        return f"Geofence exceeded: {d:.1f} m outside the inclusion zone"


class GeofenceError(ValueError):
    """A fence that cannot be checked; the message names the offending shape."""


def _segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / length2))
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


def _check(index: int, shape: object) -> str | None:
    if isinstance(shape, Polygon):
        if len(shape.vertices) < 3:
            return f"fence shape {index}: a polygon needs at least 3 vertices, got {len(shape.vertices)}"
        if not all(len(p) == 2 and math.isfinite(p[0]) and math.isfinite(p[1]) for p in shape.vertices):
            return f"fence shape {index}: polygon vertices must be finite (north, east) pairs"
        return None
    if isinstance(shape, Circle):
        if not (math.isfinite(shape.x_m) and math.isfinite(shape.y_m)):
            return f"fence shape {index}: circle centre must be finite"
        if not (math.isfinite(shape.radius_m) and shape.radius_m > 0.0):
            return f"fence shape {index}: circle radius must be positive, got {shape.radius_m!r}"
        return None
    return f"fence shape {index}: not a Polygon or Circle ({type(shape).__name__})"


@mypyc_attr(serializable=True)
class Geofence:
    """An immutable, validated set of inclusion and exclusion shapes (local NED); empty means no shape fence."""

    def __init__(self, shapes: Iterable[Shape] = ()) -> None:
        self.shapes: tuple[Shape, ...] = tuple(shapes)
        for index, shape in enumerate(self.shapes):
            problem = _check(index, shape)
            if problem:
                raise GeofenceError(problem)
        self.inclusions = tuple(s for s in self.shapes if s.inclusion)
        self.exclusions = tuple(s for s in self.shapes if not s.inclusion)

    def __len__(self) -> int:
        return len(self.shapes)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Geofence) and other.shapes == self.shapes

    def __hash__(self) -> int:
        return hash(self.shapes)

    def __repr__(self) -> str:
        return f"Geofence({list(self.shapes)!r})"

    def breach(self, x_m: float, y_m: float) -> Breach | None:
        """None inside the fence; else the first reason it is outside (an exclusion before the inclusions)."""
        for shape in self.exclusions:
            if shape.contains(x_m, y_m):
                return Breach("exclusion", max(shape.edge_distance_m(x_m, y_m), 1e-3))
        if self.inclusions and not any(s.contains(x_m, y_m) for s in self.inclusions):
            return Breach("inclusion", max(min(s.edge_distance_m(x_m, y_m) for s in self.inclusions), 1e-3))
        return None

    def clearance_m(self, x_m: float, y_m: float) -> float:
        """Signed distance to the boundary: positive inside the fence, negative outside (inf without shapes)."""
        breach = self.breach(x_m, y_m)
        if breach is not None:
            return -breach.distance_m
        inner = [s.edge_distance_m(x_m, y_m) for s in self.exclusions]
        if self.inclusions:
            inner.append(max(s.edge_distance_m(x_m, y_m) for s in self.inclusions if s.contains(x_m, y_m)))
        return min(inner, default=math.inf)


NO_FENCE = Geofence()


def distance_breach(position: Sequence[float], home: Sequence[float], max_hor_m: float,
                    max_ver_m: float) -> Breach | None:
    """GF_MAX_HOR_DIST / GF_MAX_VER_DIST (m, 0 = off): horizontally from home, and above home (NED z up is
    negative). ``position`` and ``home`` are (x, y, z) local NED."""
    if max_hor_m > 0.0:
        d = math.hypot(position[0] - home[0], position[1] - home[1])
        if d > max_hor_m:
            return Breach("horizontal", d - max_hor_m)
    if max_ver_m > 0.0:
        height = home[2] - position[2]
        if height > max_ver_m:
            return Breach("vertical", height - max_ver_m)
    return None


def contingency_breach(fence: Geofence, position: Sequence[float], home: Sequence[float], max_hor_m: float,
                       margin_m: float) -> Breach | None:
    """PX4's contingency geofence (``GF_CONT_H_MARGIN``, m; 0 = off): the emergency geofence moved in by the margin,
    its shapes and its ``GF_MAX_HOR_DIST`` circle around home alike (horizontal only, as PX4's). The breach says how
    far into the margin the vehicle is. A vehicle outside the emergency fence is in it too; the caller checks that
    first. A margin wider than the room inside the limit is breached everywhere, as PX4's (not switched off)."""
    if margin_m <= 0.0:
        return None
    x_m, y_m = position[0], position[1]
    if len(fence):
        clearance = fence.clearance_m(x_m, y_m)
        if clearance < margin_m:
            return Breach("contingency", margin_m - clearance)
    if max_hor_m > 0.0:
        beyond = math.hypot(x_m - home[0], y_m - home[1]) - (max_hor_m - margin_m)
        if beyond > 0.0:
            return Breach("contingency", beyond)
    return None


class RallyPoint(NamedTuple):
    """A safe point a return may land at instead of home; local NED (m)."""

    x_m: float
    y_m: float
    z_m: float


def closest_safe_point(x_m: float, y_m: float, home: Sequence[float], rally: Iterable[RallyPoint],
                       include_home: bool = True) -> tuple[float, float]:
    """PX4's RTL_TYPE 0 destination: the closest (horizontally) of home and the rally points, as (north, east);
    home wins a tie. ``include_home`` False (RTL_TYPE 1: "other than home") takes home only without rally points."""
    best = (home[0], home[1])
    best_d = math.hypot(x_m - home[0], y_m - home[1]) if include_home else math.inf
    for p in rally:
        d = math.hypot(x_m - p.x_m, y_m - p.y_m)
        if d < best_d:
            best, best_d = (p.x_m, p.y_m), d
    return best


# --- a return path around the fence (PX4's RTL geofence avoidance: a visibility graph and Dijkstra) -------------

PATH_NODE_CLEARANCE_M = 8.0  # corners of the path this far from the fence...
PATH_SEGMENT_CLEARANCE_M = 4.0  # ...and every leg at least this far: room for the tracking error and the corner cut
_CIRCLE_SIDES = 12  # a circle is avoided as the regular polygon around it


def _segment_segment_distance(a: Point, b: Point, c: Point, d: Point) -> float:
    """Distance between segments ab and cd (0 when they cross)."""
    def orient(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2, d3, d4 = orient(c, d, a), orient(c, d, b), orient(a, b, c), orient(a, b, d)
    if ((d1 > 0.0) != (d2 > 0.0)) and ((d3 > 0.0) != (d4 > 0.0)) and d1 * d2 != 0.0 and d3 * d4 != 0.0:
        return 0.0
    return min(_segment_distance(*a, *c, *d), _segment_distance(*b, *c, *d), _segment_distance(*c, *a, *b),
               _segment_distance(*d, *a, *b))


def _edges(vertices: Sequence[Point]) -> Iterator[tuple[Point, Point]]:
    a = vertices[-1]
    for b in vertices:
        yield a, b
        a = b


def segment_clearance_m(fence: Geofence, a: tuple[float, float], b: tuple[float, float]) -> float:
    """How far the leg a -> b stays from the fence's boundary (m); negative when it leaves the fence somewhere (an end
    outside it, or crossing into an exclusion or out of every inclusion). inf without shapes."""
    if fence.breach(*a) is not None or fence.breach(*b) is not None:
        return -1.0
    best = math.inf
    for shape in fence.exclusions:
        if isinstance(shape, Circle):
            d = _segment_distance(shape.x_m, shape.y_m, *a, *b) - shape.radius_m
        else:
            d = min(_segment_segment_distance(a, b, p, q) for p, q in _edges(shape.vertices))
        if d <= 0.0:
            return -1.0
        best = min(best, d)
    if fence.inclusions:
        # inside one inclusion all along: both ends in it and no edge of it crossed
        room = -1.0
        for shape in fence.inclusions:
            if not (shape.contains(*a) and shape.contains(*b)):
                continue
            if isinstance(shape, Circle):
                far = max(math.hypot(p[0] - shape.x_m, p[1] - shape.y_m) for p in (a, b))  # a disc is convex
                d = shape.radius_m - far
            else:
                d = min(_segment_segment_distance(a, b, p, q) for p, q in _edges(shape.vertices))
            room = max(room, d)
        if room <= 0.0:
            return -1.0
        best = min(best, room)
    return best


def _corner_nodes(fence: Geofence, clearance_m: float) -> list[tuple[float, float]]:
    """Candidate corners of a path: each polygon vertex moved off the boundary into the free side (out of an
    exclusion, into an inclusion) along its bisector, and the corners of the polygon around each exclusion circle;
    only those that are themselves at least most of the clearance inside the fence."""
    nodes = []
    for shape in fence.shapes:
        if isinstance(shape, Circle):
            if shape.inclusion:
                continue  # a convex disc needs no corner: a straight leg between two points in it stays in it
            r = (shape.radius_m + clearance_m) / math.cos(math.pi / _CIRCLE_SIDES)
            nodes += [(shape.x_m + r * math.cos(2 * math.pi * k / _CIRCLE_SIDES),
                       shape.y_m + r * math.sin(2 * math.pi * k / _CIRCLE_SIDES)) for k in range(_CIRCLE_SIDES)]
            continue
        v = shape.vertices
        area2 = sum(p[0] * q[1] - q[0] * p[1] for p, q in _edges(v))  # > 0: counter-clockwise in (x, y)
        # the free side: outside an exclusion, inside an inclusion; (dy, -dx) is the right-hand normal
        side = 1.0 if (area2 > 0.0) != shape.inclusion else -1.0
        n = len(v)
        for i in range(n):
            p, c, q = v[i - 1], v[i], v[(i + 1) % n]
            normals = []
            for s, e in ((p, c), (c, q)):
                dx, dy = e[0] - s[0], e[1] - s[1]
                length = math.hypot(dx, dy) or 1.0
                normals.append((side * dy / length, -side * dx / length))
            bx, by = normals[0][0] + normals[1][0], normals[0][1] + normals[1][1]
            norm = math.hypot(bx, by)
            if norm < 1e-9:
                continue
            bx, by = bx / norm, by / norm
            along = max(0.3, bx * normals[0][0] + by * normals[0][1])  # a sharp corner goes farther out
            nodes.append((c[0] + clearance_m / along * bx, c[1] + clearance_m / along * by))
    return [n for n in nodes if fence.clearance_m(*n) >= 0.9 * clearance_m]


def avoiding_path(fence: Geofence, start: tuple[float, float], goal: tuple[float, float],
                  node_clearance_m: float = PATH_NODE_CLEARANCE_M,
                  segment_clearance_m_: float = PATH_SEGMENT_CLEARANCE_M) -> list[tuple[float, float]]:
    """The corners of the shortest path from ``start`` to ``goal`` that keeps inside the fence (PX4's RTL avoidance:
    the legs of a visibility graph over the fence's corners, then Dijkstra), ending at ``goal``; just ``[goal]`` when
    the straight leg is clear, when the vehicle or the goal is outside the fence (the way back in crosses it
    anyway), and when no path keeps clear (the straight leg then, as PX4 falls back to the direct return)."""
    if not len(fence) or fence.breach(*start) is not None or fence.breach(*goal) is not None:
        return [goal]
    if segment_clearance_m(fence, start, goal) >= segment_clearance_m_:
        return [goal]
    nodes = [start, goal, *_corner_nodes(fence, node_clearance_m)]
    n = len(nodes)
    dist = [math.inf] * n
    prev = [-1] * n
    done = [False] * n
    dist[0] = 0.0
    # near start and goal a leg may pass closer (they can be near the fence themselves)
    for _ in range(n):
        u = min((i for i in range(n) if not done[i]), key=lambda i: dist[i], default=-1)
        if u < 0 or dist[u] == math.inf:
            break
        if u == 1:
            break
        done[u] = True
        for w in range(n):
            if done[w] or w == u:
                continue
            length = math.hypot(nodes[w][0] - nodes[u][0], nodes[w][1] - nodes[u][1])
            if dist[u] + length >= dist[w]:
                continue
            need = segment_clearance_m_ if u not in (0, 1) and w not in (0, 1) else 0.5 * segment_clearance_m_
            if segment_clearance_m(fence, nodes[u], nodes[w]) >= need:
                dist[w], prev[w] = dist[u] + length, u
    if prev[1] < 0:
        return [goal]
    path = []
    i = 1
    while i != 0:
        path.append(nodes[i])
        i = prev[i]
    return path[::-1]
