"""Find the fish and the box in a camera frame and give their tank-frame poses.

Two detectors with one interface, chosen by ``vision.mode``:

- :class:`ArucoMarkerDetector`: ArUco markers (``DICT_4X4_50``; fish 0 -> id 1,
  fish 1 -> id 2, box -> id 10 by default). A marker's four corners are mapped to the
  tank frame, so its centre and heading come out free of perspective; the fish's head
  point lies ``fish_head_offset_m`` ahead of its marker centre.
- :class:`ColourMarkerDetector`: colour marks, HSV ranges from config. Each fish wears
  a head-colour disk and a tail-colour disk (heading = tail -> head); the box is one
  colour with a front mark of another, its outline fitted by a minimum-area rectangle
  in the tank frame and its heading the long axis pointing at the front mark.

Speed: a tracked object is searched only in a small window around its predicted pose
(:class:`SearchHint`); the whole frame is searched only for objects without a hint
(lost, or never seen). Each detection carries a confidence 0-1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from core.config import Config, VisionConfig
from core.geometry import Pose, wrap_angle
from hw.vision.calibration import Calibration
from hw.vision.render import MARKER_DICTIONARY

__all__ = [
    "BOX",
    "ArucoMarkerDetector",
    "ColourMarkerDetector",
    "Detection",
    "DetectionResult",
    "Detector",
    "SearchHint",
    "fish_key",
    "in_hsv_range",
    "make_detector",
    "targets",
]

BOX = "box"
"""Target name of the box; fish are ``fish_key(i)``."""


def fish_key(index: int) -> str:
    """Target name of fish ``index`` (``"fish0"``, ``"fish1"``)."""
    return f"fish{index}"


def targets(fish_count: int = 2) -> tuple[str, ...]:
    """Every target name: the box, then the fish in index order."""
    return (BOX, *(fish_key(i) for i in range(fish_count)))


@dataclass(frozen=True, slots=True)
class Detection:
    """One object found in one frame.

    Attributes:
        target: ``"box"`` or ``"fishN"``.
        pose: tank-frame pose [m, rad]: a fish's head point, the box's centre.
        confidence: 0-1, from how well the mark's size and shape match the config.
        marker_u_px: image column of the mark's centre [px] (for overlays).
        marker_v_px: image row of the mark's centre [px].
    """

    target: str
    pose: Pose
    confidence: float
    marker_u_px: float
    marker_v_px: float


@dataclass(frozen=True, slots=True)
class SearchHint:
    """Where to look for a tracked object: its predicted pose and how far off it may be."""

    pose: Pose
    margin_m: float


@dataclass(frozen=True, slots=True)
class DetectionResult:
    """Everything found in one frame; ``full_frame`` says whether the whole image was
    searched (some object had no hint)."""

    detections: Mapping[str, Detection]
    full_frame: bool


class Detector(Protocol):
    def detect(
        self, image: np.ndarray, hints: Mapping[str, SearchHint] | None = None
    ) -> DetectionResult:
        """Detect every target; a target with a hint is searched only near it."""
        ...


def make_detector(config: Config, calibration: Calibration) -> Detector:
    """The detector ``config.vision.mode`` asks for."""
    if config.vision.mode == "colour":
        return ColourMarkerDetector(config, calibration)
    return ArucoMarkerDetector(config, calibration)


# ------------------------------------------------------------------------ helpers


@dataclass(frozen=True, slots=True)
class _Window:
    x0: int
    y0: int
    x1: int
    y1: int


def _window(
    cal: Calibration, centre: tuple[float, float], radius_m: float, shape: tuple[int, ...]
) -> _Window | None:
    """Image rectangle covering a tank-frame disk, clipped to the image."""
    cx, cy = centre
    ring = np.array(
        [(cx - radius_m, cy - radius_m), (cx + radius_m, cy - radius_m),
         (cx + radius_m, cy + radius_m), (cx - radius_m, cy + radius_m)]
    )  # fmt: skip
    px = cal.tank_to_image(ring)
    h, w = shape[:2]
    x0 = max(int(px[:, 0].min()), 0)
    y0 = max(int(px[:, 1].min()), 0)
    x1 = min(int(math.ceil(px[:, 0].max())) + 1, w)
    y1 = min(int(math.ceil(px[:, 1].max())) + 1, h)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    return _Window(x0, y0, x1, y1)


def _closeness(measured: float, expected: float) -> float:
    """1 when equal, falling linearly to 0 at 50% relative error."""
    if expected <= 0:
        return 0.0
    return max(0.0, 1.0 - 2.0 * abs(measured / expected - 1.0))


# -------------------------------------------------------------------------- ArUco


class ArucoMarkerDetector:
    """ArUco markers on the fish and the box (see the module docstring).

    Args:
        config: vision (ids, marker sides, offsets, ROI margin) and fish count.
        calibration: image <-> tank mapping.
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        v = config.vision
        self._vision = v
        self._cal = calibration
        params = cv2.aruco.DetectorParameters()
        # Sub-pixel corners: ~0.1 px instead of ~0.5 px, needed for the 3 deg heading
        # budget on a ~17 px marker.
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = 3
        # fewer adaptive-threshold passes: markers here are 15-40 px across
        params.adaptiveThreshWinSizeMin = 5
        params.adaptiveThreshWinSizeMax = 15
        params.adaptiveThreshWinSizeStep = 10
        params.minMarkerPerimeterRate = 0.02
        # Bits read from an 8 px/cell warp, ignoring 30% margins per cell: at ~3 px per
        # cell the defaults (4 px, 13%) misread ~1% of frames under noise and blur.
        params.perspectiveRemovePixelPerCell = 8
        params.perspectiveRemoveIgnoredMarginPerCell = 0.3
        self._full = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(MARKER_DICTIONARY), params
        )
        roi_params = cv2.aruco.DetectorParameters()
        for name in (
            "cornerRefinementMethod",
            "cornerRefinementWinSize",
            "adaptiveThreshWinSizeMin",
            "adaptiveThreshWinSizeMax",
            "adaptiveThreshWinSizeStep",
            "perspectiveRemovePixelPerCell",
            "perspectiveRemoveIgnoredMarginPerCell",
        ):
            setattr(roi_params, name, getattr(params, name))
        # in a small window the marker fills a large share of the image
        roi_params.minMarkerPerimeterRate = 0.1
        self._roi = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(MARKER_DICTIONARY), roi_params
        )
        self._ids: dict[int, str] = {v.box_marker_id: BOX}
        for i, mid in enumerate(v.fish_marker_ids):
            self._ids[mid] = fish_key(i)

    def _side_m(self, target: str) -> float:
        return self._vision.box_marker_side_m if target == BOX else self._vision.marker_side_m

    def _offset_m(self, target: str) -> float:
        v = self._vision
        return v.box_centre_offset_m if target == BOX else v.fish_head_offset_m

    def _marker_centre(self, target: str, pose: Pose) -> tuple[float, float]:
        return pose.to_world(-self._offset_m(target), 0.0)

    def detect(
        self, image: np.ndarray, hints: Mapping[str, SearchHint] | None = None
    ) -> DetectionResult:
        hints = hints or {}
        found: dict[str, Detection] = {}
        wanted = set(self._ids.values())
        for target, hint in hints.items():
            if target not in wanted:
                continue
            radius = self._side_m(target) * 0.95 + hint.margin_m  # plate half-diagonal
            win = _window(self._cal, self._marker_centre(target, hint.pose), radius, image.shape)
            if win is None:
                continue
            crop = cv2.cvtColor(image[win.y0 : win.y1, win.x0 : win.x1], cv2.COLOR_BGR2GRAY)
            corners, ids, _ = self._roi.detectMarkers(crop)
            for det in self._convert(corners, ids, (win.x0, win.y0)):
                if det.target == target:
                    found[target] = det
        missing = wanted - set(hints)
        full = bool(missing)
        if full:
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            corners, ids, _ = self._full.detectMarkers(gray)
            for det in self._convert(corners, ids, (0, 0)):
                if det.target in missing:
                    prev = found.get(det.target)
                    if prev is None or det.confidence > prev.confidence:
                        found[det.target] = det
        return DetectionResult(found, full)

    def _convert(
        self, corners: Sequence[np.ndarray], ids: np.ndarray | None, offset: tuple[int, int]
    ) -> list[Detection]:
        if ids is None:
            return []
        out = []
        for c, mid in zip(corners, ids.ravel(), strict=True):
            target = self._ids.get(int(mid))
            if target is None:
                continue
            px = c.reshape(4, 2).astype(np.float64) + offset
            out.append(self._pose(target, px))
        return out

    def _pose(self, target: str, corners_px: np.ndarray) -> Detection:
        # corners: top-left, top-right, bottom-right, bottom-left of the printed marker;
        # its top faces the object's heading and its columns run to the object's right
        q = self._cal.image_to_tank(corners_px)
        right = (q[1] - q[0]) + (q[2] - q[3])
        fwd = (q[0] - q[3]) + (q[1] - q[2])
        # average the two estimates of the forward direction (rows, and columns turned
        # 90 deg counter-clockwise) so one noisy edge counts half
        fx, fy = fwd[0] - right[1], fwd[1] + right[0]
        heading = math.atan2(fy, fx)
        cx, cy = (float(v) for v in q.mean(axis=0))
        off = self._offset_m(target)
        pose = Pose(cx + off * math.cos(heading), cy + off * math.sin(heading), heading)
        side = float(np.mean(np.hypot(*(np.roll(q, -1, axis=0) - q).T)))
        conf = _closeness(side, self._side_m(target))
        u, v = (float(x) for x in corners_px.mean(axis=0))
        return Detection(target, pose, conf, u, v)


