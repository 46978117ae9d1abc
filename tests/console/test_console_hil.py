"""The hardware-in-the-loop world in the console (``boxfish console --world hil``), the
refusal of a tank that cannot be opened, and what the header names.

The HIL world is the real chain with the simulator where the tank would be: the
simulator's truth rendered into an overhead image, the real vision code, the
controller, radio frames written to the slave of a real pty, the fish emulator reading
the master and driving the simulator (:class:`hw.hil.HilWorld`). The console builds it
with its default world factory; the tests only keep a reference to the world it built,
to read what the emulator has decoded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import pytest
from conftest import (
    GUARD_S,
    caught_up,
    free_port,
    new_client,
    new_context,
    page_seen,
    snapshot,
    wait_js,
    wait_text,
    wait_until,
)
from test_hwview import CAMERA_READY_JS, CAMERA_TEXTURE_JS, _mask_src

from console import hwview as H
from console.app import Console
from console.cli import main
from console.commands import Pause, Reset, SelectWorld, SetSpeed, Start, Step, StopAll
from console.replay import load_replay
from console.session import Session, default_world_factory
from console.snapshot import RunState, Snapshot, Speed, WorldKind
from console.status import WORLD_KINDS, WORLD_LABELS, status_html, world_options
from core.config import Config
from core.scenarios import paper
from core.tomlfile import write_toml_atomic
from core.world import World
from hw.emulator import open_pty
from hw.gears import STOP_GEARS
from hw.hil import HilWorld
from hw.vision.render import default_corners_px
from trials.episode import run_trial

ROOT = Path(__file__).resolve().parents[2]


def hil_config(port: int = 0) -> Config:
    """The default config in colour mode (so the Camera tab also shows the mask
    preview, an ``<img>`` in the page), on a free loopback port."""
    cfg = Config.default()
    return cfg.replace(
        vision=dataclasses.replace(cfg.vision, mode="colour"),
        console=dataclasses.replace(
            cfg.console,
            port=port or free_port(),
            runs_dir=tempfile.mkdtemp(prefix="boxfish-runs-"),  # not the checkout's runs/
        ),
    )


class Kept:
    """The default world factory, keeping every world it builds (the real ones)."""

    def __init__(self) -> None:
        self.worlds: list[World] = []

    def __call__(self, kind: WorldKind, config: Config, seed: int) -> World:
        world = default_world_factory(kind, config, seed)
        self.worlds.append(world)
        return world

    @property
    def hil(self) -> HilWorld:
        world = self.worlds[-1]
        assert isinstance(world, HilWorld), world
        return world


def fds() -> dict[str, str]:
    """This process's open file descriptors and what each is."""
    out = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            out[fd] = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue  # the listing's own descriptor, closed meanwhile
    return out


def ptys() -> set[str]:
    """This process's descriptors open on a pseudo-terminal (either end)."""
    return {fd for fd, what in fds().items() if what.startswith(("/dev/ptmx", "/dev/pts/"))}


def moved_m(snap: Snapshot, start: Snapshot) -> float:
    """How far the fish that moved most has got from its start [m]."""
    assert snap.truth is not None and start.truth is not None
    return max(math.dist((a.x, a.y), (b.x, b.y)) for a, b in zip(snap.truth[1:], start.truth[1:]))


# ------------------------------------------------------------------- the header


def test_the_header_names_the_world_and_a_replay_its_log() -> None:
    base = Snapshot(
        seq=1, state=RunState.READY, speed=Speed.X10, world_kind="hil", scenario="paper",
        seed=0, time_s=0.0, goal=(2.0, 1.0), observation=None, decision=None, truth=None,
        commands=(), gears=None, actual_speed=(math.nan, math.nan),
    )  # fmt: skip
    hil = status_html(base)
    assert "Hardware in the loop · 10x" in hil and "Simulator" not in hil
    assert "Hardware (tank) · real time" in status_html(dataclasses.replace(base, world_kind="hw"))
    replay = status_html(dataclasses.replace(base, world_kind="sim", replay_of="run<1>.jsonl"))
    assert "Replay of run&lt;1&gt;.jsonl · 10x" in replay and "Simulator" not in replay
    # the World picker: one label per world, in one order
    assert world_options(True) == tuple(WORLD_LABELS[k] for k in WORLD_KINDS)
    assert world_options(False) == (
        "Simulator", "Hardware in the loop (unavailable)", "Hardware (tank) (unavailable)"
    )  # fmt: skip


# ---------------------------------------------------------- the session on HIL


