"""trials.sampling: circles, arcs and paths of core.geometry as polylines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.config import Config
from core.geometry import LEFT, RIGHT, Arc, Circle, Pose, Turn, comfortable_circle, csc_path
from trials.sampling import arc_points, circle_points, sample_path, unit_circle

angles = st.floats(-2 * math.pi, 2 * math.pi)


@given(
    cx=st.floats(-5, 5),
    cy=st.floats(-5, 5),
    r=st.floats(0.01, 3),
    turn=st.sampled_from([LEFT, RIGHT]),
    start=angles,
    sweep=st.floats(0, 2 * math.pi),
)
def test_an_arc_runs_from_its_start_to_its_end_on_its_circle(
    cx: float, cy: float, r: float, turn: Turn, start: float, sweep: float
) -> None:
    c = Circle(cx, cy, r, turn)
    arc = Arc(c, start, sweep)
    pts = arc_points(c, start, sweep, 24)
    assert pts.shape == (25, 2)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy), r, rtol=1e-9)
    np.testing.assert_allclose(pts[0], arc.start, atol=1e-9)
    np.testing.assert_allclose(pts[-1], arc.end, atol=1e-9)


def test_a_circle_is_closed_and_the_shared_unit_circle_is_not_changed_by_callers() -> None:
    c = Circle(1.0, 2.0, 0.5, LEFT)
    pts = circle_points(c, 36)
    assert pts.shape == (37, 2)
    np.testing.assert_allclose(pts[0], pts[-1], atol=1e-12)
    np.testing.assert_allclose(pts[0], (1.5, 2.0))
    u = unit_circle(36)
    u[:] = 0.0  # a copy: the next circle is still a circle
    np.testing.assert_allclose(circle_points(c, 36), pts)


def test_sample_path_keeps_its_ends_and_length() -> None:
    rc = Config.default().comfortable_radius
    start = Pose(0.5, 0.4, 0.3)
    end = Pose(2.0, 1.2, math.pi / 2)
    n_paths = 0
    pairs: tuple[tuple[Turn, Turn], ...] = (
        (LEFT, RIGHT),
        (RIGHT, RIGHT),
        (LEFT, LEFT),
        (RIGHT, LEFT),
    )
    for first, last in pairs:
        path = csc_path(
            start, comfortable_circle(start, rc, first), comfortable_circle(end, rc, last), end
        )
        if path is None:
            continue
        n_paths += 1
        pts = sample_path(path, 64)
        assert pts.shape == (65, 2)  # fixed count, whatever the path
        np.testing.assert_allclose(pts[0], start.xy, atol=1e-9)
        np.testing.assert_allclose(pts[-1], end.xy, atol=1e-6)
        polyline = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        assert polyline == pytest.approx(path.length, rel=2e-2)
    assert n_paths >= 2
