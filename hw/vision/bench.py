"""Vision benchmark and accuracy check on rendered frames.

Renders a short sequence of the fish swimming arcs around a drifting box, then runs the
real detector and tracker on it, timing each frame's detection twice: once tracking
(windows around the predictions) and once as a whole-frame search. Used by the tests
and quoted in the notes::

    .venv/bin/python -m hw.vision.bench
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from core.config import Config
from core.geometry import Pose, wrap_angle
from hw.vision.detect import BOX, fish_key, make_detector, targets
from hw.vision.render import TankRenderer
from hw.vision.tracker import Tracker

__all__ = ["VisionBenchmark", "run_vision_benchmark", "scripted_poses"]


@dataclass(frozen=True)
class VisionBenchmark:
    """Timing [ms per 1280x720 frame] and accuracy of one mode."""

    mode: str
    frames: int
    tracking_ms_median: float
    tracking_ms_p99: float
    full_frame_ms_median: float
    position_error_mm_median: float
    position_error_mm_max: float
    heading_error_deg_median: float
    heading_error_deg_max: float
    detected_fraction: float


def scripted_poses(t: float) -> tuple[Pose, tuple[Pose, Pose]]:
    """Box and fish poses at time ``t`` [s]: fish on circles of 0.35 m at ~0.15 m/s."""
    box = Pose(1.6 + 0.05 * math.sin(0.2 * t), 1.1 + 0.03 * t / 10.0, 0.6 + 0.05 * t)
    fish = []
    for i, (cx, cy, ph) in enumerate(((0.8, 1.1, 0.0), (2.5, 1.0, 2.0))):
        w = 0.43 if i == 0 else -0.43  # [rad/s]
        a = ph + w * t
        x, y = cx + 0.35 * math.cos(a), cy + 0.35 * math.sin(a)
        fish.append(Pose(x, y, wrap_angle(a + math.copysign(math.pi / 2, w))))
    return box, (fish[0], fish[1])


def run_vision_benchmark(
    config: Config,
    mode: Literal["aruco", "colour"],
    *,
    frames: int = 100,
    seed: int = 0,
    camera_hz: float = 25.0,
) -> VisionBenchmark:
    """Render ``frames`` frames and time the detector on them in ``mode``."""
    cfg = dataclasses.replace(config, vision=dataclasses.replace(config.vision, mode=mode))
    renderer = TankRenderer(cfg, rng=np.random.default_rng(seed))
    detector = make_detector(cfg, renderer.view.calibration)
    tracker = Tracker(cfg.vision, targets(2))
    images = []
    truths = []
    for k in range(frames):
        box, fish = scripted_poses(k / camera_hz)
        images.append(renderer.render(box, fish))
        truths.append({BOX: box, fish_key(0): fish[0], fish_key(1): fish[1]})
    track_ms: list[float] = []
    full_ms: list[float] = []
    pos_mm: list[float] = []
    head_deg: list[float] = []
    found = 0
    for k, (img, truth) in enumerate(zip(images, truths, strict=True)):
        t = k / camera_hz
        hints = tracker.hints(t)
        t0 = time.perf_counter()
        result = detector.detect(img, hints)
        dt_ms = (time.perf_counter() - t0) * 1e3
        if len(hints) == len(truth):  # every object tracked: a tracking frame
            track_ms.append(dt_ms)
        t0 = time.perf_counter()
        detector.detect(img, None)
        full_ms.append((time.perf_counter() - t0) * 1e3)
        tracker.update(t, result.detections)
        for name, pose in truth.items():
            d = result.detections.get(name)
            if d is None:
                continue
            found += 1
            pos_mm.append(1000.0 * math.hypot(d.pose.x - pose.x, d.pose.y - pose.y))
            head_deg.append(abs(math.degrees(wrap_angle(d.pose.heading - pose.heading))))
    track_sorted = sorted(track_ms) or [math.nan]
    return VisionBenchmark(
        mode=mode,
        frames=frames,
        tracking_ms_median=statistics.median(track_sorted),
        tracking_ms_p99=track_sorted[min(len(track_sorted) - 1, int(0.99 * len(track_sorted)))],
        full_frame_ms_median=statistics.median(full_ms),
        position_error_mm_median=statistics.median(pos_mm) if pos_mm else math.nan,
        position_error_mm_max=max(pos_mm, default=math.nan),
        heading_error_deg_median=statistics.median(head_deg) if head_deg else math.nan,
        heading_error_deg_max=max(head_deg, default=math.nan),
        detected_fraction=found / (3 * frames),
    )


if __name__ == "__main__":  # pragma: no cover
    cfg = Config.default()
    out = [
        dataclasses.asdict(run_vision_benchmark(cfg, m, frames=200)) for m in ("aruco", "colour")
    ]
    print(json.dumps(out, indent=2))
