"""Constant-velocity tracking of the fish and the box from per-frame detections.

Each object has a small Kalman filter on ``(x, y, heading)``, each coordinate with its
own rate (a white-noise-acceleration model): it smooths the detections, estimates
velocities, predicts through dropped frames, and declares the object lost after
``vision.lost_after_s`` without a detection. Heading innovations go through
:func:`core.geometry.wrap_angle`, so crossing +-pi is smooth.

The three coordinates are filtered independently with scalar 2x2 covariances: the
coupling terms of a full 6-state filter are negligible at camera rates, and plain
floats keep an update at a few microseconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from core.config import VisionConfig
from core.geometry import Pose, wrap_angle
from core.world import Tracked
from hw.vision.detect import Detection, SearchHint

__all__ = ["ObjectTracker", "TrackEstimate", "Tracker"]


@dataclass(frozen=True, slots=True)
class TrackEstimate:
    """An object's filtered state at one time.

    Attributes:
        pose: filtered (or predicted) pose [m, rad].
        velocity: (vx, vy) [m/s] in the tank frame.
        angular_velocity: [rad/s].
        confidence: 0-1; fades while predicting, 0 once lost.
        age_s: time since the last accepted detection [s].
        lost: no detection for longer than ``lost_after_s``.
    """

    pose: Pose
    velocity: tuple[float, float]
    angular_velocity: float
    confidence: float
    age_s: float
    lost: bool

    def tracked(self) -> Tracked:
        """As the controller sees it (``core.world.Tracked``)."""
        conf = 0.0 if self.lost else self.confidence
        return Tracked(self.pose, conf, self.velocity, self.angular_velocity)


class _Axis:
    """1-D constant-velocity Kalman filter (position, rate)."""

    __slots__ = ("p", "v", "pp", "pv", "vv", "q", "wrap")

    def __init__(self, p: float, q: float, r: float, wrap: bool) -> None:
        self.p, self.v = p, 0.0
        self.pp, self.pv, self.vv = r, 0.0, 1.0  # unknown initial rate
        self.q = q
        self.wrap = wrap

    def predicted(self, dt: float) -> tuple[float, float]:
        p = self.p + self.v * dt
        return (wrap_angle(p) if self.wrap else p), self.v

    def step(self, dt: float, z: float | None, r: float) -> None:
        if dt > 0.0:
            q = self.q
            self.p += self.v * dt
            # P <- F P F' + Q for F = [[1, dt], [0, 1]], Q from white acceleration
            pp = self.pp + 2.0 * dt * self.pv + dt * dt * self.vv + q * dt**3 / 3.0
            pv = self.pv + dt * self.vv + q * dt * dt / 2.0
            self.vv += q * dt
            self.pp, self.pv = pp, pv
        if z is not None:
            y = z - self.p
            if self.wrap:
                y = wrap_angle(y)
            s = self.pp + r
            k0, k1 = self.pp / s, self.pv / s
            self.p += k0 * y
            self.v += k1 * y
            self.pp, self.pv, self.vv = (
                (1.0 - k0) * self.pp,
                (1.0 - k0) * self.pv,
                self.vv - k1 * self.pv,
            )
        if self.wrap:
            self.p = wrap_angle(self.p)


class ObjectTracker:
    """Filter for one object.

    Args:
        config: ``lost_after_s``, the process noise and the ROI margin.
        position_sigma_m: detection position noise at confidence 1 [m].
        heading_sigma_rad: detection heading noise at confidence 1 [rad].
        gate_m: while tracking, detections farther than this from the prediction
            (plus what the object could have moved) are rejected as false matches [m].
        max_speed_m_s: fastest plausible object, for the gate and search margin [m/s].
    """

    def __init__(
        self,
        config: VisionConfig,
        *,
        position_sigma_m: float = 0.003,
        heading_sigma_rad: float = math.radians(1.0),
        gate_m: float = 0.15,
        max_speed_m_s: float = 0.4,
    ) -> None:
        self._cfg = config
        self._r_pos = position_sigma_m**2
        self._r_head = heading_sigma_rad**2
        self._gate_m = gate_m
        self._vmax = max_speed_m_s
        self._axes: tuple[_Axis, _Axis, _Axis] | None = None
        self._time_s = 0.0
        self._seen_s = 0.0
        self._confidence = 0.0
        self._seen_pose = Pose(0.0, 0.0, 0.0)

    @property
    def initialised(self) -> bool:
        return self._axes is not None

    def _start(self, det: Detection, t: float) -> None:
        qa = self._cfg.track_accel_sigma_m_s2**2
        qh = self._cfg.track_turn_accel_sigma_rad_s2**2
        p = det.pose
        self._axes = (
            _Axis(p.x, qa, self._r_pos, False),
            _Axis(p.y, qa, self._r_pos, False),
            _Axis(p.heading, qh, self._r_head, True),
        )
        self._time_s = self._seen_s = t
        self._seen_pose = p
        self._confidence = det.confidence

    def update(self, time_s: float, detection: Detection | None) -> TrackEstimate | None:
        """Advance to ``time_s`` [s] (a frame's capture time) and fold in its detection.

        Returns:
            The estimate after the update, or None if the object was never seen.
        """
        axes = self._axes
        if axes is None or (detection is not None and self._lost_at(time_s)):
            # first sighting, or re-acquired after being lost: start fresh (the old
            # velocity says nothing about where it went while unseen)
            if detection is None:
                return None
            self._start(detection, time_s)
            return self.estimate(time_s)
        dt = max(time_s - self._time_s, 0.0)
        if detection is not None and not self._plausible(detection, dt):
            detection = None
        if detection is None:
            for a in axes:
                a.step(dt, None, 0.0)
        else:
            w = max(detection.confidence, 0.05)  # low confidence = noisier measurement
            p = detection.pose
            axes[0].step(dt, p.x, self._r_pos / w)
            axes[1].step(dt, p.y, self._r_pos / w)
            axes[2].step(dt, p.heading, self._r_head / w)
            self._seen_s = time_s
            self._seen_pose = Pose(axes[0].p, axes[1].p, axes[2].p)
            self._confidence = detection.confidence
        self._time_s = time_s
        return self.estimate(time_s)

    def _lost_at(self, t: float) -> bool:
        return t - self._seen_s > self._cfg.lost_after_s

    def _plausible(self, det: Detection, dt: float) -> bool:
        axes = self._axes
        if axes is None:
            return True
        px, _ = axes[0].predicted(dt)
        py, _ = axes[1].predicted(dt)
        age = dt + (self._time_s - self._seen_s)
        return math.hypot(det.pose.x - px, det.pose.y - py) <= self._gate_m + self._vmax * age

    def estimate(self, time_s: float) -> TrackEstimate | None:
        """Prediction at ``time_s`` [s] (no update), or None if never seen."""
        axes = self._axes
        if axes is None:
            return None
        age = time_s - self._seen_s
        if age > self._cfg.lost_after_s:
            # the pose stays the last one seen: extrapolating an unseen fish is a guess
            return TrackEstimate(self._seen_pose, (0.0, 0.0), 0.0, 0.0, age, True)
        dt = max(time_s - self._time_s, 0.0)
        (x, vx), (y, vy), (h, w) = (a.predicted(dt) for a in axes)
        fade = max(0.0, 1.0 - age / self._cfg.lost_after_s)
        return TrackEstimate(Pose(x, y, h), (vx, vy), w, self._confidence * fade, age, False)

    def hint(self, time_s: float) -> SearchHint | None:
        """Where the detector should look at ``time_s``; None when lost or never seen
        (then it searches the whole frame)."""
        est = self.estimate(time_s)
        if est is None or est.lost:
            return None
        margin = self._cfg.roi_margin_m + self._vmax * est.age_s
        return SearchHint(est.pose, margin)


class Tracker:
    """One :class:`ObjectTracker` per target name (``"box"``, ``"fish0"``, ...)."""

    def __init__(self, config: VisionConfig, names: Sequence[str]) -> None:
        self._names = tuple(names)
        self._trackers = {n: ObjectTracker(config) for n in self._names}

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    def hints(self, time_s: float) -> dict[str, SearchHint]:
        """Search hints for every object that is being tracked."""
        out = {}
        for n, t in self._trackers.items():
            h = t.hint(time_s)
            if h is not None:
                out[n] = h
        return out

    def update(
        self, time_s: float, detections: Mapping[str, Detection]
    ) -> dict[str, TrackEstimate | None]:
        """Fold one frame's detections in; every object is advanced to ``time_s``."""
        return {n: t.update(time_s, detections.get(n)) for n, t in self._trackers.items()}

    def estimates(self, time_s: float) -> dict[str, TrackEstimate | None]:
        return {n: t.estimate(time_s) for n, t in self._trackers.items()}
