"""The console's published data: what the session thread shows, frozen at one instant.

The session thread (:mod:`console.session`) publishes one :class:`Snapshot` per change;
the scene, the panel and the other tabs only read it. A replay
(:mod:`console.replay`) builds the same snapshots from a log, so everything that draws
a live run draws a replay too. Nothing here changes after it is built: the arrays of
:class:`Telemetry` and :class:`Trails` are fresh copies owned by their snapshot.

Public names: :class:`Speed`, :class:`RunState`, :class:`Telemetry`, :class:`Trails`,
:class:`CameraState`, :class:`Snapshot`, :data:`SITUATION_CODES`,
:data:`TELEMETRY_WINDOW_S`, :data:`WorldKind`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Literal

import numpy as np

from core.config import CameraConfig, VisionConfig
from core.decision import Decision, Situation
from core.geometry import Pose
from core.world import MotionCommand, Observation
from hw.gears import Gears
from trials.results import TrialResult

if TYPE_CHECKING:
    # types only: the simulator alone need not load the camera stack
    from hw.tank import TankHealth
    from hw.vision.calibration import Calibration
    from hw.vision.capture import Frame
    from hw.vision.detect import Detection
    from trials.excite import ExciteProgress

__all__ = [
    "SITUATION_CODES",
    "TELEMETRY_WINDOW_S",
    "CameraState",
    "ExcitationState",
    "ManualState",
    "RecordingState",
    "RunState",
    "Snapshot",
    "Speed",
    "Telemetry",
    "Trails",
    "WorldKind",
]

WorldKind = Literal["sim", "hil", "hw"]
"""Which world the session drives: the simulator, the hardware-in-the-loop world
(:class:`hw.hil.HilWorld`: the simulator seen by the tank's camera and vision code and
driven through its radio over a pty), or the tank."""

TELEMETRY_WINDOW_S = 60.0
"""Telemetry and trails cover the last minute of world time [s]."""

SITUATION_CODES: dict[Situation, int] = {
    Situation.SYN: 0,
    Situation.NSYN: 1,
    Situation.NFAD: 2,
    Situation.FP: 3,
    Situation.NFP: 4,
}
"""Situation -> small integer, for the situation timeline (-1 = none)."""


class Speed(Enum):
    """Simulation speed relative to real time."""

    X1 = "1x"
    X2 = "2x"
    X5 = "5x"
    X10 = "10x"
    MAX = "max"

    @property
    def factor(self) -> float:
        """World seconds per wall second (``inf`` = as fast as possible)."""
        return {"1x": 1.0, "2x": 2.0, "5x": 5.0, "10x": 10.0, "max": math.inf}[self.value]


class RunState(Enum):
    """Where the run is."""

    READY = "ready"
    """Reset and waiting for Start."""
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    """STOP was pressed: every fish was told to stop."""
    SUCCESS = "success"
    """The box reached the goal; the fish were stopped."""
    TIMEOUT = "timeout"
    """The simulated time limit passed; the fish were stopped."""
    ERROR = "error"
    """The world or the controller failed; the fish were stopped."""


# ------------------------------------------------------------------ published data


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The last minute of the run, one sample per control tick (oldest first).

    The arrays are fresh copies owned by the snapshot; nobody writes to them.

    Attributes:
        t: world time [s].
        cmd_speed: commanded speed of fish 0 and fish 1 [m/s].
        act_speed: actual speed of fish 0 and fish 1 [m/s] (truth in the simulator,
            the tracker's estimate on the tank).
        theta: box heading minus goal bearing [rad].
        distance: box centre to goal [m].
        situation: situation code of fish 0 and fish 1 (:data:`SITUATION_CODES`, -1 none).
    """

    t: np.ndarray
    cmd_speed: tuple[np.ndarray, np.ndarray]
    act_speed: tuple[np.ndarray, np.ndarray]
    theta: np.ndarray
    distance: np.ndarray
    situation: tuple[np.ndarray, np.ndarray]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class Trails:
    """Where the box and the fish have been: ``(N, 2)`` arrays of positions [m]."""

    box: np.ndarray
    fish: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True, slots=True)
class CameraState:
    """What the camera sees and the camera settings in force.

    Attributes:
        live: the world has a camera (the tank, or the hardware-in-the-loop world).
        frame: its newest processed frame (``hw.vision.capture.Frame``: BGR image,
            read-only), or None.
        detections: that frame's raw detections by target (``hw.vision.detect.Detection``).
        calibration: the image <-> tank mapping in force
            (``hw.vision.calibration.Calibration``), or None without a camera.
        camera: ``[camera]`` settings in force (the clicked corners among them).
        vision: ``[vision]`` settings in force (mode and HSV ranges among them).
        health: the tank's ``hw.tank.TankHealth``, or None.
        note: the outcome of the latest camera command ("" before any).
    """

    live: bool
    frame: Frame | None
    detections: Mapping[str, Detection]
    calibration: Calibration | None
    camera: CameraConfig
    vision: VisionConfig
    health: TankHealth | None = None
    note: str = ""


