"""The console's hardware mode, without hardware: real frames through the real vision code.

The lab here is a config file like a real one: ``[camera] source`` is a video of frames
the overhead-camera renderer drew (the paper scenario, colour marks), ``[radio] port``
the slave of a real pseudo-terminal, and the corners a little off (as before anyone
calibrated carefully). The console opens it with the default world factory, exactly as
``boxfish console --world hw --config lab.toml`` does, and listens beyond loopback
(127.0.0.2): the operator's browser unlocks with the passphrase, a visitor's does not.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from conftest import (
    GUARD_S,
    caught_up,
    close_notifications,
    free_port,
    new_client,
    new_context,
    page_seen,
    sent_through,
    snapshot,
    unlock,
    wait_js,
    wait_text,
    wait_until,
    world_to_page,
)

from console import hwview as H
from console.app import Console
from console.commands import HSV_NAMES, SetHsv, vision_value
from console.session import camera_world
from console.snapshot import RunState
from core.config import Config, load_config
from core.scenarios import paper
from core.tomlfile import write_toml_atomic
from hw.emulator import open_pty
from hw.vision.calibration import Calibration, tank_corners_m
from hw.vision.detect import fish_key
from hw.vision.render import TankRenderer, TankView, default_corners_px

PASSPHRASE = "tank-7"
TRUE_CORNERS = default_corners_px(1280, 720)
"""Where the renderer's camera sees the tank corners [px]."""
OFF_CORNERS = tuple((u + 12.0, v - 8.0) for u, v in TRUE_CORNERS)
"""The lab file's first, sloppy calibration [px]."""
CAMERA_READY_JS = """() => {
  const m = window.__viserMutable;
  return !!(m && m.nodeRefFromName && m.nodeRefFromName['/camera/image']
            && m.nodeRefFromName['/tank/water'] && m.nodeRefFromName['/fish/1']);
}"""
CAMERA_TEXTURE_JS = """(n) => {
  // the camera image node's texture, once the page has decoded a frame into it
  const g = window.__viserMutable.nodeRefFromName[n];
  let map = null;
  g?.traverse((o) => { if (o.material?.map) map = o.material.map; });
  const im = map?.image;
  return im && (im.width || im.naturalWidth) > 0 ? [im.width || im.naturalWidth, map.uuid] : null;
}"""


# ------------------------------------------------------------------------ the lab


@dataclasses.dataclass
class Lab:
    path: Path
    video: Path
    frame: np.ndarray
    """The rendered frame the video repeats (BGR)."""


class _Drain:
    """Reads a pty master (``hw.emulator.PtyMaster``) so the radio's stop bursts never
    fill it."""

    def __init__(self, master: Any) -> None:
        self._master = master
        self._stop = threading.Event()
        self.bytes = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            try:
                self.bytes += len(self._master.read(4096))
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)


def write_lab(tmp: Path, *, port: str, corners: Any = OFF_CORNERS) -> Lab:
    """A lab config in ``tmp`` and the camera's video: 3 s of the paper scenario."""
    cfg = Config.default()
    cfg = cfg.replace(vision=dataclasses.replace(cfg.vision, mode="colour"))
    view = TankView.from_config(cfg.camera, cfg.tank)  # the renderer's (true) camera
    renderer = TankRenderer(cfg, rng=np.random.default_rng(3), view=view)
    scen = paper()
    frame = renderer.render(scen.box, scen.fish)
    video = tmp / "tank.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (1280, 720))
    for _ in range(30):
        writer.write(renderer.render(scen.box, scen.fish))
    writer.release()
    path = tmp / "lab.toml"
    write_toml_atomic(
        {
            "camera": {"source": str(video), "corners_px": [list(c) for c in corners]},
            "vision": {"mode": "colour", "lost_after_s": 5.0},
            "radio": {"port": port},
        },
        path,
    )
    return Lab(path, video, frame)


def open_console(lab: Lab, *, host: str = "127.0.0.2", passphrase: str = PASSPHRASE) -> Console:
    config = load_config(lab.path)
    config = config.replace(
        console=dataclasses.replace(
            config.console, host=host, port=free_port(host), passphrase=passphrase
        )
    )
    console = Console(config, world="hw", config_path=str(lab.path))
    snapshot(
        console.session,
        lambda s: (
            s.camera is not None and s.camera.frame is not None and len(s.camera.detections) == 3
        ),
        "a camera frame with the box and both fish detected",
    )
    return console


