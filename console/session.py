"""The console's session: one thread that owns the world, the controller and all state.

GUI callbacks never touch control state (see DESIGN.md, "Threads in the console"):
they put one of the small frozen commands of :mod:`console.commands` on the session's
queue with :meth:`Session.submit`. The session thread drains the queue and runs the
episode — :class:`trials.episode.Episode`, the one runner ``boxfish trial`` uses, so
success and the time limit are judged as there — one control period at a time,
advancing the world in as many pieces as it draws frames at the chosen speed (paced on
its clock, ``time.monotonic`` unless one is given), and publishes a frozen
:class:`~console.snapshot.Snapshot`. Rendering reads :attr:`Session.latest` and draws it.
:meth:`Session.wait_for` blocks until a published snapshot satisfies a condition, and
:meth:`Session.flush` until every command submitted before it has been applied (the
snapshot published after them is returned): scripts and tests wait on these, not on
time.

An error in the world, the controller or a command stops every fish
(``world.stop_all``) and is reported in the snapshot; the thread keeps running so an
operator can reset.

A world with a camera (the tank, or the hardware-in-the-loop world) is also watched
while idle: its newest frame is observed at the control rate without stepping the
controller, so the console's live image and detections keep up before Start. The
camera commands (:class:`~console.commands.SetHsv`,
:class:`~console.commands.SetVisionMode`, :class:`~console.commands.SetCorners`,
:class:`~console.commands.SaveCamera`) retune and re-calibrate it between ticks and
write the settings in force into the config file;
:class:`~console.snapshot.CameraState` in each snapshot says what the camera sees.

Public names: :class:`Session`, :data:`WorldFactory`, :func:`default_world_factory`,
:func:`hardware_available`, :func:`camera_world`.
"""

from __future__ import annotations

import collections
import dataclasses
import importlib
import json
import logging
import math
import queue
import re
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from console.commands import (
    CONSOLE,
    Command,
    Excite,
    Heartbeat,
    ManualDrive,
    OperatorGone,
    Origin,
    Pause,
    Release,
    Reset,
    SaveCamera,
    SelectWorld,
    SetControl,
    SetCorners,
    SetFuzzy,
    SetGoal,
    SetHsv,
    SetPose,
    SetSpeed,
    SetVisionMode,
    Start,
    Step,
    StopAll,
    TakeOver,
    vision_value,
)
from console.recorder import Recorder, RunsFolder
from console.snapshot import (
    SITUATION_CODES,
    TELEMETRY_WINDOW_S,
    CameraState,
    ExcitationState,
    ManualState,
    RecordingState,
    RunState,
    Snapshot,
    Speed,
    Telemetry,
    Trails,
    WorldKind,
)
from core.config import Config, ConfigError, config_to_dict
from core.controller import box_theta
from core.decision import Decision
from core.geometry import Pose
from core.scenarios import resolve
from core.world import (
    STOP,
    Controller,
    ControllerFactory,
    LatchesStop,
    MotionCommand,
    Observation,
    Posable,
    Retunable,
    Scenario,
    TakesGains,
    World,
)
from hw.capabilities import HasCamera
from hw.gears import STRAIGHT, Gears, steady_values, to_gears
from trials.episode import Episode, Outcome, default_controller
from trials.excite import (
    ExciteController,
    excitation_plan,
    excitation_scenario,
)
from trials.log import RecordWriter, open_writer
from trials.results import TrialResult

if TYPE_CHECKING:
    from hw.tank import TankWorld

__all__ = [
    "Session",
    "WorldFactory",
    "camera_world",
    "default_world_factory",
    "hardware_available",
]

logger = logging.getLogger(__name__)

REST_SPEED_M_S = 0.005
"""After a stop the simulator coasts until every fish is slower than this [m/s]..."""
COAST_LIMIT_S = 10.0
"""...or for at most this long [s of world time]."""
RECORDING_CLOSE_S = 2.0
"""At a reset, how long the session waits at most for the last run's writer [s]."""
TICK_TIMES_KEPT = 20000
"""How many of the latest step durations :meth:`Session.tick_times_ms` keeps."""

# ------------------------------------------------------------------------ helpers


@dataclasses.dataclass
class _Manual:
    """A fish steered by hand, as the session thread keeps it."""

    owner: int | None
    speed_gear: int = 0
    direction_gear: int = STRAIGHT
    heard: float = 0.0
    """When input or the owner's ping answer last arrived [s, session clock]."""
    stopped: str = ""


class _Flush:
    """A marker on the command queue (:meth:`Session.flush`): set once the session
    thread has applied every command before it and published a snapshot."""

    __slots__ = ("done", "snapshot")

    def __init__(self) -> None:
        self.done = threading.Event()
        self.snapshot: Snapshot | None = None


class _Ring:
    """Fixed-capacity ring of float rows (written by the session thread only)."""

    def __init__(self, capacity: int, width: int) -> None:
        self._data = np.zeros((capacity, width))
        self._n = 0
        self._i = 0

    def clear(self) -> None:
        self._n = 0
        self._i = 0

    def append(self, row: Sequence[float]) -> None:
        self._data[self._i] = row
        self._i = (self._i + 1) % self._data.shape[0]
        self._n = min(self._n + 1, self._data.shape[0])

    def ordered(self) -> np.ndarray:
        """A fresh ``(n, width)`` copy, oldest row first."""
        if self._n < self._data.shape[0]:
            return self._data[: self._n].copy()
        return np.concatenate((self._data[self._i :], self._data[: self._i]))


def hardware_available() -> bool:
    """Whether the hardware world (``hw.tank``) can be imported."""
    try:
        importlib.import_module("hw.tank")
    except (ImportError, OSError):  # the module, or a device library underneath, missing
        logger.debug("hw.tank does not import", exc_info=True)
        return False
    return True


def camera_world(world: World | None) -> TankWorld | None:
    """The camera side of ``world`` (:class:`hw.capabilities.HasCamera`: the tank, or
    the tank inside a hardware-in-the-loop world), or None."""
    return world.camera if isinstance(world, HasCamera) else None


WorldFactory = Callable[[WorldKind, Config, int], World]


def default_world_factory(kind: WorldKind, config: Config, seed: int) -> World:
    """The simulator, the hardware-in-the-loop world (``"hil"``: :class:`hw.hil.HilWorld`,
    seeded with ``seed``) or the tank (``"hw"``)."""
    # imported here: the simulator alone need not load the camera stack
    if kind == "hw":
        from hw.tank import TankWorld

        return TankWorld(config)
    if kind == "hil":
        from hw.hil import HilWorld

        return HilWorld(config, seed=seed)
    from hw.sim.world import SimWorld

    return SimWorld(config, seed=seed)


