"""The fish emulator on a real pty, the hardware commands, and hardware-in-the-loop
trials through the whole chain (renderer -> vision -> controller -> radio -> pty ->
emulator -> simulator)."""

from __future__ import annotations

import argparse
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.config import Config, load_config
from core.scenarios import paper
from core.world import MotionCommand, World
from hw.emulator import FishEmulator, open_pty
from hw.gears import STOP_GEARS, Gears, steady_values, to_gears
from hw.hil import HilWorld
from hw.radio import DefaultCodec, Radio
from hw.sim.world import SimWorld
from hw.vision.render import default_corners_px
from trials.hil import run_hil_trial

CFG = Config.default()
ROOT = Path(__file__).resolve().parents[2]


def _radio_on(path: str) -> Radio:
    return Radio(CFG.radio.__class__(port=path)).open()


# ---------------------------------------------------------------------- emulator


def test_every_gear_the_radio_can_send_reaches_the_simulated_fish_exactly() -> None:
    # SimWorld takes motion commands; the emulator passes each gear's steady values,
    # which to_gears maps back. That is exact on everything to_gears emits (what the
    # radio sends). A sharp-mode gear whose rate a normal gear also reaches (to_gears
    # never emits one) arrives as that normal gear.
    sim = SimWorld(CFG, seed=0)
    sim.reset(paper())
    master, _ = open_pty()
    emu = FishEmulator(CFG, sim, master)
    emitted = {
        to_gears(MotionCommand(*steady_values(Gears(s, d, m), CFG.fish)), CFG.fish)
        for s in range(16)
        for d in range(15)
        for m in range(2)
    }
    assert any(g.turn_mode == 1 for g in emitted)
    codec = DefaultCodec()
    try:
        for k, g in enumerate(sorted(emitted, key=lambda g: (g.speed_gear, g.direction_gear))):
            emu.apply(codec.decoder().feed(codec.encode(0, g, k) + codec.encode(1, g, k)))
            assert sim.gears == (g, g)
    finally:
        master.close()


def test_emulator_drives_the_simulated_fish_from_pty_frames() -> None:
    master, slave_path = open_pty()
    sim = SimWorld(CFG, seed=0)
    sim.reset(paper())
    emu = FishEmulator(CFG, sim, master)
    radio = _radio_on(slave_path)
    try:
        radio.send([Gears(9, 3, 0), Gears(4, 14, 1)])
        frames = emu.poll()
        assert [f.gears for f in frames] == [Gears(9, 3, 0), Gears(4, 14, 1)]
        assert sim.gears == (Gears(9, 3, 0), Gears(4, 14, 1))  # exactly those gears
        start = sim.truth().fish_poses
        sim.advance(2.0)
        moved = [a.distance_to(*b.xy) for a, b in zip(start, sim.truth().fish_poses, strict=True)]
        assert moved[0] > 0.2 and moved[1] > 0.05  # gear 9 ~0.2 m/s, gear 4 ~0.09 m/s
        # garbage on the line and a damaged frame are counted and ignored
        good = DefaultCodec().encode(1, Gears(2, 7, 0), 1)
        bad = bytearray(DefaultCodec().encode(0, Gears(15, 0, 1), 1))
        bad[5] ^= 0x04
        radio.port.write(b"\x00\x13noise\xaa" + bytes(bad) + good)
        emu.poll()
        s = emu.stats
        assert s.malformed == 1 and s.skipped_bytes > 0
        assert sim.gears == (Gears(9, 3, 0), Gears(2, 7, 0))
        # a stop burst reaches both fish; frames 255 address all of them
        radio.stop_all("test")
        emu.poll()
        assert sim.gears == (STOP_GEARS, STOP_GEARS)
        radio.port.write(DefaultCodec().encode(255, Gears(5, 7, 0), 9))
        emu.poll()
        assert sim.gears == (Gears(5, 7, 0), Gears(5, 7, 0))
    finally:
        radio.close()
        master.close()


