"""Plane geometry for the Comfortable Circle Approach.

Everything is in the tank frame: metres, radians, headings counter-clockwise from +x.
Scalar ``math`` is used on purpose: the control step plans 16 paths per tick and
NumPy's per-call overhead would dominate at this size.

Public names: :func:`wrap_angle`, :class:`Pose`, :class:`Circle`, :func:`tangent`,
:class:`Arc`, :class:`Line`, :class:`Path`, :func:`comfortable_circle` and the
distance helpers used by the free-path test.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

TAU = 2.0 * math.pi
EPS = 1e-9

Turn = Literal[1, -1]
"""Direction of travel on a circle: ``+1`` counter-clockwise (turning left), ``-1`` clockwise."""

LEFT: Turn = 1
RIGHT: Turn = -1


def wrap_angle(angle: float) -> float:
    """Wrap an angle to ``(-pi, pi]`` [rad]. The one angle-wrapping function of boxfish."""
    a = math.fmod(angle + math.pi, TAU)
    if a <= 0.0:
        a += TAU
    return a - math.pi


def ccw_sweep(start: float, end: float) -> float:
    """Counter-clockwise angle from ``start`` to ``end`` in ``[0, 2*pi)`` [rad]."""
    s = math.fmod(end - start, TAU)
    if s < 0.0:
        s += TAU
    if s >= TAU - 1e-9:
        s = 0.0  # a full turn from rounding is no turn
    return s


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar pose: position [m] and heading [rad, CCW from +x].

    For a fish this is its head point (the point that pushes) and its heading; for the
    box its centre and the direction it is pushed.
    """

    x: float
    y: float
    heading: float

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)

    @property
    def direction(self) -> tuple[float, float]:
        """Unit vector along the heading."""
        return (math.cos(self.heading), math.sin(self.heading))

    def distance_to(self, x: float, y: float) -> float:
        return math.hypot(x - self.x, y - self.y)

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        """Express a tank-frame point in this pose's frame (x forward, y left) [m]."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        dx, dy = x - self.x, y - self.y
        return (c * dx + s * dy, -s * dx + c * dy)

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        """Tank-frame point of the local point ``(u forward, v left)`` [m]."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        return (self.x + c * u - s * v, self.y + s * u + c * v)


@dataclass(frozen=True, slots=True)
class Circle:
    """A directed circle: centre [m], radius [m] and travel direction ``turn``."""

    cx: float
    cy: float
    radius: float
    turn: Turn

    def angle_of(self, x: float, y: float) -> float:
        """Polar angle of a point seen from the centre [rad]."""
        return math.atan2(y - self.cy, x - self.cx)

    def point(self, angle: float) -> tuple[float, float]:
        return (self.cx + self.radius * math.cos(angle), self.cy + self.radius * math.sin(angle))

    def heading_at(self, angle: float) -> float:
        """Travel heading at the point of polar angle ``angle`` [rad]."""
        return wrap_angle(angle + self.turn * math.pi / 2.0)

    def contains(self, x: float, y: float) -> bool:
        return math.hypot(x - self.cx, y - self.cy) < self.radius


def comfortable_circle(pose: Pose, radius: float, turn: Turn) -> Circle:
    """The directed circle of ``radius`` through ``pose``, tangent to its heading.

    ``turn=LEFT`` puts the centre on the left of the heading and travels CCW.
    """
    c, s = math.cos(pose.heading), math.sin(pose.heading)
    # left normal is (-s, c)
    return Circle(pose.x - turn * radius * s, pose.y + turn * radius * c, radius, turn)


def comfortable_circles(pose: Pose, radius: float) -> tuple[Circle, Circle]:
    """Both directed circles of ``radius`` through ``pose``: (turning left, turning right)."""
    return comfortable_circle(pose, radius, LEFT), comfortable_circle(pose, radius, RIGHT)


@dataclass(frozen=True, slots=True)
class Tangent:
    """A directed common tangent from circle ``a`` to circle ``b``."""

    start: tuple[float, float]
    end: tuple[float, float]
    heading: float

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