@pytest.fixture(scope="module")
def pty() -> Iterator[tuple[Any, str]]:
    master, slave = open_pty()
    drain = _Drain(master)
    yield master, slave
    drain.close()
    master.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory, pty: tuple[Any, str]) -> Lab:
    return write_lab(tmp_path_factory.mktemp("lab"), port=pty[1])


@pytest.fixture(scope="module")
def console(lab: Lab) -> Iterator[Console]:
    c = open_console(lab)
    yield c
    c.close()


@pytest.fixture(scope="module")
def context(browser: Any) -> Iterator[Any]:
    ctx = new_context(browser)
    yield ctx
    ctx.close()


def open_page(console: Console, context: Any) -> tuple[Any, Any]:
    """A new page on the console, on its Camera tab, and the server's client of it."""

    def load() -> Any:
        page = context.new_page()
        page.goto(console.url)
        wait_js(page, CAMERA_READY_JS, "the camera image, the water and the fish in its scene")
        return page

    page, client = new_client(console, load)
    page.get_by_role("tab", name="Camera").click()
    return page, client


@pytest.fixture(scope="module")
def page_client(console: Console, context: Any) -> tuple[Any, Any]:
    """The operator's page (unlocked with the passphrase), on its Camera tab with the
    operator's controls there."""
    page, client = open_page(console, context)
    unlock(page, console, client, PASSPHRASE)
    wait_until(
        lambda: console.hwview.operator(client.client_id),
        "the Camera tab's operator controls built on the server",
        seen=lambda: page_seen(page),
    )
    page.get_by_role("tab", name="Camera").click()
    wait_text(page, "Calibrate: click the tank corners", "the Calibrate button")
    return page, client


def node_js(name: str, what: str) -> str:
    return f"() => window.__viserSceneTree.getState()['{name}']?.{what}"


# --------------------------------------------------------------- compute (no browser)


def test_the_warp_puts_each_tank_point_where_the_calibration_sees_it() -> None:
    tank = Config.default().tank
    K = np.array([[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]])
    plain = Calibration.from_points(np.array(TRUE_CORNERS), tank_corners_m(tank))
    lens = Calibration.from_points(
        np.array(TRUE_CORNERS), tank_corners_m(tank), camera_matrix=K,
        dist_coeffs=np.array([-0.12, 0.03, 0.0, 0.0, 0.0]),
    )  # fmt: skip
    for cal in (plain, lens):  # warpPerspective, and remap through the lens model
        warp = H.TankWarp(cal, tank, px_per_m=100.0)
        assert warp.size == (320, 220)
        for x, y in ((0.4, 0.3), (1.7, 1.2), (2.9, 1.9)):
            image = np.zeros((720, 1280, 3), dtype=np.uint8)
            u, v = cal.tank_to_image(np.array([(x, y)]))[0]
            cv2.circle(image, (round(u), round(v)), 3, (255, 255, 255), -1)
            raster = warp.apply(image)
            r, c = np.unravel_index(np.argmax(raster[:, :, 0]), raster.shape[:2])
            # row 0 is the tank's y = 0 edge, so the scene shows it the right way up
            assert (c + 0.5) / 100.0 == pytest.approx(x, abs=0.02)
            assert (r + 0.5) / 100.0 == pytest.approx(y, abs=0.02)


