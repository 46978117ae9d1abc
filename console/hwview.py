"""The console's hardware mode: the live camera image, detections, colour thresholds and
calibration.

When the world has a camera (:func:`console.session.camera_world`: the tank, or the
hardware-in-the-loop world), :class:`HardwareView` draws, from each snapshot's
:class:`~console.snapshot.CameraState`:

=============================  ======================================================
``/camera/image``              the newest frame warped into the tank frame (3.2 x 2.2 m,
                               2 mm below the water plane, under every overlay; the
                               water mesh is hidden while it shows)
``/camera/detections/<t>``     a ring with a heading tick at each raw detection
                               (``box``, ``fish0``, ``fish1``)
``/camera/labels/<t>``         its label, ``"fish 0 · 0.93"`` (name and confidence)
``/calibrate/frame``           (one operator's browser, while calibrating) the raw
                               camera frame over the tank; ``/calibrate/corner<i>`` the
                               corners clicked so far
=============================  ======================================================

and a "Camera" tab: the camera's status (or why the hardware is unavailable), and in
colour mode a false-colour mask preview of every HSV range in force, shared by all
browsers. Operators also get the vision mode, six sliders for one HSV range at a time,
"Save thresholds", and "Calibrate": click the four tank corners on the raw frame, and
the homography, the tank and the ``[camera] corners_px`` of the ``--config`` file follow.
Where an operator is in that clicking is a :class:`console.corner_clicks.CornerClicks`
(a frozen value, no GUI); this module draws it and turns clicks into its steps.

The image is updated at ``image_hz`` (5 Hz) and only for a new frame or new settings:
warping a 1280 x 720 frame to 800 x 550 and encoding it as JPEG costs about 1.5 ms of
the render thread (:attr:`HardwareView.update_ms` keeps the measured costs).

Like the rest of ``console/``, this holds no control logic: every change goes through
:meth:`console.panel.Panel.submit` (the operator check) as a session command, and the
session applies it between ticks and writes the config file.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
import viser

from console.access import handle_removed, refuse
from console.commands import HSV_NAMES, SaveCamera, SetCorners, SetHsv, SetVisionMode, vision_value
from console.corner_clicks import CORNER_NAMES, CornerClicks, ray_on_plane
from console.panel import Panel
from console.scene import TankScene
from console.session import Session
from console.snapshot import CameraState, Snapshot
from console.status import WORLD_LABELS
from core.config import Config, ConfigError, TankConfig, VisionConfig

if TYPE_CHECKING:
    from hw.vision.calibration import Calibration
    from hw.vision.capture import Frame
    from hw.vision.detect import Detection

__all__ = [
    "CALIBRATE_FRAME",
    "CAMERA_IMAGE",
    "HSV_LABELS",
    "HardwareView",
    "TankWarp",
    "detection_label",
    "detection_node",
    "hsv_masks",
    "label_node",
    "mask_preview",
]

logger = logging.getLogger(__name__)

CAMERA = "/camera"
CAMERA_IMAGE = "/camera/image"
CALIBRATE_FRAME = "/calibrate/frame"

HSV_LABELS: dict[str, str] = {
    "fish_head_hsv/0": "Fish 0 head",
    "fish_tail_hsv/0": "Fish 0 tail",
    "fish_head_hsv/1": "Fish 1 head",
    "fish_tail_hsv/1": "Fish 1 tail",
    "box_hsv": "Box body",
    "box_front_hsv": "Box front mark",
}
_SLIDERS = (("H low", 179), ("S low", 255), ("V low", 255), ("H high", 179), ("S high", 255),
            ("V high", 255))  # fmt: skip

_Z_IMAGE = -0.002
"""The camera image lies just below the water plane (z = 0), under every overlay [m]."""
_Z_MARK = 0.05
_Z_MARK_LABEL = 0.09
_Z_CALIBRATE = 0.30
"""The raw frame for calibration floats over everything else in the scene [m]."""
_MARK_RADIUS_M = 0.045
_MARK_RGB = (235, 0, 170)
_OVERLAY_OPACITY = 0.6
"""Fish and box drawn over the camera image let it show through."""
_MASK_WIDTH_PX = 320


def detection_node(target: str) -> str:
    """Scene node of a detection marker (``target`` = ``box``, ``fish0``, ...)."""
    return f"{CAMERA}/detections/{target}"


def label_node(target: str) -> str:
    return f"{CAMERA}/labels/{target}"


def detection_label(target: str, confidence: float) -> str:
    """``"fish 0 · 0.93"``: the target and its confidence."""
    name = f"fish {target[4:]}" if target.startswith("fish") else target
    return f"{name} · {confidence:.2f}"


# ------------------------------------------------------------------ image compute


class TankWarp:
    """Warps camera frames into a top view of the tank (one calibration, one size).

    The raster has ``px_per_m`` pixels per metre; its row 0 is the tank's y = 0 edge
    (viser lays an image's first row at -y), so it shows the right way up on the scene's
    tank frame. Without lens distortion one ``cv2.warpPerspective`` by the calibration's
    homography does it; with distortion a ``cv2.remap`` through maps computed once from
    :meth:`Calibration.tank_to_image` (the same cost per frame).

    Args:
        calibration: ``hw.vision.calibration.Calibration`` in force.
        tank: the tank's size.
        px_per_m: raster resolution [px/m].
    """

    def __init__(
        self, calibration: Calibration, tank: TankConfig, *, px_per_m: float = 250.0
    ) -> None:
        self.calibration = calibration
        self.size = (round(tank.length_m * px_per_m), round(tank.width_m * px_per_m))
        w, h = self.size
        sx, sy = w / tank.length_m, h / tank.width_m
        # raster pixel centre (c, r) <-> tank point ((c + 0.5) / sx, (r + 0.5) / sy)
        to_raster = np.array([[sx, 0.0, -0.5], [0.0, sy, -0.5], [0.0, 0.0, 1.0]])
        self._matrix = to_raster @ np.asarray(calibration.image_to_tank_h)
        self._maps: tuple[np.ndarray, np.ndarray] | None = None
        dist = calibration.dist_coeffs
        if calibration.camera_matrix is not None and dist is not None and np.any(dist):
            cols, rows = np.meshgrid(np.arange(w), np.arange(h))
            pts = np.column_stack([((cols + 0.5) / sx).ravel(), ((rows + 0.5) / sy).ravel()])
            px = calibration.tank_to_image(pts).astype(np.float32)
            self._maps = cv2.convertMaps(
                px[:, 0].reshape(h, w), px[:, 1].reshape(h, w), cv2.CV_16SC2
            )

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The tank-frame raster of a BGR frame (BGR, ``size`` = (width, height) px)."""
        if self._maps is not None:
            return cv2.remap(image, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        return cv2.warpPerspective(image, self._matrix, self.size, flags=cv2.INTER_LINEAR)


def hsv_masks(image_bgr: np.ndarray, vision: VisionConfig) -> dict[str, np.ndarray]:
    """One mask per HSV range in force (:data:`console.commands.HSV_NAMES`), through the
    detector's own thresholding (``hw.vision.detect.in_hsv_range``)."""
    from hw.vision.detect import in_hsv_range

    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    return {name: in_hsv_range(hsv, vision_value(vision, name)) for name in HSV_NAMES}


def _range_rgb(hsv: tuple[int, ...]) -> tuple[int, int, int]:
    """Display colour of an HSV range: its middle hue, full saturation and value."""
    lo, hi = hsv[0], hsv[3]
    mid = (lo + hi) / 2.0 if lo <= hi else ((lo + hi + 180) / 2.0) % 180
    px = np.array([[[round(mid) % 180, 255, 255]]], dtype=np.uint8)
    r, g, b = (int(v) for v in cv2.cvtColor(px, cv2.COLOR_HSV2RGB)[0, 0])
    return (r, g, b)


def mask_preview(
    image_bgr: np.ndarray, vision: VisionConfig, *, width_px: int = _MASK_WIDTH_PX
) -> tuple[np.ndarray, dict[str, int]]:
    """False-colour picture of every HSV range's mask over a dimmed grey image.

    Each range's pixels take the range's own middle hue (the yellow tail yellow, the
    green box green), so the operator sees at once what each threshold catches.

    Args:
        image_bgr: a tank-frame raster (:class:`TankWarp`: row 0 at y = 0).
        vision: the HSV ranges.
        width_px: width of the preview [px].

    Returns:
        (RGB image ``width_px`` wide, the tank's +y up as in the scene's top view;
        pixels caught per range name).
    """
    h, w = image_bgr.shape[:2]
    # linear, not area, interpolation: 0.15 ms instead of 1.6 ms at 800 -> 320 px, and
    # the marks (36 mm disks) stay 3-4 px across
    small = cv2.resize(image_bgr, (width_px, max(1, round(h * width_px / w))),
                       interpolation=cv2.INTER_LINEAR)  # fmt: skip
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    out = np.repeat((grey // 3)[:, :, None], 3, axis=2)
    counts = {}
    for name, mask in hsv_masks(small, vision).items():
        hit = mask > 0
        counts[name] = int(np.count_nonzero(hit))
        out[hit] = _range_rgb(vision_value(vision, name))
    return np.ascontiguousarray(out[::-1]), counts


def _ring(radius: float, z: float, segs: int = 36) -> np.ndarray:
    """Line segments of a circle with a tick from the centre along +x (the heading)."""
    a = np.linspace(0.0, 2.0 * math.pi, segs + 1)
    p = np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, z)], 1)
    ring = np.stack([p[:-1], p[1:]], 1)
    tick = np.array([[[0.0, 0.0, z], [1.6 * radius, 0.0, z]]])
    return np.concatenate([ring, tick]).astype(np.float32)


def _yaw(heading: float) -> tuple[float, float, float, float]:
    return (math.cos(heading / 2.0), 0.0, 0.0, math.sin(heading / 2.0))


# ---------------------------------------------------------------- per-operator state


@dataclass
class _Operator:
    """The Camera-tab widgets of one operator's browser, and its calibration."""

    client: viser.ClientHandle
    show_image: viser.GuiCheckboxHandle
    mode: viser.GuiDropdownHandle[Literal["aruco", "colour"]]
    range: viser.GuiDropdownHandle[str]
    sliders: tuple[viser.GuiSliderHandle[int], ...]
    """H, S, V low, then H, S, V high of the range shown."""
    save_vision: viser.GuiButtonHandle
    prompt: viser.GuiMarkdownHandle
    calibrate: viser.GuiButtonHandle
    undo: viser.GuiButtonHandle
    cancel: viser.GuiButtonHandle
    save_corners: viser.GuiButtonHandle
    shown: tuple[str, tuple[int, ...], str] | None = None
    """(range name, values, mode) the widgets show."""
    sent_s: float = 0.0
    """When this browser last changed a threshold (its widgets are not overwritten
    for a moment, so a slider being dragged does not jump back)."""
    clicks: CornerClicks = CornerClicks()
    """Where this operator's calibration by clicking is (:mod:`console.corner_clicks`)."""
    corner_nodes: list[viser.IcosphereHandle] = field(default_factory=list)
    """The clicked corners' markers (their labels are children)."""
    frame_node: viser.ImageHandle | None = None
    """The raw frame shown while calibrating."""
    water_shadow: viser.MeshHandle | None = None
    """Hides the shared camera image in this browser while its checkbox is off."""


# ------------------------------------------------------------------------- the view


class HardwareView:
    """The console's hardware mode (see the module docstring).

    Args:
        server: the viser server.
        session: the session (its snapshots; commands go through ``panel``).
        panel: the control panel (tabs, the operator gate, scene clicks).
        scene: the tank scene (the water and the overlays the image goes under).
        config: the configuration the console started with.
        config_path: the ``--config`` file calibration and thresholds are saved into
            (None: nothing is saved, and the panel says so).
        image_hz: how often the camera image and the mask preview are refreshed [Hz].
        px_per_m: resolution of the warped image [px/m].
        jpeg_quality: JPEG quality of the camera image (0-100).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        panel: Panel,
        scene: TankScene,
        config: Config,
        *,
        config_path: str | None = None,
        image_hz: float = 5.0,
        px_per_m: float = 250.0,
        jpeg_quality: int = 80,
    ) -> None:
        self.server = server
        self.session = session
        self.panel = panel
        self.scene = scene
        self.config = config
        self.config_path = config_path
        self._period = 1.0 / image_hz
        self._px_per_m = px_per_m
        self._lock = threading.Lock()
        self._tab_lock = threading.Lock()  # viser allows one `with tab:` at a time
        self._operators: dict[int, _Operator] = {}
        self._warp: TankWarp | None = None
        self._last_image_s = 0.0
        self._drawn: tuple[int, int, int] = (-1, -1, -1)
        """(frame number, id of the calibration, id of the vision settings) drawn."""
        self._showing = False
        self._status_text = ""
        self._status_s = 0.0
        self.update_ms: list[float] = []
        """Render-thread cost of each camera image update [ms] (the last 200)."""
        self.mask_counts: dict[str, int] = {}
        """Pixels each HSV range caught in the latest mask preview."""
        self._build_scene(jpeg_quality)
        self._build_tab()
        panel.operator_hooks.append(self._on_operator)
        server.on_client_disconnect(self._on_disconnect)

    # --- shared scene and tab ---------------------------------------------------------
    def _build_scene(self, jpeg_quality: int) -> None:
        sc = self.server.scene
        t = self.config.tank
        sc.add_frame(CAMERA, show_axes=False)
        self.image = sc.add_image(
            CAMERA_IMAGE,
            np.zeros((2, 2, 3), dtype=np.uint8),
            t.length_m,
            t.width_m,
            format="jpeg",
            jpeg_quality=jpeg_quality,
            cast_shadow=False,
            receive_shadow=False,
            position=(0.5 * t.length_m, 0.5 * t.width_m, _Z_IMAGE),
            visible=False,
        )
        from hw.vision.detect import targets

        self.marks: dict[str, viser.LineSegmentsHandle] = {}
        self.labels: dict[str, viser.LabelHandle] = {}
        for target in targets(2):
            self.marks[target] = sc.add_line_segments(
                detection_node(target),
                points=_ring(_MARK_RADIUS_M, 0.0),
                colors=_MARK_RGB,
                thickness=2.5,
                thickness_units="screen",
                position=(0.0, 0.0, _Z_MARK),
                visible=False,
            )
            self.labels[target] = sc.add_label(
                label_node(target),
                detection_label(target, 0.0),
                position=(0.0, 0.0, _Z_MARK_LABEL),
                anchor="bottom-center",
                font_screen_scale=0.7,
                visible=False,
            )

    def _build_tab(self) -> None:
        gui = self.server.gui
        self.tab = self.panel.tabs.add_tab("Camera", icon=viser.Icon.CAMERA)
        with self._tab_lock, self.tab:
            self.status = gui.add_markdown(self._status(self.session.latest), order=1)
            self.mask_note = gui.add_markdown("", order=2)
            self.mask = gui.add_image(
                np.zeros((4, 4, 3), dtype=np.uint8),
                label="Colour masks of the thresholds in force",
                format="jpeg",
                jpeg_quality=85,
                order=3,
                visible=False,
            )

    # --- operators ----------------------------------------------------------------------
    def _on_operator(self, client: viser.ClientHandle) -> None:
        """Build one operator's Camera-tab controls (a Panel operator hook)."""
        gui = client.gui
        snap = self.session.latest
        cam = snap.camera
        vision = cam.vision if cam is not None else self.config.vision
        first = HSV_NAMES[0]
        path = self.config_path
        ranges: tuple[str, ...] = tuple(HSV_LABELS[n] for n in HSV_NAMES)
        values = vision_value(vision, first)
        with self._tab_lock, self.tab:
            show_image = gui.add_checkbox(
                "Camera image", True, hint="Show the live image in this browser", order=4
            )
            folder = gui.add_folder("Colour thresholds", order=10, expand_by_default=True)
            with folder:
                mode = gui.add_dropdown(
                    "Vision mode", ("aruco", "colour"), initial_value=vision.mode, order=10.0
                )
                range_ = gui.add_dropdown(
                    "Range", ranges, initial_value=HSV_LABELS[first], order=10.1
                )
                sliders = tuple(
                    gui.add_slider(
                        label,
                        min=0,
                        max=top,
                        step=1,
                        initial_value=values[k],
                        order=10.2 + 0.01 * k,
                    )
                    for k, (label, top) in enumerate(_SLIDERS)
                )
                gui.add_markdown(
                    "<small>OpenCV scale: H 0-179, S and V 0-255; H low above H high "
                    "wraps through red.</small>",
                    order=10.3,
                )
                save_vision = gui.add_button(
                    "Save thresholds" + (f" to {path}" if path else ""),
                    icon=viser.Icon.DEVICE_FLOPPY,
                    disabled=path is None,
                    hint=None if path else "Start the console with --config FILE to save",
                    order=10.4,
                )
            folder = gui.add_folder("Calibration", order=20, expand_by_default=True)
            with folder:
                prompt = gui.add_markdown(CornerClicks().prompt(path), order=20.0)
                calibrate = gui.add_button(
                    "Calibrate: click the tank corners",
                    icon=viser.Icon.CROSSHAIR,
                    order=20.1,
                )
                undo = gui.add_button("Undo corner", disabled=True, order=20.2)
                cancel = gui.add_button("Cancel", disabled=True, order=20.3)
                save_corners = gui.add_button(
                    "Save calibration", color="green", disabled=True, order=20.4
                )
        op = _Operator(
            client=client,
            show_image=show_image,
            mode=mode,
            range=range_,
            sliders=sliders,
            save_vision=save_vision,
            prompt=prompt,
            calibrate=calibrate,
            undo=undo,
            cancel=cancel,
            save_corners=save_corners,
        )
        op.shown = (first, values, vision.mode)
        with self._lock:
            self._operators[client.client_id] = op

        @op.show_image.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self._show_image_in(op, bool(event.target.value))

        @op.mode.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                op.sent_s = time.monotonic()
                self.set_mode(event.client_id, str(event.target.value), client=event.client)

        @op.range.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self._show_range(op, self._range_of(op), force=True)

        for slider in op.sliders:

            @slider.on_update
            def _(event: viser.GuiEvent) -> None:
                if event.client is None:
                    return  # set by the server to show the range in force
                name = self._range_of(op)
                hsv = tuple(int(s.value) for s in op.sliders)
                op.sent_s = time.monotonic()
                op.shown = (name, hsv, op.shown[2] if op.shown else "")
                self.set_hsv(event.client_id, name, hsv, client=event.client)

        @op.save_vision.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save_vision(event.client_id, client=event.client)

        @op.calibrate.on_click
        def _(event: viser.GuiEvent) -> None:
            self.begin_calibration(event.client_id, client=event.client)

        @op.undo.on_click
        def _(event: viser.GuiEvent) -> None:
            self.undo_corner(event.client_id)

        @op.cancel.on_click
        def _(event: viser.GuiEvent) -> None:
            self.end_calibration(event.client_id)

        @op.save_corners.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save_calibration(event.client_id, client=event.client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._operators.pop(client.client_id, None)

    def operator(self, client_id: int) -> _Operator | None:
        """The Camera-tab state of one operator's browser (for tests)."""
        with self._lock:
            return self._operators.get(client_id)

    @staticmethod
    def _range_of(op: _Operator) -> str:
        label = str(op.range.value)
        return next((n for n, v in HSV_LABELS.items() if v == label), HSV_NAMES[0])

    def _show_range(self, op: _Operator, name: str, *, force: bool = False) -> None:
        """Set one operator's sliders to the range in force (the server's own update:
        its ``on_update`` sees no client and sends nothing)."""
        cam = self.session.latest.camera
        if cam is None:
            return
        values = vision_value(cam.vision, name)
        shown = (name, values, cam.vision.mode)
        if not force and op.shown == shown:
            return
        op.shown = shown
        for slider, v in zip(op.sliders, values, strict=True):
            if int(slider.value) != v:
                slider.value = v
        if str(op.mode.value) != cam.vision.mode:
            op.mode.value = cam.vision.mode

    def _show_image_in(self, op: _Operator, on: bool) -> None:
        """One browser's camera image on or off: off shadows the shared image node with a
        water-coloured quad in that browser only (viser's scope rule)."""
        if on:
            if op.water_shadow is not None:
                op.water_shadow.remove()
                op.water_shadow = None
            return
        if op.water_shadow is not None:
            return
        t = self.config.tank
        hl, hw = 0.5 * t.length_m, 0.5 * t.width_m
        op.water_shadow = op.client.scene.add_mesh_simple(
            CAMERA_IMAGE,
            vertices=np.array(
                [[-hl, -hw, 0], [hl, -hw, 0], [hl, hw, 0], [-hl, hw, 0]], dtype=np.float32
            ),
            faces=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=self.scene.palette.water,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
            position=(hl, hw, _Z_IMAGE),
        )

    # --- commands (server-side checked: a visitor's forged message ends here too) ------
    def set_hsv(
        self,
        client_id: int | None,
        name: str,
        hsv: tuple[int, ...],
        *,
        client: viser.ClientHandle | None = None,
    ) -> bool:
        """Ask the session to set HSV range ``name``; returns whether it was sent."""
        cmd = SetHsv(name, tuple(hsv))
        cam = self.session.latest.camera
        try:
            if cam is not None:
                cmd.applied_to(cam.vision)  # refuse bad values in this browser at once
        except ConfigError as e:
            refuse(client, str(e))
            return False
        return self.panel.submit(client_id, cmd, client=client)

    def set_mode(
        self, client_id: int | None, mode: str, *, client: viser.ClientHandle | None = None
    ) -> bool:
        if mode not in ("aruco", "colour"):
            refuse(client, f"Unknown vision mode {mode!r}.")
            return False
        return self.panel.submit(client_id, SetVisionMode(mode), client=client)

    def save_vision(
        self, client_id: int | None, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Ask the session to write the mode and HSV ranges in force into the config file."""
        if self.config_path is None:
            refuse(client, "No config file: start the console with --config FILE.")
            return False
        cmd = SaveCamera(self.config_path, vision=True)
        return self.panel.submit(client_id, cmd, client=client)

    def begin_calibration(
        self, client_id: int | None, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Show one operator the raw camera frame to click the tank corners on."""
        if not self._gate(client_id, "calibrate", client):
            return False
        assert client_id is not None
        op = self.operator(client_id)
        if op is None:
            return False
        snap = self.session.latest
        cam = snap.camera
        frame = cam.frame.image if cam is not None and cam.frame is not None else None
        if frame is None and cam is not None and not cam.live:
            frame = self._grab(cam.camera.source, op.client)
        if frame is None:
            refuse(op.client, "No camera frame to calibrate on.")
            return False
        clicks = CornerClicks.begin(frame, self.config.tank)
        assert clicks.placement is not None  # begin() places the frame
        (w_m, h_m), (cx, cy) = clicks.placement.size_m, clicks.placement.centre_m
        rgb = np.ascontiguousarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)[::-1])
        with self._lock:
            self._clear_calibration(op)
            op.clicks = clicks
            # viser lays an image's first row at -y: flipped, image up is scene +y
            op.frame_node = op.client.scene.add_image(
                CALIBRATE_FRAME, rgb, w_m, h_m, format="jpeg", jpeg_quality=90,
                cast_shadow=False, receive_shadow=False, position=(cx, cy, _Z_CALIBRATE),
            )  # fmt: skip

        def on_click(event: viser.SceneClickEvent) -> None:
            self.click_corner(client_id, event.ray_origin, event.ray_direction)

        self.panel.claim_clicks(client_id, on_click)
        self._sync_calibration(op)
        return True

    def _grab(self, source: str, client: viser.ClientHandle) -> np.ndarray | None:
        """One frame from the camera when no tank world holds it (calibrating before the
        tank could open, e.g. with no corners yet)."""
        from hw.radio import HardwareError
        from hw.vision.capture import Capture

        try:
            with Capture(source) as cap:
                frame = cap.wait_for(1, 3.0)
        except HardwareError as e:
            refuse(client, str(e))
            return None
        return None if frame is None else np.asarray(frame.image)

    def click_corner(
        self,
        client_id: int | None,
        origin: tuple[float, float, float],
        direction: tuple[float, float, float],
    ) -> tuple[float, float] | None:
        """Record the image pixel a click ray hits on the raw frame (None if it misses)."""
        if not self._gate(client_id, "click a calibration corner", None) or client_id is None:
            return None
        op = self.operator(client_id)
        if op is None or not op.clicks.calibrating:
            return None
        hit = ray_on_plane(origin, direction, _Z_CALIBRATE)
        if hit is None:
            return None
        x, y = hit
        with self._lock:
            before = op.clicks
            op.clicks = before.clicked(x, y)
            if op.clicks is before:
                return None  # off the frame, or all four corners are in
            i = len(before.corners)
            uv = op.clicks.corners[i]
            sc = op.client.scene
            op.corner_nodes.append(
                sc.add_icosphere(
                    f"/calibrate/corner{i}",
                    radius=0.03,
                    color=(255, 40, 40),
                    position=(x, y, _Z_CALIBRATE + 0.01),
                )
            )
            sc.add_label(  # a child: removed with its corner
                f"/calibrate/corner{i}/label",
                CORNER_NAMES[i].split(" ")[0],
                position=(0.0, 0.0, 0.05),
                anchor="bottom-center",
            )
        self._sync_calibration(op)
        return uv

    def undo_corner(self, client_id: int | None) -> None:
        op = self.operator(client_id) if client_id is not None else None
        if op is None:
            return
        with self._lock:
            if op.clicks.can_undo:
                op.clicks = op.clicks.undone()
                op.corner_nodes.pop().remove()
        self._sync_calibration(op)

    def end_calibration(self, client_id: int | None) -> None:
        """Leave calibration: the raw frame goes, clicks place the goal again."""
        op = self.operator(client_id) if client_id is not None else None
        if op is None or client_id is None:
            return
        with self._lock:
            self._clear_calibration(op)
        self.panel.claim_clicks(client_id, None)
        self._sync_calibration(op)

    def save_calibration(
        self, client_id: int | None, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Re-calibrate from the four clicked corners and save them into the config file."""
        from hw.vision.calibration import Calibration, CalibrationError, tank_corners_m

        op = self.operator(client_id) if client_id is not None else None
        corners = op.clicks.corners if op is not None else ()
        if len(corners) != 4:
            if not self._gate(client_id, "save a calibration", client):
                return False
            refuse(client, "Click all four corners first.")
            return False
        try:
            cal = Calibration.from_points(np.array(corners), tank_corners_m(self.config.tank))
        except CalibrationError as e:
            refuse(client, f"Not a calibration: {e}. Undo and click again.")
            return False
        if not self.panel.submit(client_id, SetCorners(corners), client=client):
            return False
        if self.config_path is not None:
            self.panel.submit(client_id, SaveCamera(self.config_path, calibration=True))
        self.end_calibration(client_id)
        t = self.config.tank
        mm = 1000.0 / cal.px_per_m(0.5 * t.length_m, 0.5 * t.width_m)
        where = f"saved to {self.config_path}" if self.config_path else "not saved (no --config)"
        if client is not None:
            client.add_notification(
                "Calibrated",
                f"{mm:.2f} mm per pixel at the tank centre; {where}.",
                color="green",
                auto_close_seconds=6.0,
            )
        return True

    def _gate(self, client_id: int | None, what: str, client: viser.ClientHandle | None) -> bool:
        """The panel's operator check, for actions that are not (yet) a command."""
        return self.panel.gate.allow(client_id, what, client=client)

    def _clear_calibration(self, op: _Operator) -> None:
        for node in op.corner_nodes:
            node.remove()
        op.corner_nodes = []
        if op.frame_node is not None:
            op.frame_node.remove()
            op.frame_node = None
        op.clicks = CornerClicks()

    def _sync_calibration(self, op: _Operator) -> None:
        with self._lock:
            clicks = op.clicks
        op.prompt.content = clicks.prompt(self.config_path)
        op.calibrate.disabled = clicks.calibrating
        op.undo.disabled = not clicks.can_undo
        op.cancel.disabled = not clicks.calibrating
        op.save_corners.disabled = not clicks.can_save

    # --- drawing (render thread) ------------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Refresh the Camera tab and, at ``image_hz`` for a new frame or new settings,
        the image, the markers and the mask preview. Call it every render tick."""
        now = time.monotonic()
        if now - self._status_s >= 0.5:
            self._status_s = now
            text = self._status(snap)
            if text != self._status_text:
                self._status_text = text
                self.status.content = text
        cam = snap.camera
        frame = cam.frame if cam is not None and cam.live else None
        calibration = cam.calibration if cam is not None else None
        if cam is None or frame is None or calibration is None:
            if self._showing:
                self._hide()
            return
        self._sync_operators(cam, now)
        key = (frame.number, id(calibration), id(cam.vision))
        if key == self._drawn:
            return
        settings_changed = key[1:] != self._drawn[1:]
        if not settings_changed and now - self._last_image_s < self._period:
            return
        self._last_image_s = now
        self._drawn = key
        self._draw(cam, frame, calibration)

    def _draw(self, cam: CameraState, frame: Frame, calibration: Calibration) -> None:
        t0 = time.perf_counter()
        warp = self._warp
        if warp is None or warp.calibration is not calibration:
            warp = self._warp = TankWarp(calibration, self.config.tank, px_per_m=self._px_per_m)
        raster = warp.apply(np.asarray(frame.image))
        rgb = cv2.cvtColor(raster, cv2.COLOR_BGR2RGB)
        colour = cam.vision.mode == "colour"
        preview, counts = mask_preview(raster, cam.vision) if colour else (None, {})
        with self.server.atomic():
            self.image.image = rgb  # viser encodes the JPEG here
            self._draw_marks(cam.detections)
            if preview is not None:
                self.mask.image = preview
            self.mask_counts = counts
            if self.mask.visible != colour:
                self.mask.visible = colour
                self.mask_note.content = (
                    "" if colour else
                    "Vision mode **aruco**: the HSV thresholds apply in colour mode."
                )  # fmt: skip
            if not self._showing:
                self._showing = True
                self.image.visible = True
                self.scene.water.visible = False
                for h in (self.scene.box, *self.scene.fish):
                    h.opacity = _OVERLAY_OPACITY
        self.update_ms.append((time.perf_counter() - t0) * 1000.0)
        del self.update_ms[:-200]

    def _draw_marks(self, detections: Mapping[str, Detection]) -> None:
        for target, mark in self.marks.items():
            det = detections.get(target)
            label = self.labels[target]
            if det is None:
                if mark.visible:
                    mark.visible = False
                    label.visible = False
                continue
            p = det.pose
            mark.position = (p.x, p.y, _Z_MARK)
            mark.wxyz = _yaw(p.heading)
            label.position = (p.x, p.y + 0.06, _Z_MARK_LABEL)
            text = detection_label(target, det.confidence)
            if label.text != text:
                label.text = text
            if not mark.visible:
                mark.visible = True
                label.visible = True

    def _hide(self) -> None:
        self._showing = False
        self._drawn = (-1, -1, -1)
        with self.server.atomic():
            self.image.visible = False
            self.mask.visible = False
            self.scene.water.visible = True
            for h in (self.scene.box, *self.scene.fish):
                h.opacity = 1.0
            for target in self.marks:
                self.marks[target].visible = False
                self.labels[target].visible = False

    def _sync_operators(self, cam: CameraState, now: float) -> None:
        """Show the thresholds in force in every operator's sliders (unless that operator
        is changing them right now)."""
        with self._lock:
            ops = list(self._operators.values())
        for op in ops:
            if now - op.sent_s < 1.0:
                continue
            try:
                self._show_range(op, self._range_of(op))
            except Exception as e:  # one browser's failure must not stop the others'
                if not handle_removed(e):  # its browser left while this frame ran
                    logger.exception("syncing the thresholds of client %d", op.client.client_id)

    def _status(self, snap: Snapshot) -> str:
        cam = snap.camera
        if snap.replay_of:  # a recording: whatever world it came from, no frames in it
            return f"**Replay of {snap.replay_of}** — a trial log holds no camera frames."
        if cam is None or not cam.live:
            if snap.error and snap.error.startswith("hardware world unavailable"):
                return (
                    f"**Hardware unavailable** — {snap.error.split(': ', 1)[-1]}. "
                    "The simulator is running; there is no camera image."
                )
            if snap.world_kind != "sim":  # the camera world did not open
                why = snap.error or "not open"
                return f"**{WORLD_LABELS[snap.world_kind]}** — no camera image: {why}."
            return (
                "**Simulator** — no camera. Choose *Hardware in the loop* or *Hardware "
                "(tank)* under Run ▸ Scenario and world for the live image."
            )
        h = cam.health
        frame = cam.frame
        parts = [f"**Camera** {h.camera if h is not None else '?'}"]
        if snap.world_kind == "hil":
            parts[0] += " (hardware in the loop: the simulator's rendered frames)"
        if frame is not None:
            parts.append(f"frame {frame.number}")
        if h is not None and math.isfinite(h.frame_age_s):
            parts.append(f"{h.frame_age_s * 1000:.0f} ms old")
        if h is not None and math.isfinite(h.vision_ms):
            parts.append(f"vision {h.vision_ms:.1f} ms")
        parts.append(f"mode {cam.vision.mode}")
        if h is not None and h.link:
            parts.append(f"radio {h.link}")
        stop = h.stop_reason if h is not None else ""
        lines = [" · ".join(parts)]
        if stop:
            lines.append(f"Fish stopped: {stop}")
        if cam.detections:
            found = ", ".join(
                detection_label(k, d.confidence) for k, d in sorted(cam.detections.items())
            )
            lines.append(f"Detected: {found}")
        else:
            lines.append("Detected: nothing")
        if cam.note:
            lines.append(f"<small>{cam.note}</small>")
        return "  \n".join(lines)
