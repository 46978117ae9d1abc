"""The tank world end to end without a tank: rendered frames through the real capture
thread and vision, commands through the real radio into a real pty; and the watchdog
stopping the fish on a stale camera, a lost fish, an unplugged radio and STOP."""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from core.config import Config
from core.geometry import Pose
from core.world import MotionCommand, Scenario, World
from hw.gears import STOP_GEARS, Gears, to_gears
from hw.radio import DefaultCodec, HardwareError, Radio, RadioFrame
from hw.tank import TankWorld
from hw.vision.capture import Capture
from hw.vision.render import TankRenderer, default_corners_px

WATCHDOG_S = 0.3
TICK_S = 0.05
HANG_S = 30.0
"""Only a guard against a hang. The tank runs on the real clock, and how soon it reacts
on a busy machine is a wall-clock figure, not asserted here (``boxfish trial --hil``
and the radio's tests measure it): these tests wait for the state the tank publishes,
and check that it never acts *before* its limit."""
BOX = Pose(1.6, 1.1, 0.4)
FISH = (Pose(0.8, 0.6, 0.3), Pose(2.5, 1.6, -2.0))
GO = [MotionCommand(0.15, 0.1), MotionCommand(0.1, -0.05)]


def _config() -> Config:
    cfg = Config.default()
    return dataclasses.replace(
        cfg,
        camera=dataclasses.replace(cfg.camera, corners_px=default_corners_px(1280, 720)),
        vision=dataclasses.replace(cfg.vision, lost_after_s=0.3),
        radio=dataclasses.replace(cfg.radio, watchdog_s=WATCHDOG_S, stop_repeat=3),
    ).validate()


class Camera:
    """A rendered camera at ~40 Hz that can be frozen or have a marker covered."""

    def __init__(self, config: Config) -> None:
        self._renderer = TankRenderer(config, rng=np.random.default_rng(0))
        self._lock = threading.Lock()
        self._frozen = False
        self._hide: set[str] = set()

    def set(self, *, frozen: bool | None = None, hide: set[str] | None = None) -> None:
        with self._lock:
            if frozen is not None:
                self._frozen = frozen
            if hide is not None:
                self._hide = set(hide)

    def __call__(self) -> np.ndarray | None:
        time.sleep(0.025)
        with self._lock:
            frozen, hide = self._frozen, set(self._hide)
        if frozen:
            return None  # the camera delivers nothing (cable pulled, driver hung)
        return self._renderer.render(BOX, FISH, hide=hide)


class Pty:
    """A pty pair whose slave is reached through a symlink (like /dev/serial/by-id)."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self._dec = DefaultCodec().decoder()
        self.master, self.slave = os.openpty()
        link.symlink_to(os.ttyname(self.slave))
        os.set_blocking(self.master, False)

    def read(self) -> list[RadioFrame]:
        out = []
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except (BlockingIOError, OSError):
                break
            if not chunk:
                break
            out.extend(self._dec.feed(chunk))
        return out

    def unplug(self) -> None:
        os.close(self.master)
        os.close(self.slave)
        self.link.unlink()

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[TankWorld, Camera, Pty, Config]]:
    cfg = _config()
    pty = Pty(tmp_path / "radio")
    cfg = dataclasses.replace(cfg, radio=dataclasses.replace(cfg.radio, port=str(pty.link)))
    camera = Camera(cfg)
    cap = Capture(camera).start()
    radio = Radio(cfg.radio, backoff_s=(0.02, 0.1)).open()
    world = TankWorld(cfg, cap, radio)
    try:
        yield world, camera, pty, cfg
    finally:
        world.close()
        pty.close()


def _run_until(
    world: TankWorld, pty: Pty, cond: Callable[[list[RadioFrame]], bool], timeout_s: float = HANG_S
) -> tuple[float, list[RadioFrame]]:
    """Tick the world (observe, act GO, advance) until ``cond`` holds on the frames of a
    tick; return the elapsed time and those frames."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        world.observe()
        world.act(GO)
        frames = pty.read()
        if cond(frames):
            return time.monotonic() - t0, frames
        world.advance(TICK_S)
    raise AssertionError(f"condition not met in {timeout_s} s; status {world.health}")


def _is_go(frames: list[RadioFrame], cfg: Config) -> bool:
    want = [to_gears(c, cfg.fish) for c in GO]
    return len(frames) == 2 and [f.gears for f in frames] == want


def _all_stop(frames: list[RadioFrame]) -> bool:
    return bool(frames) and all(f.gears == STOP_GEARS for f in frames)


def _settle(world: TankWorld, pty: Pty, cfg: Config) -> None:
    world.reset(Scenario("tank", BOX, (0.4, 1.8)))
    _run_until(world, pty, lambda fr: _is_go(fr, cfg))


# ------------------------------------------------------------------------ tests


def test_tank_world_is_a_world_and_sees_the_rendered_tank(rig) -> None:
    world, _, pty, cfg = rig
    as_world: World = world  # pyright checks the protocol statically ...
    assert isinstance(as_world, World)  # ... and runtime_checkable at run time
    _settle(world, pty, cfg)
    obs = world.observe()
    assert obs.box is not None and obs.frame > 0
    assert obs.goal == (0.4, 1.8)
    assert math.hypot(obs.box.pose.x - BOX.x, obs.box.pose.y - BOX.y) < 0.01
    for tr, truth in zip(obs.fish, FISH, strict=True):
        assert tr is not None and not tr.lost
        assert math.hypot(tr.pose.x - truth.x, tr.pose.y - truth.y) < 0.01
    assert world.status == ""
    h = world.health
    # measured (inside the watchdog: a later frame would have stopped the fish, and the
    # status says none did); their size is `boxfish trial --hil`'s and `bench
    # --vision`'s to report, not a timed test's
    assert h.camera == "running" and h.link == "up"
    assert 0.0 < h.vision_ms and 0.0 < h.frame_to_radio_ms