def tangent(a: Circle, b: Circle) -> Tangent | None:
    """The directed common tangent leaving ``a`` and joining ``b`` in their directions.

    For directed circles there is at most one such tangent: with travel direction
    ``t`` the tangent points are ``c - turn*r*left(t)`` and ``c_b - c_a = L t +
    (turn_b r_b - turn_a r_a) left(t)``. It exists when the centre distance is at
    least ``|turn_b r_b - turn_a r_a|`` (outer tangents when both turn alike, inner
    tangents, needing ``d >= r_a + r_b``, otherwise). Returns ``None`` when it does
    not exist, or when the circles coincide (no unique tangent).
    """
    dx, dy = b.cx - a.cx, b.cy - a.cy
    d2 = dx * dx + dy * dy
    delta = b.turn * b.radius - a.turn * a.radius
    l2 = d2 - delta * delta
    if l2 < -1e-12 or d2 < EPS * EPS:
        return None
    length = math.sqrt(max(l2, 0.0))
    t = math.atan2(dy, dx) - math.atan2(delta, length)
    ct, st = math.cos(t), math.sin(t)
    # left(t) = (-st, ct); tangent point p = c - turn*r*left(t)
    sx = a.cx + a.turn * a.radius * st
    sy = a.cy - a.turn * a.radius * ct
    ex = b.cx + b.turn * b.radius * st
    ey = b.cy - b.turn * b.radius * ct
    return Tangent((sx, sy), (ex, ey), wrap_angle(t))


# --------------------------------------------------------------------------- paths


@dataclass(frozen=True, slots=True)
class Arc:
    """An arc of a directed circle, from polar angle ``start_angle`` sweeping ``sweep`` >= 0."""

    circle: Circle
    start_angle: float
    sweep: float

    @property
    def length(self) -> float:
        return self.circle.radius * self.sweep

    @property
    def curvature(self) -> float:
        """Signed curvature [1/m], positive turning left."""
        return self.circle.turn / self.circle.radius

    def angle_at(self, s: float) -> float:
        return self.start_angle + self.circle.turn * (s / self.circle.radius)

    def pose_at(self, s: float) -> Pose:
        a = self.angle_at(s)
        x, y = self.circle.point(a)
        return Pose(x, y, self.circle.heading_at(a))

    @property
    def start(self) -> tuple[float, float]:
        return self.circle.point(self.start_angle)

    @property
    def end(self) -> tuple[float, float]:
        return self.circle.point(self.angle_at(self.length))


@dataclass(frozen=True, slots=True)
class Line:
    """A straight segment from ``start`` to ``end`` [m]."""

    start: tuple[float, float]
    end: tuple[float, float]

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def heading(self) -> float:
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    curvature = 0.0

    def pose_at(self, s: float) -> Pose:
        length = self.length
        f = 0.0 if length < EPS else s / length
        return Pose(
            self.start[0] + f * (self.end[0] - self.start[0]),
            self.start[1] + f * (self.end[1] - self.start[1]),
            self.heading,
        )


Segment = Arc | Line