def test_the_session_drives_the_hil_world_like_any_world() -> None:
    """Step, Start at 10x and as fast as possible, Pause, STOP (stop frames over the pty,
    then the simulated fish glide to rest), Reset, and a switch to the simulator and
    back: each closes the world it leaves, pty and capture thread with it."""
    kept = Kept()
    threads0 = set(threading.enumerate())
    fds0 = fds()
    ptys0 = ptys()
    session = Session(hil_config(), world="hil", world_factory=kept)
    session.start()
    try:
        start = snapshot(session, lambda s: s.decision is not None, "the HIL world reset")
        assert start.world_kind == "hil" and start.error is None, start.message
        assert start.camera is not None and start.camera.live and start.camera.frame is not None
        assert set(start.camera.detections) == {"box", "fish0", "fish1"}
        assert start.truth is not None  # the simulator's truth, drawn under the camera's view
        hil = kept.hil
        period = 1.0 / hil.config.control.rate_hz
        # Step: one control period, then the fish are stopped again (frames sent: 2 per tick)
        session.submit(Step())
        snap = snapshot(session, lambda s: s.ticks == 1 and s.state is RunState.PAUSED, "a step")
        assert snap.time_s == pytest.approx(period)
        session.flush()
        assert hil.emulator.stats.gears == (STOP_GEARS, STOP_GEARS)
        # at 10x, then as fast as the chain goes: simulated time, paced by the session
        session.submit(SetSpeed(Speed.X10))
        session.submit(Start())
        snap = snapshot(session, lambda s: s.running and moved_m(s, start) > 0.05, "fish moving")
        session.submit(SetSpeed(Speed.MAX))
        t = snap.time_s
        snap = snapshot(session, lambda s: s.time_s > t + 2.0, "2 s more at max speed")
        assert snap.camera is not None and snap.camera.frame is not None
        assert snap.camera.frame.number > start.camera.frame.number
        assert hil.emulator.stats.malformed == 0
        session.submit(Pause())
        snap = session.flush()
        assert snap.state is RunState.PAUSED
        # STOP while running: stop frames reach the emulator, then the fish glide to rest
        session.submit(Start())
        snapshot(session, lambda s: s.running, "running again")
        wait_until(
            lambda: any(g.speed_gear > 0 for g in hil.emulator.stats.gears),
            "a fish swimming (a speed gear above 0 at the emulator)",
            seen=lambda: hil.emulator.stats.gears,
        )
        frames = hil.emulator.stats.frames
        session.submit(StopAll("test STOP"))
        snap = session.flush()
        assert snap.state is RunState.STOPPED
        stats = hil.emulator.stats
        assert stats.gears == (STOP_GEARS, STOP_GEARS) and stats.frames >= frames + 2
        snap = snapshot(session, lambda s: "fish at rest" in s.message, "the fish at rest")
        assert stats.gears == hil.emulator.stats.gears  # coasting sends nothing
        # Reset: the same seed, the same start
        session.submit(Reset("paper", 0))
        snap = snapshot(session, lambda s: s.time_s == 0.0 and s.ticks == 0, "reset")
        assert snap.truth == start.truth
        # to the simulator and back: the world left is closed (its pty and its thread)
        session.submit(SelectWorld("sim"))
        snap = session.flush()
        assert snap.world_kind == "sim" and snap.camera is not None and not snap.camera.live
        wait_until(
            lambda: not any(t.name == "boxfish-capture" for t in threading.enumerate()),
            "the HIL camera thread ended",
            seen=lambda: [t.name for t in threading.enumerate()],
        )
        assert ptys() <= ptys0, "the HIL world's pty left open"
        session.submit(SelectWorld("hil"))
        snap = session.flush()
        assert snap.world_kind == "hil" and snap.camera is not None and snap.camera.live
        assert kept.hil is not hil
    finally:
        session.close()
    wait_until(lambda: set(threading.enumerate()) <= threads0, "every thread ended",
               seen=lambda: [t.name for t in set(threading.enumerate()) - threads0])  # fmt: skip
    assert fds().keys() <= fds0.keys(), {k: v for k, v in fds().items() if k not in fds0}


# ------------------------------------------------------------------- the browser


