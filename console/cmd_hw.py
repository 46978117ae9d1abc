"""``boxfish emulate-fish`` and ``boxfish calibrate``: the hardware commands.

``emulate-fish --port PORT`` drives simulated fish, in real time, with the radio frames
arriving on PORT (``--port pty`` makes a new pseudo-terminal and prints the path the
radio should open). ``calibrate`` writes the tank corners' image positions into the
config file's ``[camera] corners_px``: given as ``--corners "u,v;u,v;u,v;u,v"`` (lower
left, lower right, upper right, upper left), or else it saves one frame from the camera
as a PNG to read them off and says how to pass them.

A missing port or camera is one line naming it and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from console.cmd_plan import load_run_config

if TYPE_CHECKING:
    from hw.emulator import FishEmulator
    from hw.sim.world import SimWorld
    from hw.vision.capture import Frame

__all__ = ["parse_corners", "run_calibrate", "run_emulator", "serve_emulator"]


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
) -> None:
    """Run the emulated fish in real time: poll the port, advance the simulator.

    Args:
        emulator: a :class:`hw.emulator.FishEmulator`.
        world: its :class:`hw.sim.world.SimWorld`.
        step_s: simulated (and real) time per loop [s].
        report_s: how often a status line goes to ``out`` [s].
        duration_s: stop after this long [s]; None runs until Ctrl-C.
    """
    start = time.monotonic()
    next_report = start + report_s
    tick = start
    while duration_s is None or time.monotonic() - start < duration_s:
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
    parts.append(f"frames {stats.frames} malformed {stats.malformed}")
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
    try:
        serve_emulator(emulator, world, out=lambda s: print(s, flush=True))
    except KeyboardInterrupt:
        pass
    finally:
        s = emulator.stats
        print(
            f"stopped: {s.frames} frames, {s.malformed} malformed, "
            f"{s.skipped_bytes} stray bytes, missed {list(s.missed)}",
            flush=True,
        )
        if pty is not None:
            pty.close()
        else:
            port.close()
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

        raise HardwareError(
            f"camera source {source!r} opened but gave no frame in {timeout_s:g} s"
        )
    return frame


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
    corners_text = getattr(args, "corners", None)
    if not corners_text:
        source = args.source or config.camera.source
        try:
            frame = _grab_frame(source)
        except HardwareError as e:
            return _fail(str(e))
        png = Path(out).with_suffix(".calibrate.png")
        cv2.imwrite(str(png), frame.image)
        print(
            f"saved a {frame.image.shape[1]}x{frame.image.shape[0]} frame from {source!r} to "
            f"{png}.\nRead the tank corners' pixel positions off it and run\n"
            f'  boxfish calibrate --out {out} --corners "u,v;u,v;u,v;u,v"\n'
            "in the order lower-left (tank origin), lower-right, upper-right, upper-left."
        )
        return 0
    try:
        corners = parse_corners(corners_text)
        cal = Calibration.from_points(corners[:4], tank_corners_m(config.tank))
    except (ValueError, CalibrationError) as e:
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