def _release_stop(world: World) -> None:
    """Let the fish move again: the tank latches a stop (STOP, pause, reset) until its
    ``resume()`` (:class:`core.world.LatchesStop`), so Start and Step release it; the
    simulator does not latch."""
    if isinstance(world, LatchesStop):
        world.resume()


def _device_error(e: BaseException) -> str:
    """One line on why the tank could not be opened: a missing camera, port or
    calibration says what is missing (its message names it); anything else its type."""
    if type(e).__name__ in ("HardwareError", "ConfigError", "CalibrationError"):
        return str(e)
    return "".join(traceback.format_exception_only(type(e), e)).strip()


# ------------------------------------------------------------------------ session


def _action_of(cmd: Command) -> tuple[str, dict[str, Any]] | None:
    """What the recording says of an operator's command: its kind and data (None for
    the browsers' heartbeats)."""
    if isinstance(cmd, Heartbeat):
        return None
    if isinstance(cmd, SetGoal):
        return "goal", {"x": cmd.x, "y": cmd.y, "text": f"({cmd.x:.2f}, {cmd.y:.2f}) m"}
    if isinstance(cmd, SetPose):
        p = cmd.pose
        what = "box" if cmd.target == "box" else f"fish {cmd.target}"
        return "drag", {
            "target": cmd.target,
            "pose": [p.x, p.y, p.heading],
            "text": f"{what} to ({p.x:.2f}, {p.y:.2f}) m",
        }
    if isinstance(cmd, SetFuzzy | SetControl):
        detail: dict[str, Any] = {}
        if isinstance(cmd, SetFuzzy):
            for name, fc in (("sync", cmd.sync), ("push", cmd.push)):
                if fc is not None:
                    detail[name] = config_to_dict(fc.spec)
            return "fuzzy", {**detail, "text": " and ".join(detail) + " sets"}
        return "gains", {"control": config_to_dict(cmd.control)}
    if isinstance(cmd, StopAll):
        return "stop", {"reason": cmd.reason, "text": cmd.reason}
    if isinstance(cmd, ManualDrive):
        return "manual", {
            "fish": cmd.fish,
            "speed_gear": cmd.speed_gear,
            "direction_gear": cmd.direction_gear,
            "text": f"fish {cmd.fish} gears {cmd.speed_gear}/{cmd.direction_gear}",
        }
    if isinstance(cmd, TakeOver | Release):
        kind = "take over" if isinstance(cmd, TakeOver) else "release"
        return kind, {"fish": cmd.fish, "text": f"fish {cmd.fish}"}
    if isinstance(cmd, OperatorGone):
        return "operator gone", {"text": cmd.reason}
    name = type(cmd).__name__
    detail = {}
    for f in dataclasses.fields(cmd):
        v = getattr(cmd, f.name)
        detail[f.name] = v.value if hasattr(v, "value") else v
    try:
        json.dumps(detail)
    except (TypeError, ValueError):
        detail = {"text": repr(cmd)[:200]}
    return re.sub(r"(?<!^)(?=[A-Z])", " ", name).lower(), detail