@dataclass(frozen=True, slots=True)
class Path:
    """A path of arcs and lines with an exact length.

    ``kind`` names the combination (``"LSL"``, ``"LSR"``, ``"RSL"``, ``"RSR"``: first
    letter the fish's comfortable circle, last the forbidden circle). ``start`` is the
    pose the path begins at; ``end`` the pose it arrives at.
    """

    segments: tuple[Segment, ...]
    start: Pose
    end: Pose
    kind: str = ""
    length: float = field(init=False)
    """Exact length [m]: the sum of the segments' lengths (computed once; the
    controller compares sixteen path lengths per tick)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", sum(seg.length for seg in self.segments))

    def pose_at(self, s: float) -> Pose:
        """The pose at arc length ``s`` [m], clamped to the path."""
        if s <= 0.0 or not self.segments:
            return self.start
        for seg in self.segments:
            if s <= seg.length:
                return seg.pose_at(s)
            s -= seg.length
        return self.end

    def point_at(self, s: float) -> tuple[float, float]:
        return self.pose_at(s).xy

    def curvature_at(self, s: float) -> float:
        """Signed curvature [1/m] at arc length ``s``."""
        for seg in self.segments:
            if s <= seg.length:
                return seg.curvature
            s -= seg.length
        return self.segments[-1].curvature if self.segments else 0.0

    def project(
        self, x: float, y: float, s_min: float = 0.0, s_max: float = math.inf
    ) -> tuple[float, float]:
        """The arc length of the path point nearest ``(x, y)`` within ``[s_min, s_max]``
        and its distance [m]. Exact per segment (no sampling)."""
        best_s, best_d = s_min, math.inf
        s0 = 0.0
        for seg in self.segments:
            s1 = s0 + seg.length
            lo, hi = max(s_min, s0), min(s_max, s1)
            if lo <= hi:
                if isinstance(seg, Line):
                    (ax, ay), (bx, by) = seg.start, seg.end
                    vx, vy = bx - ax, by - ay
                    l2 = vx * vx + vy * vy
                    t = ((x - ax) * vx + (y - ay) * vy) / l2 if l2 > 1e-18 else 0.0
                    local = t * seg.length
                else:
                    c = seg.circle
                    phi = math.atan2(y - c.cy, x - c.cx)
                    if c.turn > 0:
                        off = ccw_sweep(seg.start_angle, phi)
                    else:
                        off = ccw_sweep(phi, seg.start_angle)
                    if off > seg.sweep:
                        # beyond the arc: nearer to its end or to its start
                        rest = (TAU - off) * c.radius
                        local = seg.length if (off - seg.sweep) * c.radius < rest else 0.0
                    else:
                        local = off * c.radius
                sl = min(max(s0 + local, lo), hi)
                px, py = seg.pose_at(sl - s0).xy
                d = math.hypot(px - x, py - y)
                if d < best_d:
                    best_s, best_d = sl, d
            s0 = s1
        if best_d == math.inf:
            s = min(max(s_min, 0.0), self.length)
            px, py = self.point_at(s)
            return s, math.hypot(px - x, py - y)
        return best_s, best_d

    def remaining(self, s_from: float) -> Path:
        """The part of the path from arc length ``s_from`` to its end."""
        if s_from <= 0.0:
            return self
        segs: list[Segment] = []
        s0 = 0.0
        for seg in self.segments:
            s1 = s0 + seg.length
            if s1 <= s_from:
                s0 = s1
                continue
            if s0 >= s_from:
                segs.append(seg)
            else:
                cut = s_from - s0
                if isinstance(seg, Arc):
                    da = cut / seg.circle.radius
                    segs.append(
                        Arc(seg.circle, seg.start_angle + seg.circle.turn * da, seg.sweep - da)
                    )
                else:
                    segs.append(Line(seg.pose_at(cut).xy, seg.end))
            s0 = s1
        return Path(tuple(segs), self.pose_at(s_from), self.end, self.kind)

    def sample(self, spacing: float = 0.02) -> list[tuple[float, float]]:
        """Points along the path every ``spacing`` [m] or closer, ends included."""
        pts: list[tuple[float, float]] = [self.start.xy]
        for seg in self.segments:
            n = max(1, math.ceil(seg.length / spacing))
            for i in range(1, n + 1):
                pts.append(seg.pose_at(seg.length * i / n).xy)
        return pts

    def __iter__(self) -> Iterator[Segment]:
        return iter(self.segments)


def csc_path(start: Pose, first: Circle, second: Circle, end: Pose, kind: str = "") -> Path | None:
    """Arc on ``first`` from ``start`` + directed tangent + arc on ``second`` to ``end``.

    ``start`` must lie on ``first`` travelling with it and ``end`` on ``second``.
    When the two directed circles coincide the path is the single arc between them.
    Returns ``None`` when the directed tangent does not exist.
    """
    a0 = first.angle_of(start.x, start.y)
    a3 = second.angle_of(end.x, end.y)
    same = (
        first.turn == second.turn
        and abs(first.radius - second.radius) < 1e-9
        and math.hypot(first.cx - second.cx, first.cy - second.cy) < 1e-9
    )
    if same:
        sweep = ccw_sweep(a0, a3) if first.turn > 0 else ccw_sweep(a3, a0)
        return Path((Arc(first, a0, sweep),), start, end, kind)
    tan = tangent(first, second)
    if tan is None:
        return None
    a1 = first.angle_of(*tan.start)
    a2 = second.angle_of(*tan.end)
    sweep1 = ccw_sweep(a0, a1) if first.turn > 0 else ccw_sweep(a1, a0)
    sweep2 = ccw_sweep(a2, a3) if second.turn > 0 else ccw_sweep(a3, a2)
    segs: list[Segment] = []
    if sweep1 * first.radius > 1e-12:
        segs.append(Arc(first, a0, sweep1))
    if tan.length > 1e-12:
        segs.append(Line(tan.start, tan.end))
    if sweep2 * second.radius > 1e-12:
        segs.append(Arc(second, a2, sweep2))
    return Path(tuple(segs), start, end, kind)


# ----------------------------------------------------------------- distances (free test)


def point_segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """Distance from point P to segment AB [m]."""
    vx, vy = bx - ax, by - ay
    l2 = vx * vx + vy * vy
    if l2 < EPS * EPS:
        return math.hypot(px - ax, py - ay)
    t = max(0.0, min(1.0, ((px - ax) * vx + (py - ay) * vy) / l2))
    return math.hypot(px - ax - t * vx, py - ay - t * vy)


def _segments_intersect(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> bool:
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    return (d1 * d2 < 0.0) and (d3 * d4 < 0.0)


def segment_segment_distance(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float], d: tuple[float, float]
) -> float:
    """Distance between segments AB and CD [m] (0 when they cross)."""
    if _segments_intersect(a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1]):
        return 0.0
    return min(
        point_segment_distance(a[0], a[1], c[0], c[1], d[0], d[1]),
        point_segment_distance(b[0], b[1], c[0], c[1], d[0], d[1]),
        point_segment_distance(c[0], c[1], a[0], a[1], b[0], b[1]),
        point_segment_distance(d[0], d[1], a[0], a[1], b[0], b[1]),
    )


def _in_sweep(arc: Arc, angle: float) -> bool:
    if arc.circle.turn > 0:
        return ccw_sweep(arc.start_angle, angle) <= arc.sweep + 1e-12
    return ccw_sweep(angle, arc.start_angle) <= arc.sweep + 1e-12


def point_arc_distance(px: float, py: float, arc: Arc) -> float:
    """Distance from a point to an arc [m]."""
    c = arc.circle
    ang = math.atan2(py - c.cy, px - c.cx)
    if _in_sweep(arc, ang):
        return abs(math.hypot(px - c.cx, py - c.cy) - c.radius)
    (sx, sy), (ex, ey) = arc.start, arc.end
    return min(math.hypot(px - sx, py - sy), math.hypot(px - ex, py - ey))


def arc_segment_distance(arc: Arc, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance between an arc and segment AB [m] (0 when they cross).

    The minimum is attained at an endpoint of one of them, at a crossing, or at the
    arc point whose radius is perpendicular to AB; all candidates are checked.
    """
    c = arc.circle
    r = c.radius
    ax, ay = a
    bx, by = b
    vx, vy = bx - ax, by - ay
    l2 = vx * vx + vy * vy
    # crossings of the circle with the segment
    if l2 > EPS * EPS:
        fx, fy = ax - c.cx, ay - c.cy
        bq = 2.0 * (fx * vx + fy * vy)
        cq = fx * fx + fy * fy - r * r
        disc = bq * bq - 4.0 * l2 * cq
        if disc >= 0.0:
            sq = math.sqrt(disc)
            for t in ((-bq - sq) / (2.0 * l2), (-bq + sq) / (2.0 * l2)):
                if 0.0 <= t <= 1.0:
                    ix, iy = ax + t * vx, ay + t * vy
                    if _in_sweep(arc, math.atan2(iy - c.cy, ix - c.cx)):
                        return 0.0
    best = min(point_arc_distance(ax, ay, arc), point_arc_distance(bx, by, arc))
    (sx, sy), (ex, ey) = arc.start, arc.end
    best = min(
        best,
        point_segment_distance(sx, sy, ax, ay, bx, by),
        point_segment_distance(ex, ey, ax, ay, bx, by),
    )
    if l2 > EPS * EPS:
        # arc point nearest the segment's line: along the normal through the centre
        ln = math.sqrt(l2)
        nx, ny = -vy / ln, vx / ln
        for sgn in (1.0, -1.0):
            qx, qy = c.cx + sgn * r * nx, c.cy + sgn * r * ny
            if _in_sweep(arc, math.atan2(qy - c.cy, qx - c.cx)):
                best = min(best, point_segment_distance(qx, qy, ax, ay, bx, by))
    return best