# ------------------------------------------------------------------------- colour


def in_hsv_range(hsv: np.ndarray, r: Sequence[int]) -> np.ndarray:
    """``cv2.inRange`` for an (H S V low, H S V high) range; a hue range whose low end
    exceeds its high end wraps through 0 (red). OpenCV's scale: H 0-179, S and V 0-255.

    The detector's masks, and the console's mask preview (one implementation of both)."""
    lo = np.array(r[:3], dtype=np.uint8)
    hi = np.array(r[3:], dtype=np.uint8)
    if lo[0] <= hi[0]:
        return cv2.inRange(hsv, lo, hi)
    a = cv2.inRange(hsv, lo, np.array((179, hi[1], hi[2]), dtype=np.uint8))
    b = cv2.inRange(hsv, np.array((0, lo[1], lo[2]), dtype=np.uint8), hi)
    return cv2.bitwise_or(a, b)


@dataclass(frozen=True, slots=True)
class _Blob:
    u_px: float
    v_px: float
    area_px: float


def _blobs(mask: np.ndarray, offset: tuple[int, int], min_area_px: float) -> list[_Blob]:
    # Outer contours find the blobs (~0.15 ms on a full 1280x720 mask, where
    # connectedComponentsWithStats takes ~3.5 ms); each blob's centroid and area are
    # then the pixel moments inside its bounding box.
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        m = cv2.moments(mask[y : y + h, x : x + w], binaryImage=True)
        area = m["m00"]
        if area >= min_area_px:
            out.append(
                _Blob(m["m10"] / area + x + offset[0], m["m01"] / area + y + offset[1], area)
            )
    return out


