"""Hardware in the loop: the real camera/vision/radio code closed around the simulator.

::

    SimWorld --truth--> TankRenderer --image--> Capture (thread) --> TankWorld:
        detect -> track -> Observation -> Controller -> to_gears -> Radio
    --bytes--> pty slave ... pty master --> FishEmulator --gears--> SimWorld

Only the fish, the water and the camera's optics are simulated; every byte and every
pixel goes through the code that runs on the tank. :class:`HilWorld` is a
:class:`core.world.World` (plus the simulator's ``truth()`` and ``wall_contacts``, and the
tank's camera, :class:`hw.capabilities.HasCamera`), so :class:`trials.episode.Episode` drives
it with the same loop and metrics as a simulated trial (:func:`trials.hil.run_hil_trial`),
and the console's session drives it as ``boxfish console --world hil``.
Time is the simulator's: the loop runs as fast as the machine allows (the console paces
it at the speed an operator picks, as it paces the simulator), while the frame-to-radio
latency is measured on the real clock. :meth:`HilWorld.close` closes the pty, the radio
and the camera thread.

The camera renders the frame due at each control tick (frames sit on the
``sim.camera_hz`` grid, so the observed frame is 0-1 camera period old, as on the tank);
frames no tick would look at are not drawn (``render_all_frames`` draws them too).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import statistics
import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from core.config import Config
from core.geometry import Pose, wrap_angle
from core.world import MotionCommand, Observation, Scenario
from hw.emulator import FishEmulator, open_pty
from hw.radio import Radio
from hw.sim.world import SimWorld, Truth
from hw.tank import TankWorld
from hw.vision.capture import Capture
from hw.vision.detect import BOX, fish_key
from hw.vision.render import TankRenderer, TankView, default_corners_px

__all__ = ["HilWorld"]


def _percentile(values: Sequence[float], q: float) -> float:
    if not values:
        return math.nan
    return float(np.percentile(np.asarray(values), q))


class HilWorld:
    """The simulator seen through the tank's camera/vision and driven through its radio.

    Args:
        config: the configuration; ``camera.corners_px`` (default: the synthetic
            camera's corners) is both the renderer's camera and the calibration.
        seed: seeds the simulator and the renderer's noise.
        mode: vision mode; default ``config.vision.mode``.
        render_all_frames: draw every camera frame, not only the ones a tick observes.
    """

    def __init__(
        self,
        config: Config,
        *,
        seed: int = 0,
        mode: Literal["aruco", "colour"] | None = None,
        render_all_frames: bool = False,
    ) -> None:
        cam = config.camera
        if not cam.corners_px:
            corners = default_corners_px(cam.width_px, cam.height_px)
            cam = dataclasses.replace(cam, corners_px=corners)
        vision = config.vision if mode is None else dataclasses.replace(config.vision, mode=mode)
        self._pty, slave = open_pty()
        cfg = dataclasses.replace(
            config, camera=cam, vision=vision, radio=dataclasses.replace(config.radio, port=slave)
        ).validate()
        self.config = cfg
        self.sim = SimWorld(cfg, seed=seed)
        view = TankView.from_config(cfg.camera, cfg.tank)
        self._renderer = TankRenderer(cfg, rng=np.random.default_rng(seed + 7919), view=view)
        self._render_all = render_all_frames
        self._frames: queue.Queue[tuple[np.ndarray, float]] = queue.Queue()
        self._pushed = 0
        self._truths: dict[int, Truth] = {}
        self._pos_err_mm: list[float] = []
        self._head_err_deg: list[float] = []
        self._vision_ms: list[float] = []
        self._scored = 0
        self._capture = Capture(self._next_frame, reconnect_s=0.01).start()
        radio = Radio(cfg.radio).open()
        self._radio = radio
        self.tank = TankWorld(
            cfg,
            self._capture,
            radio,
            calibration=view.calibration,
            clock=lambda: self.sim.time_s,
            guard=False,  # simulated time: the loop cannot stall the (simulated) fish
        )
        self.emulator = FishEmulator(cfg, self.sim, self._pty)
        self._next_frame_k = 0

    # the camera thread's source: the frames the simulator side pushed, in order
    def _next_frame(self) -> tuple[np.ndarray, float] | None:
        try:
            return self._frames.get(timeout=0.05)
        except queue.Empty:
            return None

    def _shoot(self, truth: Truth | None = None) -> None:
        """Render the true scene (now, or the given snapshot) and hand it to the camera
        thread."""
        if truth is None:
            truth = self.sim.truth()
        image = self._renderer.render(truth.box, truth.fish_poses)
        self._pushed += 1
        self._truths[self._pushed] = truth
        self._frames.put((image, truth.time_s))

    # ------------------------------------------------------------------ World API
    @property
    def time_s(self) -> float:
        return self.sim.time_s

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        self.sim.reset(scenario, seed=seed)
        self._next_frame_k = 1
        self._shoot()
        self._wait_frame()
        return self.tank.reset(scenario)

    def observe(self) -> Observation:
        self._wait_frame()
        obs = self.tank.observe()
        self._score()
        return obs

    def act(self, commands: Sequence[MotionCommand]) -> None:
        self.tank.act(commands)
        self._deliver()

    def _deliver(self, timeout_s: float = 2.0) -> None:
        """Let the emulator read every frame the radio has written before time moves on.

        A pty hands bytes from slave to master through a kernel work queue, so they can
        arrive a moment after the write; waiting for them keeps the run deterministic
        (the fish get each tick's gears at the tick, not one physics chunk later).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            self.emulator.poll()
            s = self.emulator.stats
            if s.frames + s.malformed >= self._radio.frames_sent:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"HIL radio: {self._radio.frames_sent} frames sent, "
                    f"{s.frames + s.malformed} reached the emulator in {timeout_s:g} s"
                )
            time.sleep(0.0002)

    def advance(self, dt: float) -> None:
        hz = self.config.sim.camera_hz
        end = self.sim.time_s + dt
        due: Truth | None = None
        while (t_frame := self._next_frame_k / hz) <= end + 1e-9:
            self.sim.advance(max(t_frame - self.sim.time_s, 0.0))
            self._next_frame_k += 1
            if self._render_all:
                self._shoot()
            else:
                due = self.sim.truth()  # the newest frame the next tick can see
            self.emulator.poll()
        self.sim.advance(max(end - self.sim.time_s, 0.0))
        self.emulator.poll()
        if due is not None:
            # Drawn only now, after the rest of the tick's physics: on the tank the
            # world does not use the computer's time, so the frame-to-radio latency
            # must not include the simulator's work.
            self._shoot(due)

    def set_goal(self, goal: tuple[float, float]) -> None:
        self.tank.set_goal(goal)
        self.sim.set_goal(goal)

    def stop_all(self, reason: str) -> None:
        self.tank.stop_all(reason)
        self._deliver()

    def close(self) -> None:
        self.tank.close()  # stops the fish, closes the radio and the capture
        self._pty.close()
        self.sim.close()

    def resume(self) -> None:
        """Release an operator STOP (:class:`core.world.LatchesStop`, as the tank)."""
        self.tank.resume()

    @property
    def camera(self) -> TankWorld:
        """The tank side that sees the rendered frames (:class:`hw.capabilities.HasCamera`)."""
        return self.tank

    # ------------------------------------------------------- simulator pass-through
    def truth(self) -> Truth:
        return self.sim.truth()

    @property
    def wall_contacts(self) -> int:
        return self.sim.wall_contacts

    # -------------------------------------------------------------------- figures
    def _wait_frame(self) -> None:
        if self._capture.wait_for(self._pushed, 5.0) is None:
            raise RuntimeError(f"HIL camera did not deliver frame {self._pushed} within 5 s")

    def _score(self) -> None:
        frame = self.tank.latest_frame
        if frame is None or frame.number <= self._scored:
            return
        self._scored = frame.number
        truth = self._truths.pop(frame.number, None)
        for k in [k for k in self._truths if k < frame.number]:
            del self._truths[k]
        if truth is None:
            return
        self._vision_ms.append(self.tank.health.vision_ms)
        poses: dict[str, Pose] = {BOX: truth.box}
        for i, f in enumerate(truth.fish):
            poses[fish_key(i)] = f.pose
        for name, det in self.tank.detections.items():
            p = poses.get(name)
            if p is None:
                continue
            self._pos_err_mm.append(1000.0 * math.hypot(det.pose.x - p.x, det.pose.y - p.y))
            d = wrap_angle(det.pose.heading - p.heading)
            self._head_err_deg.append(abs(math.degrees(d)))

    def figures(self) -> dict[str, Any]:
        """The chain's figures so far (see :class:`HilResult`)."""
        lat = self.tank.latencies_ms()
        stats = self.emulator.stats
        return {
            "vision_error_mm": (
                statistics.median(self._pos_err_mm) if self._pos_err_mm else math.nan
            ),
            "vision_heading_error_deg": (
                statistics.median(self._head_err_deg) if self._head_err_deg else math.nan
            ),
            "frame_to_radio_ms": {"p50": _percentile(lat, 50.0), "p99": _percentile(lat, 99.0)},
            "vision_ms": {
                "p50": _percentile(self._vision_ms, 50.0),
                "p99": _percentile(self._vision_ms, 99.0),
            },
            "malformed_frames": stats.malformed,
            "radio_frames": stats.frames,
            "frames": self._pushed,
        }
