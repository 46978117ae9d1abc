"""A synthetic overhead camera: OpenCV drawings of the tank, the box and the fish.

The simulator's true poses go in; a BGR image comes out that the real vision pipeline
reads as if it came from the lab camera: water, walls, a lighting gradient that drifts
a little from frame to frame, sensor noise and a slight optical blur, with the fish and
the box carrying their ArUco markers or colour marks exactly where ``VisionConfig``
says they are. The camera looks down at a slight tilt, so the tank appears as a
trapezoid and the homography is not a plain scale.

Everything random comes from the generator passed in (seeded by the caller).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from core.config import CameraConfig, Config, TankConfig
from core.geometry import Pose, rectangle_corners
from hw.vision.calibration import Calibration, tank_corners_m

__all__ = ["MARKER_DICTIONARY", "TankRenderer", "TankView", "default_corners_px"]

MARKER_DICTIONARY = cv2.aruco.DICT_4X4_50
"""ArUco dictionary of every marker boxfish draws and detects."""

# BGR colours (chosen clear of the default HSV ranges in VisionConfig)
_WATER = (112, 108, 96)
_FLOOR = (60, 62, 64)
_WALL = (205, 205, 200)
_FISH_BODY = (72, 74, 78)
_FISH_FIN = (50, 52, 56)
_BOX_PLAIN = (170, 196, 214)
_WHITE = (245, 245, 245)
_HEAD_COLOURS = ((40, 60, 225), (40, 60, 225))  # red heads
_TAIL_COLOURS = ((40, 210, 230), (220, 120, 40))  # yellow, blue
_BOX_GREEN = (60, 170, 60)
_BOX_FRONT = (200, 50, 200)  # magenta


def default_corners_px(width_px: int, height_px: int) -> tuple[tuple[float, float], ...]:
    """Image corners of the tank for the synthetic camera [px], lower-left first.

    The tank fills most of the frame; the far (upper) edge is about 6% shorter than the
    near one and slightly rotated, as from a camera tilted a few degrees.
    """
    sx, sy = width_px / 1280.0, height_px / 720.0
    pts = ((170.0, 690.0), (1115.0, 682.0), (1087.0, 46.0), (199.0, 34.0))
    return tuple((u * sx, v * sy) for u, v in pts)


@dataclass(frozen=True, eq=False)
class TankView:
    """How the camera sees the tank: the tank->image mapping and the image size."""

    calibration: Calibration
    width_px: int
    height_px: int

    @staticmethod
    def from_config(camera: CameraConfig, tank: TankConfig) -> TankView:
        """The configured camera (``camera.corners_px``), or the synthetic camera of
        :func:`default_corners_px` when no calibration is configured."""
        corners = camera.corners_px or default_corners_px(camera.width_px, camera.height_px)
        cal = Calibration.from_points(np.array(corners[:4]), tank_corners_m(tank))
        return TankView(cal, camera.width_px, camera.height_px)

    def to_px(self, pts_m: np.ndarray) -> np.ndarray:
        """Tank points [m] -> image points [px], N x 2."""
        return self.calibration.tank_to_image(pts_m)


def _fixed(pts_px: np.ndarray) -> np.ndarray:
    # 4 fractional bits: cv2 drawing with shift=4 places vertices to 1/16 px
    return np.round(pts_px * 16.0).astype(np.int32).reshape(-1, 1, 2)


class TankRenderer:
    """Draws overhead camera frames of the tank at given true poses.

    Args:
        config: tank, box, fish and vision settings (marker ids, sizes, colours).
        view: camera model; default from ``config.camera`` (synthetic corners).
        rng: source of the lighting field, frame-to-frame flicker and noise.
        noise_sigma: sensor noise per channel [grey levels].
        mode: ``"aruco"`` or ``"colour"``; default ``config.vision.mode``.
    """

    def __init__(
        self,
        config: Config,
        *,
        rng: np.random.Generator,
        view: TankView | None = None,
        noise_sigma: float = 3.0,
        mode: str | None = None,
    ) -> None:
        self._config = config
        self._view = view if view is not None else TankView.from_config(config.camera, config.tank)
        self._rng = rng
        self._mode = mode if mode is not None else config.vision.mode
        if self._mode not in ("aruco", "colour"):
            raise ValueError(f"unknown vision mode {self._mode!r}")
        h, w = self._view.height_px, self._view.width_px
        self._background = self._draw_background()
        self._gain = self._lighting_field(h, w)
        self._noise = self._noise_bank(h, w, noise_sigma, 4)
        dictionary = cv2.aruco.getPredefinedDictionary(MARKER_DICTIONARY)
        cell = 12  # source pixels per marker cell (the warp supersamples from these)
        self._markers = {
            mid: _marker_with_quiet_zone(dictionary, mid, cell)
            for mid in (*config.vision.fish_marker_ids, config.vision.box_marker_id)
        }

    @property
    def view(self) -> TankView:
        return self._view

    # ---------------------------------------------------------------- static parts
    def _draw_background(self) -> np.ndarray:
        v = self._view
        img = np.full((v.height_px, v.width_px, 3), _FLOOR, dtype=np.uint8)
        tank = self._config.tank
        inner = _fixed(v.to_px(tank_corners_m(tank)))
        wall = 0.05
        outer_m = np.array(
            [
                (-wall, -wall),
                (tank.length_m + wall, -wall),
                (tank.length_m + wall, tank.width_m + wall),
                (-wall, tank.width_m + wall),
            ]
        )
        cv2.fillPoly(img, [_fixed(v.to_px(outer_m))], _WALL, cv2.LINE_AA, 4)
        cv2.fillPoly(img, [inner], _WATER, cv2.LINE_AA, 4)
        return img

    def _lighting_field(self, h: int, w: int) -> np.ndarray:
        """Per-pixel gain (uint8, 128 = 1.0): a ramp plus a few soft bright patches."""
        rng = self._rng
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        xx /= w
        yy /= h
        ang = rng.uniform(0, 2 * math.pi)
        gain = 0.92 + 0.10 * (np.cos(ang) * (xx - 0.5) + np.sin(ang) * (yy - 0.5))
        for _ in range(3):
            cx, cy = rng.uniform(0.1, 0.9, size=2)
            r = rng.uniform(0.12, 0.3)
            gain += rng.uniform(0.04, 0.10) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / r**2)
        g = np.clip(gain * 128.0, 0, 255).astype(np.uint8)
        return cv2.merge([g, g, g])

    def _noise_bank(self, h: int, w: int, sigma: float, n: int) -> list[tuple[np.ndarray, ...]]:
        # Drawing fresh noise for a 1280x720 frame costs ~15 ms in NumPy; a small bank
        # drawn once from the seeded generator and picked per frame costs ~0.5 ms.
        bank = []
        for _ in range(n):
            z = np.rint(self._rng.normal(0.0, sigma, size=(h, w, 3))).astype(np.int16)
            bank.append((np.clip(z, 0, 255).astype(np.uint8), np.clip(-z, 0, 255).astype(np.uint8)))
        return bank

    # -------------------------------------------------------------------- objects
    def _poly(self, img: np.ndarray, pts_m: np.ndarray, colour: tuple[int, ...]) -> None:
        cv2.fillPoly(img, [_fixed(self._view.to_px(pts_m))], colour, cv2.LINE_AA, 4)

    def _disk(
        self, img: np.ndarray, centre: tuple[float, float], r: float, colour: tuple[int, ...]
    ) -> None:
        # a circle on the tank floor is an ellipse in the tilted camera: project its rim
        t = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
        rim = np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)])
        self._poly(img, rim, colour)

    def _draw_box(self, img: np.ndarray, box: Pose) -> None:
        b = self._config.box
        corners = np.array(rectangle_corners(box, b.length_m, b.width_m))
        if self._mode == "colour":
            self._poly(img, corners, _BOX_GREEN)
            # front mark: a strip just inside the front face, so the outer outline of
            # body + mark stays the box rectangle
            hl, hw = b.length_m / 2, b.width_m / 2
            strip = [(hl - 0.06, -hw + 0.03), (hl - 0.015, -hw + 0.03),
                     (hl - 0.015, hw - 0.03), (hl - 0.06, hw - 0.03)]  # fmt: skip
            self._poly(img, np.array([box.to_world(u, v) for u, v in strip]), _BOX_FRONT)
        else:
            self._poly(img, corners, _BOX_PLAIN)
            v = self._config.vision
            off = v.box_centre_offset_m
            centre = Pose(*box.to_world(-off, 0.0), box.heading)
            self._draw_marker(img, v.box_marker_id, centre, v.box_marker_side_m)

    def _draw_fish(self, img: np.ndarray, index: int, fish: Pose) -> None:
        f = self._config.fish
        L, W = f.length_m, f.width_m
        # body outline in the fish frame (u forward from the head point, v left)
        us = np.array([0.0, -0.03, -0.08, -0.15, -0.22, -0.27, -0.30]) * (L / 0.30)
        half = np.array([0.0, 0.38, 0.5, 0.45, 0.28, 0.14, 0.08]) * W
        side = [(u, h) for u, h in zip(us, half, strict=True)]
        outline = side + [(u, -h) for u, h in reversed(side)]
        self._poly(img, np.array([fish.to_world(u, v) for u, v in outline]), _FISH_BODY)
        fin = [(-0.27 * L / 0.30, 0.0), (-L - 0.02, 0.6 * W), (-L - 0.02, -0.6 * W)]
        self._poly(img, np.array([fish.to_world(u, v) for u, v in fin]), _FISH_FIN)
        v = self._config.vision
        if self._mode == "colour":
            head = fish.to_world(-v.colour_head_offset_m, 0.0)
            tail = fish.to_world(-v.colour_head_offset_m - v.colour_tail_spacing_m, 0.0)
            self._disk(img, tail, v.colour_blob_radius_m, _TAIL_COLOURS[index])
            self._disk(img, head, v.colour_blob_radius_m, _HEAD_COLOURS[index])
        else:
            centre = Pose(*fish.to_world(-v.fish_head_offset_m, 0.0), fish.heading)
            self._draw_marker(img, v.fish_marker_ids[index], centre, v.marker_side_m)

    def _draw_marker(self, img: np.ndarray, marker_id: int, centre: Pose, side_m: float) -> None:
        """Warp marker ``marker_id`` onto the image, its top edge facing ``centre.heading``.

        The marker's image columns run to the object's right and its rows backwards, so
        the printed marker is not mirrored when seen from above (the tank frame is
        right-handed with z up, the image frame has y down).
        """
        src = self._markers[marker_id]
        n = src.shape[0]  # source pixels across the plate (marker + 1-cell quiet zone)
        plate_m = side_m * 8.0 / 6.0
        s = plate_m / n
        c, si = math.cos(centre.heading), math.sin(centre.heading)
        # source (col, row) -> tank: u = -(row - n/2) s, v = -(col - n/2) s
        a = np.array(
            [
                [si * s, -c * s, 0.0],
                [-c * s, -si * s, 0.0],
                [0.0, 0.0, 1.0],
            ]
        )
        a[0, 2] = centre.x - (a[0, 0] + a[0, 1]) * n / 2
        a[1, 2] = centre.y - (a[1, 0] + a[1, 1]) * n / 2
        quad = np.array([(0, 0), (n, 0), (n, n), (0, n)], dtype=np.float64)
        quad_m = quad @ a[:2, :2].T + a[:2, 2]
        quad_px = self._view.to_px(quad_m)
        x0 = max(int(math.floor(quad_px[:, 0].min())) - 1, 0)
        y0 = max(int(math.floor(quad_px[:, 1].min())) - 1, 0)
        x1 = min(int(math.ceil(quad_px[:, 0].max())) + 2, img.shape[1])
        y1 = min(int(math.ceil(quad_px[:, 1].max())) + 2, img.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        # warp at 4x and area-average down: a camera pixel integrates over its area
        k = 4
        shift = np.array([[k, 0, -k * x0], [0, k, -k * y0], [0, 0, 1]], dtype=np.float64)
        g = shift @ self._view.calibration.tank_to_image_h @ a
        big_w, big_h = (x1 - x0) * k, (y1 - y0) * k
        big = cv2.resize(img[y0:y1, x0:x1], (big_w, big_h), interpolation=cv2.INTER_NEAREST)
        cv2.warpPerspective(
            src, g, (big_w, big_h), dst=big, flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )  # fmt: skip
        img[y0:y1, x0:x1] = cv2.resize(big, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)

    # --------------------------------------------------------------------- frames
    def render(
        self,
        box: Pose | None,
        fish: Sequence[Pose | None],
        *,
        hide: Collection[str] = (),
    ) -> np.ndarray:
        """One camera frame (BGR uint8, ``height_px x width_px x 3``).

        Args:
            box: the box's true pose (centre, push heading), or None to leave it out.
            fish: each fish's true pose (head point, heading), or None.
            hide: objects whose markers are covered this frame (``"box"``,
                ``"fish0"``, ``"fish1"``): the body is drawn, the marker is not.
        """
        img = self._background.copy()
        if box is not None:
            if "box" in hide:
                b = self._config.box
                self._poly(img, np.array(rectangle_corners(box, b.length_m, b.width_m)), _BOX_PLAIN)
            else:
                self._draw_box(img, box)
        for i, pose in enumerate(fish):
            if pose is None:
                continue
            if f"fish{i}" in hide:
                self._draw_fish_body_only(img, pose)
            else:
                self._draw_fish(img, i, pose)
        flicker = 1.0 + 0.03 * float(self._rng.standard_normal())
        img = cv2.multiply(img, self._gain, scale=flicker / 128.0)
        pos, neg = self._noise[int(self._rng.integers(len(self._noise)))]
        cv2.add(img, pos, dst=img)
        cv2.subtract(img, neg, dst=img)
        return cv2.GaussianBlur(img, (3, 3), 0.7)

    def _draw_fish_body_only(self, img: np.ndarray, fish: Pose) -> None:
        f = self._config.fish
        outline = [(0.0, 0.0), (-0.08, 0.5 * f.width_m), (-f.length_m, 0.0),
                   (-0.08, -0.5 * f.width_m)]  # fmt: skip
        self._poly(img, np.array([fish.to_world(u, v) for u, v in outline]), _FISH_BODY)


def _marker_with_quiet_zone(
    dictionary: cv2.aruco.Dictionary, marker_id: int, cell: int
) -> np.ndarray:
    """The marker as BGR with a one-cell white margin (ArUco needs contrast around it)."""
    m = cv2.aruco.generateImageMarker(dictionary, marker_id, 6 * cell)
    plate = cv2.copyMakeBorder(m, cell, cell, cell, cell, cv2.BORDER_CONSTANT, value=255)
    plate = np.where(plate > 127, _WHITE[0], 20).astype(np.uint8)
    return cv2.cvtColor(plate, cv2.COLOR_GRAY2BGR)
