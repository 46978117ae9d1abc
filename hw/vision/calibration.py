"""Camera calibration: image pixels <-> tank metres by a plane homography.

The tank floor is a plane, so a homography from four or more image <-> tank point pairs
(normally the four tank corners an operator clicks) maps any image point to the tank
frame. When a camera matrix and distortion coefficients are known, lens distortion is
removed from the *points* (``cv2.undistortPoints``) before the homography; whole images
are never undistorted, which would cost a remap per frame.

The result is saved into the config file's ``[camera] corners_px``
(:func:`save_calibration`); the colour thresholds an operator tunes in the console go
into ``[vision]`` (:func:`save_vision`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core.config import (
    CameraConfig,
    Config,
    ConfigError,
    TankConfig,
    VisionConfig,
    config_from_dict,
    config_to_dict,
)
from core.tomlfile import read_toml, write_toml_atomic

__all__ = [
    "Calibration",
    "CalibrationError",
    "VISION_TUNING_KEYS",
    "save_calibration",
    "save_vision",
    "tank_corners_m",
]

# iterate the point undistortion to convergence (the default is a fixed 5 steps)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


class CalibrationError(ValueError):
    """Too few or degenerate calibration points, or no calibration configured."""


def tank_corners_m(tank: TankConfig) -> np.ndarray:
    """Tank corners [m] in the order of ``camera.corners_px``: lower-left, lower-right,
    upper-right, upper-left (counter-clockwise from the origin)."""
    L, W = tank.length_m, tank.width_m
    return np.array([(0.0, 0.0), (L, 0.0), (L, W), (0.0, W)], dtype=np.float64)


def _as_points(pts: Any, name: str) -> np.ndarray:
    a = np.asarray(pts, dtype=np.float64)
    if a.ndim == 1 and a.size == 2:
        a = a.reshape(1, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: expected N x 2 points, got shape {a.shape}")
    return a


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Calibration:
    """Image <-> tank mapping of one camera.

    Attributes:
        image_to_tank_h: 3x3 homography from undistorted image pixels to tank metres.
        camera_matrix: 3x3 intrinsics, or None for an ideal (distortion-free) camera.
        dist_coeffs: OpenCV distortion coefficients (k1 k2 p1 p2 [k3 ...]), or None.
    """

    image_to_tank_h: np.ndarray
    camera_matrix: np.ndarray | None = None
    dist_coeffs: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_to_tank_h", _readonly(self.image_to_tank_h))
        if self.camera_matrix is not None:
            object.__setattr__(self, "camera_matrix", _readonly(self.camera_matrix))
            dist = np.zeros(5) if self.dist_coeffs is None else self.dist_coeffs
            object.__setattr__(self, "dist_coeffs", _readonly(np.ravel(dist)))

    # ------------------------------------------------------------------- building
    @staticmethod
    def from_points(
        image_px: Any,
        tank_m: Any,
        *,
        camera_matrix: Any = None,
        dist_coeffs: Any = None,
    ) -> Calibration:
        """Fit the homography to four or more point pairs (least squares beyond four).

        Args:
            image_px: N x 2 image points [px] (as the camera sees them, distorted).
            tank_m: N x 2 matching tank points [m].
            camera_matrix: optional 3x3 intrinsics; with it, points are undistorted
                before fitting.
            dist_coeffs: optional distortion coefficients (needs ``camera_matrix``).

        Raises:
            CalibrationError: fewer than 4 pairs, or they are degenerate (collinear).
        """
        img = _as_points(image_px, "image_px")
        tank = _as_points(tank_m, "tank_m")
        if len(img) != len(tank):
            raise CalibrationError(f"{len(img)} image points but {len(tank)} tank points")
        if len(img) < 4:
            raise CalibrationError(f"need at least 4 point pairs, got {len(img)}")
        K = None if camera_matrix is None else np.asarray(camera_matrix, dtype=np.float64)
        D = None if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64)
        if K is not None and K.shape != (3, 3):
            raise CalibrationError(f"camera matrix must be 3x3, got {K.shape}")
        ideal = _undistort(img, K, D)
        H, _ = cv2.findHomography(ideal, tank, 0)
        if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-18:
            raise CalibrationError("degenerate calibration points (collinear or repeated)")
        return Calibration(H / H[2, 2], K, D)

    @staticmethod
    def from_config(camera: CameraConfig, tank: TankConfig) -> Calibration:
        """The calibration stored in ``[camera]``: ``corners_px`` are the tank corners
        (lower-left, lower-right, upper-right, upper-left).

        Raises:
            CalibrationError: ``camera.corners_px`` is not set.
        """
        if len(camera.corners_px) < 4:
            raise CalibrationError(
                "camera.corners_px is not set: run `boxfish calibrate` to click the tank corners"
            )
        K = np.array(camera.camera_matrix, dtype=np.float64) if camera.camera_matrix else None
        D = np.array(camera.dist_coeffs, dtype=np.float64) if camera.dist_coeffs else None
        corners = np.array(camera.corners_px[:4], dtype=np.float64)
        return Calibration.from_points(
            corners, tank_corners_m(tank), camera_matrix=K, dist_coeffs=D
        )

    # ----------------------------------------------------------------- transforms
    @property
    def tank_to_image_h(self) -> np.ndarray:
        """3x3 homography from tank metres to undistorted image pixels."""
        return np.linalg.inv(self.image_to_tank_h)

    def image_to_tank(self, image_px: Any) -> np.ndarray:
        """Map image points [px] (distorted, as captured) to tank points [m], N x 2."""
        pts = _undistort(_as_points(image_px, "image_px"), self.camera_matrix, self.dist_coeffs)
        return _apply(self.image_to_tank_h, pts)

    def tank_to_image(self, tank_m: Any) -> np.ndarray:
        """Map tank points [m] to image points [px] (with lens distortion), N x 2."""
        ideal = _apply(self.tank_to_image_h, _as_points(tank_m, "tank_m"))
        K, D = self.camera_matrix, self.dist_coeffs
        if K is None or D is None or not np.any(D):
            return ideal
        # back to normalised rays, then through the lens model
        rays = np.linalg.solve(K, np.column_stack([ideal, np.ones(len(ideal))]).T).T
        projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, D)
        return projected.reshape(-1, 2)

    def px_per_m(self, x_m: float, y_m: float) -> float:
        """Local image scale at a tank point [px/m] (geometric mean of both axes)."""
        p = self.tank_to_image(np.array([(x_m, y_m), (x_m + 0.01, y_m), (x_m, y_m + 0.01)]))
        ex = float(np.hypot(*(p[1] - p[0])))
        ey = float(np.hypot(*(p[2] - p[0])))
        return float(np.sqrt(ex * ey)) / 0.01

    def reprojection_error_m(self, image_px: Any, tank_m: Any) -> float:
        """Largest distance [m] between mapped image points and their tank points."""
        d = self.image_to_tank(image_px) - _as_points(tank_m, "tank_m")
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def _apply(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = pts @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def _undistort(pts: np.ndarray, K: np.ndarray | None, D: np.ndarray | None) -> np.ndarray:
    if K is None or D is None or not np.any(D):
        return pts
    out = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, P=K, criteria=_UNDISTORT_CRITERIA)
    return out.reshape(-1, 2)


def save_calibration(
    path: str | os.PathLike[str],
    corners_px: Sequence[tuple[float, float]],
    *,
    base: Config | None = None,
) -> Config:
    """Write ``corners_px`` into ``[camera]`` of the config file at ``path``, atomically.

    Other tables of an existing file are kept as written; the ``[camera]`` table is
    rewritten whole. The merged file is validated before anything is written.

    Args:
        path: config TOML to update (created if missing).
        corners_px: the tank corners in the image [px]: lower-left, lower-right,
            upper-right, upper-left.
        base: configuration the file overrides (default: the built-in defaults).

    Returns:
        The configuration the file now holds.

    Raises:
        ConfigError: the existing file is malformed or the corners are invalid.
    """
    p = Path(path)
    raw = _read_raw(p)
    camera = dict(raw.get("camera", {}))
    camera["corners_px"] = [[float(u), float(v)] for u, v in corners_px]
    merged = {**raw, "camera": camera}
    config = config_from_dict(merged, base)
    merged["camera"] = config_to_dict(config.camera)
    write_toml_atomic(merged, p)
    return config


VISION_TUNING_KEYS = ("mode", "fish_head_hsv", "fish_tail_hsv", "box_hsv", "box_front_hsv")
"""The ``[vision]`` keys the console's Camera tab tunes and :func:`save_vision` writes."""


