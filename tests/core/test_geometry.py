"""Geometry: hand-solved tangents and paths, and invariants over all poses."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.geometry import (
    LEFT,
    RIGHT,
    Arc,
    Circle,
    Line,
    Pose,
    arc_segment_distance,
    ccw_sweep,
    comfortable_circle,
    csc_path,
    paths_cross,
    point_arc_distance,
    polyline,
    segment_bounds,
    segment_distance,
    segment_segment_distance,
    segment_within,
    tangent,
    wrap_angle,
)

angles = st.one_of(
    st.floats(-10 * math.pi, 10 * math.pi, allow_nan=False),
    st.sampled_from([math.pi, -math.pi, math.pi - 1e-12, -math.pi + 1e-12, 0.0, 2 * math.pi]),
)
coords = st.floats(-3.0, 3.0, allow_nan=False)
poses = st.builds(Pose, coords, coords, angles)


def arcs(r_min: float, sweep_min: float) -> st.SearchStrategy[Arc]:
    """Arcs centred within 2 m of the origin, of radius ``r_min``..1.5 m and sweep
    ``sweep_min``..2 pi, either way round."""
    return st.builds(
        lambda cx, cy, r, a0, sweep, turn: Arc(Circle(cx, cy, r, turn), a0, sweep),
        st.floats(-2, 2),
        st.floats(-2, 2),
        st.floats(r_min, 1.5),
        angles,
        st.floats(sweep_min, 2 * math.pi),
        st.sampled_from([LEFT, RIGHT]),
    )


@given(angles)
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_wrap_angle_values() -> None:
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.25) == pytest.approx(-0.25)


def test_comfortable_circle_sides() -> None:
    p = Pose(1.0, 2.0, math.pi / 2)  # heading +y: left is -x
    left = comfortable_circle(p, 0.5, LEFT)
    right = comfortable_circle(p, 0.5, RIGHT)
    assert (left.cx, left.cy) == pytest.approx((0.5, 2.0))
    assert (right.cx, right.cy) == pytest.approx((1.5, 2.0))
    a = left.angle_of(p.x, p.y)
    assert left.heading_at(a) == pytest.approx(p.heading)
    assert wrap_angle(right.heading_at(right.angle_of(p.x, p.y)) - p.heading) == pytest.approx(0)


def test_outer_tangent_hand_solved() -> None:
    a = Circle(0.0, 0.0, 1.0, LEFT)
    b = Circle(4.0, 0.0, 1.0, LEFT)
    t = tangent(a, b)
    assert t is not None
    assert t.start == pytest.approx((0.0, -1.0))
    assert t.end == pytest.approx((4.0, -1.0))
    assert t.heading == pytest.approx(0.0)
    t2 = tangent(Circle(0, 0, 1, RIGHT), Circle(4, 0, 1, RIGHT))
    assert t2 is not None and t2.start == pytest.approx((0.0, 1.0))


def test_inner_tangent_hand_solved() -> None:
    # LSR between unit circles 4 m apart: L = sqrt(16 - 4), heading +30 deg
    t = tangent(Circle(0, 0, 1, LEFT), Circle(4, 0, 1, RIGHT))
    assert t is not None
    assert t.length == pytest.approx(math.sqrt(12.0))
    assert t.heading == pytest.approx(math.radians(30.0))
    assert t.start == pytest.approx((0.5, -math.sqrt(3) / 2))
    assert t.end == pytest.approx((3.5, math.sqrt(3) / 2))


def test_inner_tangent_needs_separation_and_different_radii_outer() -> None:
    assert tangent(Circle(0, 0, 1, LEFT), Circle(1.5, 0, 1, RIGHT)) is None
    assert tangent(Circle(0, 0, 1, LEFT), Circle(0, 0, 1, LEFT)) is None
    # outer tangent of unequal circles: |d| must exceed the radius difference
    t = tangent(Circle(0, 0, 2, LEFT), Circle(5, 0, 1, LEFT))
    assert t is not None
    assert t.length == pytest.approx(math.sqrt(25 - 1))
    assert tangent(Circle(0, 0, 2, LEFT), Circle(0.5, 0, 1, LEFT)) is None


def test_straight_path_and_u_turn() -> None:
    start, end = Pose(0, 0, 0), Pose(4, 0, 0)
    p = csc_path(
        start, comfortable_circle(start, 1, LEFT), comfortable_circle(end, 1, LEFT), end, "LSL"
    )
    assert p is not None and p.length == pytest.approx(4.0)
    end = Pose(0, 2, math.pi)
    p = csc_path(
        start, comfortable_circle(start, 1, LEFT), comfortable_circle(end, 1, LEFT), end, "LSL"
    )
    assert p is not None and len(p.segments) == 1 and p.length == pytest.approx(math.pi)
    # the right-turn way round is a full loop of 3 pi / 2 + ... : RSR here is longer
    p2 = csc_path(
        start, comfortable_circle(start, 1, RIGHT), comfortable_circle(end, 1, RIGHT), end, "RSR"
    )
    assert p2 is not None and p2.length > p.length


def test_quarter_turn_lsl() -> None:
    # start heading +x at origin, end heading +y at (2, 2), R = 1: arc 90 deg? No: LSL
    # circles centred (0, 1) and (1, 2): tangent from (0.. ) -> hand: straight 1 m + 2 arcs
    start, end = Pose(0, 0, 0), Pose(2, 3, math.pi / 2)
    p = csc_path(
        start, comfortable_circle(start, 1, LEFT), comfortable_circle(end, 1, LEFT), end, "LSL"
    )
    # centres (0, 1) and (1, 3): tangent length = sqrt(1 + 4) = sqrt(5); arcs sum to pi/2
    assert p is not None
    assert p.length == pytest.approx(math.sqrt(5) + math.pi / 2)


@settings(max_examples=300, deadline=None)
@given(
    poses,
    poses,
    st.floats(0.1, 1.0),
    st.sampled_from([LEFT, RIGHT]),
    st.sampled_from([LEFT, RIGHT]),
)
def test_path_endpoints_and_length(start: Pose, end: Pose, r: float, t1, t2) -> None:
    p = csc_path(start, comfortable_circle(start, r, t1), comfortable_circle(end, r, t2), end)
    if p is None:
        return
    s0 = p.pose_at(0.0)
    assert (s0.x, s0.y) == pytest.approx(start.xy, abs=1e-7)
    e = p.pose_at(p.length)
    assert (e.x, e.y) == pytest.approx(end.xy, abs=1e-6)
    if p.segments:
        last = p.segments[-1].pose_at(p.segments[-1].length)
        assert (last.x, last.y) == pytest.approx(end.xy, abs=1e-6)
        assert abs(wrap_angle(last.heading - end.heading)) < 1e-6
        first = p.segments[0].pose_at(0.0)
        assert abs(wrap_angle(first.heading - start.heading)) < 1e-6
    # continuity and sampled length
    pts = p.sample(0.005)
    poly = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
    assert poly <= p.length + 1e-6
    assert poly == pytest.approx(p.length, rel=1e-3, abs=1e-4)
    for a, b in zip(pts, pts[1:]):
        assert math.dist(a, b) <= 0.0051


def test_ccw_sweep() -> None:
    assert ccw_sweep(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    assert ccw_sweep(math.pi / 2, 0.0) == pytest.approx(3 * math.pi / 2)
    assert ccw_sweep(1.0, 1.0) == 0.0


def test_distances_hand_solved() -> None:
    assert segment_segment_distance((0, 0), (1, 0), (0, 1), (1, 1)) == pytest.approx(1.0)
    assert segment_segment_distance((0, 0), (1, 1), (0, 1), (1, 0)) == 0.0
    quarter = Arc(Circle(0, 0, 1, LEFT), 0.0, math.pi / 2)  # from (1,0) to (0,1)
    assert point_arc_distance(0, 0, quarter) == pytest.approx(1.0)
    assert point_arc_distance(-2, 0, quarter) == pytest.approx(math.hypot(2, 1))
    # a horizontal segment at y = 2 above the arc: nearest arc point (0, 1)... no (0,1) is
    # the end; the perpendicular foot at angle pi/2 is in the sweep -> distance 1
    assert arc_segment_distance(quarter, (-1, 2), (1, 2)) == pytest.approx(1.0)
    assert arc_segment_distance(quarter, (0, 0), (2, 2)) == 0.0  # crosses at 45 deg
    assert arc_segment_distance(quarter, (-0.5, -0.5), (-0.4, -0.9)) > 0.5
    b = segment_bounds(quarter)
    assert b == pytest.approx((0.0, 0.0, 1.0, 1.0))
    line = Line((0, 0), (3, 4))
    assert line.length == 5.0
    assert segment_bounds(line) == (0, 0, 3, 4)


@settings(max_examples=200, deadline=None)
@given(arcs(0.2, 0.05), coords, coords, coords, coords)
def test_arc_segment_distance_matches_sampling(arc: Arc, ax, ay, bx, by) -> None:
    r, sweep = arc.circle.radius, arc.sweep
    d = arc_segment_distance(arc, (ax, ay), (bx, by))
    n = 400
    sampled = min(
        segment_segment_distance(
            arc.pose_at(arc.length * i / n).xy,
            arc.pose_at(arc.length * (i + 1) / n).xy,
            (ax, ay),
            (bx, by),
        )
        for i in range(n)
    )
    # the chord polyline lies within r(1 - cos(dtheta/2)) of the arc
    tol = r * (1 - math.cos(sweep / n / 2)) + 1e-7
    assert d == pytest.approx(sampled, abs=tol + 1e-6)


offsets = st.one_of(
    st.sampled_from([0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 2e-9, -2e-9, 1e-6]),
    st.floats(-0.5, 0.5),
)


@settings(max_examples=1500, deadline=None)
@given(
    arcs(0.05, 0.0),
    angles,
    offsets,
    st.floats(-1.0, 1.0),
    st.floats(0.0, 1.0),
    st.sampled_from([0.0, 0.0, 1e-9, 0.03, 0.1]),
    st.booleans(),
)
def test_segment_within_answers_as_the_distance_does(
    arc: Arc, phi, off, t0, span, d, chord
) -> None:
    """The cheap test agrees with ``segment_distance(...) <= d`` everywhere, also for
    segments tangent to the circle, touching it at an end, or a rounding error away."""
    cx, cy, r = arc.circle.cx, arc.circle.cy, arc.circle.radius
    if chord:
        # a chord whose ends lie on (or just off) the circle
        q = r + off
        a = (cx + q * math.cos(phi), cy + q * math.sin(phi))
        b = (cx + q * math.cos(phi + 3 * span), cy + q * math.sin(phi + 3 * span))
    else:
        # a segment along the tangent at angle phi, moved off the circle by ``off``
        px, py = cx + (r + off + d) * math.cos(phi), cy + (r + off + d) * math.sin(phi)
        tx, ty = -math.sin(phi), math.cos(phi)
        a = (px + t0 * tx, py + t0 * ty)
        b = (px + (t0 - span) * tx, py + (t0 - span) * ty)
    assert segment_within(arc, a, b, d) == (segment_distance(arc, a, b) <= d)
    line = Line((cx, cy), arc.end)
    assert segment_within(line, a, b, d) == (segment_distance(line, a, b) <= d)


@settings(max_examples=300, deadline=None)
@given(arcs(0.1, 0.0))
def test_arc_bounds_contain_the_arc_tightly(arc: Arc) -> None:
    r = arc.circle.radius
    x0, y0, x1, y1 = segment_bounds(arc)
    pts = [arc.pose_at(arc.length * i / 720).xy for i in range(721)]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    tol = r * (1 - math.cos(2 * math.pi / 720)) + 1e-9
    assert x0 <= min(xs) + 1e-9 and y0 <= min(ys) + 1e-9
    assert x1 >= max(xs) - 1e-9 and y1 >= max(ys) - 1e-9
    assert min(xs) - x0 <= tol and min(ys) - y0 <= tol
    assert x1 - max(xs) <= tol and y1 - max(ys) <= tol


@settings(max_examples=200, deadline=None)
@given(poses, poses, st.floats(0.2, 0.6), coords, coords, st.floats(0.0, 1.0))
def test_project_matches_dense_sampling_and_remaining(start, end, r, px, py, frac) -> None:
    p = csc_path(start, comfortable_circle(start, r, LEFT), comfortable_circle(end, r, RIGHT), end)
    if p is None or p.length < 1e-6:
        return
    s, d = p.project(px, py)
    n = 2000
    dense = min(
        (math.dist(p.point_at(p.length * i / n), (px, py)), p.length * i / n) for i in range(n + 1)
    )
    assert d <= dense[0] + 1e-9
    assert d == pytest.approx(dense[0], abs=p.length / n + 1e-9)
    assert math.dist(p.point_at(s), (px, py)) == pytest.approx(d, abs=1e-9)
    cut = frac * p.length
    rest = p.remaining(cut)
    assert rest.length == pytest.approx(p.length - cut, abs=1e-9)
    assert rest.pose_at(0).xy == pytest.approx(p.pose_at(cut).xy, abs=1e-9)
    assert rest.pose_at(rest.length).xy == pytest.approx(end.xy, abs=1e-6)


# ------------------------------------------------------------------ crossing paths


def _line_path(a: tuple[float, float], b: tuple[float, float]):
    from core.geometry import Path

    h = math.atan2(b[1] - a[1], b[0] - a[0])
    return Path((Line(a, b),), Pose(a[0], a[1], h), Pose(b[0], b[1], h))


def test_paths_cross_when_their_lines_or_arcs_do() -> None:
    x1 = _line_path((0.0, 0.0), (1.0, 1.0))
    x2 = _line_path((0.0, 1.0), (1.0, 0.0))
    parallel = _line_path((0.0, 0.1), (1.0, 1.1))
    assert paths_cross(x1, x2) and paths_cross(x2, x1)
    assert not paths_cross(x1, parallel)
    # a semi-circle from (1, 0) round to (-1, 0) through (0, 1) meets the line x = 0
    # from (0, 0.5) to (0, 2), and not the line y = 1.5
    start = Pose(1.0, 0.0, math.pi / 2)
    arc = Arc(Circle(0.0, 0.0, 1.0, LEFT), 0.0, math.pi)
    from core.geometry import Path

    semi = Path((arc,), start, Pose(-1.0, 0.0, -math.pi / 2))
    assert paths_cross(semi, _line_path((0.0, 0.5), (0.0, 2.0)))
    assert not paths_cross(semi, _line_path((-2.0, 1.5), (2.0, 1.5)))
    # the polyline of an arc keeps its points on the circle, every step or less
    pts = polyline(semi, 0.05)
    assert len(pts) == math.ceil(math.pi / 0.05) + 1
    assert all(abs(math.hypot(x, y) - 1.0) < 1e-9 for x, y in pts)
