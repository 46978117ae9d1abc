"""``boxfish emulate-fish`` and ``boxfish calibrate``: the hardware commands.

``emulate-fish --port PORT`` drives simulated fish, in real time, with the radio frames
arriving on PORT (``--port pty`` makes a new pseudo-terminal and prints the path the
radio should open). ``calibrate`` writes the tank corners' image positions into the
config file's ``[camera] corners_px``: given as ``--corners "u,v;u,v;u,v;u,v"`` (lower
left, lower right, upper right, upper left), or clicked on one camera frame shown in a
small viser page (:class:`CornerPicker`, at ``--host``/``--port``). The frame is also
saved as a PNG next to the config file.

A missing port or camera is one line naming it and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from console.cmd_plan import load_run_config

if TYPE_CHECKING:
    from hw.emulator import FishEmulator
    from hw.sim.world import SimWorld
    from hw.vision.capture import Frame

__all__ = ["CornerPicker", "parse_corners", "run_calibrate", "run_emulator", "serve_emulator"]

CORNER_NAMES = ("lower-left (tank origin)", "lower-right", "upper-right", "upper-left")


def _fail(message: str) -> int:
    print(f"boxfish: {message}", file=sys.stderr)
    return 2


# ------------------------------------------------------------------ emulate-fish


def serve_emulator(
    emulator: FishEmulator,
    world: SimWorld,
    *,
    step_s: float = 0.01,
    report_s: float = 1.0,
    duration_s: float | None = None,
    out: Callable[[str], None] = print,
    stop: Callable[[], bool] = lambda: False,
) -> None:
    """Run the emulated fish in real time: poll the port, advance the simulator.

    Args:
        emulator: a :class:`hw.emulator.FishEmulator`.
        world: its :class:`hw.sim.world.SimWorld`.
        step_s: simulated (and real) time per loop [s].
        report_s: how often a status line goes to ``out`` [s].
        duration_s: stop after this long [s]; None runs until ``stop`` is set.
        stop: asked once a loop; True ends it (``run_emulator``'s answers True after
            Ctrl-C or SIGTERM).
    """
    start = time.monotonic()
    next_report = start + report_s
    tick = start
    while not stop() and (duration_s is None or time.monotonic() - start < duration_s):
        emulator.poll()
        world.advance(step_s)
        tick += step_s
        now = time.monotonic()
        if now >= next_report:
            next_report += report_s
            out(_status_line(emulator, world))
        if tick > now:
            time.sleep(tick - now)
        elif now - tick > 1.0:
            tick = now  # fell far behind (machine busy): do not race to catch up


def _status_line(emulator: FishEmulator, world: SimWorld) -> str:
    import math

    stats = emulator.stats
    truth = world.truth()
    parts = [f"t={truth.time_s:7.1f} s"]
    for i, f in enumerate(truth.fish):
        g = f.gears
        parts.append(
            f"fish{i} ({f.pose.x:.2f}, {f.pose.y:.2f}, {math.degrees(f.pose.heading):4.0f} deg)"
            f" gears {g.speed_gear}/{g.direction_gear}/{g.turn_mode}"
        )
    b = truth.box
    parts.append(f"box ({b.x:.2f}, {b.y:.2f})")
    parts.append(f"frames {stats.frames} malformed {stats.malformed} stale {stats.stale}")
    return "  ".join(parts)


def run_emulator(args: argparse.Namespace) -> int:
    """``boxfish emulate-fish --port PORT [--scenario S]``."""
    from core.scenarios import resolve
    from hw.emulator import FishEmulator, open_pty
    from hw.radio import HardwareError, open_serial
    from hw.sim.world import SimWorld

    config = load_run_config(args)
    scenario = resolve(args.scenario, config, 0)
    pty = None
    if args.port == "pty":
        pty, path = open_pty()
        port = pty
        print(f"emulated fish listening on {path}  (radio.port = {path!r})", flush=True)
    else:
        try:
            port = open_serial(args.port, config.radio.baudrate)
        except HardwareError as e:
            return _fail(str(e))
        print(f"emulated fish listening on {args.port}", flush=True)
    world = SimWorld(config, seed=0)
    world.reset(scenario)
    emulator = FishEmulator(config, world, port)
    # Ctrl-C (and SIGTERM) set a plain flag the loop reads, whatever SIGINT's inherited
    # disposition: a KeyboardInterrupt raised wherever the signal lands could land in
    # the physics engine's collision callbacks, which run under cffi, and cffi prints
    # and swallows an exception raised there. The handler takes no lock (a handler
    # that did could wait forever on one its own thread holds); time.sleep resumes
    # after it, so the loop sees the flag within a step.
    stopping = [False]

    def on_signal(_signum: int, _frame: object) -> None:
        stopping[0] = True

    previous: dict[int, Any] = {}
    try:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, on_signal)
        serve_emulator(
            emulator, world, out=lambda s: print(s, flush=True), stop=lambda: stopping[0]
        )
    except KeyboardInterrupt:
        pass  # a Ctrl-C before the handlers were in place
    finally:
        s = emulator.stats
        print(
            f"stopped: {s.frames} frames, {s.malformed} malformed, "
            f"{s.skipped_bytes} stray bytes, missed {list(s.missed)}, "
            f"{s.stale} stale, {s.unknown_fish} for unknown fish",
            flush=True,
        )
        if pty is not None:
            pty.close()
        else:
            port.close()
        for sig, handler in previous.items():
            if handler is not None:  # None: a handler not installed from Python
                signal.signal(sig, handler)
    return 0


# ------------------------------------------------------------------- calibrate


def parse_corners(text: str) -> tuple[tuple[float, float], ...]:
    """``"u,v;u,v;u,v;u,v"`` -> four or more (u, v) image points [px].

    Raises:
        ValueError: not at least four ``u,v`` pairs of numbers.
    """
    pts = []
    for part in text.replace(" ", "").strip(";").split(";"):
        try:
            u, v = (float(x) for x in part.split(","))
        except ValueError:
            raise ValueError(f"bad corner {part!r}: expected u,v in pixels") from None
        pts.append((u, v))
    if len(pts) < 4:
        raise ValueError(
            f"need 4 corners (lower-left; lower-right; upper-right; upper-left), got {len(pts)}"
        )
    return tuple(pts)


def _grab_frame(source: str, timeout_s: float = 5.0) -> Frame:
    from hw.vision.capture import Capture

    with Capture(source) as cap:
        frame = cap.wait_for(1, timeout_s)
    if frame is None:
        from hw.radio import HardwareError

        raise HardwareError(f"camera source {source!r} opened but gave no frame in {timeout_s:g} s")
    return frame


class CornerPicker:
    """A viser page showing one camera frame; the operator clicks the tank corners.

    The frame lies on the scene's ground plane, one scene unit per ``PX_PER_UNIT``
    pixels, centred on the origin with image right = +x and image up = +y; a click's
    ray meets that plane at the pixel clicked. Callbacks only record the click under a
    lock and redraw; :meth:`wait` returns the corners once "Save" is pressed.

    Args:
        image: the BGR frame.
        host: bind address of the page.
        port: its port (viser takes the next free one if it is busy).
    """

    PX_PER_UNIT = 100.0

    def __init__(self, image: object, *, host: str = "127.0.0.1", port: int = 8081) -> None:
        import cv2
        import numpy as np
        import viser

        img = np.asarray(image)
        self._h, self._w = int(img.shape[0]), int(img.shape[1])
        self._lock = threading.Lock()
        self._corners: list[tuple[float, float]] = []
        self._done = threading.Event()
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        sc = self.server.scene
        sc.set_up_direction("+z")
        sc.configure_environment_map(hdri=None)
        # viser lays an image's first row at -y; flip it so image up is scene +y (checked
        # in a browser: without the flip the picture shows upside down)
        rgb = np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB)[::-1])
        sc.add_image(
            "/frame", rgb, self._w / self.PX_PER_UNIT, self._h / self.PX_PER_UNIT,
            format="jpeg", receive_shadow=False, cast_shadow=False,
        )  # fmt: skip
        gui = self.server.gui
        self._help = gui.add_markdown(self._prompt())
        undo = gui.add_button("Undo last corner")
        self._save = gui.add_button("Save", disabled=True)

        @undo.on_click
        def _(_event: object) -> None:
            with self._lock:
                if self._corners:
                    self._corners.pop()
            self._redraw()

        @self._save.on_click
        def _(_event: object) -> None:
            with self._lock:
                ready = len(self._corners) == 4
            if ready:
                self._done.set()

        @sc.on_click()
        def _(event: viser.SceneClickEvent) -> None:
            self.click_ray(event.ray_origin, event.ray_direction)

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            fov = math.radians(30.0)
            half = 0.5 * max(self._h, self._w / max(client.camera.aspect, 0.1)) / self.PX_PER_UNIT
            with client.atomic():
                client.camera.fov = fov
                client.camera.up_direction = (0.0, 1.0, 0.0)
                client.camera.position = (0.0, 0.0, 1.05 * half / math.tan(fov / 2))
                client.camera.look_at = (0.0, 0.0, 0.0)

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    @property
    def corners(self) -> tuple[tuple[float, float], ...]:
        with self._lock:
            return tuple(self._corners)

    def pixel_of(self, x: float, y: float) -> tuple[float, float]:
        """Scene point on the frame -> image pixel (u right, v down) [px]."""
        k = self.PX_PER_UNIT
        return (x * k + 0.5 * self._w, 0.5 * self._h - y * k)

    def click_ray(
        self, origin: tuple[float, float, float], direction: tuple[float, float, float]
    ) -> tuple[float, float] | None:
        """Record the pixel a click ray hits (None if it misses the frame)."""
        ox, oy, oz = origin
        dx, dy, dz = direction
        if abs(dz) < 1e-12 or -oz / dz <= 0:
            return None
        s = -oz / dz
        u, v = self.pixel_of(ox + s * dx, oy + s * dy)
        if not (0.0 <= u <= self._w and 0.0 <= v <= self._h):
            return None
        with self._lock:
            if len(self._corners) >= 4:
                return None
            self._corners.append((u, v))
        self._redraw()
        return (u, v)

    def _prompt(self) -> str:
        n = len(self._corners)
        if n >= 4:
            return "All four corners set: press **Save** (or undo)."
        return f"Click the tank's **{CORNER_NAMES[n]}** corner ({n}/4 done)."

    def _redraw(self) -> None:
        with self._lock:
            pts = list(self._corners)
            self._help.content = self._prompt()
            self._save.disabled = len(pts) < 4
        sc = self.server.scene
        k = self.PX_PER_UNIT
        for i in range(4):
            name = f"/corner{i}"
            if i < len(pts):
                u, v = pts[i]
                pos = ((u - 0.5 * self._w) / k, (0.5 * self._h - v) / k, 0.02)
                sc.add_icosphere(name, radius=0.06, color=(255, 40, 40), position=pos)
                sc.add_label(f"{name}/label", CORNER_NAMES[i].split(" ")[0], position=(0, 0, 0.1))
            else:
                sc.remove_by_name(name)

    def wait(self, timeout_s: float | None = None) -> tuple[tuple[float, float], ...] | None:
        """Block until Save (the four corners) or the timeout (None)."""
        if not self._done.wait(timeout_s):
            return None
        return self.corners

    def close(self) -> None:
        self.server.stop()


def run_calibrate(args: argparse.Namespace) -> int:
    """``boxfish calibrate [--source S] [--corners "u,v;..."] --out FILE``."""
    import cv2

    from core.config import ConfigError
    from hw.radio import HardwareError
    from hw.vision.calibration import (
        Calibration,
        CalibrationError,
        save_calibration,
        tank_corners_m,
    )

    config = load_run_config(args)
    out = args.out or args.config
    if not out:
        return _fail("calibrate: say which config file to write (--out FILE or --config FILE)")
    corners_text = args.corners
    if corners_text:
        try:
            corners = parse_corners(corners_text)
        except ValueError as e:
            return _fail(f"calibrate: {e}")
    else:
        source = args.source or config.camera.source
        try:
            frame = _grab_frame(source)
        except HardwareError as e:
            return _fail(str(e))
        png = Path(out).with_suffix(".calibrate.png")
        cv2.imwrite(str(png), frame.image)
        picker = CornerPicker(frame.image, host=args.host, port=args.port)
        print(
            f"frame from {source!r} saved to {png}; open {picker.url} and click the tank "
            "corners: lower-left (origin), lower-right, upper-right, upper-left; then Save.",
            flush=True,
        )
        try:
            picked = picker.wait()
        finally:
            picker.close()
        if picked is None:
            return _fail("calibrate: no corners saved")
        corners = picked
    try:
        cal = Calibration.from_points(corners[:4], tank_corners_m(config.tank))
    except CalibrationError as e:
        return _fail(f"calibrate: {e}")
    try:
        saved = save_calibration(out, corners[:4], base=config)
    except ConfigError as e:
        return _fail(f"calibrate: {e}")
    mid = cal.px_per_m(0.5 * config.tank.length_m, 0.5 * config.tank.width_m)
    print(
        f"wrote [camera] corners_px to {out}: {len(saved.camera.corners_px)} corners, "
        f"{1000.0 / mid:.2f} mm per pixel at the tank centre"
    )
    return 0