def test_mask_preview_colours_what_each_range_catches(lab: Lab) -> None:
    cfg = Config.default()
    vision = dataclasses.replace(cfg.vision, mode="colour")
    cal = Calibration.from_points(np.array(TRUE_CORNERS), tank_corners_m(cfg.tank))
    raster = H.TankWarp(cal, cfg.tank).apply(lab.frame)
    preview, counts = H.mask_preview(raster, vision, width_px=320)
    assert preview.shape == (220, 320, 3)
    assert all(counts[n] > 0 for n in HSV_NAMES), counts  # every mark caught
    assert counts["box_hsv"] > 10 * counts["fish_tail_hsv/0"]  # the box is big
    # the green box shows green in the preview, at the box (y up, as in the top view)
    box = paper().box
    r, c = round(220 - box.y * 100.0), round(box.x * 100.0)
    patch = preview[r - 3 : r + 4, c - 3 : c + 4].reshape(-1, 3).astype(int)
    assert any(g > 200 and g > rr + 100 and g > b + 100 for rr, g, b in patch), patch
    # a range of a hue nobody wears catches nothing; a wrapping one (170..10) still red
    none = SetHsv("fish_head_hsv/0", (90, 120, 80, 100, 255, 255)).applied_to(vision)
    wrap = SetHsv("fish_head_hsv/0", (170, 120, 80, 10, 255, 255)).applied_to(vision)
    assert H.mask_preview(raster, none)[1]["fish_head_hsv/0"] == 0
    assert H.mask_preview(raster, wrap)[1]["fish_head_hsv/0"] >= counts["fish_head_hsv/0"]


# ------------------------------------------------------------------------- browser


@pytest.mark.browser
def test_the_warped_camera_image_lies_under_the_overlays_with_detections_marked(
    console: Console, page_client: tuple[Any, Any], lab: Lab
) -> None:
    page, client = page_client
    snap = console.session.latest
    assert snap.world_kind == "hw" and snap.camera is not None and snap.camera.live
    # the scene has the image, shown, just below the water plane (which it replaces)
    wait_js(page, f"() => ({node_js(H.CAMERA_IMAGE, 'effectiveVisibility')})() === true",
            "the camera image shown")  # fmt: skip
    z = page.evaluate(f"() => window.__viserMutable.nodeRefFromName['{H.CAMERA_IMAGE}']"
                      ".position.toArray()")  # fmt: skip
    assert -0.01 < z[2] < 0.0
    assert page.evaluate(node_js("/tank/water", "effectiveVisibility")) is False
    props = page.evaluate(node_js(H.CAMERA_IMAGE, "message.props"))
    assert props["render_width"] == pytest.approx(3.2) and props["render_height"] == 2.2
    # the image sent is the frame warped into the tank frame (row 0 = y 0)
    shown = console.hwview.image.image
    assert shown is not None and shown.shape == (550, 800, 3)
    # what the page draws at a bare tank point is the camera's water, not the schematic's:
    # once the server has sent an image and the page has decoded one into the node's
    # texture (the frames differ only by the renderer's noise)
    wait_until(lambda: console.hwview.update_ms, "a camera image sent")
    caught_up(console, page)
    wait_js(page, CAMERA_TEXTURE_JS, "a camera frame decoded into the image node", H.CAMERA_IMAGE)
    img = _screenshot(page)
    for x, y in ((0.85, 1.45), (3.05, 1.65), (2.25, 0.25)):  # clear of overlays and grid
        px = _pixels(img, world_to_page(page, client, x, y, 0.0))
        cam = cv2.cvtColor(shown, cv2.COLOR_RGB2BGR)[round(y * 250), round(x * 250)][::-1]
        assert np.abs(px.mean(axis=0) - cam).max() < 40, (px.mean(axis=0), cam)
        r, g, b = px.mean(axis=0)
        assert not (b > 170 and b > r + 25), "the schematic water shows through"
    # each detection is marked at its pose, labelled with its confidence
    dets = console.session.latest.camera.detections  # type: ignore[union-attr]
    caught_up(console, page)  # the page shows the marks of the frame detected now
    for target, det in dets.items():
        node = H.detection_node(target)
        assert page.evaluate(node_js(node, "effectiveVisibility")), node
        pos = page.evaluate(f"() => window.__viserMutable.nodeRefFromName['{node}']"
                            ".position.toArray()")  # fmt: skip
        assert math.hypot(pos[0] - det.pose.x, pos[1] - det.pose.y) < 0.01
        # the label: name and confidence (of the frame drawn: it changes with the noise)
        text = page.evaluate(node_js(H.label_node(target), "message.props.text"))
        name, conf = text.split(" · ")
        assert name == H.detection_label(target, 0.0).split(" · ")[0]
        assert float(conf) == pytest.approx(det.confidence, abs=0.1)
        assert 0.0 < det.confidence <= 1.0
    assert set(dets) == {"box", "fish0", "fish1"}
    # and the detections are where the renderer drew the objects (within the sloppy
    # calibration's error)
    truth = {"box": paper().box, "fish0": paper().fish[0], "fish1": paper().fish[1]}
    for target, det in dets.items():
        assert math.hypot(det.pose.x - truth[target].x, det.pose.y - truth[target].y) < 0.06
    wait_text(page, "Detected: box")
    cost = console.hwview.update_ms
    print(f"camera image update: median {np.median(cost):.2f} ms, max {max(cost):.2f} ms "
          f"over {len(cost)} updates")  # fmt: skip


