"""Calibration by clicking the tank's corners on a raw camera frame: the state, no GUI.

The Camera tab (:mod:`console.hwview`) shows one operator the raw frame floating over
the tank, and the operator clicks the four tank corners on it in the order of
``camera.corners_px`` (:data:`CORNER_NAMES`). :class:`CornerClicks` is where that
operator is: idle, or on a frame with 0 to 4 corners clicked. Each step returns a new
value; the GUI keeps the current one per browser and draws it. :class:`FramePlacement`
is where the frame lies in the scene, so a click on it becomes an image pixel.

Nothing here computes the calibration: the session does that from the corners
(:class:`console.commands.SetCorners`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from core.config import TankConfig

__all__ = ["CORNER_NAMES", "CornerClicks", "FramePlacement", "ray_on_plane"]

CORNER_NAMES = ("lower-left (tank origin)", "lower-right", "upper-right", "upper-left")
"""The order of ``camera.corners_px`` (as ``boxfish calibrate`` asks for them)."""

FRAME_MARGIN_M = 0.3
"""The raw frame is shown as large as fits in the tank grown by this [m] (both ways):
about the size of the tank, so the clicks land near the water they mean."""


@dataclass(frozen=True, slots=True)
class FramePlacement:
    """Where a raw camera frame lies over the tank in the scene.

    The frame is centred on the tank, image up along the tank's +y, and scaled (aspect
    kept) to the largest size that fits in the tank grown by :data:`FRAME_MARGIN_M`.

    Attributes:
        width_px: the frame's width [px]; ``height_px`` its height [px].
        m_per_px: scene metres per image pixel [m/px].
        centre_m: the tank's centre, where the frame's centre lies [m].
    """

    width_px: int
    height_px: int
    m_per_px: float
    centre_m: tuple[float, float]

    @classmethod
    def over(cls, tank: TankConfig, width_px: int, height_px: int) -> FramePlacement:
        """The placement of a ``width_px`` x ``height_px`` frame over ``tank``."""
        k = min(
            (tank.length_m + FRAME_MARGIN_M) / width_px, (tank.width_m + FRAME_MARGIN_M) / height_px
        )
        return cls(width_px, height_px, k, (0.5 * tank.length_m, 0.5 * tank.width_m))

    @property
    def size_m(self) -> tuple[float, float]:
        """The frame's width and height in the scene [m]."""
        return (self.width_px * self.m_per_px, self.height_px * self.m_per_px)

    def pixel_of(self, x: float, y: float) -> tuple[float, float] | None:
        """The image pixel (u right, v down) [px] at scene point ``(x, y)`` [m], or None
        off the frame."""
        cx, cy = self.centre_m
        u = (x - cx) / self.m_per_px + 0.5 * self.width_px
        v = 0.5 * self.height_px - (y - cy) / self.m_per_px
        if not (0.0 <= u <= self.width_px and 0.0 <= v <= self.height_px):
            return None
        return (u, v)

    def point_of(self, u: float, v: float) -> tuple[float, float]:
        """The scene point [m] of image pixel ``(u, v)`` [px] (the inverse of
        :meth:`pixel_of`)."""
        cx, cy = self.centre_m
        return (
            cx + (u - 0.5 * self.width_px) * self.m_per_px,
            cy + (0.5 * self.height_px - v) * self.m_per_px,
        )


def ray_on_plane(
    origin: tuple[float, float, float], direction: tuple[float, float, float], z: float
) -> tuple[float, float] | None:
    """Where a click ray meets the horizontal plane at height ``z`` [m], or None when it
    runs parallel to it or away from it."""
    ox, oy, oz = origin
    dx, dy, dz = direction
    if abs(dz) < 1e-12:
        return None
    s = (z - oz) / dz
    if s <= 0 or not math.isfinite(s):
        return None
    return (ox + s * dx, oy + s * dy)


@dataclass(frozen=True, slots=True, eq=False)
class CornerClicks:
    """One operator's calibration by clicking: idle, or on a raw frame with 0-4 corners.

    Attributes:
        frame: the raw BGR frame being clicked on, or None (idle).
        placement: where that frame lies in the scene (None when idle).
        corners: the corners clicked so far, in :data:`CORNER_NAMES` order [px].
    """

    frame: np.ndarray | None = None
    placement: FramePlacement | None = None
    corners: tuple[tuple[float, float], ...] = ()

    @property
    def calibrating(self) -> bool:
        """A frame is shown to click on."""
        return self.frame is not None

    @property
    def complete(self) -> bool:
        """All four corners are clicked (ready to save)."""
        return len(self.corners) == len(CORNER_NAMES)

    @property
    def next_corner(self) -> str | None:
        """The corner to click next, or None (idle, or all four clicked)."""
        if not self.calibrating or self.complete:
            return None
        return CORNER_NAMES[len(self.corners)]

    @property
    def can_undo(self) -> bool:
        return self.calibrating and bool(self.corners)

    @property
    def can_save(self) -> bool:
        return self.calibrating and self.complete

    @staticmethod
    def begin(frame: np.ndarray, tank: TankConfig) -> CornerClicks:
        """Start over on ``frame`` (BGR, H x W x 3), laid over ``tank``, no corner yet."""
        h, w = frame.shape[:2]
        return CornerClicks(frame=frame, placement=FramePlacement.over(tank, w, h))

    def clicked(self, x: float, y: float) -> CornerClicks:
        """The state after a click at scene point ``(x, y)`` [m]: one more corner if the
        click hit the frame and a corner is still missing, else unchanged (``self``)."""
        if self.placement is None or self.complete:
            return self
        uv = self.placement.pixel_of(x, y)
        if uv is None:
            return self
        return replace(self, corners=(*self.corners, uv))

    def undone(self) -> CornerClicks:
        """The state without the last corner (unchanged when there is none)."""
        if not self.corners:
            return self
        return replace(self, corners=self.corners[:-1])

    def prompt(self, config_path: str | None) -> str:
        """What the operator reads (markdown): what to click next, or what to press."""
        if not self.calibrating:
            where = f" and saved into `{config_path}`" if config_path else ""
            return (
                "Click the four tank corners on the raw camera frame; the homography is "
                f"computed{where}."
            )
        n = len(self.corners)
        if self.complete:
            return "All four corners set: press **Save calibration** (or undo)."
        return f"Click the tank's **{CORNER_NAMES[n]}** corner ({n}/4)."