def test_emulator_counts_missed_sequence_numbers() -> None:
    master, slave_path = open_pty()
    sim = SimWorld(CFG, seed=0)
    sim.reset(paper())
    emu = FishEmulator(CFG, sim, master)
    radio = _radio_on(slave_path)
    codec = DefaultCodec()
    try:
        for seq in (250, 251, 254, 3):  # 2 missed, then 4 missed across the wrap
            radio.port.write(codec.encode(0, Gears(3, 7, 0), seq))
        emu.poll()
        assert emu.stats.missed == (6, 0)
        radio.port.write(codec.encode(42, Gears(3, 7, 0), 0))  # not one of our fish
        emu.poll()
        assert emu.stats.unknown_fish == 1
    finally:
        radio.close()
        master.close()


GUARD_S = 60.0
"""How long a test waits for a state the emulator publishes before failing."""


class _Lines:
    """A child's stdout lines, read by a thread, so a wait for the next one is bounded
    (``readline`` on a silent child would block forever)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        self.seen: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self._queue.put(line)
        self._queue.put("")  # the end: the process closed its stdout

    def until(self, what: str, test) -> str:
        """The first new line for which ``test(line)`` holds."""
        deadline = time.monotonic() + GUARD_S
        while True:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"no {what} within {GUARD_S} s; seen {self.seen[-3:]}"
                ) from None
            assert line, f"the emulator ended before {what}; it printed {self.seen[-3:]}"
            self.seen.append(line)
            if test(line):
                return line

    def rest(self) -> str:
        """Everything after the lines read so far, once the process has ended."""
        self._thread.join(GUARD_S)
        out = []
        while not self._queue.empty():
            out.append(self._queue.get())
        return "".join(out)


def _emulator(*prefix: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*prefix, sys.executable, "-m", "console.cli", "emulate-fish", "--port", "pty"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _stop(proc: subprocess.Popen[str], sig: int) -> None:
    """Send ``sig`` and wait for the emulator to end by itself, with exit status 0."""
    proc.send_signal(sig)
    proc.wait(timeout=GUARD_S)  # stdout is the reader thread's
    assert proc.stderr is not None
    assert proc.returncode == 0, proc.stderr.read()


def test_emulate_fish_command_on_a_new_pty() -> None:
    proc = _emulator()
    try:
        lines = _Lines(proc)
        line = lines.until("the listening line", lambda s: True)
        assert line.startswith("emulated fish listening on /dev/pts/"), line
        radio = _radio_on(line.split()[4])
        for _ in range(20):
            radio.send([Gears(8, 7, 0), Gears(8, 7, 0)])
            time.sleep(0.06)  # the radio's pace, not a wait
        radio.port.write(b"\xaa\x55\x00\x01\x02\x03\x04\x05")  # bad checksum
        # the emulator's status lines publish what it has seen
        lines.until("a status line counting the malformed frame", lambda s: "malformed 1" in s)
        radio.close()
        _stop(proc, signal.SIGINT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "gears 8/7/0" in "".join(lines.seen)
    assert "stopped: 40 frames, 1 malformed" in lines.rest()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_emulate_fish_stops_on_a_signal_even_started_with_sigint_ignored(sig) -> None:
    # a job a script starts in the background inherits SIGINT ignored (an ignored
    # signal stays ignored across exec), so Python's own KeyboardInterrupt is never
    # raised there; the emulator installs its handlers itself
    proc = _emulator("sh", "-c", "trap '' INT; exec \"$@\"", "sh")
    try:
        lines = _Lines(proc)
        lines.until("the listening line", lambda s: s.startswith("emulated fish listening"))
        lines.until("a status line (serving)", lambda s: s.startswith("t="))
        _stop(proc, sig)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "stopped: 0 frames" in lines.rest()


def test_emulate_fish_missing_port_is_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "console.cli", "emulate-fish", "--port", "/dev/ttyNOPE7"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert "/dev/ttyNOPE7" in proc.stderr and "Traceback" not in proc.stderr


# --------------------------------------------------------------------- calibrate


def test_calibrate_writes_corners_into_the_config(tmp_path: Path) -> None:
    from console.cmd_hw import run_calibrate

    out = tmp_path / "lab.toml"
    out.write_text('[radio]\nport = "/dev/ttyUSB1"\n')
    corners = default_corners_px(1280, 720)
    text = ";".join(f"{u},{v}" for u, v in corners)
    args = argparse.Namespace(
        config=None, preset=None, source=None, out=str(out), corners=text, host="", port=0
    )
    assert run_calibrate(args) == 0
    cfg = load_config(out)
    assert cfg.camera.corners_px == corners
    assert tomllib.loads(out.read_text())["radio"]["port"] == "/dev/ttyUSB1"
    args.corners = "1,2;3,4;5,6"
    assert run_calibrate(args) == 2  # too few corners: a message, not a traceback


PAGE_GUARD_MS = 60_000
"""Hang guard of the calibration page's waits [ms]: each returns when the page shows
what it waits for; only a page that never does runs into it."""
FRAME_CLICKS_JS = """([local, clicks]) => {
  // how far (page px) the page's camera puts each image point from where the test will
  // click it: the image lies in the /frame node's plane, centred, 100 px per unit
  const m = window.__viserMutable;
  const cam = m?.camera, frame = m?.nodeRefFromName?.['/frame'], canvas = m?.canvas;
  if (!cam || !frame || !canvas) return null;
  frame.updateWorldMatrix(true, false);
  const r = canvas.getBoundingClientRect();
  let worst = 0;
  for (let k = 0; k < local.length; k++) {
    const v = frame.localToWorld(cam.position.clone().set(local[k][0], local[k][1], 0));
    v.project(cam);
    const x = r.left + (v.x + 1) / 2 * r.width, y = r.top + (1 - v.y) / 2 * r.height;
    worst = Math.max(worst, Math.hypot(x - clicks[k][0], y - clicks[k][1]));
  }
  return worst;
}"""


@pytest.mark.browser
def test_calibrate_by_clicking_the_corners_in_a_browser(tmp_path: Path) -> None:
    if not os.path.exists("/usr/bin/chromium"):
        pytest.skip("Debian chromium not installed (make test installs it)")
    from playwright.sync_api import sync_playwright

    # a camera: a video file of the rendered tank
    from core.geometry import Pose
    from hw.vision.render import TankRenderer

    renderer = TankRenderer(CFG, rng=np.random.default_rng(0))
    frame = renderer.render(Pose(1.6, 1.1, 0.0), [None, None])
    video = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (1280, 720))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for _ in range(5):
        w.write(frame)
    w.release()
    out = tmp_path / "lab.toml"
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "calibrate", "--source", str(video)]
        + ["--out", str(out), "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = ""
        while "click the tank" not in line:  # viser prints its banner first
            line = proc.stdout.readline()
            assert line, "calibrate exited early"
        assert f"http://127.0.0.1:{port}" in line, line
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path="/usr/bin/chromium", headless=True, args=["--no-sandbox"]
            )
            # tall enough that the picture's top lies below the panel and the notices
            page = browser.new_page(viewport={"width": 800, "height": 900})
            page.set_default_timeout(PAGE_GUARD_MS)  # its clicks wait within the guard too
            page.goto(f"http://127.0.0.1:{port}")
            page.wait_for_function(
                "() => !!(window.__viserMutable?.nodeRefFromName?.['/frame'])",
                timeout=PAGE_GUARD_MS,
            )
            page.get_by_text("(0/4 done)").wait_for(timeout=PAGE_GUARD_MS)
            # the camera set on connect shows 1.68 image px per screen px, centred on the
            # image: wait until the page's camera puts the corners where they will be clicked
            scale = 1.05 * 0.5 * max(720, 1280 / (800 / 900)) / 450
            corners = default_corners_px(1280, 720)
            clicks = [(400 + (u - 640) / scale, 450 + (v - 360) / scale) for u, v in corners]
            local = [((u - 640) / 100.0, (360 - v) / 100.0) for u, v in corners]
            try:
                page.wait_for_function(
                    f"(a) => {{ const e = ({FRAME_CLICKS_JS})(a); return e !== null && e < 1.5; }}",
                    arg=[local, clicks],
                    timeout=PAGE_GUARD_MS,
                    polling=50,
                )
            except Exception as e:  # say what the page's camera does instead
                worst = page.evaluate(FRAME_CLICKS_JS, [local, clicks])
                raise AssertionError(
                    f"the page's camera never put the corners where they are clicked "
                    f"(worst {worst} px off)"
                ) from e
            for k, (u, v) in enumerate(clicks):
                page.mouse.click(u, v)
                page.get_by_text(f"({k + 1}/4 done)" if k < 3 else "press Save").wait_for(
                    timeout=PAGE_GUARD_MS
                )
            page.get_by_role("button", name="Save").click()
            proc.wait(timeout=PAGE_GUARD_MS / 1000)
            browser.close()
        out_text, err = proc.communicate(timeout=PAGE_GUARD_MS / 1000)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "wrote [camera] corners_px" in out_text
    got = np.array(load_config(out).camera.corners_px)
    want = np.array(default_corners_px(1280, 720))
    assert np.max(np.abs(got - want)) < 3.0  # within a couple of pixels of the true corners
    assert (tmp_path / "lab.calibrate.png").exists()


# --------------------------------------------------------------------------- HIL


def test_hil_world_is_a_world_and_the_chain_is_faithful() -> None:
    world = HilWorld(CFG, seed=3)
    try:
        as_world: World = world
        assert isinstance(as_world, World)
    finally:
        world.close()
    r = run_hil_trial(CFG, paper(), 3, time_limit_s=8.0)
    j = r.to_json()
    ticks = round(8.0 * CFG.control.rate_hz)
    assert j["hil"] is True and j["time_s"] == pytest.approx(8.0)
    assert j["malformed_frames"] == 0
    assert j["radio_frames"] >= 2 * ticks  # one frame per fish per tick
    assert j["camera_frames"] == ticks + 1
    assert j["vision_error_mm"] <= 10.0
    assert j["vision_heading_error_deg"] <= 3.0
    # the latency's size is a benchmark figure (`boxfish trial --hil`, docs/performance.md)
    assert 0.0 < j["frame_to_radio_ms"]["p50"] <= j["frame_to_radio_ms"]["p99"]
    assert j["box_path_m"] >= 0.0 and set(j["situation_counts"]) >= {"FP", "NFP"}


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["aruco", "colour"])
def test_hil_paper_trial_reaches_the_goal(mode: str) -> None:
    r = run_hil_trial(CFG, paper(), 0, mode=mode)  # type: ignore[arg-type]
    j = r.to_json()
    # the chain's own figures hold whatever the controller does
    assert j["vision_error_mm"] <= 10.0 and j["vision_heading_error_deg"] <= 3.0
    assert j["malformed_frames"] == 0
    # the latency budget (p99 <= 10 ms) is measured by `boxfish trial --hil` on a quiet
    # machine (docs/performance.md), not asserted here
    assert 0.0 < j["frame_to_radio_ms"]["p50"] <= j["frame_to_radio_ms"]["p99"]
    assert j["radio_frames"] >= 2 * round(j["time_s"] * CFG.control.rate_hz) - 2
    assert r.success, j
    assert j["time_s"] < 90.0  # about 31 s, as in plain simulation


def test_hil_figures_do_not_leak_descriptors() -> None:
    before = len(os.listdir("/proc/self/fd"))
    for _ in range(3):
        run_hil_trial(CFG, paper(), 1, time_limit_s=0.5)
    assert len(os.listdir("/proc/self/fd")) <= before + 2
