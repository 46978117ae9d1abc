"""Vision on rendered camera frames: calibration, detection in both modes, tracking
through a covered marker, capture with reconnect, and the speed budget."""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import threading
import time
import tomllib
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pytest

from core.config import Config, load_config
from core.geometry import Pose, wrap_angle
from hw.radio import HardwareError
from hw.vision.bench import run_vision_benchmark
from hw.vision.calibration import Calibration, CalibrationError, save_calibration, tank_corners_m
from hw.vision.capture import Capture
from hw.vision.detect import BOX, SearchHint, fish_key, make_detector, targets
from hw.vision.render import TankRenderer, TankView, default_corners_px
from hw.vision.tracker import Tracker

CFG = Config.default()
MODES: tuple[Literal["aruco", "colour"], ...] = ("aruco", "colour")


def _cfg(mode: str) -> Config:
    return dataclasses.replace(CFG, vision=dataclasses.replace(CFG.vision, mode=mode))


def _random_layout(rng: np.random.Generator) -> tuple[Pose, list[Pose]]:
    """Box and two fish anywhere in the tank, apart from each other."""
    box = Pose(rng.uniform(0.4, 2.8), rng.uniform(0.4, 1.8), rng.uniform(-math.pi, math.pi))
    fish: list[Pose] = []
    while len(fish) < 2:
        p = Pose(rng.uniform(0.35, 2.85), rng.uniform(0.35, 1.85), rng.uniform(-math.pi, math.pi))
        if math.hypot(p.x - box.x, p.y - box.y) > 0.6 and all(
            math.hypot(p.x - q.x, p.y - q.y) > 0.45 for q in fish
        ):
            fish.append(p)
    return box, fish


# ------------------------------------------------------------------- calibration


def test_homography_round_trip_is_exact() -> None:
    view = TankView.from_config(CFG.camera, CFG.tank)
    cal = view.calibration
    pts = np.random.default_rng(0).uniform((0, 0), (3.2, 2.2), size=(500, 2))
    back = cal.image_to_tank(cal.tank_to_image(pts))
    assert np.max(np.hypot(*(back - pts).T)) < 1e-6
    # and the synthetic camera is really tilted: not a plain scale + offset
    h = cal.tank_to_image_h / cal.tank_to_image_h[2, 2]
    assert abs(h[2, 0]) + abs(h[2, 1]) > 1e-5


def test_round_trip_with_lens_distortion() -> None:
    K = np.array([[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]])
    D = np.array([-0.25, 0.08, 0.001, -0.0005, 0.0])
    corners = np.array(default_corners_px(1280, 720))
    ideal = Calibration.from_points(corners, tank_corners_m(CFG.tank))
    lens = Calibration(ideal.image_to_tank_h, K, D)
    pts = np.random.default_rng(1).uniform((0, 0), (3.2, 2.2), size=(300, 2))
    img = lens.tank_to_image(pts)
    # distortion moves points by pixels near the edges ...
    assert np.max(np.hypot(*(img - ideal.tank_to_image(pts)).T)) > 5.0
    # ... and undistorting the points brings them back
    back = lens.image_to_tank(img)
    assert np.max(np.hypot(*(back - pts).T)) < 1e-6


def test_calibration_from_noisy_clicked_corners_and_extra_points() -> None:
    view = TankView.from_config(CFG.camera, CFG.tank)
    rng = np.random.default_rng(2)
    tank_pts = np.vstack([tank_corners_m(CFG.tank), rng.uniform((0, 0), (3.2, 2.2), (8, 2))])
    clicked = view.to_px(tank_pts) + rng.normal(0, 0.5, (len(tank_pts), 2))  # half-pixel clicks
    cal = Calibration.from_points(clicked, tank_pts)
    assert cal.reprojection_error_m(clicked, tank_pts) < 0.006