@pytest.mark.browser
def test_an_hsv_slider_changes_the_mask_preview_and_the_detection_in_force(
    console: Console, page_client: tuple[Any, Any]
) -> None:
    page, client = page_client
    op = console.hwview.operator(client.client_id)
    assert op is not None
    name = "fish_tail_hsv/0"  # fish 0's yellow tail disk (the heads share one red)
    cam0 = console.session.latest.camera
    assert cam0 is not None and fish_key(0) in cam0.detections
    before = vision_value(cam0.vision, name)

    def counts() -> Any:
        return console.hwview.mask_counts

    wait_until(lambda: counts().get(name, 0) > 0, f"{name} caught in the mask", seen=counts)
    preview0 = console.hwview.mask.image.copy()
    src0 = wait_until(lambda: _mask_src(page), "the mask preview in the page")

    def sliders() -> Any:
        return tuple(int(s.value) for s in op.sliders)

    # pick the range in the page: the sliders show it (no notification over the select)
    close_notifications(page)
    page.locator(f"[id='{op.range._impl.uuid}']").click()  # noqa: SLF001
    page.get_by_role("option", name=H.HSV_LABELS[name]).click()
    wait_until(lambda: sliders() == before, f"the sliders showing {name}", seen=sliders)
    # the page's own inputs: H high 100, then H low 90 (a hue no mark has)
    fields = [
        page.locator(f"[id='{s._impl.uuid}']").locator("xpath=following-sibling::div//input")  # noqa: SLF001
        for s in op.sliders
    ]

    # (first the page shows the range picked: typing into a field the server is
    # rewriting would mix the two)
    def shown() -> Any:
        return tuple(int(f.input_value()) for f in fields)

    wait_until(lambda: shown() == before, f"the page's fields showing {name}", seen=shown)
    for k, value in ((3, "100"), (0, "90")):
        fields[k].fill(value)
        fields[k].press("Enter")
    want = (90, before[1], before[2], 100, before[4], before[5])
    snap = snapshot(
        console.session,
        lambda s: s.camera is not None and vision_value(s.camera.vision, name) == want,
        f"{name} = {want} in force",
    )
    # in force: the tank's detector uses it (the newest frame detected again) ...
    world = camera_world(console.session._world)  # noqa: SLF001
    assert world is not None and vision_value(world.config.vision, name) == want
    snap = snapshot(
        console.session,
        lambda s: s.camera is not None and fish_key(0) not in s.camera.detections,
        "fish 0 no longer detected",
    )
    assert fish_key(1) in snap.camera.detections  # type: ignore[union-attr]
    # ... the preview shows it catching nothing, in the page too ...
    wait_until(lambda: counts().get(name) == 0, f"{name} catching nothing", seen=counts)
    assert not np.array_equal(console.hwview.mask.image, preview0)
    wait_until(lambda: _mask_src(page) != src0, "a new mask preview in the page")
    # ... and fish 0's marker is gone from the scene
    node = H.detection_node(fish_key(0))
    wait_js(page, f"() => ({node_js(node, 'effectiveVisibility')})() === false",
            f"{node} hidden")  # fmt: skip
    # back to the file's range (through the same server-side path)
    assert console.hwview.set_hsv(client.client_id, name, before)
    snapshot(
        console.session,
        lambda s: s.camera is not None and fish_key(0) in s.camera.detections,
        "fish 0 detected again",
    )
    wait_until(lambda: sliders() == before, f"the sliders back at {before}", seen=sliders)
    # bad values never reach the session
    assert not console.hwview.set_hsv(client.client_id, name, (0, 0, 0, 200, 255, 255))
    assert not console.hwview.set_hsv(client.client_id, "fish_fin_hsv", before)