def test_a_stale_camera_stops_the_fish_after_the_watchdog_time(rig) -> None:
    world, camera, pty, cfg = rig
    _settle(world, pty, cfg)
    camera.set(frozen=True)
    elapsed, frames = _run_until(world, pty, _all_stop)
    # the newest frame may be up to one camera period old when the camera freezes
    assert elapsed >= WATCHDOG_S - 2 * TICK_S  # not before the watchdog's time
    assert world.status.startswith("stale observation")
    assert len(frames) == 2 * cfg.radio.stop_repeat  # the burst
    camera.set(frozen=False)
    _run_until(world, pty, lambda fr: _is_go(fr, cfg))
    assert world.status == ""


def test_lost_fish_stops_every_fish(rig) -> None:
    world, camera, pty, cfg = rig
    _settle(world, pty, cfg)
    camera.set(hide={"fish1"})
    elapsed, _ = _run_until(world, pty, _all_stop)
    assert elapsed >= cfg.vision.lost_after_s - 3 * TICK_S  # not before it is lost
    assert world.status == "lost: fish 1"
    camera.set(hide=set())
    _run_until(world, pty, lambda fr: _is_go(fr, cfg))


def test_operator_stop_sends_stop_frames_at_once_and_holds(rig) -> None:
    world, _, pty, cfg = rig
    _settle(world, pty, cfg)
    world.stop_all("operator pressed STOP")
    frames = pty.read()  # written inside stop_all, before any tick
    assert len(frames) == 2 * cfg.radio.stop_repeat and _all_stop(frames)
    for _ in range(5):
        world.observe()
        world.act(GO)
        assert _all_stop(pty.read())
        world.advance(TICK_S)
    assert world.status == "operator pressed STOP"
    world.resume()
    _run_until(world, pty, lambda fr: _is_go(fr, cfg))


def test_unplugged_radio_reconnects_and_sends_stop_first(rig, tmp_path: Path) -> None:
    world, _, pty, cfg = rig
    _settle(world, pty, cfg)
    pty.unplug()  # the pty closes under the radio
    t0 = time.monotonic()
    while "radio link down" not in world.status:
        assert time.monotonic() - t0 < HANG_S, "the link never went down"
        world.observe()
        world.act(GO)
        world.advance(TICK_S)
    assert str(pty.link) in world.status
    assert world.health.link != "up"
    new = Pty(pty.link)  # plugged back in, under the same name
    try:
        # the first frames after the reconnection are stop frames
        _elapsed, frames = _run_until(world, new, bool)
        assert [f.gears for f in frames[: 2 * cfg.radio.stop_repeat]] == [STOP_GEARS] * 6
        _run_until(world, new, lambda fr: _is_go(fr, cfg))
        assert world.status == "" and world.health.link == "up"
    finally:
        new.close()


def test_guard_stops_the_fish_when_the_control_loop_stalls(rig) -> None:
    world, _, pty, cfg = rig
    _settle(world, pty, cfg)
    t0 = time.monotonic()
    frames: list[RadioFrame] = []
    while not frames:
        # how soon after the limit the guard acts is a wall-clock figure, not asserted
        # here (a loaded machine delays the guard thread); that it acts at all, and never
        # before the limit, is
        assert time.monotonic() - t0 < HANG_S, "the guard never stopped the fish"
        time.sleep(0.01)
        frames = pty.read()
    assert time.monotonic() - t0 >= WATCHDOG_S - 0.05  # not before the limit
    assert _all_stop(frames) and world.status == "control loop stalled"


# ------------------------------------------------------------ missing hardware


def test_missing_port_camera_and_calibration_are_clear_errors(tmp_path: Path) -> None:
    cfg = _config()
    bad_port = dataclasses.replace(cfg, radio=dataclasses.replace(cfg.radio, port="/dev/nope9"))
    with pytest.raises(HardwareError, match="/dev/nope9"):
        TankWorld(bad_port, capture=Capture(lambda: None))
    m, s = os.openpty()
    try:
        port = os.ttyname(s)
        bad_cam = dataclasses.replace(
            cfg,
            camera=dataclasses.replace(cfg.camera, source=str(tmp_path / "nocam.mp4")),
            radio=dataclasses.replace(cfg.radio, port=port),
        )
        with pytest.raises(HardwareError, match="nocam.mp4"):
            TankWorld(bad_cam, guard=False)
        uncal = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, corners_px=()))
        with pytest.raises(HardwareError, match="boxfish calibrate"):
            TankWorld(uncal, capture=Capture(lambda: None), radio=Radio(cfg.radio))
    finally:
        os.close(m)
        os.close(s)


def test_act_checks_the_command_count(rig) -> None:
    world, _, _, _ = rig
    with pytest.raises(ValueError, match="2 commands"):
        world.act([MotionCommand(0.1, 0.0)])


def test_gears_reach_the_pty_exactly(rig) -> None:
    world, _, pty, cfg = rig
    _settle(world, pty, cfg)
    cmds = [MotionCommand(0.3, 0.5), MotionCommand(0.0, -0.2)]
    world.act(cmds)
    got = pty.read()
    assert [f.gears for f in got] == [to_gears(c, cfg.fish) for c in cmds]
    assert got[0].gears.turn_mode == 1 and got[1].gears == Gears(0, 12, 0)
