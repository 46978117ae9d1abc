"""The real tank as a :class:`core.world.World`: overhead camera in, fish radio out.

``observe()`` takes the newest camera frame, detects the fish and the box (searching
near their predicted poses while they are tracked), runs the tracking filter and returns
an :class:`~core.world.Observation` stamped with the frame's capture time.
``act(commands)`` maps each command to radio gears (:func:`hw.gears.to_gears`, the same
mapping the simulator uses) and sends one frame per fish, unless the :class:`Watchdog`
says stop: no fresh frame for ``radio.watchdog_s``, a fish lost, the radio link down, or
an operator's STOP. Then every fish gets stop frames and :attr:`TankWorld.status` says
why. ``advance(dt)`` waits on the real clock until the next tick.

A guard thread also stops the fish if ``act`` itself stops being called (the control
loop hung): the radio is shared with it under a lock.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from core.config import CameraConfig, Config, VisionConfig
from core.world import MotionCommand, Observation, Scenario, Tracked
from hw.gears import STOP_GEARS, to_gears
from hw.radio import HardwareError, Radio, Watchdog
from hw.vision.calibration import Calibration, CalibrationError
from hw.vision.capture import Capture, Frame
from hw.vision.detect import BOX, Detection, Detector, fish_key, make_detector, targets
from hw.vision.tracker import Tracker

__all__ = ["TankHealth", "TankWorld"]


@dataclass(frozen=True, slots=True)
class TankHealth:
    """What the console shows about the hardware.

    Attributes:
        stop_reason: why the fish are stopped ("" while they may move).
        camera: the capture's status (``"running"`` or what failed).
        link: radio link state (``"up"`` or why it is down).
        frame: number of the newest processed frame (0 before the first).
        frame_age_s: age of that frame at the last ``act`` [s] (nan before the first).
        vision_ms: time the last frame's detection took [ms].
        frame_to_radio_ms: capture of the last acted-on frame to its radio write [ms].
    """

    stop_reason: str
    camera: str
    link: str
    frame: int
    frame_age_s: float
    vision_ms: float
    frame_to_radio_ms: float


class TankWorld:
    """The tank world (implements :class:`core.world.World`).

    Args:
        config: the configuration (camera, vision, radio, fish sections).
        capture: a started :class:`Capture`; default opens ``config.camera.source``.
        radio: an opened :class:`Radio`; default opens ``config.radio.port``.
        calibration: image <-> tank mapping; default from ``config.camera.corners_px``.
        clock: the clock of the frames' capture times [s] (``time.monotonic`` for a real
            camera; the hardware-in-the-loop run passes the simulator's clock).
        sleep: how :meth:`advance` waits [s].
        guard: run the thread that stops the fish when ``act`` stalls.

    Raises:
        HardwareError: the camera or the radio port cannot be opened, or the camera is
            not calibrated; the message names what is missing.
    """

    def __init__(
        self,
        config: Config,
        capture: Capture | None = None,
        radio: Radio | None = None,
        *,
        calibration: Calibration | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        guard: bool = True,
    ) -> None:
        self._config = config
        if calibration is None:
            try:
                calibration = Calibration.from_config(config.camera, config.tank)
            except CalibrationError as e:
                raise HardwareError(str(e)) from None
        self._calibration = calibration
        self._detector: Detector = make_detector(config, calibration)
        self._fish_count = len(config.radio.fish_ids)
        self._names = targets(self._fish_count)
        self._tracker = Tracker(config.vision, self._names)
        self._clock = clock
        self._sleep = sleep
        self._watchdog = Watchdog(config.radio.watchdog_s)
        self._period_s = 1.0 / config.control.rate_hz
        """Time to the next ``act`` [s] (the last ``advance``'s): the watchdog looks that
        far ahead, so the stop goes out before the data is ``watchdog_s`` old, not after."""
        self._seen_s: list[float | None] = [None] * len(config.radio.fish_ids)
        """Capture time of each fish's last detection [s of ``clock``]."""
        self._lock = threading.Lock()  # guards the radio and the watchdog
        own_radio = radio is None
        if radio is None:
            # on the world's clock, and retried often enough that a port that comes back
            # gets its stop frames within the watchdog time (the default backoff grows
            # to 2 s)
            radio = Radio(
                config.radio,
                clock=clock,
                backoff_s=(0.05, max(0.05, 0.5 * config.radio.watchdog_s)),
            ).open()
        self._radio = radio
        try:
            if capture is None:
                capture = Capture(config.camera.source).start()
            self._capture = capture
        except HardwareError:
            if own_radio:
                radio.close()
            raise
        self._t0 = clock()
        self._goal: tuple[float, float] = (0.5 * config.tank.length_m, 0.5 * config.tank.width_m)
        self._obs: Observation | None = None
        self._frame: Frame | None = None
        self._frame_time_s: float | None = None
        self._acted_frame = 0
        self._stopped_reason = ""
        self._next_tick_s: float | None = None
        self._vision_ms = math.nan
        self._latency_ms = math.nan
        self._latencies_ms: list[float] = []
        self._detections: dict[str, Detection] = {}
        self._last_act_wall_s = time.monotonic()
        self._closed = threading.Event()
        self._guard: threading.Thread | None = None
        if guard:
            self._guard = threading.Thread(
                target=self._guard_loop, name="boxfish-guard", daemon=True
            )
            self._guard.start()

    # ------------------------------------------------------------------ World API
    @property
    def time_s(self) -> float:
        """Seconds since reset on the world's clock."""
        return self._clock() - self._t0

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        """Start a run: the goal comes from ``scenario``; the poses are whatever the
        camera sees (the tank cannot be rearranged by software)."""
        del seed  # nothing random on the tank
        self._goal = (float(scenario.goal[0]), float(scenario.goal[1]))
        self._t0 = self._clock()
        self._next_tick_s = None
        return self.observe()

    def observe(self) -> Observation:
        frame = self._capture.latest()
        if frame is not None and (self._frame is None or frame.number != self._frame.number):
            self._process(frame)
        if self._obs is None or self._obs.goal != self._goal:
            self._obs = self._observation()
        return self._obs

    def act(self, commands: Sequence[MotionCommand]) -> None:
        """Send the commands, or stop frames when the watchdog says so.

        Raises:
            ValueError: not one command per fish, or a command is not finite.
        """
        if len(commands) != self._fish_count:
            raise ValueError(f"need {self._fish_count} commands, got {len(commands)}")
        gears = [to_gears(c, self._config.fish_for(i)) for i, c in enumerate(commands)]
        fish = self._obs.fish if self._obs is not None else (None,) * self._fish_count
        # judged at the next tick: stop now if by then the newest frame or a fish's last
        # sighting would be older than watchdog_s (the promise is "within watchdog_s")
        ahead = self._clock() + self._period_s
        limit = self._watchdog.timeout_s
        lost = [
            i
            for i, tr in enumerate(fish)
            if tr is None
            or tr.lost
            or (i < len(self._seen_s) and (s := self._seen_s[i]) is not None and ahead - s > limit)
        ]
        with self._lock:
            self._last_act_wall_s = time.monotonic()
            radio = self._radio
            radio.ensure_link()  # a reconnect sends its stop burst first
            reason = self._watchdog.check(
                ahead,
                last_observation_s=self._frame_time_s,
                lost_fish=lost,
                link_up=radio.link_up,
                link_reason=radio.link_reason,
            )
            if reason:
                if reason != self._stopped_reason:
                    radio.stop_all(reason)  # the burst, once per new cause
                else:
                    radio.send([STOP_GEARS] * self._fish_count)
                self._stopped_reason = reason
                return
            self._stopped_reason = ""
            ok = radio.send(gears)
        frame = self._frame
        if ok and frame is not None and frame.number != self._acted_frame:
            self._acted_frame = frame.number
            self._latency_ms = (time.monotonic() - frame.received_s) * 1e3
            self._latencies_ms.append(self._latency_ms)

    def advance(self, dt: float) -> None:
        """Wait until the next tick ``dt`` after the previous one on the real clock (a
        late tick does not make the next one early)."""
        self._period_s = dt
        now = time.monotonic()
        nxt = (self._next_tick_s if self._next_tick_s is not None else now) + dt
        if nxt < now:
            nxt = now
        self._next_tick_s = nxt
        wait = nxt - now
        if wait > 0.0:
            self._sleep(wait)

    def set_goal(self, goal: tuple[float, float]) -> None:
        self._goal = (float(goal[0]), float(goal[1]))

    def stop_all(self, reason: str) -> None:
        """Operator STOP: stop frames now, and on every tick until :meth:`resume`."""
        with self._lock:
            self._watchdog.press_stop(reason or "operator pressed STOP")
            self._stopped_reason = self._watchdog.reason
            self._radio.stop_all(self._stopped_reason)

    def resume(self) -> None:
        """Release an operator STOP (the watchdog's own causes clear by themselves)."""
        with self._lock:
            self._watchdog.resume()

    def close(self) -> None:
        self._closed.set()
        if self._guard is not None:
            self._guard.join(timeout=1.0)
        with self._lock:
            self._radio.stop_all("closing")
            self._radio.close()
        self._capture.close()

    # ---------------------------------------------------------------- tank extras
    @property
    def camera(self) -> TankWorld:
        """The camera side of this world (:class:`hw.capabilities.HasCamera`): the tank itself."""
        return self

    @property
    def status(self) -> str:
        """Why the fish are stopped, or "" while they may move."""
        with self._lock:
            return self._stopped_reason

    @property
    def health(self) -> TankHealth:
        frame = self._frame
        age = math.nan if self._frame_time_s is None else self._clock() - self._frame_time_s
        return TankHealth(
            stop_reason=self.status,
            camera=self._capture.status,
            link="up" if self._radio.link_up else self._radio.link_reason,
            frame=0 if frame is None else frame.number,
            frame_age_s=age,
            vision_ms=self._vision_ms,
            frame_to_radio_ms=self._latency_ms,
        )

    @property
    def goal(self) -> tuple[float, float]:
        return self._goal

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def latest_frame(self) -> Frame | None:
        """The newest processed frame (for the console's live image)."""
        return self._frame

    @property
    def detections(self) -> dict[str, Detection]:
        """The newest frame's raw detections (for the console's markers)."""
        return dict(self._detections)

    @property
    def config(self) -> Config:
        """The configuration in force (with any :meth:`set_vision`/:meth:`set_camera`)."""
        return self._config

    def set_vision(self, vision: VisionConfig) -> None:
        """Detect with new vision settings (HSV ranges, mode, marker geometry).

        The newest frame is detected again at once, for :attr:`detections` only: the
        tracker keeps its estimates and folds in detections from the next frame on.
        Call it from the thread that calls :meth:`observe`.
        """
        config = dataclasses.replace(self._config, vision=vision).validate()
        self._detector = make_detector(config, self._calibration)
        self._config = config
        frame = self._frame
        if frame is not None:
            hints = self._tracker.hints(frame.time_s)
            self._detections = dict(self._detector.detect(frame.image, hints).detections)

    def set_camera(self, camera: CameraConfig) -> None:
        """Re-calibrate from new ``[camera]`` settings (the clicked tank corners). The
        tracker starts over: its estimates were in the old calibration's tank frame.

        Call it from the thread that calls :meth:`observe`.

        Raises:
            HardwareError: the new settings do not make a calibration.
        """
        config = dataclasses.replace(self._config, camera=camera).validate()
        try:
            calibration = Calibration.from_config(config.camera, config.tank)
        except CalibrationError as e:
            raise HardwareError(str(e)) from None
        self._calibration = calibration
        self._detector = make_detector(config, calibration)
        self._tracker = Tracker(config.vision, self._names)
        self._config = config
        self._frame = None  # the newest frame is processed again, with the new mapping

    def latencies_ms(self) -> list[float]:
        """Frame-to-radio latency of every acted-on frame so far [ms]."""
        return list(self._latencies_ms)

    # -------------------------------------------------------------------- inside
    def _process(self, frame: Frame) -> None:
        t = frame.time_s
        hints = self._tracker.hints(t)
        t0 = time.perf_counter()
        result = self._detector.detect(frame.image, hints)
        self._vision_ms = (time.perf_counter() - t0) * 1e3
        self._detections = dict(result.detections)
        est = self._tracker.update(t, result.detections)
        for i in range(len(self._seen_s)):
            e = est.get(fish_key(i))
            if e is not None and not e.lost:
                self._seen_s[i] = t - e.age_s
        self._frame = frame
        self._frame_time_s = t
        self._obs = self._observation()

    def _observation(self) -> Observation:
        frame = self._frame
        if frame is None:
            return Observation(
                time_s=self.time_s,
                frame=0,
                box=None,
                fish=(None,) * self._fish_count,
                goal=self._goal,
            )
        est = self._tracker.estimates(frame.time_s)

        def tracked(name: str) -> Tracked | None:
            e = est.get(name)
            return None if e is None else e.tracked()

        return Observation(
            time_s=frame.time_s - self._t0,
            frame=frame.number,
            box=tracked(BOX),
            fish=tuple(tracked(fish_key(i)) for i in range(self._fish_count)),
            goal=self._goal,
        )

    def _guard_loop(self) -> None:
        limit = self._config.radio.watchdog_s
        period = min(0.05, limit / 4)
        while not self._closed.wait(period):
            with self._lock:
                stalled = time.monotonic() - self._last_act_wall_s
                if stalled > limit and self._stopped_reason != "control loop stalled":
                    self._stopped_reason = "control loop stalled"
                    self._radio.stop_all(self._stopped_reason)