@pytest.mark.browser
def click_corners(console: Console, page: Any, client: Any) -> None:
    """Calibrate in the page: press Calibrate, click the tank's true corners on the raw
    frame shown, Save."""
    op = console.hwview.operator(client.client_id)
    assert op is not None
    goal0 = console.session.latest.goal
    page.get_by_role("tab", name="Camera").click()
    # the button sits below the fold of the panel, whose status lines and mask preview
    # re-flow with every frame: under load a pointer click kept landing on the panel
    # (CI: "<div ... mantine-Paper-root> intercepts pointer events" for 30 s), so the
    # click event goes to the button itself
    page.get_by_role("button", name="Calibrate: click the tank corners").dispatch_event("click")
    wait_until(lambda: op.clicks.frame is not None, "a frame grabbed for the corner clicks")
    frame = op.clicks.frame
    assert frame is not None
    wait_js(page, f"() => ({node_js(H.CALIBRATE_FRAME, 'effectiveVisibility')})() === true",
            "the grabbed frame shown")  # fmt: skip
    caught_up(console, page)  # where it lies, applied
    wait_text(page, "lower-left (tank origin)")
    tank = console.config.tank
    h, w = frame.shape[:2]
    k = min((tank.length_m + 0.3) / w, (tank.width_m + 0.3) / h)
    for i, (u, v) in enumerate(TRUE_CORNERS):
        x = 0.5 * tank.length_m + (u - 0.5 * w) * k
        y = 0.5 * tank.width_m + (0.5 * h - v) * k
        page.mouse.click(*world_to_page(page, client, x, y, H._Z_CALIBRATE))  # noqa: SLF001
        wait_until(
            lambda i=i: len(op.clicks.corners) == i + 1,
            f"corner {i + 1} of 4 clicked",
            seen=lambda: op.clicks.corners,
        )
    wait_text(page, "All four corners set")
    assert console.session.latest.goal == goal0  # the clicks did not move the goal
    page.get_by_role("button", name="Save calibration").dispatch_event("click")


@pytest.mark.browser
def test_clicking_four_corners_saves_a_calibration_that_loads(
    console: Console, page_client: tuple[Any, Any], lab: Lab, pty: tuple[Any, str]
) -> None:
    page, client = page_client
    op = console.hwview.operator(client.client_id)
    assert op is not None
    click_corners(console, page, client)

    # the file now holds the clicked corners, and loads
    def saved() -> Any:
        cfg = load_config(lab.path)
        c = cfg.camera.corners_px
        return cfg if c and math.dist(c[0], OFF_CORNERS[0]) > 5.0 else None

    cfg = wait_until(saved, "the clicked corners saved in the lab file")
    for got, want in zip(cfg.camera.corners_px, TRUE_CORNERS, strict=True):
        assert math.dist(got, want) < 3.0  # a page pixel is ~2.7 image pixels here
    assert cfg.vision.mode == "colour" and cfg.radio.port == pty[1]  # other tables kept
    assert cfg.camera.source == str(lab.video)  # and the rest of [camera]
    new = Calibration.from_config(cfg.camera, cfg.tank)
    err = new.reprojection_error_m(np.array(TRUE_CORNERS), tank_corners_m(cfg.tank))
    assert err < 0.01
    old = Calibration.from_points(np.array(OFF_CORNERS), tank_corners_m(cfg.tank))
    assert old.reprojection_error_m(np.array(TRUE_CORNERS), tank_corners_m(cfg.tank)) > 0.02
    # the console re-calibrated in force: the tank maps the true corners onto the tank
    snap = snapshot(
        console.session,
        lambda s: s.camera is not None and s.camera.camera.corners_px == cfg.camera.corners_px,
        "the saved corners in force",
    )
    cal = snap.camera.calibration  # type: ignore[union-attr]
    assert cal.reprojection_error_m(np.array(TRUE_CORNERS), tank_corners_m(cfg.tank)) < 0.01
    assert "saved [camera] corners_px" in snap.camera.note  # type: ignore[union-attr]
    wait_js(page, f"() => ({node_js(H.CALIBRATE_FRAME, 'effectiveVisibility')})() === undefined",
            "the grabbed frame removed")  # fmt: skip
    assert op.clicks.frame is None
    assert client.client_id not in console.panel._click_claims  # noqa: SLF001 (goal clicks back)