def save_vision(
    path: str | os.PathLike[str],
    vision: VisionConfig,
    *,
    keys: Sequence[str] = VISION_TUNING_KEYS,
    base: Config | None = None,
) -> Config:
    """Write ``keys`` of ``vision`` into ``[vision]`` of the config file at ``path``,
    atomically.

    Other keys of ``[vision]`` and other tables are kept as written. The merged file is
    validated before anything is written.

    Args:
        path: config TOML to update (created if missing).
        vision: the vision settings to take the values from.
        keys: which ``[vision]`` keys to write (default: mode and the HSV ranges).
        base: configuration the file overrides (default: the built-in defaults).

    Returns:
        The configuration the file now holds.

    Raises:
        ConfigError: the existing file is malformed, or a key is unknown or bad.
    """
    p = Path(path)
    raw = _read_raw(p)
    values = config_to_dict(vision)
    table = dict(raw.get("vision", {}))
    for k in keys:
        if k not in values:
            raise ConfigError(f"vision.{k}", "unknown key")
        table[k] = values[k]
    merged = {**raw, "vision": table}
    config = config_from_dict(merged, base)
    write_toml_atomic(merged, p)
    return config


def _read_raw(p: Path) -> dict[str, Any]:
    """The config file's tables as written, or none when there is no file yet."""
    return read_toml(p, "config file") if p.exists() else {}