@pytest.mark.browser
def test_hil_in_the_browser_live_camera_start_and_stop_frames(browser: Any) -> None:
    """A real console on HIL, a real browser: the Camera tab's image changes while the
    run goes, Start makes the fish swim, STOP ALL FISH puts stop frames on the pty for
    the emulator; closing the console leaves no thread and no descriptor behind."""
    threads0 = set(threading.enumerate())
    fds0 = fds()
    kept = Kept()
    console = Console(hil_config(), world="hil", world_factory=kept)
    ctx = new_context(browser)
    try:
        start = snapshot(
            console.session,
            lambda s: s.decision is not None and s.camera is not None and s.camera.live
            and len(s.camera.detections) == 3,
            "the HIL world reset, the box and both fish detected",
        )  # fmt: skip
        assert start.world_kind == "hil"
        hil = kept.hil

        def load() -> Any:
            page = ctx.new_page()
            page.goto(console.url)
            wait_js(page, CAMERA_READY_JS, "the camera image, the water and the fish in its scene")
            return page

        page, _client = new_client(console, load)
        wait_text(page, "Hardware in the loop · 1x", "the header naming the HIL world")
        assert "Simulator" not in page.locator("body").inner_text()
        page.get_by_role("tab", name="Camera").click()
        wait_text(page, "hardware in the loop: the simulator's rendered frames")
        wait_until(lambda: console.hwview.update_ms, "a camera image sent")
        caught_up(console, page)
        texture0 = wait_js(page, CAMERA_TEXTURE_JS, "a camera frame in the image node",
                           H.CAMERA_IMAGE)  # fmt: skip
        mask0 = wait_until(lambda: _mask_src(page), "the mask preview in the page")
        # Start, from the page
        page.get_by_role("tab", name="Run").click()
        page.get_by_role("button", name="Start", exact=True).click()
        snap = snapshot(
            console.session,
            lambda s: s.running and moved_m(s, start) > 0.05,
            "the fish swimming 5 cm from where they started",
        )
        assert snap.camera is not None and snap.camera.frame is not None
        assert snap.camera.frame.number > start.camera.frame.number  # type: ignore[union-attr]
        # the page's image follows the run: a new texture, a new mask preview
        page.get_by_role("tab", name="Camera").click()
        js = f"""(old) => {{ const t = ({CAMERA_TEXTURE_JS})('{H.CAMERA_IMAGE}');
                             return t && t[1] !== old ? t : null; }}"""
        wait_js(page, js, "a newer camera frame decoded into the image node", texture0[1])
        wait_until(lambda: (src := _mask_src(page)) and src != mask0,
                   "a newer mask preview in the page", seen=lambda: page_seen(page))  # fmt: skip
        wait_text(page, "Detected: box")
        # STOP ALL FISH, from the page: the emulator decodes the stop frames
        wait_until(
            lambda: any(g.speed_gear > 0 for g in hil.emulator.stats.gears),
            "a fish swimming (a speed gear above 0 at the emulator)",
            seen=lambda: hil.emulator.stats.gears,
        )
        frames = hil.emulator.stats.frames
        page.get_by_role("tab", name="Run").click()
        page.get_by_role("button", name="STOP ALL FISH").click()
        snapshot(console.session, lambda s: s.state is RunState.STOPPED, "the fish stopped")
        console.session.flush(GUARD_S)  # the STOP applied: its frames are at the emulator
        stats = hil.emulator.stats
        assert stats.gears == (STOP_GEARS, STOP_GEARS), stats
        assert stats.frames >= frames + 2 and stats.malformed == 0, stats
        page.get_by_role("tab", name="Camera").click()
        wait_js(page, "() => document.body.innerText.includes('Fish stopped: STOP pressed')",
                "the Camera tab saying the fish are stopped")  # fmt: skip
    finally:
        console.close()
        ctx.close()
    wait_until(lambda: set(threading.enumerate()) <= threads0, "every thread ended",
               seen=lambda: [t.name for t in set(threading.enumerate()) - threads0])  # fmt: skip
    left = {k: v for k, v in fds().items() if k not in fds0}
    assert not left, f"descriptors left open: {left}"