@pytest.mark.browser
def test_an_uncalibrated_lab_calibrates_in_the_console_then_opens_the_tank(
    lab: Lab, context: Any, tmp_path: Path
) -> None:
    """The first day: no corners yet, so the tank cannot open; the operator calibrates on
    a frame grabbed from the camera, then picks the hardware world."""
    master, slave = open_pty()
    drain = _Drain(master)
    path = tmp_path / "new-lab.toml"
    text = lab.path.read_text().replace(load_config(lab.path).radio.port, slave)
    write_toml_atomic(
        {**__import__("tomllib").loads(text), "camera": {"source": str(lab.video)}}, path
    )
    config = load_config(path)
    config = config.replace(console=dataclasses.replace(config.console, port=free_port()))
    c = Console(config, world="hw", config_path=str(path))
    try:
        snap = snapshot(
            c.session, lambda s: s.decision is not None and bool(s.error), "the tank refused"
        )
        assert snap.world_kind == "sim" and "corners_px is not set" in (snap.error or "")
        page, client = open_page(c, context)
        wait_text(page, "Hardware unavailable")
        click_corners(c, page, client)
        cfg = wait_until(
            lambda: load_config(path).camera.corners_px and load_config(path),
            "the clicked corners saved in the new lab file",
        )
        assert all(math.dist(a, b) < 3.0 for a, b in zip(cfg.camera.corners_px, TRUE_CORNERS))
        # now the tank opens, from the World dropdown, with the new calibration
        view = c.panel.view_of(client.client_id)
        assert view is not None and view.controls is not None
        page.get_by_role("tab", name="Run").click()
        page.locator(f"[id='{view.controls.world._impl.uuid}']").click()  # noqa: SLF001
        page.get_by_role("option", name="Hardware (tank)").click()
        snap = snapshot(
            c.session,
            lambda s: s.world_kind == "hw" and s.camera is not None
            and len(s.camera.detections) == 3,
            "the tank open, the box and both fish detected",
        )  # fmt: skip
        assert snap.camera is not None and snap.camera.camera.corners_px == cfg.camera.corners_px
        wait_until(lambda: c.hwview.update_ms, "a camera image sent")
    finally:
        c.close()
        drain.close()
        master.close()


@pytest.mark.browser
def test_visitors_can_neither_retune_nor_calibrate(
    console: Console, page_client: tuple[Any, Any], context: Any, lab: Lab
) -> None:
    c = console
    operator, oclient = page_client
    op = c.hwview.operator(oclient.client_id)
    assert op is not None
    visitor, vclient = open_page(c, context)
    wait_text(visitor, "Colour masks of the thresholds in force")
    assert visitor.get_by_role("button", name="Calibrate: click the tank corners").count() == 0
    assert visitor.get_by_text("H low").count() == 0
    assert c.hwview.operator(vclient.client_id) is None
    text0 = lab.path.read_text()
    vision0 = c.session.latest.camera.vision  # type: ignore[union-attr]
    corners0 = c.session.latest.camera.camera.corners_px  # type: ignore[union-attr]
    vid = vclient.client_id
    n0 = [cid for cid, _ in c.panel.refused].count(vid)
    # every server-side entry point refuses the visitor
    assert not c.hwview.set_hsv(vid, "box_hsv", (0, 0, 0, 179, 255, 255), client=vclient)
    assert not c.hwview.set_mode(vid, "aruco", client=vclient)
    assert not c.hwview.save_vision(vid, client=vclient)
    assert not c.hwview.begin_calibration(vid, client=vclient)
    assert c.hwview.click_corner(vid, (1.6, 1.1, 15.0), (0.0, 0.0, -1.0)) is None
    assert not c.hwview.save_calibration(vid, client=vclient)
    wait_text(visitor, "view-only", "the view-only notice")
    assert [cid for cid, _ in c.panel.refused].count(vid) == n0 + 6
    # the operator's slider, Save and Calibrate, replayed from the visitor's websocket
    send = """([uuid, v]) => window.__viserMutable.sendMessage(
        {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: v}})"""
    visitor.evaluate(send, [op.sliders[0]._impl.uuid, 90])  # noqa: SLF001
    visitor.evaluate(send, [op.save_vision._impl.uuid, True])  # noqa: SLF001
    visitor.evaluate(send, [op.calibrate._impl.uuid, True])  # noqa: SLF001
    # the server has handled all three, and whatever reached the session is applied
    view = c.panel.view_of(vid)
    assert view is not None and view.access is not None
    sent_through(visitor, view.access.passphrase)
    snap = c.session.flush(GUARD_S)
    assert snap.camera is not None and snap.camera.vision == vision0
    assert snap.camera.camera.corners_px == corners0
    assert op.clicks.frame is None
    assert lab.path.read_text() == text0
    # the same message from the operator's own browser does retune (not vacuous)
    name = c.hwview._range_of(op)  # noqa: SLF001
    low0 = vision_value(vision0, name)[0]
    operator.evaluate(send, [op.sliders[0]._impl.uuid, low0 + 1])  # noqa: SLF001
    snapshot(
        c.session,
        lambda s: s.camera is not None and vision_value(s.camera.vision, name)[0] == low0 + 1,
        "the operator's slider in force",
    )
    assert c.hwview.set_hsv(oclient.client_id, name, vision_value(vision0, name))
    snapshot(
        c.session, lambda s: s.camera is not None and s.camera.vision == vision0, "back as it was"
    )
    assert c.session.latest.state is RunState.READY


