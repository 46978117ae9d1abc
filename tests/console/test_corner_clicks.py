"""The Camera tab's click-the-corners calibration state, without a browser."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from console.corner_clicks import (
    CORNER_NAMES,
    FRAME_MARGIN_M,
    CornerClicks,
    FramePlacement,
    ray_on_plane,
)
from core.config import Config

TANK = Config.default().tank
FRAME = np.zeros((720, 1280, 3), dtype=np.uint8)
"""A 1280 x 720 frame (H x W x 3), as the lab camera gives."""


def test_idle_says_what_to_do_and_offers_nothing_but_calibrate() -> None:
    idle = CornerClicks()
    assert not idle.calibrating and not idle.can_undo and not idle.can_save
    assert idle.next_corner is None
    assert "`lab.toml`" in idle.prompt("lab.toml")
    assert "saved into" not in idle.prompt(None)
    assert idle.clicked(1.6, 1.1) is idle  # no frame: nothing to click on


def test_four_clicks_in_order_then_no_more() -> None:
    clicks = CornerClicks.begin(FRAME, TANK)
    assert clicks.calibrating and clicks.corners == () and not clicks.can_undo
    place = clicks.placement
    assert place is not None
    wanted = [(100.0, 650.0), (1180.0, 660.0), (1170.0, 60.0), (110.0, 70.0)]
    for i, (u, v) in enumerate(wanted):
        assert clicks.next_corner == CORNER_NAMES[i]
        assert f"**{CORNER_NAMES[i]}** corner ({i}/4)" in clicks.prompt(None)
        assert not clicks.can_save
        before = clicks
        clicks = clicks.clicked(*place.point_of(u, v))
        assert len(clicks.corners) == i + 1 and len(before.corners) == i  # a new value
        assert math.dist(clicks.corners[-1], (u, v)) < 1e-9
    assert clicks.complete and clicks.can_save and clicks.next_corner is None
    assert "All four corners set" in clicks.prompt(None)
    assert clicks.clicked(*place.point_of(640.0, 360.0)) is clicks  # a fifth is ignored


def test_a_click_off_the_frame_changes_nothing() -> None:
    clicks = CornerClicks.begin(FRAME, TANK)
    place = clicks.placement
    assert place is not None
    w_m, h_m = place.size_m
    cx, cy = place.centre_m
    for x, y in ((cx - 0.51 * w_m, cy), (cx, cy + 0.51 * h_m), (-5.0, -5.0)):
        assert clicks.clicked(x, y) is clicks
    # the frame's own corners are on it
    assert len(clicks.clicked(cx - 0.5 * w_m, cy + 0.5 * h_m).corners) == 1


def test_undo_takes_back_the_last_corner_only() -> None:
    clicks = CornerClicks.begin(FRAME, TANK)
    assert clicks.undone() is clicks
    place = clicks.placement
    assert place is not None
    one = clicks.clicked(*place.point_of(10.0, 20.0))
    two = one.clicked(*place.point_of(30.0, 40.0))
    back = two.undone()
    assert back.corners == one.corners and back.can_undo
    assert back.undone().corners == () and not back.undone().can_undo
    assert back.frame is FRAME and back.calibrating  # undo keeps the frame


def test_the_state_is_frozen() -> None:
    clicks = CornerClicks.begin(FRAME, TANK)
    with pytest.raises(dataclasses.FrozenInstanceError):
        clicks.corners = ((1.0, 2.0),)  # type: ignore[misc]


@pytest.mark.parametrize("shape", [(720, 1280), (480, 752), (1000, 1000), (200, 1600)])
def test_the_frame_fits_the_tank_and_margin_tightly(shape: tuple[int, int]) -> None:
    h, w = shape
    place = FramePlacement.over(TANK, w, h)
    w_m, h_m = place.size_m
    room = (TANK.length_m + FRAME_MARGIN_M, TANK.width_m + FRAME_MARGIN_M)
    assert w_m <= room[0] + 1e-9 and h_m <= room[1] + 1e-9
    assert w_m == pytest.approx(room[0]) or h_m == pytest.approx(room[1])  # no smaller
    assert w_m / h_m == pytest.approx(w / h)  # the picture is not stretched
    assert place.centre_m == (0.5 * TANK.length_m, 0.5 * TANK.width_m)
    assert place.pixel_of(*place.centre_m) == pytest.approx((0.5 * w, 0.5 * h))
    # image up is the tank's +y
    low, high = place.pixel_of(1.6, 1.0), place.pixel_of(1.6, 1.2)
    assert low is not None and high is not None and low[1] > high[1]


@given(u=st.floats(0.0, 1280.0), v=st.floats(0.0, 720.0))
def test_pixel_and_point_are_inverse(u: float, v: float) -> None:
    place = FramePlacement.over(TANK, 1280, 720)
    uv = place.pixel_of(*place.point_of(u, v))
    assert uv is not None
    assert math.dist(uv, (u, v)) < 1e-6


def test_a_click_ray_meets_the_frame_plane_below_the_camera() -> None:
    assert ray_on_plane((1.6, 1.1, 15.0), (0.0, 0.0, -1.0), 0.3) == pytest.approx((1.6, 1.1))
    x, y = ray_on_plane((0.0, 0.0, 10.0), (0.1, -0.2, -1.0), 0.0)  # type: ignore[misc]
    assert (x, y) == pytest.approx((1.0, -2.0))
    assert ray_on_plane((0.0, 0.0, 10.0), (1.0, 0.0, 0.0), 0.3) is None  # parallel
    assert ray_on_plane((0.0, 0.0, 10.0), (0.0, 0.0, 1.0), 0.3) is None  # looking away
    assert ray_on_plane((0.0, 0.0, 0.1), (0.0, 0.0, -1.0), 0.3) is None  # plane behind