class ColourMarkerDetector:
    """Colour marks on the fish and the box (see the module docstring).

    Args:
        config: vision (HSV ranges, disk geometry, ROI margin), box size.
        calibration: image <-> tank mapping.
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        self._vision: VisionConfig = config.vision
        self._box = config.box
        self._cal = calibration
        self._fish_count = len(config.vision.fish_marker_ids)
        # image scale at the tank centre sets the expected blob areas (the tilt changes
        # it by a few percent across the tank; the area checks are loose)
        self._px_per_m = calibration.px_per_m(0.5 * config.tank.length_m, 0.5 * config.tank.width_m)

    # geometry of the marks relative to the pose
    def _fish_mark_centre(self, pose: Pose) -> tuple[float, float]:
        v = self._vision
        return pose.to_world(-v.colour_head_offset_m - 0.5 * v.colour_tail_spacing_m, 0.0)

    def detect(
        self, image: np.ndarray, hints: Mapping[str, SearchHint] | None = None
    ) -> DetectionResult:
        hints = hints or {}
        found: dict[str, Detection] = {}
        v = self._vision
        wanted = targets(self._fish_count)
        missing = [t for t in wanted if t not in hints]
        full_hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV) if missing else image
        for target in wanted:
            hint = hints.get(target)
            if hint is None:
                hsv, off = full_hsv, (0, 0)
            else:
                if target == BOX:
                    centre = hint.pose.xy
                    radius = 0.5 * math.hypot(self._box.length_m, self._box.width_m)
                else:
                    centre = self._fish_mark_centre(hint.pose)
                    radius = 0.5 * v.colour_tail_spacing_m + v.colour_blob_radius_m
                win = _window(self._cal, centre, radius + hint.margin_m, image.shape)
                if win is None:
                    continue
                hsv = cv2.cvtColor(image[win.y0 : win.y1, win.x0 : win.x1], cv2.COLOR_BGR2HSV)
                off = (win.x0, win.y0)
            pred = hint.pose if hint is not None else None
            det = (
                self._detect_box(hsv, off, pred)
                if target == BOX
                else self._detect_fish(int(target[4:]), hsv, off, pred)
            )
            if det is not None:
                found[target] = det
        return DetectionResult(found, bool(missing))

    def _detect_fish(
        self, index: int, hsv: np.ndarray, off: tuple[int, int], pred: Pose | None
    ) -> Detection | None:
        v = self._vision
        r_px = v.colour_blob_radius_m * self._px_per_m
        expected_area = math.pi * r_px * r_px
        min_area = 0.25 * expected_area
        heads = _blobs(in_hsv_range(hsv, v.fish_head_hsv[index]), off, min_area)
        tails = _blobs(in_hsv_range(hsv, v.fish_tail_hsv[index]), off, min_area)
        if not heads or not tails:
            return None
        hp = self._cal.image_to_tank(np.array([(b.u_px, b.v_px) for b in heads]))
        tp = self._cal.image_to_tank(np.array([(b.u_px, b.v_px) for b in tails]))
        best: tuple[float, int, int] | None = None
        for i, h in enumerate(hp):
            for j, t in enumerate(tp):
                d = float(np.hypot(*(h - t)))
                score = _closeness(d, v.colour_tail_spacing_m)
                if score <= 0.0:
                    continue
                if pred is not None:
                    # the head disk nearest the prediction wins among plausible pairs
                    hx, hy = pred.to_world(-v.colour_head_offset_m, 0.0)
                    score /= 1.0 + 10.0 * math.hypot(h[0] - hx, h[1] - hy)
                if best is None or score > best[0]:
                    best = (score, i, j)
        if best is None:
            return None
        _, i, j = best
        h, t = hp[i], tp[j]
        heading = math.atan2(h[1] - t[1], h[0] - t[0])
        off_m = v.colour_head_offset_m
        hx, hy = float(h[0]), float(h[1])
        pose = Pose(hx + off_m * math.cos(heading), hy + off_m * math.sin(heading), heading)
        conf = (
            _closeness(float(np.hypot(*(h - t))), v.colour_tail_spacing_m)
            * min(1.0, _closeness(heads[i].area_px, expected_area) + 0.5)
            * min(1.0, _closeness(tails[j].area_px, expected_area) + 0.5)
        )
        return Detection(fish_key(index), pose, conf, heads[i].u_px, heads[i].v_px)

    def _detect_box(
        self, hsv: np.ndarray, off: tuple[int, int], pred: Pose | None
    ) -> Detection | None:
        v, b = self._vision, self._box
        body = in_hsv_range(hsv, v.box_hsv)
        front = in_hsv_range(hsv, v.box_front_hsv)
        mask = cv2.bitwise_or(body, front)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        expected_px = b.length_m * b.width_m * self._px_per_m**2
        outline = max(contours, key=cv2.contourArea)
        if cv2.contourArea(outline) < 0.3 * expected_px:
            return None
        pts_px = outline.reshape(-1, 2).astype(np.float64) + off
        # fit the rectangle in the tank frame (mm for float32 precision): perspective gone
        pts_mm = (self._cal.image_to_tank(pts_px) * 1000.0).astype(np.float32)
        (cx, cy), (w, h), ang = cv2.minAreaRect(pts_mm)
        cx, cy = cx / 1000.0, cy / 1000.0
        axis = math.radians(ang) if w >= h else math.radians(ang + 90.0)
        length, width = max(w, h) / 1000.0, min(w, h) / 1000.0
        conf = _closeness(length, b.length_m) * _closeness(width, b.width_m)
        marks = _blobs(front, off, 0.02 * expected_px)
        if marks:
            m = max(marks, key=lambda bl: bl.area_px)
            fx, fy = self._cal.image_to_tank(np.array([(m.u_px, m.v_px)]))[0]
            if math.cos(axis) * (fx - cx) + math.sin(axis) * (fy - cy) < 0:
                axis += math.pi
        else:
            # no front mark: the outline alone leaves a 180 deg ambiguity
            conf *= 0.3
            if pred is not None and math.cos(axis - pred.heading) < 0:
                axis += math.pi
        u, vv = (float(x) for x in pts_px.mean(axis=0))
        return Detection(BOX, Pose(float(cx), float(cy), wrap_angle(axis)), conf, u, vv)