# ---------------------------------------------------------- hardware missing


def test_a_missing_port_or_camera_is_one_line_and_the_ui_says_so(tmp_path: Path, lab: Lab) -> None:
    bad = tmp_path / "bad-port.toml"
    bad.write_text(lab.path.read_text().replace(load_config(lab.path).radio.port,
                                                "/dev/ttyBOXFISH-NONE"))  # fmt: skip
    c = Console(
        load_config(bad).replace(
            console=dataclasses.replace(Config.default().console, port=free_port())
        ),
        world="hw",
        config_path=str(bad),
    )
    try:
        snap = snapshot(
            c.session, lambda s: s.decision is not None and bool(s.error), "the tank refused"
        )
        assert snap.world_kind == "sim" and snap.camera is not None and not snap.camera.live
        assert snap.error is not None and "\n" not in snap.error
        assert snap.error.startswith(
            "hardware world unavailable: cannot open radio port '/dev/ttyBOXFISH-NONE'"
        )
        wait_until(
            lambda: "Hardware unavailable" in c.hwview.status.content,
            "the Camera tab saying the hardware is unavailable",
            seen=lambda: c.hwview.status.content,
        )
        assert "/dev/ttyBOXFISH-NONE" in c.hwview.status.content
        assert not c.hwview.image.visible
    finally:
        c.close()
    # on the command line: a missing camera (the port exists) is one line, and the
    # console does not start (it never serves the simulator in the tank's place)
    pty3, slave = open_pty()
    try:
        text = lab.path.read_text().replace(str(lab.video), str(tmp_path / "no-camera.avi"))
        cfg = tmp_path / "nocam.toml"
        cfg.write_text(text.replace(load_config(lab.path).radio.port, slave))
        proc = subprocess.run(
            [sys.executable, "-m", "console.cli", "console", "--world", "hw", "--config",
             str(cfg), "--port", str(free_port())],
            capture_output=True, text=True, timeout=GUARD_S,
            cwd=Path(__file__).resolve().parents[2],
        )  # fmt: skip
    finally:
        pty3.close()
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stderr.strip().splitlines() == [
        f"boxfish console: --world hw: the tank cannot be opened: cannot open camera source "
        f"'{tmp_path / 'no-camera.avi'}'"
    ], proc.stderr
    assert "Ctrl-C to quit" not in proc.stdout, proc.stdout