class Session:
    """Owns the world and the controller; runs them on its own thread.

    Args:
        config: the configuration (validated).
        world: ``"sim"``, ``"hil"`` or ``"hw"``; an unavailable tank falls back to
            the simulator and says so in the snapshot (``boxfish console`` refuses to
            start instead).
        scenario: ``paper``, ``random`` or a TOML file.
        seed: seed of the random scenario and of the simulator.
        world_factory: builds a world (tests inject their own).
        controller_factory: builds a controller.
        clock: the wall clock that paces the world at 1x-10x [s] (tests pass one they
            move by hand); :meth:`wait_for` and :meth:`flush` time out on the real one.
            The manual dead-man (``console.manual_timeout_s``) counts on it too.
        runs: where every run is recorded (:class:`console.recorder.RunsFolder`); None
            records nothing there.
        log_file: a file every run is recorded to as well (``boxfish console --log``;
            ``.mcap`` writes MCAP), replaced by each new run.
    """

    def __init__(
        self,
        config: Config,
        *,
        world: WorldKind = "sim",
        scenario: str = "paper",
        seed: int = 0,
        world_factory: WorldFactory = default_world_factory,
        controller_factory: ControllerFactory = default_controller,
        clock: Callable[[], float] = time.monotonic,
        runs: RunsFolder | None = None,
        log_file: str | None = None,
    ) -> None:
        self.config = config
        self._runs = runs
        self._log_file = log_file
        self._clock = clock
        self._queue: queue.SimpleQueue[tuple[Command, Origin] | _Flush] = queue.SimpleQueue()
        self._world_factory = world_factory
        self._controller_factory = controller_factory
        self._cond = threading.Condition()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._hw_available = hardware_available()

        # --- everything below is owned by the session thread after start() ---
        self._world_kind: WorldKind = world
        self._scenario_name = scenario
        self._seed = seed
        self._world: World | None = None
        self._controller: Controller | None = None
        self._episode: Episode | None = None
        """The episode under way on ``_world`` (:mod:`trials.episode`): the one runner,
        so the console judges success and the time limit as ``boxfish trial`` does."""
        self._result: TrialResult | None = None
        self._state = RunState.READY
        self._speed = Speed.X1
        self._goal: tuple[float, float] = (0.0, 0.0)
        self._obs: Observation | None = None
        self._decision: Decision | None = None
        self._commands: tuple[MotionCommand, ...] = (STOP, STOP)
        self._message = ""
        self._error: str | None = None
        self._success_time: float | None = None
        self._ticks = 0
        self._substep = 0
        self._step_pending = False
        self._coasting = False
        self._coast_until = 0.0
        self._seq = 0
        self._camera_note = ""
        self._watched_frame = -1
        self._watch_preview_s = 0.0
        self._rate_wall0 = 0.0
        self._rate_world0 = 0.0
        self._rtf = 0.0
        self._last_publish = 0.0
        self._flushes: list[_Flush] = []
        self._tick_ms: collections.deque[float] = collections.deque(maxlen=TICK_TIMES_KEPT)
        self._guard_reason = ""
        self._manual: dict[int, _Manual] = {}
        self._recorder: Recorder | None = None
        self._recording: tuple[str, str | None] | None = None
        self._excite: ExciteController | None = None
        """The excitation the episode runs (the Model folder), until the next reset."""
        self._excite_outcome = ""
        self._excite_log: str | None = None
        window = int(math.ceil(TELEMETRY_WINDOW_S * config.control.rate_hz)) + 1
        self._tele = _Ring(window, 11)
        self._trail = _Ring(window, 6)
        self._latest = Snapshot(
            seq=0,
            state=RunState.READY,
            speed=Speed.X1,
            world_kind=world,
            scenario=scenario,
            seed=seed,
            time_s=0.0,
            goal=(0.0, 0.0),
            observation=None,
            decision=None,
            truth=None,
            commands=(STOP, STOP),
            gears=None,
            actual_speed=(0.0, 0.0),
            message="starting",
            hw_available=self._hw_available,
        )

    # --- public, any thread ------------------------------------------------------
    @property
    def latest(self) -> Snapshot:
        """The most recently published snapshot (never blocks)."""
        return self._latest

    def tick_times_ms(self) -> list[float]:
        """How long the session thread's last world steps took [ms], oldest first (at
        most :data:`TICK_TIMES_KEPT`): each is one display step of the run, the
        controller's tick with it when one falls due (``boxfish soak`` reports their
        99th percentile)."""
        return list(self._tick_ms)

    def submit(self, command: Command, origin: Origin = CONSOLE) -> None:
        """Queue an operator command for the session thread (never blocks); ``origin``
        says who sent it (the run's recording logs it with each action)."""
        self._queue.put((command, origin))

    def start(self) -> None:
        """Start the session thread (builds the world on it)."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="boxfish-session", daemon=True)
        self._thread.start()

    def wait_for(self, predicate: Callable[[Snapshot], bool], timeout: float = 5.0) -> Snapshot:
        """Block until a published snapshot satisfies ``predicate`` [s of timeout].

        Raises:
            TimeoutError: with the last snapshot's state when it does not happen.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self._latest):
                left = deadline - time.monotonic()
                if left <= 0:
                    s = self._latest
                    raise TimeoutError(
                        f"session: condition not met in {timeout} s "
                        f"(state {s.state.value}, t={s.time_s:.2f} s, {s.message!r})"
                    )
                self._cond.wait(left)
            return self._latest

    def flush(self, timeout: float = 5.0) -> Snapshot:
        """Block until the session thread has applied every command submitted before
        this call, and return the snapshot it published after them [s of timeout].

        A barrier for callers that must know their commands took effect (or that a
        command did not), without waiting on time: commands are applied in the order
        they were submitted.

        Raises:
            TimeoutError: with the last snapshot's state when the thread does not get
                there (it is not running, or hangs).
        """
        marker = _Flush()
        self._queue.put(marker)
        if not marker.done.wait(timeout) or marker.snapshot is None:
            s = self._latest
            raise TimeoutError(
                f"session: queued commands not applied in {timeout} s "
                f"(state {s.state.value}, t={s.time_s:.2f} s, {s.message!r})"
            )
        return marker.snapshot

    def close(self, timeout: float = 5.0) -> None:
        """Stop the fish, close the world and end the thread."""
        self._closing.set()
        self._queue.put((Pause(), CONSOLE))  # wake the loop
        if self._thread is not None:
            self._thread.join(timeout)

    # --- the session thread ---------------------------------------------------------
    def _run(self) -> None:
        self._guard(self._open_world, self._world_kind, self._scenario_name, self._seed)
        self._publish()
        next_due = self._clock()
        while not self._closing.is_set():
            active = self._active()
            watching = not active and camera_world(self._world) is not None
            if active:
                timeout = max(0.0, next_due - self._clock())
            elif watching:
                timeout = max(0.0, next_due - self._clock())
            else:
                timeout = 0.5
            changed = self._drain(timeout)
            if self._closing.is_set():
                break
            now = self._clock()
            active = self._active()
            if active and now >= next_due:
                n, wall_dt = self._pacing()
                began = time.perf_counter()
                if self._running():
                    self._guard(self._substep_once, n)
                else:
                    self._guard(self._coast_once, n)
                self._tick_ms.append(1000.0 * (time.perf_counter() - began))
                if not self._world_paced():
                    next_due = max(next_due + wall_dt, now - 0.25)
                else:
                    next_due = now
                changed = True
            elif watching and not active and now >= next_due:
                changed = self._watch() or changed
                next_due = max(next_due + 1.0 / self.config.control.rate_hz, now - 0.25)
            elif not active:
                next_due = self._clock()
            if changed:
                self._publish_throttled()
            if self._flushes:
                self._release_flushes()
        self._shutdown()

    def _drain(self, timeout: float) -> bool:
        """Apply queued commands, waiting up to ``timeout`` [s] for the first."""
        changed = False
        try:
            cmd = self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return False
        while True:
            if isinstance(cmd, _Flush):
                self._flushes.append(cmd)  # released once this iteration has published
            else:
                command, origin = cmd
                self._note_action(command, origin)
                self._guard(self._apply, command, origin)
                changed = True
            try:
                cmd = self._queue.get_nowait()
            except queue.Empty:
                return changed

    def _guard(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn``; on any error stop the fish and report it (never raise)."""
        try:
            fn(*args)
        except ConfigError as e:
            self._message = f"refused: {e}"
        except Exception as e:  # the session thread's boundary: stop the fish, carry on
            detail = "".join(traceback.format_exception_only(type(e), e)).strip()
            self._error = detail
            self._state = RunState.ERROR
            self._step_pending = False
            self._message = f"error: {detail}"
            self._stop_fish(f"console error: {detail}")
            logger.exception("session: %s failed; every fish stopped", fn.__name__)

    def _stop_fish(self, reason: str) -> None:
        self._commands = (STOP, STOP)
        if self._world is None:
            return
        try:
            self._world.stop_all(reason)
        except Exception:  # runs inside the thread's error handler too: it must not raise
            logger.exception("session: stopping the fish failed (%s)", reason)

    def _world_paced(self) -> bool:
        """The tank's advance() waits on the real clock itself. (The hardware-in-the-loop
        world runs on the simulator's clock, as in ``boxfish trial --hil``: it is paced
        here like the simulator, at every speed the machine can keep up with.)"""
        return self._world_kind == "hw"

    def _pacing(self) -> tuple[int, float]:
        """Display substeps per control period and wall seconds per substep."""
        period = 1.0 / self.config.control.rate_hz
        if self._world_paced():
            return 1, 0.0
        factor = self._speed.factor
        if math.isinf(factor):
            return 1, 0.0
        # Split each control period so the world is shown near render_hz.
        n = max(1, round(self.config.console.render_hz * period / factor))
        return n, period / n / factor

    # --- building and resetting -----------------------------------------------------
    def _open_world(self, kind: WorldKind, scenario: str, seed: int) -> None:
        """Build the world of ``kind`` (the new one first: if it cannot be built, the
        old one stays in charge) and reset it to ``scenario``."""
        if kind != "sim" and not self._hw_available:  # HIL runs the tank's code too
            kind = "sim"
            self._error = "hardware world unavailable"
            self._message = "hardware world unavailable: running the simulator"
        try:
            new = self._world_factory(kind, self.config, seed)
        except (RuntimeError, ValueError, OSError) as e:  # HardwareError, Config/CalibrationError
            if kind != "hw":
                raise
            detail = _device_error(e)
            self._error = f"hardware world unavailable: {detail}"
            self._message = "hardware world unavailable"
            if self._world is not None:
                return  # keep driving the world we have
            kind = "sim"
            new = self._world_factory(kind, self.config, seed)
        old = self._world
        if old is not None:
            self._stop_fish("switching worlds")
            try:
                old.close()
            except (RuntimeError, ValueError, OSError):  # the new world takes over anyway
                logger.exception("session: closing the %s world failed", self._world_kind)
        self._world = new
        self._world_kind = kind
        if self._controller is None:
            self._controller = self._controller_factory(self.config)
        self._reset(scenario, seed)

    def _reset(
        self,
        scenario_name: str,
        seed: int,
        *,
        excite: ExciteController | None = None,
        layout: Scenario | None = None,
    ) -> None:
        """Start over from ``scenario_name`` (or the ``layout`` given), driven by the
        controller, or by ``excite`` (an excitation: the scenario's name is kept for
        the next reset)."""
        scen: Scenario = layout if layout is not None else resolve(scenario_name, self.config, seed)
        assert self._world is not None and self._controller is not None
        self._stop_fish("reset")
        if self._episode is not None:
            self._episode.close()  # closes the recording of the run it held
        self._closed_recording()
        self._manual.clear()
        self._excite, self._excite_outcome, self._excite_log = excite, "", None
        # a new episode each time: the config may have changed (the camera's settings)
        self._episode = Episode(
            self._world,
            excite if excite is not None else self._controller,
            self.config,
            record_trace=False,
            time_limit_s=5.0 * excite.plan.total_s + 120.0 if excite is not None else None,
        )
        self._obs = self._episode.reset(scen, seed)
        self._result = None
        self._scenario_name = scenario_name
        self._seed = seed
        self._goal = self._obs.goal
        self._state = RunState.READY
        self._step_pending = False
        self._coasting = False
        self._substep = 0
        self._ticks = 0
        self._guard_reason = ""
        self._success_time = None
        self._mark_rate()
        self._commands = (STOP, STOP)
        self._tele.clear()
        self._trail.clear()
        if not (self._error or "").startswith("hardware world unavailable"):
            self._error = None  # an unavailable tank stays reported until it is picked again
        self._message = f"reset: {scen.name}"
        self._preview()

    def _preview(self) -> None:
        """Plan from the current world without touching the controller's state.

        While not running, the operator still sees what the controller would do
        (a moved goal re-plans at once): the controller previews, its state untouched.
        """
        if self._episode is None or self._controller is None:
            return
        self._obs = self._episode.observe()
        deciding = self._excite if self._excite is not None else self._controller
        self._decision = deciding.preview(self._obs)

    # --- commands --------------------------------------------------------------------
    def _apply(self, cmd: Command, origin: Origin = CONSOLE) -> None:
        world = self._world
        if isinstance(cmd, TakeOver | Release | ManualDrive | Heartbeat | OperatorGone):
            self._apply_manual(cmd, origin)
            return
        if isinstance(cmd, StopAll):
            self._stop_fish(cmd.reason)
            if self._excite is not None and not self._excite_outcome:
                self._finish_excitation("stopped")  # after the stop: it waits on the writer
            self._end_manual(f"STOP: {cmd.reason}")
            self._step_pending = False
            if self._state is not RunState.ERROR:
                self._state = RunState.STOPPED
                self._start_coasting()
            self._message = f"all fish stopped: {cmd.reason}"
            return
        if isinstance(cmd, SelectWorld):
            if cmd.kind != "sim" and not self._hw_available:
                self._error = "hardware world unavailable"
                self._message = "hardware world unavailable"
                return
            self._error = None
            if cmd.kind != self._world_kind or world is None:
                self._open_world(cmd.kind, self._scenario_name, self._seed)
            return
        if isinstance(cmd, Reset):
            if world is None:
                self._open_world(
                    self._world_kind,
                    cmd.scenario or self._scenario_name,
                    self._seed if cmd.seed is None else cmd.seed,
                )
            else:
                self._reset(
                    cmd.scenario or self._scenario_name,
                    self._seed if cmd.seed is None else cmd.seed,
                )
            return
        if isinstance(cmd, SetFuzzy):
            if not isinstance(self._controller, Retunable):
                raise ConfigError("fuzzy", "this controller cannot be retuned while running")
            self._controller.set_fuzzy(sync=cmd.sync, push=cmd.push)
            self._message = "fuzzy tuning replaced"
            if not self._running():
                self._preview()
            return
        if isinstance(cmd, SetControl):
            cmd.control.validate("control")
            if not isinstance(self._controller, TakesGains):
                raise ConfigError("control", "this controller cannot take new gains while running")
            self._controller.set_control(cmd.control)
            self.config = self.config.replace(control=cmd.control)
            self._message = "control gains replaced"
            if not self._running():
                self._preview()
            return
        if isinstance(cmd, SetHsv | SetVisionMode | SetCorners | SaveCamera):
            try:
                self._apply_camera(cmd)
            except ConfigError as e:
                self._camera_note = f"refused: {e}"
                raise
            return
        if isinstance(cmd, SetSpeed):
            self._speed = cmd.speed
            self._mark_rate()
            self._message = f"speed {cmd.speed.value}"
            return
        if world is None:
            raise RuntimeError("no world (reset to try again)")
        if isinstance(cmd, Excite):
            self._start_excitation(cmd)
            return
        if isinstance(cmd, Start | Step) and self._excite_outcome:
            self._message = f"refused: the excitation is over ({self._excite_outcome}); reset first"
            return
        if isinstance(cmd, Start):
            if self._state is RunState.ERROR:
                self._message = "refused: reset after an error"
                return
            _release_stop(world)
            self._state = RunState.RUNNING
            self._coasting = False
            self._substep = 0
            self._mark_rate()
            self._message = "running"
            self._open_recording()
        elif isinstance(cmd, Pause):
            self._coasting = False
            if self._state is RunState.RUNNING:
                self._state = RunState.PAUSED
                self._stop_fish("paused")
                self._message = "paused"
        elif isinstance(cmd, Step):
            if self._state is RunState.ERROR:
                self._message = "refused: reset after an error"
                return
            if self._state is RunState.RUNNING:
                self._state = RunState.PAUSED
            _release_stop(world)
            self._coasting = False
            self._substep = 0
            self._step_pending = True
            self._message = "single step"
            self._open_recording()
        elif isinstance(cmd, SetGoal):
            goal = self._clamp_goal(cmd.x, cmd.y)
            world.set_goal(goal)
            self._goal = goal
            self._message = f"goal moved to ({goal[0]:.2f}, {goal[1]:.2f}) m"
            if not self._running():
                self._preview()
        elif isinstance(cmd, SetPose):
            self._set_pose(cmd)

    def _apply_camera(self, cmd: SetHsv | SetVisionMode | SetCorners | SaveCamera) -> None:
        """Retune, re-calibrate or save the camera (the session's config follows, so a
        tank opened later starts with the same settings)."""
        cam = camera_world(self._world)
        in_force: Config = cam.config if cam is not None else self.config
        if isinstance(cmd, SaveCamera):
            self._save_camera(cmd, in_force)
            return
        if isinstance(cmd, SetCorners):
            camera = dataclasses.replace(
                in_force.camera, corners_px=tuple((float(u), float(v)) for u, v in cmd.corners_px)
            )
            camera.validate("camera")
            if cam is not None:
                try:
                    cam.set_camera(camera)
                except (ValueError, RuntimeError) as e:  # degenerate corners
                    raise ConfigError("camera.corners_px", str(e)) from None
            self.config = self.config.replace(
                camera=dataclasses.replace(self.config.camera, corners_px=camera.corners_px)
            )
            self._camera_note = "re-calibrated from the clicked corners"
        else:
            if isinstance(cmd, SetHsv):
                vision = cmd.applied_to(in_force.vision)
                what = f"{cmd.name} = {tuple(vision_value(vision, cmd.name))}"
            else:
                if cmd.mode not in ("aruco", "colour"):
                    raise ConfigError("vision.mode", f"must be aruco or colour, got {cmd.mode!r}")
                vision = dataclasses.replace(in_force.vision, mode=cmd.mode)
                what = f"vision mode {cmd.mode}"
            vision.validate("vision")
            if cam is not None:
                cam.set_vision(vision)
            self.config = self.config.replace(vision=vision)
            self._camera_note = what
        self._message = self._camera_note
        if not self._running():
            self._preview()

    def _save_camera(self, cmd: SaveCamera, in_force: Config) -> None:
        from hw.vision.calibration import save_calibration, save_vision

        written = []
        try:
            if cmd.calibration:
                corners = in_force.camera.corners_px
                if len(corners) < 4:
                    raise ConfigError("camera.corners_px", "no calibration to save")
                save_calibration(cmd.path, corners[:4])
                written.append("[camera] corners_px")
            if cmd.vision:
                save_vision(cmd.path, in_force.vision)
                written.append("[vision] mode and HSV ranges")
        except OSError as e:
            raise ConfigError("", f"cannot write {cmd.path}: {e}") from None
        self._camera_note = f"saved {' and '.join(written) or 'nothing'} to {cmd.path}"
        self._message = self._camera_note

    def _watch(self) -> bool:
        """Observe a camera world while idle (no control step); True on a new frame."""
        episode, cam = self._episode, camera_world(self._world)
        if episode is None or cam is None:
            return False
        try:
            obs = episode.observe()
        except Exception as e:  # unguarded in the thread's loop: a camera must not end it
            note = f"camera: {e}"
            if note != self._camera_note:  # not 10 times a second: once per new failure
                self._camera_note = note
                logger.exception("session: watching the camera failed")
                return True
            return False
        frame = cam.latest_frame
        number = frame.number if frame is not None else 0
        if number == self._watched_frame:
            return False
        self._watched_frame = number
        self._obs = obs
        now = self._clock()
        if self._controller is not None and now - self._watch_preview_s >= 0.5:
            self._watch_preview_s = now  # what the controller would do, twice a second
            self._decision = self._controller.preview(obs)
        return True

    def _running(self) -> bool:
        return self._state is RunState.RUNNING or self._step_pending

    def _active(self) -> bool:
        """Whether the world clock runs: under control, or coasting after a stop."""
        return self._running() or self._coasting

    def _clamp_goal(self, x: float, y: float) -> tuple[float, float]:
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ConfigError("goal", f"not a position: ({x}, {y})")
        t = self.config.tank
        m = min(self.config.console.goal_margin_m, 0.5 * min(t.length_m, t.width_m))
        return (min(max(x, m), t.length_m - m), min(max(y, m), t.width_m - m))

    def _set_pose(self, cmd: SetPose) -> None:
        world = self._world
        if not isinstance(world, Posable) or self._world_kind != "sim":
            raise ConfigError("pose", "only the simulator's objects can be moved by hand")
        if self._running():
            raise ConfigError("pose", "pause before moving the box or a fish")
        p = cmd.pose
        if not all(math.isfinite(v) for v in (p.x, p.y, p.heading)):
            raise ConfigError("pose", f"not a pose: {p}")
        t = self.config.tank
        m = self.config.console.drag_margin_m
        pose = Pose(min(max(p.x, m), t.length_m - m), min(max(p.y, m), t.width_m - m), p.heading)
        self._coasting = False
        truth = self._truth_poses()
        before = None
        if truth is not None:
            before = truth[0] if cmd.target == "box" else truth[1 + int(cmd.target)]
        world.set_pose(cmd.target, pose)
        name = "box" if cmd.target == "box" else f"fish {cmd.target}"
        if before is not None and math.hypot(pose.x - before.x, pose.y - before.y) < 1e-6:
            # a shift-drag turns it where it is
            heading = math.degrees(math.atan2(math.sin(pose.heading), math.cos(pose.heading)))
            self._message = f"{name} turned to {heading:+.0f}° at ({pose.x:.2f}, {pose.y:.2f}) m"
        else:
            self._message = f"{name} placed at ({pose.x:.2f}, {pose.y:.2f}) m"
        self._preview()

    # --- excitation (the Model folder) -------------------------------------------------
    def _start_excitation(self, cmd: Excite) -> None:
        """Excite ``cmd.fish`` (:mod:`trials.excite`) in this world, as a new run from
        where the fish is (in the simulator the box and the other fish are first parked
        in corners, as a lab clears the tank; the tank's are avoided where they are),
        recorded like every run."""
        if self._state is RunState.ERROR:
            self._message = "refused: reset after an error"
            return
        obs = self._obs
        n_fish = 2 if obs is None else len(obs.fish)
        if not (isinstance(cmd.fish, int) and 0 <= cmd.fish < n_fish):
            raise ConfigError("excite.fish", f"no fish {cmd.fish!r} (0-{n_fish - 1})")
        plan = excitation_plan(
            self.config.fish_for(cmd.fish), seed=cmd.seed, hold_scale=cmd.hold_scale
        )
        excite = ExciteController(self.config, cmd.fish, plan=plan)
        truth = self._truth_poses()
        if truth is not None:  # a world that places its objects: park the others
            layout = excitation_scenario(self.config, cmd.fish, start=truth[1 + cmd.fish])
        else:  # the tank: nothing moves, the scenario only names the run
            base = resolve(self._scenario_name, self.config, self._seed)
            seen = obs.fish if obs is not None else ()
            fish = (
                tuple(f.pose if f is not None else p for f, p in zip(seen, base.fish, strict=False))
                or base.fish
            )
            box = obs.box.pose if obs is not None and obs.box is not None else base.box
            layout = Scenario(f"excite-fish{cmd.fish}", box, self._goal, fish)
        self._reset(self._scenario_name, cmd.seed, excite=excite, layout=layout)
        assert self._world is not None
        _release_stop(self._world)
        self._state = RunState.RUNNING
        self._coasting = False
        self._substep = 0
        self._mark_rate()
        self._open_recording(layout.name)
        self._excite_log = self._recording[0] if self._recording is not None else None
        self._message = f"excitation of fish {cmd.fish}: {len(plan.steps)} steps"

    def _finish_excitation(self, outcome: str) -> None:
        """End the excitation's episode (its result recorded) and stop the fish."""
        episode, excite = self._episode, self._excite
        if episode is None or excite is None or self._excite_outcome:
            return
        self._stop_fish(f"excitation {outcome}")  # first: nothing below may delay it
        if not episode.over:
            episode.finish()
        rec = self._recorder  # the recording whole once the end is published (Fit reads it)
        if rec is not None and not rec.wait_closed(RECORDING_CLOSE_S):
            logger.warning("session: the excitation's recording is still being written")
        self._excite_outcome = outcome
        self._result = episode.result()
        self._step_pending = False
        self._state = RunState.STOPPED
        self._message = f"excitation {outcome}: {excite.progress.line()}"
        self._start_coasting()

    def _excitation_state(self) -> ExcitationState | None:
        if self._excite is None:
            return None
        return ExcitationState(self._excite.progress, self._excite_outcome, self._excite_log)

    # --- manual override -------------------------------------------------------------
    def _apply_manual(
        self, cmd: TakeOver | Release | ManualDrive | Heartbeat | OperatorGone, origin: Origin
    ) -> None:
        """Take a fish over, steer it, hear its operator, give it back.

        The commands are the operator's gears put through the one gear mapping
        (:func:`hw.gears.steady_values` here, :func:`hw.gears.to_gears` on the way to
        the radio), given to the episode in place of the controller's; the
        controller still decides for the fish every tick, so the other one plans
        around it and it is picked up from its pose when released.
        """
        now = self._clock()
        if isinstance(cmd, Heartbeat):
            for m in self._manual.values():
                if m.owner == origin.client_id and origin.client_id is not None:
                    m.heard = now
            return
        if isinstance(cmd, OperatorGone):
            for i, m in self._manual.items():
                if m.owner == origin.client_id:
                    m.owner = None
                    self._hold_manual(i, m, cmd.reason)
            return
        n_fish = 2 if self._obs is None else len(self._obs.fish)
        if not (isinstance(cmd.fish, int) and 0 <= cmd.fish < n_fish):
            raise ConfigError("manual.fish", f"no fish {cmd.fish!r} (0-{n_fish - 1})")
        if isinstance(cmd, TakeOver):
            m = self._manual.get(cmd.fish)
            if m is None:
                m = self._manual[cmd.fish] = _Manual(owner=origin.client_id, heard=now)
            else:  # another operator (or the same after a reload) takes it on
                m.owner, m.heard = origin.client_id, now
            self._message = f"fish {cmd.fish} is steered by hand ({origin.name}); stopped"
            m.speed_gear, m.direction_gear, m.stopped = 0, STRAIGHT, ""
            return
        if isinstance(cmd, Release):
            if self._manual.pop(cmd.fish, None) is not None:
                self._message = f"fish {cmd.fish} handed back to the controller"
            return
        assert isinstance(cmd, ManualDrive)
        m = self._manual.get(cmd.fish)
        if m is None:
            raise ConfigError("manual", f"take fish {cmd.fish} over first")
        if m.owner != origin.client_id:
            raise ConfigError("manual", f"fish {cmd.fish} is steered from another browser")
        sg, dg = cmd.speed_gear, cmd.direction_gear
        if not (isinstance(sg, int) and 0 <= sg <= 15):
            raise ConfigError("manual.speed_gear", f"must be 0-15, got {sg!r}")
        if not (isinstance(dg, int) and 0 <= dg <= 14):
            raise ConfigError("manual.direction_gear", f"must be 0-14, got {dg!r}")
        m.speed_gear, m.direction_gear, m.heard = sg, dg, now
        if m.stopped:
            self._message = f"fish {cmd.fish}: manual input again"
        m.stopped = ""

    def _hold_manual(self, i: int, m: _Manual, reason: str) -> None:
        if not m.stopped:
            m.stopped = reason
            self._message = f"fish {i} stopped: {reason}"

    def _dead_man(self) -> None:
        """Stop every hand-steered fish whose operator has not been heard from for
        ``console.manual_timeout_s`` (no input, no ping answered)."""
        limit = self.config.console.manual_timeout_s
        now = self._clock()
        for i, m in self._manual.items():
            if m.owner is not None and now - m.heard > limit:
                self._hold_manual(i, m, f"no input or heartbeat from the operator for {limit:g} s")

    def _manual_commands(self) -> dict[int, MotionCommand]:
        out = {}
        for i, m in self._manual.items():
            if m.stopped or m.speed_gear == 0 and m.direction_gear == STRAIGHT:
                out[i] = STOP
            else:
                v, w = steady_values(Gears(m.speed_gear, m.direction_gear), self.config.fish_for(i))
                out[i] = MotionCommand(v, w)
        return out

    def _end_manual(self, reason: str) -> None:
        """STOP overrides manual control: every fish goes back to the controller
        (which is stopped too); an operator takes one over again to steer it."""
        if self._manual:
            fish = ", ".join(str(i) for i in sorted(self._manual))
            self._manual.clear()
            logger.info("manual control of fish %s ended by %s", fish, reason)

    # --- recording ---------------------------------------------------------------------
    def _note_action(self, cmd: Command, origin: Origin) -> None:
        """Log an operator's command into the run's recording (before it is applied:
        a reset's goes into the run it ends)."""
        rec = self._recorder
        if rec is None:
            return
        action = _action_of(cmd)
        if action is None:
            return
        what, detail = action
        t = self._world.time_s if self._world is not None else 0.0
        rec.action(t, origin.name, what, detail)

    def _open_recording(self, name: str | None = None) -> None:
        """A run starts: record it (the runs folder, and ``--log``), unless this
        episode is recorded already; ``name`` names the file (default: the scenario)."""
        episode = self._episode
        if episode is None or episode.log is not None:
            return
        if self._runs is None and self._log_file is None:
            return
        writers: list[RecordWriter] = []
        path: str | None = None
        try:
            if self._runs is not None:
                p = self._runs.new_path(name or self._scenario_name)
                writers.append(open_writer(p, self.config))
                path = str(p)
                self._runs.prune(keep_also=p)
            if self._log_file is not None:
                writers.append(open_writer(self._log_file, self.config))
        except OSError as e:  # a full or read-only disk must not stop the run
            for w in writers:
                w.close()
            self._message = f"running, NOT recorded: {e}"
            logger.error("session: cannot open the recording (%s)", e)
            return
        rec = Recorder(writers, self.config)
        extra = {"excite": self._excite.header()} if self._excite is not None else {}
        episode.attach_log(
            rec,
            world=self._world_kind,
            started=time.strftime("%Y-%m-%d %H:%M:%S"),
            **extra,
        )
        self._recorder = rec
        self._recording = (path or self._log_file or "", self._log_file)

    def _closed_recording(self) -> None:
        """The episode closed its recording (a reset, another world): let the writer
        finish its last batch before the next run starts, so a recording is whole once
        the reset is published; bounded, and only at a reset, never during a run."""
        rec = self._recorder
        if rec is not None and not rec.wait_closed(RECORDING_CLOSE_S):
            logger.warning(
                "session: the recording is still being written after %s s", RECORDING_CLOSE_S
            )
        self._recorder = None
        self._recording = None

    def _recording_state(self) -> RecordingState | None:
        rec, paths = self._recorder, self._recording
        if rec is None or paths is None:
            return None
        return RecordingState(
            paths[0], paths[1], rec.written, rec.dropped, rec.errors, rec.finished
        )

    # --- one tick -----------------------------------------------------------------------
    def _substep_once(self, n: int) -> None:
        """One display step of the run: a control period begins (the episode judges,
        then decides and acts) every ``n`` steps, and each step advances the world by
        a ``1/n`` of a period."""
        episode = self._episode
        assert episode is not None
        period = episode.period_s
        if self._substep == 0:
            if self._excite is not None and self._excite.done and not self._excite_outcome:
                self._finish_excitation("done")
                return
            if self._manual:
                self._dead_man()
            episode.set_manual(self._manual_commands())  # {} hands every fish back
            decision = episode.control()
            obs = episode.observation
            assert obs is not None  # control() observed
            self._obs = obs
            self._goal = obs.goal
            if decision is None:
                self._end_episode(episode, obs)
                return
            self._decision = decision
            self._commands = tuple(decision.commands)
            self._record(obs, decision, self._commands)
            self._note_guard(episode.guard_reason)
        episode.advance(period / n)
        self._substep = (self._substep + 1) % n
        if self._substep == 0:
            self._ticks += 1
            if self._step_pending:
                self._step_pending = False
                self._stop_fish("single step done")
                if self._state is not RunState.RUNNING:
                    self._state = RunState.PAUSED
                    self._message = "stepped one control period"
        self._measure_rate(episode.time_s)

    def _note_guard(self, reason: str) -> None:
        """Say when the episode's guard (:class:`hw.guard.ObservationGuard`) stops the
        fish because what the controller sees is too old, and when it lets them go."""
        if reason == self._guard_reason:
            return
        self._guard_reason = reason
        if reason:
            self._message = f"fish stopped: {reason}"
        else:
            self._message = "running: fresh observations again"

    def _end_episode(self, episode: Episode, obs: Observation) -> None:
        """The episode judged itself over: stop the fish, say why, let them glide."""
        outcome = episode.outcome
        self._stop_fish("goal reached" if outcome is Outcome.SUCCESS else "time limit")
        if self._excite is not None and not self._excite_outcome:
            self._excite_outcome = "goal reached" if outcome is Outcome.SUCCESS else "time limit"
        self._record(obs, self._decision, self._commands)
        self._result = episode.result()
        self._step_pending = False
        if outcome is Outcome.SUCCESS:
            self._state = RunState.SUCCESS
            self._success_time = self._result.time_s
            self._message = f"goal reached at {self._result.time_s:.1f} s"
        else:
            self._state = RunState.TIMEOUT
            self._message = f"time limit {episode.time_limit_s:.0f} s reached"
        self._start_coasting()

    def _start_coasting(self) -> None:
        """After a stop the simulated fish glide to rest, as real ones do: keep the
        physics (not the controller) running until they are still."""
        if self._world_kind != "hw" and self._world is not None:  # simulated water
            self._coasting = True
            self._substep = 0
            self._coast_until = self._world.time_s + COAST_LIMIT_S

    def _coast_once(self, n: int) -> None:
        episode = self._episode
        assert episode is not None
        episode.advance(episode.period_s / n)
        self._substep = (self._substep + 1) % n
        if self._substep != 0:
            return
        obs = episode.observe()
        self._obs = obs
        self._record(obs, None, self._commands)
        speeds = self._actual_speeds(obs)
        at_rest = all(abs(v) < REST_SPEED_M_S for v in speeds if math.isfinite(v))
        if at_rest or episode.time_s >= self._coast_until:
            self._coasting = False
            self._message += " · fish at rest" if at_rest else " · stopped coasting"

    def _record(
        self,
        obs: Observation,
        decision: Decision | None,
        cmds: Sequence[MotionCommand],
    ) -> None:
        speeds = self._actual_speeds(obs)
        sit = [-1.0, -1.0]
        if decision is not None:
            for f in decision.fish:
                if 0 <= f.index < 2:
                    sit[f.index] = float(SITUATION_CODES.get(f.situation, -1))
        box = obs.box.pose if obs.box is not None else None
        dist = math.hypot(box.x - obs.goal[0], box.y - obs.goal[1]) if box is not None else math.nan
        theta = math.nan
        if decision is not None and decision.box is not None:
            theta = decision.theta
        elif box is not None:
            theta = box_theta(box, obs.goal)  # while coasting no decision is made
        c0 = cmds[0].speed if len(cmds) > 0 else 0.0
        c1 = cmds[1].speed if len(cmds) > 1 else 0.0
        self._tele.append(
            (
                obs.time_s,
                c0,
                c1,
                speeds[0],
                speeds[1],
                theta,
                dist,
                sit[0],
                sit[1],
                0.0,
                0.0,
            )
        )
        truth = self._truth_poses()
        poses: list[Pose | None]
        if truth is not None:
            poses = list(truth)
        else:
            poses = [obs.box.pose if obs.box else None] + [
                f.pose if f is not None else None for f in obs.fish
            ]
        row: list[float] = []
        for p in poses[:3]:
            row.extend((p.x, p.y) if p is not None else (math.nan, math.nan))
        while len(row) < 6:
            row.extend((math.nan, math.nan))
        self._trail.append(row)

    def _truth_poses(self) -> tuple[Pose, ...] | None:
        """True poses ``(box, fish0, fish1)`` when the world knows them (the simulator)."""
        t = self._episode.truth() if self._episode is not None else None
        return None if t is None else (t.box, *t.fish_poses)

    def _actual_speeds(self, obs: Observation) -> tuple[float, float]:
        t = self._episode.truth() if self._episode is not None else None
        if t is not None and len(t.fish_speeds) >= 2:
            return (t.fish_speeds[0], t.fish_speeds[1])
        out = []
        for f in obs.fish[:2]:
            out.append(math.hypot(*f.velocity) if f is not None else math.nan)
        while len(out) < 2:
            out.append(math.nan)
        return (out[0], out[1])

    def _mark_rate(self) -> None:
        """Measure the rate afresh from now (Start, a new speed, Reset): until the first
        measurement there is none, not the last run's or the last speed's."""
        self._rate_wall0 = self._clock()
        self._rate_world0 = self._world.time_s if self._world is not None else 0.0
        self._rtf = 0.0

    def _measure_rate(self, world_time: float) -> None:
        if self._state is not RunState.RUNNING:
            return  # a single step is no run: its period over the idle wall time is no rate
        wall = self._clock() - self._rate_wall0
        if wall >= 2.0:
            self._rtf = (world_time - self._rate_world0) / wall
            self._rate_wall0 = self._clock()
            self._rate_world0 = world_time

    # --- publishing ------------------------------------------------------------------------
    def _publish_throttled(self) -> None:
        # As fast as possible the loop ticks thousands of times a second; copying
        # the telemetry each time would dominate, and nobody renders faster than
        # render_hz anyway.
        now = self._clock()
        if (
            self._state is RunState.RUNNING
            and now - self._last_publish < 0.5 / self.config.console.render_hz
        ):
            return
        self._last_publish = now
        self._publish()

    def _publish(self) -> None:
        world = self._world
        tele = self._tele.ordered()
        trail = self._trail.ordered()
        truth = self._truth_poses()
        obs = self._obs
        speeds: tuple[float, ...] = (math.nan, math.nan)
        if world is not None and obs is not None:
            try:
                speeds = self._actual_speeds(obs)
            except Exception:  # unguarded in the thread's loop: publish without speeds
                logger.exception("session: reading the fish speeds failed")
        # the one gear mapping, as the radio would send these commands
        gears: tuple[Gears, ...] | None = tuple(
            to_gears(c, self.config.fish_for(i)) for i, c in enumerate(self._commands)
        )
        self._seq += 1
        cam = camera_world(world)
        if cam is not None:
            in_force = cam.config
            camera = CameraState(
                live=True,
                frame=cam.latest_frame,
                detections=cam.detections,
                calibration=cam.calibration,
                camera=in_force.camera,
                vision=in_force.vision,
                health=cam.health,
                note=self._camera_note,
            )
        else:
            camera = CameraState(
                live=False,
                frame=None,
                detections={},
                calibration=None,
                camera=self.config.camera,
                vision=self.config.vision,
                note=self._camera_note,
            )
        snap = Snapshot(
            seq=self._seq,
            state=self._state,
            speed=self._speed,
            world_kind=self._world_kind,
            scenario=self._scenario_name,
            seed=self._seed,
            time_s=world.time_s if world is not None else 0.0,
            goal=self._goal,
            observation=obs,
            decision=self._decision,
            truth=truth,
            commands=self._commands,
            gears=gears,
            actual_speed=speeds,
            telemetry=Telemetry(
                t=tele[:, 0],
                cmd_speed=(tele[:, 1], tele[:, 2]),
                act_speed=(tele[:, 3], tele[:, 4]),
                theta=tele[:, 5],
                distance=tele[:, 6],
                situation=(tele[:, 7], tele[:, 8]),
            ),
            trails=Trails(box=trail[:, 0:2], fish=(trail[:, 2:4], trail[:, 4:6])),
            message=self._message,
            error=self._error,
            hw_available=self._hw_available,
            success_time_s=self._success_time,
            realtime_factor=self._rtf if self._state is RunState.RUNNING else 0.0,
            ticks=self._ticks,
            camera=camera,
            result=self._result,
            manual=tuple(
                ManualState(i, m.owner, m.speed_gear, m.direction_gear, m.stopped)
                for i, m in sorted(self._manual.items())
            ),
            recording=self._recording_state(),
            excitation=self._excitation_state(),
        )
        with self._cond:
            self._latest = snap
            self._cond.notify_all()

    def _release_flushes(self) -> None:
        """Publish (not throttled) and tell every waiting :meth:`flush` it is done."""
        self._publish()
        snap = self._latest
        flushes, self._flushes = self._flushes, []
        for f in flushes:
            f.snapshot = snap
            f.done.set()

    def _shutdown(self) -> None:
        self._stop_fish("console closed")
        self._state = RunState.STOPPED
        self._message = "closed"
        try:
            self._publish()
            if self._flushes:
                self._release_flushes()
        finally:
            if self._episode is not None:
                self._episode.close()
            if self._recorder is not None:  # its thread is a daemon: let it finish
                self._recorder.wait_closed(5.0)
            if self._world is not None:
                try:
                    self._world.close()
                except Exception:  # the end of the session thread
                    logger.exception("session: closing the world failed")