def test_calibration_rejects_too_few_or_degenerate_points() -> None:
    with pytest.raises(CalibrationError, match="at least 4"):
        Calibration.from_points([(0, 0), (1, 0), (1, 1)], [(0, 0), (1, 0), (1, 1)])
    with pytest.raises(CalibrationError, match="degenerate"):
        line = [(0, 0), (1, 1), (2, 2), (3, 3)]
        Calibration.from_points(line, line)
    with pytest.raises(CalibrationError, match="boxfish calibrate"):
        Calibration.from_config(dataclasses.replace(CFG.camera, corners_px=()), CFG.tank)


def test_save_calibration_writes_corners_and_keeps_other_tables(tmp_path: Path) -> None:
    path = tmp_path / "lab.toml"
    path.write_text('[radio]\nport = "/dev/ttyACM3"\n\n[camera]\nsource = "2"\n')
    corners = ((100.5, 700.0), (1180.0, 690.0), (1150.0, 20.0), (130.0, 30.0))
    cfg = save_calibration(path, corners)
    raw = tomllib.loads(path.read_text())
    assert raw["radio"] == {"port": "/dev/ttyACM3"}
    assert raw["camera"]["source"] == "2"
    loaded = load_config(path)
    assert loaded.camera.corners_px == corners == cfg.camera.corners_px
    assert loaded.radio.port == "/dev/ttyACM3"
    assert not list(tmp_path.glob(".lab.toml.*"))  # the temporary file is gone


# --------------------------------------------------------------------- detection


@pytest.mark.parametrize("mode", MODES)
def test_detection_accuracy_on_rendered_frames(mode: str) -> None:
    cfg = _cfg(mode)
    rng = np.random.default_rng(10)
    renderer = TankRenderer(cfg, rng=rng)
    det = make_detector(cfg, renderer.view.calibration)
    pos, head = [], []
    for _ in range(30):
        box, fish = _random_layout(rng)
        truth = {BOX: box, fish_key(0): fish[0], fish_key(1): fish[1]}
        img = renderer.render(box, fish)
        full = det.detect(img)
        # tracking windows around a prediction that is a few cm and degrees off
        hints = {
            n: SearchHint(Pose(p.x + 0.03, p.y - 0.02, p.heading + 0.1), CFG.vision.roi_margin_m)
            for n, p in truth.items()
        }
        roi = det.detect(img, hints)
        assert full.full_frame and not roi.full_frame
        for result in (full, roi):
            assert set(result.detections) == set(truth)
            for n, p in truth.items():
                d = result.detections[n]
                assert 0.0 < d.confidence <= 1.0
                pos.append(1000 * math.hypot(d.pose.x - p.x, d.pose.y - p.y))
                head.append(abs(math.degrees(wrap_angle(d.pose.heading - p.heading))))
    assert statistics.median(pos) <= 10.0
    assert statistics.median(head) <= 3.0
    assert max(pos) <= 25.0 and max(head) <= 10.0


def test_nothing_is_detected_in_an_empty_tank() -> None:
    for mode in MODES:
        cfg = _cfg(mode)
        r = TankRenderer(cfg, rng=np.random.default_rng(3))
        empty = r.render(None, [None, None])
        assert make_detector(cfg, r.view.calibration).detect(empty).detections == {}


def test_box_heading_uses_the_front_mark_all_the_way_round() -> None:
    cfg = _cfg("colour")
    r = TankRenderer(cfg, rng=np.random.default_rng(4))
    det = make_detector(cfg, r.view.calibration)
    for deg in range(-180, 180, 15):
        box = Pose(1.6, 1.1, math.radians(deg))
        d = det.detect(r.render(box, [None, None])).detections[BOX]
        assert abs(math.degrees(wrap_angle(d.pose.heading - box.heading))) < 2.0


# ---------------------------------------------------------------------- tracking