@pytest.mark.browser
def test_the_world_picker_offers_hil_and_switches_to_it(browser: Any) -> None:
    kept = Kept()
    ptys0 = ptys()
    console = Console(hil_config(), world="sim", world_factory=kept)
    ctx = new_context(browser)
    try:
        snapshot(console.session, lambda s: s.decision is not None, "the simulator reset")

        def load() -> Any:
            page = ctx.new_page()
            page.goto(console.url)
            wait_js(page, CAMERA_READY_JS, "the camera image, the water and the fish in its scene")
            return page

        page, client = new_client(console, load)
        view = console.panel.view_of(client.client_id)
        assert view is not None and view.controls is not None
        assert tuple(view.controls.world.options) == world_options(True)
        page.locator(f"[id='{view.controls.world._impl.uuid}']").click()  # noqa: SLF001
        page.get_by_role("option", name="Hardware in the loop").click()
        snap = snapshot(
            console.session,
            lambda s: s.world_kind == "hil" and s.camera is not None and s.camera.live,
            "the HIL world picked in the page, its camera live",
        )
        assert snap.error is None and isinstance(kept.worlds[-1], HilWorld)
        wait_text(page, "Hardware in the loop · 1x", "the header naming the HIL world")
        wait_until(lambda: console.hwview.image.visible, "the camera image shown")
        # and back: the HIL world is closed, its pty with it
        page.locator(f"[id='{view.controls.world._impl.uuid}']").click()  # noqa: SLF001
        page.get_by_role("option", name="Simulator").click()
        snapshot(console.session, lambda s: s.world_kind == "sim", "the simulator picked again")
        wait_text(page, "Simulator · 1x", "the header naming the simulator")
        assert ptys() <= ptys0, "the HIL world's pty left open"
    finally:
        ctx.close()
        console.close()


@pytest.mark.browser
def test_a_replay_names_its_log_never_the_simulator(browser: Any, tmp_path: Path) -> None:
    log = tmp_path / "hil-run.jsonl"
    run_trial(Config.default(), paper(), seed=0, time_limit_s=2.0, log_path=log)
    # a header that says where it was recorded (as the console's recordings do)
    header, rest = log.read_text().split("\n", 1)
    log.write_text(json.dumps({**json.loads(header), "world": "hil"}) + "\n" + rest)
    cfg = Config.default()
    cfg = cfg.replace(console=dataclasses.replace(cfg.console, port=free_port()))
    console = Console(cfg, replay=load_replay(log))
    ctx = new_context(browser)
    try:
        page = ctx.new_page()
        page.goto(console.url)
        wait_text(page, "Replay of hil-run.jsonl (recorded on Hardware in the loop)",
                  "the header naming the log and its world")  # fmt: skip
        assert "Simulator" not in page.locator("body").inner_text()
        page.get_by_role("tab", name="Camera").click()
        wait_text(page, "a trial log holds no camera frames")
        assert "Simulator" not in page.locator("body").inner_text()
    finally:
        ctx.close()
        console.close()


# -------------------------------------------------------------- the command line


def _lab(path: Path, **sections: dict[str, Any]) -> str:
    """A lab config file: the camera calibrated, and these sections."""
    corners = [list(c) for c in default_corners_px(1280, 720)]
    write_toml_atomic({"camera": {"corners_px": corners}, **sections}, path)
    return str(path)


def test_the_console_refuses_a_tank_it_cannot_open(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--world hw without the tank is one line naming what is missing and exit 2: the
    console never serves the simulator in its place."""
    master, slave = open_pty()
    try:
        cases = {
            "camera.corners_px is not set": None,
            "cannot open radio port '/dev/ttyBOXFISH-NONE'": _lab(
                tmp_path / "no-port.toml", radio={"port": "/dev/ttyBOXFISH-NONE"}
            ),
            f"cannot open camera source '{tmp_path / 'none.avi'}'": _lab(
                tmp_path / "no-camera.toml", radio={"port": slave}, camera={
                    "source": str(tmp_path / "none.avi"),
                    "corners_px": [list(c) for c in default_corners_px(1280, 720)],
                },
            ),
        }  # fmt: skip
        for missing, config in cases.items():
            port = free_port()
            argv = ["console", "--world", "hw", "--port", str(port)]
            assert main(argv + (["--config", config] if config else [])) == 2, missing
            out, err = capsys.readouterr()
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(
                "boxfish console: --world hw: the tank cannot be opened: "
            ), err
            assert missing in lines[0], (missing, lines)
            assert "Simulator" not in out + err and "http://" not in out, out
            with socket.socket() as s:  # nothing ever listened there
                s.bind(("127.0.0.1", port))
    finally:
        master.close()


def test_console_world_hil_serves_and_shuts_down_cleanly() -> None:
    """``boxfish console --world hil`` from the command line: it serves, and SIGINT stops
    the fish and ends it with status 0."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "console", "--world", "hil", "--port",
         str(free_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        lines = []
        assert proc.stdout is not None
        for line in proc.stdout:  # until it serves (or exits)
            lines.append(line.strip())
            if "Ctrl-C to quit" in line:
                break
        assert any("Ctrl-C to quit" in s for s in lines), lines
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, (lines, out, err)
    assert "boxfish console: stopping the fish and shutting down" in out, out
    assert "Traceback" not in err, err