@dataclass(frozen=True, slots=True)
class ManualState:
    """A fish steered by an operator's hand.

    Attributes:
        fish: its index.
        owner: the browser (client id) that took it over; None once that browser is
            gone (any operator may release it).
        speed_gear: the speed gear asked for (0-15).
        direction_gear: the direction gear asked for (0-14, 7 straight).
        stopped: why it is held stopped ("" while it swims as asked): the dead-man
            (no input or ping answered for ``console.manual_timeout_s``), the
            operator's browser gone, or STOP.
    """

    fish: int
    owner: int | None
    speed_gear: int
    direction_gear: int
    stopped: str = ""


@dataclass(frozen=True, slots=True)
class RecordingState:
    """The recording of the run under way.

    Attributes:
        path: the recording in the runs folder.
        extra: the ``--log`` file written as well, or None.
        written: records written so far.
        dropped: records dropped because the writer fell behind (0 unless it did).
        errors: one line per writer that failed.
        closed: everything is written and the files are closed (the run ended).
    """

    path: str
    extra: str | None
    written: int
    dropped: int
    errors: tuple[str, ...] = ()
    closed: bool = False


@dataclass(frozen=True, slots=True)
class ExcitationState:
    """The excitation under way or just ended (the Model folder, :mod:`trials.excite`).

    Attributes:
        progress: where the plan is (``trials.excite.ExciteProgress``).
        outcome: "" while it runs; ``done``, ``stopped`` or ``time limit`` once over.
        log: its recording (None when the run is not recorded).
    """

    progress: ExciteProgress
    outcome: str = ""
    log: str | None = None

    @property
    def over(self) -> bool:
        return bool(self.outcome)


def _empty_telemetry() -> Telemetry:
    z = np.zeros(0)
    return Telemetry(z, (z, z), (z, z), z, z, (z, z))


def _empty_trails() -> Trails:
    z = np.zeros((0, 2))
    return Trails(z, (z, z))


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything the console shows, frozen at one instant.

    Attributes:
        seq: publication counter (increases by one per snapshot).
        state: run state.
        speed: simulation speed.
        world_kind: ``"sim"``, ``"hil"`` or ``"hw"``.
        scenario: scenario name; ``seed`` its seed.
        time_s: world time [s].
        goal: goal position [m].
        observation: the latest observation (None before the world exists).
        decision: the controller's latest decision (a preview while not running).
        truth: true poses ``(box, fish0, fish1)`` in the simulator, else None.
        commands: the commands in force, one per fish.
        gears: radio gears of those commands (None when ``hw.gears`` is unavailable).
        actual_speed: actual speed of each fish [m/s].
        telemetry: the last minute of samples.
        trails: box and fish trails.
        message: the latest event, for the operator.
        error: what failed, when ``state`` is ERROR (or a world switch failed).
        hw_available: whether the hardware world can be imported.
        success_time_s: world time the goal was reached [s], or None.
        realtime_factor: measured world seconds per wall second while running.
        ticks: control ticks since reset.
        camera: what the camera sees and the camera settings in force.
        result: the episode's metrics once it is over (success or the time limit),
            as ``boxfish trial`` reports them; None while it goes on.
        replay_of: what a replayed snapshot shows: the log's file name and, when the
            log says, the world it was recorded on; None for the live run. A replay
            shows a recording, not ``world_kind``'s world.
        manual: the fish steered by hand (:class:`ManualState`), by fish index.
        recording: the run's recording, or None when none is open.
        excitation: the excitation under way or last ended since the reset
            (:class:`ExcitationState`), or None.
    """

    seq: int
    state: RunState
    speed: Speed
    world_kind: WorldKind
    scenario: str
    seed: int
    time_s: float
    goal: tuple[float, float]
    observation: Observation | None
    decision: Decision | None
    truth: tuple[Pose, ...] | None
    commands: tuple[MotionCommand, ...]
    gears: tuple[Gears, ...] | None
    actual_speed: tuple[float, ...]
    telemetry: Telemetry = field(default_factory=_empty_telemetry)
    trails: Trails = field(default_factory=_empty_trails)
    message: str = ""
    error: str | None = None
    hw_available: bool = False
    success_time_s: float | None = None
    realtime_factor: float = 0.0
    ticks: int = 0
    camera: CameraState | None = None
    result: TrialResult | None = None
    replay_of: str | None = None
    manual: tuple[ManualState, ...] = ()
    recording: RecordingState | None = None
    excitation: ExcitationState | None = None

    def manual_of(self, fish: int) -> ManualState | None:
        """The hand-steering of ``fish``, or None when the controller steers it."""
        for m in self.manual:
            if m.fish == fish:
                return m
        return None

    @property
    def running(self) -> bool:
        return self.state is RunState.RUNNING

    @property
    def box_pose(self) -> Pose | None:
        """The box as drawn: truth in the simulator, else what the camera sees."""
        if self.truth is not None:
            return self.truth[0]
        obs = self.observation
        return obs.box.pose if obs is not None and obs.box is not None else None

    @property
    def fish_poses(self) -> tuple[Pose | None, ...]:
        """Each fish as drawn (head point and heading)."""
        if self.truth is not None:
            return tuple(self.truth[1:])
        obs = self.observation
        if obs is None:
            return (None, None)
        return tuple(f.pose if f is not None else None for f in obs.fish)