def segment_distance(seg: Segment, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance between a path segment and the straight segment AB [m]."""
    if isinstance(seg, Line):
        return segment_segment_distance(seg.start, seg.end, a, b)
    return arc_segment_distance(seg, a, b)


def segment_within(seg: Segment, a: tuple[float, float], b: tuple[float, float], d: float) -> bool:
    """Whether ``segment_distance(seg, a, b) <= d`` [m], the same answer, cheaper.

    An arc whose circle stays more than ``d`` (+ 1e-9 m) clear of AB, or wholly
    encloses AB that far inside, is decided from the circle alone (one point-segment
    distance, no crossings or sweep tests); the margin is six orders above the
    rounding of either computation, so both agree (property-tested).
    """
    if isinstance(seg, Arc):
        c = seg.circle
        r = c.radius
        reach = d + 1e-9
        cx, cy = c.cx, c.cy
        if point_segment_distance(cx, cy, a[0], a[1], b[0], b[1]) > r + reach:
            return False  # AB outside the circle grown by d
        ra = math.hypot(a[0] - cx, a[1] - cy)
        rb = math.hypot(b[0] - cx, b[1] - cy)
        if (ra if ra > rb else rb) < r - reach:
            return False  # AB inside the circle shrunk by d
    return segment_distance(seg, a, b) <= d


def segment_bounds(seg: Segment) -> tuple[float, float, float, float]:
    """Axis-aligned bounding box ``(xmin, ymin, xmax, ymax)`` of a path segment [m]."""
    if isinstance(seg, Line):
        (x0, y0), (x1, y1) = seg.start, seg.end
        return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    c = seg.circle
    r = c.radius
    # the arc covers the polar angles [lo, hi] counter-clockwise, lo in [0, 2 pi)
    lo = (seg.start_angle if c.turn > 0 else seg.start_angle - seg.sweep) % TAU
    hi = lo + seg.sweep
    xa, xb = c.cx + r * math.cos(lo), c.cx + r * math.cos(hi)
    ya, yb = c.cy + r * math.sin(lo), c.cy + r * math.sin(hi)
    xmin, xmax = (xa, xb) if xa < xb else (xb, xa)
    ymin, ymax = (ya, yb) if ya < yb else (yb, ya)
    half = math.pi / 2.0
    # an axis extreme at angle q is on the arc if q or q + 2 pi lies in [lo, hi]
    if lo <= TAU <= hi or hi >= TAU * 2:
        xmax = c.cx + r
    if lo <= half <= hi or lo <= half + TAU <= hi:
        ymax = c.cy + r
    if lo <= math.pi <= hi or lo <= math.pi + TAU <= hi:
        xmin = c.cx - r
    if lo <= 3 * half <= hi or lo <= 3 * half + TAU <= hi:
        ymin = c.cy - r
    if lo == 0.0:
        xmax = c.cx + r
    return (xmin, ymin, xmax, ymax)


def polyline(path: Path, step: float = 0.05) -> list[tuple[float, float]]:
    """The path as points: a line's ends, an arc every ``step`` metres or less [m]."""
    xs, ys = _polyline_xy(path, step)
    return list(zip(xs, ys, strict=True))


def _polyline_xy(path: Path, step: float) -> tuple[list[float], list[float]]:
    start = path.start
    xs, ys = [start.x], [start.y]
    for seg in path.segments:
        if isinstance(seg, Line):
            xs.append(seg.end[0])
            ys.append(seg.end[1])
            continue
        c = seg.circle
        r, turn, a0 = c.radius, c.turn, seg.start_angle
        n = max(1, math.ceil(seg.length / step))
        for k in range(1, n + 1):
            # Arc.pose_at's point, without the pose
            a = a0 + turn * ((seg.length * k / n) / r)
            xs.append(c.cx + r * math.cos(a))
            ys.append(c.cy + r * math.sin(a))
    return xs, ys


def paths_cross(a: Path, b: Path, step: float = 0.05) -> bool:
    """Whether two paths cross each other (as polylines, arcs every ``step`` m)."""
    ax, ay = _polyline_xy(a, step)
    bx, by = _polyline_xy(b, step)
    if min(ax) > max(bx) or max(ax) < min(bx) or min(ay) > max(by) or max(ay) < min(by):
        return False  # their bounding boxes are apart
    nb = len(bx) - 1
    # each of b's pieces' bounding box, once
    lo_x = [bx[j] if bx[j] < bx[j + 1] else bx[j + 1] for j in range(nb)]
    hi_x = [bx[j] if bx[j] > bx[j + 1] else bx[j + 1] for j in range(nb)]
    lo_y = [by[j] if by[j] < by[j + 1] else by[j + 1] for j in range(nb)]
    hi_y = [by[j] if by[j] > by[j + 1] else by[j + 1] for j in range(nb)]
    for i in range(len(ax) - 1):
        px, py, qx, qy = ax[i], ay[i], ax[i + 1], ay[i + 1]
        x0, x1 = (px, qx) if px < qx else (qx, px)
        y0, y1 = (py, qy) if py < qy else (qy, py)
        for j in range(nb):
            # bounding boxes first: most pairs are far apart
            if lo_x[j] > x1 or hi_x[j] < x0 or lo_y[j] > y1 or hi_y[j] < y0:
                continue
            if _segments_intersect(px, py, qx, qy, bx[j], by[j], bx[j + 1], by[j + 1]):
                return True
    return False


def rectangle_corners(
    center: Pose, length: float, width: float
) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Corners of a rectangle of ``length`` along ``center.heading`` and ``width`` [m], CCW
    starting at the rear right corner."""
    hl, hw = length / 2.0, width / 2.0
    return (
        center.to_world(-hl, -hw),
        center.to_world(hl, -hw),
        center.to_world(hl, hw),
        center.to_world(-hl, hw),
    )


def point_in_polygon(x: float, y: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule point-in-polygon test."""
    inside = False
    n = len(poly)
    j = n - 1
    for i in range(n):
        xi, yi = poly[i]
        xj, yj = poly[j]
        if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside
