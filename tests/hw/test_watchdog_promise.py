"""The watchdog's promise, measured where the bytes arrive: stop frames for every fish
within ``radio.watchdog_s`` (the default, 0.5 s) of a stale camera, a lost fish, the
radio link coming back after it went down, and STOP.

The rig is the tank's own code — the capture thread, the vision, :class:`TankWorld`, the
radio, a real pty — on a simulated clock, as in hardware in the loop: every frame carries
its capture time on that clock, the test waits for the capture thread to have published
each frame and for the pty to have delivered every byte the radio wrote (published state,
never a sleep), and stamps each decoded frame with the clock's time when its bytes came
out of the pty. So the figures are exact and do not depend on how busy the machine is.
"""

from __future__ import annotations

import dataclasses
import os
import queue
import select
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from core.config import Config
from core.geometry import Pose
from core.world import MotionCommand, Scenario
from hw.gears import STOP_GEARS
from hw.radio import DefaultCodec, Radio
from hw.tank import TankWorld
from hw.vision.capture import Capture
from hw.vision.render import TankRenderer, default_corners_px

CFG0 = Config.default()
W = CFG0.radio.watchdog_s
TICK_S = 1.0 / CFG0.control.rate_hz
CAMERA_HZ = CFG0.sim.camera_hz
HANG_S = 30.0
"""Only a guard against a hang (wall clock); nothing here is timed on the wall clock."""
BOX = Pose(1.6, 1.1, 0.4)
FISH = (Pose(0.8, 0.6, 0.3), Pose(2.5, 1.6, -2.0))
GO = [MotionCommand(0.15, 0.1), MotionCommand(0.1, -0.05)]


def test_the_promise_is_the_default_half_second() -> None:
    assert W == 0.5  # the figure the issue promises; the tests below use the default


class Clock:
    """Simulated time [s], moved on by the test."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Camera:
    """A camera source fed by the test: each frame pushed with its capture time."""

    def __init__(self, config: Config) -> None:
        r = TankRenderer(config, rng=np.random.default_rng(0))
        self.images = {
            "all": r.render(BOX, FISH),
            "no fish1": r.render(BOX, FISH, hide={"fish1"}),
        }
        self._q: queue.Queue[tuple[np.ndarray, float]] = queue.Queue()
        self.pushed = 0

    def push(self, which: str, t: float) -> None:
        self.pushed += 1
        self._q.put((self.images[which], t))

    def __call__(self) -> tuple[np.ndarray, float] | None:
        try:
            return self._q.get(timeout=0.05)
        except queue.Empty:
            return None


class Pty:
    """A pty reached through a symlink; every decoded frame stamped with the clock."""

    def __init__(self, link: Path, clock: Clock) -> None:
        self.link = link
        self.clock = clock
        self._dec = DefaultCodec().decoder()
        self.master, self.slave = os.openpty()
        link.symlink_to(os.ttyname(self.slave))
        os.set_blocking(self.master, False)
        self.frames: list[tuple[float, int, bool]] = []
        """(arrival time [s], fish id, is a stop frame) of every frame decoded."""
        self.open = True

    def drain(self, expect: int) -> None:
        """Read until ``expect`` frames have arrived in all (the radio's count)."""
        deadline = time.monotonic() + HANG_S
        while len(self.frames) < expect:
            assert time.monotonic() < deadline, f"{len(self.frames)} of {expect} frames came"
            select.select([self.master], [], [], 0.05)
            try:
                chunk = os.read(self.master, 65536)
            except (BlockingIOError, OSError):
                continue
            for f in self._dec.feed(chunk):
                self.frames.append((self.clock(), f.fish_id, f.gears == STOP_GEARS))

    def unplug(self) -> None:
        os.close(self.master)
        os.close(self.slave)
        self.link.unlink()
        self.open = False

    def close(self) -> None:
        if self.open:
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        self.clock = Clock()
        self.pty = Pty(tmp_path / "radio", self.clock)
        cfg = Config.default()
        self.cfg = dataclasses.replace(
            cfg,
            camera=dataclasses.replace(cfg.camera, corners_px=default_corners_px(1280, 720)),
            radio=dataclasses.replace(cfg.radio, port=str(self.pty.link)),
        ).validate()
        self.camera = Camera(self.cfg)
        self.capture = Capture(self.camera, reconnect_s=0.01).start()
        # the world opens its own radio, on its own clock (as on the tank)
        self.world = TankWorld(
            self.cfg, self.capture, clock=self.clock, sleep=lambda _s: None, guard=False
        )
        self.radio: Radio = self.world._radio  # noqa: SLF001 - its frame count
        self.sent_before = 0
        """Frames the radio had written before the current pty was plugged in."""
        self.view = "all"
        self.camera_on = True
        self.last_frame_s: float | None = None
        self.next_frame_k = 0

    def tick(self) -> None:
        """One control tick at the clock's time: the newest camera frame due (if the
        camera works), observe, act GO, every byte through the pty; then time moves on."""
        t = self.clock()
        k = int(np.floor(t * CAMERA_HZ + 1e-9))
        if self.camera_on and k >= self.next_frame_k:
            self.next_frame_k = k + 1
            self.last_frame_s = k / CAMERA_HZ
            self.camera.push(self.view, self.last_frame_s)
            assert self.capture.wait_for(self.camera.pushed, HANG_S) is not None
        self.world.observe()
        self.world.act(GO)
        self.deliver()
        self.world.advance(TICK_S)
        self.clock.t = round(t + TICK_S, 9)

    def deliver(self) -> None:
        if self.pty.open:
            self.pty.drain(self.radio.frames_sent - self.sent_before)

    def settle(self) -> None:
        self.world.reset(Scenario("tank", BOX, (0.4, 1.8)))
        for _ in range(10):
            self.tick()
        assert self.world.status == "", self.world.status
        assert not self.pty.frames[-1][2], "GO frames before the fault"

    def run_for(self, seconds: float) -> None:
        end = self.clock() + seconds
        while self.clock() < end - 1e-9:
            self.tick()

    def first_stops(self, since_s: float) -> dict[int, float]:
        """Arrival time of the first stop frame for each fish at or after ``since_s``."""
        out: dict[int, float] = {}
        for t, fid, stop in self.pty.frames:
            if t >= since_s - 1e-9 and stop and fid not in out:
                out[fid] = t
        return out

    def go_after(self, t0: float) -> list[float]:
        """Arrival times of GO frames later than ``t0``."""
        return [t for t, _, stop in self.pty.frames if not stop and t > t0 + 1e-9]

    def close(self) -> None:
        self.world.close()
        self.pty.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.close()


def _assert_kept(rig: Rig, fault_s: float, *, until_s: float | None = None) -> None:
    """Both fish had a stop frame within W of ``fault_s``, and no GO frame came later than
    ``fault_s + W`` (up to ``until_s``, when the cause cleared)."""
    stops = rig.first_stops(fault_s)
    ids = set(rig.cfg.radio.fish_ids)
    assert set(stops) == ids, f"stop frames for {sorted(stops)} only"
    for fid, t in stops.items():
        assert t - fault_s <= W + 1e-9, f"fish {fid}: stop {t - fault_s:.3f} s after the fault"
    late = [t for t in rig.go_after(fault_s + W) if until_s is None or t < until_s]
    assert not late, f"GO frames {[round(t - fault_s, 3) for t in late]} s after the fault"


def test_stale_camera_stop_frames_within_the_watchdog_time(rig: Rig) -> None:
    rig.settle()
    rig.camera_on = False  # the camera delivers nothing from now on
    fault_s = rig.last_frame_s  # the newest data there is: its age is the fault's
    assert fault_s is not None
    rig.run_for(1.0)
    assert rig.world.status.startswith("stale observation")
    _assert_kept(rig, fault_s)
    # and not long before the promise: within one tick of it
    assert min(rig.first_stops(fault_s).values()) - fault_s > W - TICK_S - 1.0 / CAMERA_HZ


def test_lost_fish_stop_frames_within_the_watchdog_time(rig: Rig) -> None:
    rig.settle()
    fault_s = rig.last_frame_s  # fish 1 was last seen in this frame
    assert fault_s is not None
    rig.view = "no fish1"
    rig.run_for(1.0)
    assert rig.world.status == "lost: fish 1"
    _assert_kept(rig, fault_s)
    rig.view = "all"
    rig.run_for(0.5)
    assert rig.world.status == "" and not rig.pty.frames[-1][2]  # back to GO


def test_operator_stop_frames_at_once(rig: Rig) -> None:
    rig.settle()
    fault_s = rig.clock()
    rig.world.stop_all("operator pressed STOP")
    rig.deliver()
    stops = rig.first_stops(fault_s)
    assert set(stops) == set(rig.cfg.radio.fish_ids)
    assert all(t == fault_s for t in stops.values())  # written inside stop_all
    rig.run_for(1.0)
    _assert_kept(rig, fault_s)
    rig.world.resume()
    rig.run_for(0.3)
    assert not rig.pty.frames[-1][2]


def test_link_down_then_back_stop_frames_first_within_the_watchdog_time(
    rig: Rig, tmp_path: Path
) -> None:
    rig.settle()
    rig.pty.unplug()  # the adapter is pulled
    rig.run_for(1.5)  # long enough for the reconnect backoff to grow
    assert "radio link down" in rig.world.status
    new = Pty(rig.pty.link, rig.clock)  # plugged back in, under the same name
    rig.pty = new
    rig.sent_before = rig.radio.frames_sent
    back_s = rig.clock()
    rig.run_for(1.0)
    assert rig.world.status == "" and rig.radio.link_up
    frames = new.frames
    n = len(rig.cfg.radio.fish_ids)
    # the first frames on the new link are stops, for every fish ...
    assert frames and all(stop for _, _, stop in frames[: n * rig.cfg.radio.stop_repeat])
    assert {fid for _, fid, _ in frames[:n]} == set(rig.cfg.radio.fish_ids)
    # ... and they came within the watchdog time of the port coming back
    stops = rig.first_stops(back_s)
    assert set(stops) == set(rig.cfg.radio.fish_ids)
    assert all(t - back_s <= W + 1e-9 for t in stops.values()), stops