def test_ctrl_c_as_soon_as_the_console_serves_stops_the_fish(lab: Lab, tmp_path: Path) -> None:
    """Ctrl-C in the first moments (the server already answers while the GUI is still
    being built) is a clean stop: the message, exit status 0, no traceback, and if the
    radio has sent anything, its last word to every fish is speed gear 0."""
    import signal
    import urllib.request

    from hw.radio import DefaultCodec

    master, slave = open_pty()
    frames: list[Any] = []
    decoder = DefaultCodec().decoder()
    done = threading.Event()

    def read() -> None:
        while not done.wait(0.01):
            try:
                data = master.read(4096)
            except OSError:
                return
            if data:
                frames.extend(decoder.feed(data))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    cfg = tmp_path / "lab.toml"
    cfg.write_text(lab.path.read_text().replace(load_config(lab.path).radio.port, slave))
    port = free_port()

    def answers() -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=0.5):
                return True
        except OSError:
            return False

    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "console", "--world", "hw", "--config",
         str(cfg), "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=Path(__file__).resolve().parents[2],
    )  # fmt: skip

    def last_gears() -> dict[int, Any]:
        last: dict[int, Any] = {}
        for f in list(frames):
            last[f.fish_id] = f.gears
        return last

    try:
        wait_until(lambda: proc.poll() is not None or answers(), "the console serving", every=0.02)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=GUARD_S)
        assert proc.returncode == 0, (out, err)
        # the last stop burst may still be on its way through the pty: what the reader
        # has decoded last for every fish must come to speed gear 0
        wait_until(
            lambda: all(g.speed_gear == 0 for g in last_gears().values()),
            "speed gear 0 as the last word to every fish",
            seen=last_gears,
        )
    finally:
        if proc.poll() is None:
            proc.kill()
        done.set()
        reader.join(1.0)
        master.close()
    assert "boxfish console: stopping the fish and shutting down" in out, out
    assert "Traceback" not in err, err


# ------------------------------------------------------------------------- helpers


def _screenshot(page: Any) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def _pixels(img: np.ndarray, xy: tuple[float, float], r: int = 2) -> np.ndarray:
    x, y = round(xy[0]), round(xy[1])
    return img[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3)


def _mask_src(page: Any) -> str | None:
    """The object URL of the mask preview in the page (viser shows a GUI image as an
    ``<img>`` with a fresh ``blob:`` URL each time its data changes)."""
    return page.evaluate(
        """() => { const i = [...document.querySelectorAll('img')]
                     .filter(e => e.src.startsWith('blob:'));
                   return i.length === 1 ? i[0].src : null; }"""
    )


# ------------------------------------------------------ the hardware-in-the-loop world


def test_start_releases_the_tanks_latched_stop_in_the_hil_world() -> None:
    """The tank latches every stop (reset, pause, STOP) until resumed: the console's
    Start must release it, or the fish never move on the tank."""
    from console.commands import Start, StopAll
    from console.session import Session
    from hw.hil import HilWorld
    from hw.sim.world import SimWorld

    def factory(kind: str, cfg: Config, seed: int) -> Any:
        return HilWorld(cfg, seed=seed, mode="colour") if kind == "hw" else SimWorld(cfg)

    session = Session(Config.default(), world="hw", world_factory=factory)
    session.start()
    try:
        snap = snapshot(
            session, lambda s: s.camera is not None and s.camera.frame is not None, "a frame"
        )
        assert snap.world_kind == "hw" and snap.camera is not None and snap.camera.live
        assert set(snap.camera.detections) == {"box", "fish0", "fish1"}
        world = session._world  # noqa: SLF001 (the HIL world, to see what the fish got)
        assert isinstance(world, HilWorld)
        assert world.tank.status == "reset"  # the reset's stop, latched
        start = [f.pose for f in world.truth().fish]
        for _ in range(2):  # and again after an operator's STOP
            session.submit(Start())
            ticks = session.flush(GUARD_S).ticks  # (counted from Start on)
            snapshot(session, lambda s, n=ticks: s.ticks >= n + 10, f"tick {ticks + 10}")
            assert world.tank.status == ""
            assert any(g.speed_gear > 0 for g in world.emulator.stats.gears)
            session.submit(StopAll("STOP pressed"))
            snapshot(session, lambda s: s.state is RunState.STOPPED, "STOPPED")
            assert world.tank.status == "STOP pressed"
            assert all(g.speed_gear == 0 for g in world.emulator.stats.gears)
        moved = [math.dist(a.xy, f.pose.xy) for a, f in zip(start, world.truth().fish)]
        assert min(moved) > 0.05, moved
    finally:
        session.close()