@pytest.mark.parametrize("mode", MODES)
def test_marker_covered_for_a_second_is_predicted_then_lost_then_reacquired(mode: str) -> None:
    cfg = _cfg(mode)
    renderer = TankRenderer(cfg, rng=np.random.default_rng(5))
    det = make_detector(cfg, renderer.view.calibration)
    tracker = Tracker(cfg.vision, targets(2))
    hz = 25.0
    box = Pose(1.6, 1.1, 0.3)
    v = 0.12  # fish 0 swims straight along +x [m/s]

    def fish0(t: float) -> Pose:
        return Pose(0.6 + v * t, 0.7, 0.0)

    states = []
    full_frames = []
    for k in range(int(4.0 * hz)):
        t = k / hz
        covered = 1.0 <= t < 2.0
        hide = {"fish0"} if covered else set()
        img = renderer.render(box, [fish0(t), Pose(2.6, 1.6, 2.0)], hide=hide)
        result = det.detect(img, tracker.hints(t))
        full_frames.append(result.full_frame)
        est = tracker.update(t, result.detections)[fish_key(0)]
        assert est is not None
        states.append((t, covered, est))
    lost_after = cfg.vision.lost_after_s
    phases = {"tracking": 0, "predicting": 0, "lost": 0, "reacquired": 0}
    for t, covered, est in states:
        truth = fish0(t)
        err = math.hypot(est.pose.x - truth.x, est.pose.y - truth.y)
        if 0.5 <= t < 1.0:  # tracking: smoothed, with the right velocity
            phases["tracking"] += 1
            assert err < 0.01 and not est.lost
            assert abs(est.velocity[0] - v) < 0.03 and abs(est.velocity[1]) < 0.03
        elif covered and t - 1.0 < lost_after - 0.05:  # predicting through the gap
            phases["predicting"] += 1
            assert not est.lost and 0.0 < est.confidence < 1.0
            assert err < 0.02  # constant velocity keeps it on the fish
        elif covered and t - 1.0 > lost_after + 0.05:
            phases["lost"] += 1
            assert est.lost and est.tracked().lost
            assert est.tracked().confidence == 0.0
        elif t >= 2.2:  # re-acquired by the whole-frame search
            phases["reacquired"] += 1
            assert not est.lost and err < 0.01
    assert min(phases.values()) >= 10, phases
    # whole-frame search ran while fish 0 was lost (and at the start), not while tracking
    lost_frames = [k for k, (_, _, e) in enumerate(states) if e.lost]
    assert lost_frames and all(full_frames[k + 1] for k in lost_frames[:-1])
    assert not any(full_frames[int(0.5 * hz) : int(1.0 * hz)])


def test_tracker_heading_crosses_pi_smoothly() -> None:
    from hw.vision.detect import Detection

    tracker = Tracker(CFG.vision, ("box",))
    w = 0.8  # [rad/s]
    last = None
    for k in range(60):
        t = k / 25
        h = wrap_angle(math.pi - 0.6 + w * t)
        est = tracker.update(t, {"box": Detection("box", Pose(1.0, 1.0, h), 1.0, 0, 0)})["box"]
        assert est is not None
        if k > 10:
            assert abs(wrap_angle(est.pose.heading - h)) < 0.02
            assert abs(est.angular_velocity - w) < 0.1
        last = est
    assert last is not None


# ----------------------------------------------------------------------- capture


def test_capture_keeps_only_the_latest_frame_with_its_time_and_number() -> None:
    n = [0]
    lock = threading.Lock()

    def camera() -> tuple[np.ndarray, float]:
        time.sleep(0.002)
        with lock:
            n[0] += 1
            k = n[0]
        return np.full((4, 4, 3), k % 256, np.uint8), 100.0 + k

    with Capture(camera) as cap:
        first = cap.wait_for(1, 2.0)
        assert first is not None and first.number >= 1
        later = cap.wait_for(first.number + 20, 2.0)
        assert later is not None and later.number >= first.number + 20
        assert later.time_s == 100.0 + later.number  # the source's capture time is kept
        assert later.received_s <= time.monotonic()
        assert not later.image.flags.writeable
        assert cap.status == "running"


def test_capture_reconnects_after_the_source_fails_and_says_so() -> None:
    calls = [0]

    def flaky() -> np.ndarray:
        calls[0] += 1
        if 5 <= calls[0] < 8:
            raise OSError("USB camera unplugged")
        time.sleep(0.001)
        return np.zeros((2, 2, 3), np.uint8)

    cap = Capture(flaky, reconnect_s=0.05).start()
    try:
        statuses = set()
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and (cap.failures < 3 or cap.status != "running"):
            statuses.add(cap.status)
            time.sleep(0.002)
        assert cap.failures == 3
        assert any("unplugged" in s and "reconnecting" in s for s in statuses)
        assert cap.status == "running"
        frame = cap.latest()
        assert frame is not None and frame.number >= 4
    finally:
        cap.close()


def test_capture_from_a_video_file_and_reopens_at_its_end(tmp_path: Path) -> None:
    path = tmp_path / "tank.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 50.0, (64, 48))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for k in range(10):
        w.write(np.full((48, 64, 3), 20 * k, np.uint8))
    w.release()
    cap = Capture(str(path), reconnect_s=0.01).start()
    try:
        frame = cap.wait_for(15, 3.0)  # more frames than the file has: it was reopened
        assert frame is not None and frame.image.shape == (48, 64, 3)
        assert cap.failures >= 1
    finally:
        cap.close()


def test_missing_camera_is_a_hardware_error_naming_it() -> None:
    with pytest.raises(HardwareError, match="no-such-camera.avi"):
        Capture("/nonexistent/no-such-camera.avi").start()


# ------------------------------------------------------------------------- speed


@pytest.mark.parametrize("mode", MODES)
def test_the_vision_benchmark_runs_and_reports(mode: Literal["aruco", "colour"]) -> None:
    # the figures themselves (the tracking budget, the whole-frame search's cost) are
    # `boxfish bench --vision`'s to measure, on a quiet machine: see docs/performance.md
    b = run_vision_benchmark(CFG, mode, frames=20, seed=1)
    assert b.detected_fraction == 1.0
    for v in (b.tracking_ms_median, b.full_frame_ms_median):
        assert math.isfinite(v) and v > 0.0


def test_bench_vision_prints_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    from console.cli import main

    assert main(["bench", "--repeat", "100", "--vision", "--frames", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["control_step_us"] > 0.0 and out["build"]
    assert set(out["vision"]) == {"aruco", "colour"}
    assert out["vision"]["aruco"]["tracking_ms_median"] > 0.0


def test_close_never_releases_the_source_while_the_reader_is_inside_read(monkeypatch) -> None:
    # releasing a cv2.VideoCapture from another thread during read() aborts the process
    inside, leave = threading.Event(), threading.Event()
    events: list[str] = []

    class SlowSource:
        def isOpened(self) -> bool:  # noqa: N802 (cv2's name)
            return True

        def get(self, prop: int) -> float:
            return 0.0

        def read(self) -> tuple[bool, np.ndarray]:
            events.append("read")
            inside.set()
            leave.wait(10.0)
            events.append("read done")
            return True, np.zeros((4, 4, 3), np.uint8)

        def release(self) -> None:
            events.append("release")

    monkeypatch.setattr(Capture, "_open", lambda self: SlowSource())
    cap = Capture("rtsp://slow.example/stream").start()
    reader = cap._thread  # noqa: SLF001 (the test follows the reader thread)
    assert reader is not None and inside.wait(10.0)
    cap.close()  # the read has not returned: close gives up waiting for the reader ...
    assert cap.status == "closed"
    assert "release" not in events  # ... and leaves the release to it
    leave.set()
    reader.join(10.0)
    assert not reader.is_alive()
    assert events.count("release") == 1 and events.index("release") > events.index("read done")
