"""The operator's commands: small frozen values that GUI callbacks put on the session's queue.

viser runs callbacks on a pool of threads, so they never touch control state
(DESIGN.md, "Threads in the console"): each one builds one of these and hands it to
:meth:`console.panel.Panel.submit`, the operator gate, which queues it for the session
thread (:meth:`console.session.Session.submit`). The session applies them between
ticks, in order.

Public names: :class:`Start`, :class:`Pause`, :class:`Step`, :class:`Reset`,
:class:`SetSpeed`, :class:`SetGoal`, :class:`SetPose`, :class:`StopAll`,
:class:`SelectWorld`, :class:`SetFuzzy`, the camera commands (:class:`SetHsv`,
:class:`SetVisionMode`, :class:`SetCorners`, :class:`SaveCamera`), manual override
(:class:`TakeOver`, :class:`Release`, :class:`ManualDrive`, :class:`Heartbeat`,
:class:`OperatorGone`), :class:`Excite` (the Model folder), the :data:`Command` union,
:class:`Origin` (who sent one), :data:`HSV_NAMES` and :func:`vision_value`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from console.snapshot import Speed, WorldKind
from core.config import ConfigError, ControlConfig, VisionConfig
from core.fuzzy import FuzzyController
from core.geometry import Pose
from core.world import PoseTarget

__all__ = [
    "CONSOLE",
    "HSV_NAMES",
    "Command",
    "Excite",
    "Heartbeat",
    "ManualDrive",
    "OperatorGone",
    "Origin",
    "Pause",
    "Release",
    "Reset",
    "SaveCamera",
    "SelectWorld",
    "SetControl",
    "SetCorners",
    "SetFuzzy",
    "SetGoal",
    "SetHsv",
    "SetPose",
    "SetSpeed",
    "SetVisionMode",
    "Start",
    "Step",
    "StopAll",
    "TakeOver",
    "vision_value",
]


@dataclass(frozen=True, slots=True)
class Start:
    """Run (or resume) the control loop."""


@dataclass(frozen=True, slots=True)
class Pause:
    """Hold the fish and the world clock (the fish are told to stop)."""


@dataclass(frozen=True, slots=True)
class Step:
    """Advance one control period, then pause."""


@dataclass(frozen=True, slots=True)
class Reset:
    """Start over from a scenario.

    Attributes:
        scenario: ``paper``, ``random`` or a TOML file; None keeps the current one.
        seed: seed of the random scenario and of the world; None keeps the current one.
    """

    scenario: str | None = None
    seed: int | None = None


@dataclass(frozen=True, slots=True)
class SetSpeed:
    speed: Speed


@dataclass(frozen=True, slots=True)
class SetGoal:
    """Move the goal to ``(x, y)`` [m]; clamped inside the tank with a margin."""

    x: float
    y: float


@dataclass(frozen=True, slots=True)
class SetPose:
    """Place the box or a fish by hand (simulator, while not running)."""

    target: PoseTarget
    pose: Pose


@dataclass(frozen=True, slots=True)
class StopAll:
    """Stop every fish at once."""

    reason: str = "STOP pressed"


@dataclass(frozen=True, slots=True)
class SelectWorld:
    kind: WorldKind


@dataclass(frozen=True, slots=True)
class SetFuzzy:
    """Replace the controller's fuzzy controllers (the fuzzy workbench); None keeps one.

    Takes effect at the controller's next tick (and re-plans at once while paused).
    """

    sync: FuzzyController | None = None
    push: FuzzyController | None = None


@dataclass(frozen=True, slots=True)
class SetControl:
    """Replace the controller's control gains (``[control]``, validated): the Fuzzy
    tab's Auto-tune applying a candidate. From the controller's next tick; kept for the
    trials that follow (the session's configuration changes too)."""

    control: ControlConfig


@dataclass(frozen=True, slots=True)
class TakeOver:
    """Steer fish ``fish`` by hand from now on (it starts stopped: gears 0 and 7); the
    controller keeps deciding for the other fish, around this one."""

    fish: int


@dataclass(frozen=True, slots=True)
class Release:
    """Give fish ``fish`` back to the controller, which picks up from its pose."""

    fish: int


@dataclass(frozen=True, slots=True)
class ManualDrive:
    """What the hand-steered fish is told: a speed gear 0-15 and a direction gear 0-14
    (7 straight), mapped to a motion command through the one gear mapping
    (:mod:`hw.gears`) and sent as the controller's commands are."""

    fish: int
    speed_gear: int
    direction_gear: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The operator's browser answered a ping: its hand-steered fish may go on."""


@dataclass(frozen=True, slots=True)
class OperatorGone:
    """The operator's browser is gone: every fish it steers by hand is stopped."""

    reason: str = "the operator's browser disconnected"


@dataclass(frozen=True, slots=True)
class Excite:
    """Excite fish ``fish`` (:mod:`trials.excite`) in the session's world, recorded like
    every run: the plan seeded with ``seed``, every hold times ``hold_scale``. STOP (and
    STOP ALL FISH) ends it; Reset returns to the scenario."""

    fish: int
    seed: int = 0
    hold_scale: float = 1.0


@dataclass(frozen=True, slots=True)
class Origin:
    """Who sent a command: the browser's client id (None: the console itself) and how
    the recording names them (``operator 127.0.0.1``)."""

    client_id: int | None
    name: str


CONSOLE = Origin(None, "console")
"""Commands the console makes itself (at start, at exit, from a script)."""


HSV_NAMES = (
    "fish_head_hsv/0",
    "fish_tail_hsv/0",
    "fish_head_hsv/1",
    "fish_tail_hsv/1",
    "box_hsv",
    "box_front_hsv",
)
"""The colour detector's HSV ranges: ``[vision]`` key, ``/fish index`` for per-fish ones."""


@dataclass(frozen=True, slots=True)
class SetHsv:
    """Set one HSV range of the colour detector (low H S V, high H S V; a low hue above
    the high one wraps through red). Takes effect from the next frame."""

    name: str
    """One of :data:`HSV_NAMES`."""
    hsv: tuple[int, ...]

    def applied_to(self, vision: VisionConfig) -> VisionConfig:
        """``vision`` with this range set.

        Raises:
            ConfigError: an unknown range, or values off OpenCV's HSV scale.
        """
        if self.name not in HSV_NAMES:
            raise ConfigError(f"vision.{self.name}", f"not an HSV range ({', '.join(HSV_NAMES)})")
        key, _, index = self.name.partition("/")
        if len(self.hsv) != 6:
            raise ConfigError(f"vision.{key}", "needs 6 values: H S V low, H S V high")
        # a whole number sent as 10.0 is 10; anything else is left for the schema to refuse
        try:
            hsv = tuple(int(v) if float(v).is_integer() else v for v in self.hsv)
        except (TypeError, ValueError, OverflowError):
            msg = f"HSV values must be numbers, got {self.hsv}"
            raise ConfigError(f"vision.{key}", msg) from None
        if index:
            ranges = list(getattr(vision, key))
            ranges[int(index)] = hsv
            new = dataclasses.replace(vision, **{key: tuple(ranges)})
        else:
            new = dataclasses.replace(vision, **{key: hsv})
        new.validate("vision")  # the one HSV check (core.config)
        return new


@dataclass(frozen=True, slots=True)
class SetVisionMode:
    """Detect ArUco markers or colour marks from the next frame on."""

    mode: Literal["aruco", "colour"]


@dataclass(frozen=True, slots=True)
class SetCorners:
    """Re-calibrate the camera from the tank corners clicked in its image [px]
    (lower-left, lower-right, upper-right, upper-left)."""

    corners_px: tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class SaveCamera:
    """Write the camera settings in force into the config file ``path`` (atomically):
    ``calibration`` the ``[camera] corners_px``, ``vision`` the mode and HSV ranges."""

    path: str
    calibration: bool = False
    vision: bool = False


Command = (
    Start
    | Pause
    | Step
    | Reset
    | SetSpeed
    | SetGoal
    | SetPose
    | StopAll
    | SelectWorld
    | SetFuzzy
    | SetControl
    | SetHsv
    | SetVisionMode
    | SetCorners
    | SaveCamera
    | TakeOver
    | Release
    | ManualDrive
    | Heartbeat
    | OperatorGone
    | Excite
)


def vision_value(vision: VisionConfig, name: str) -> tuple[int, ...]:
    """The HSV range ``name`` (one of :data:`HSV_NAMES`) of ``vision``."""
    key, _, index = name.partition("/")
    value = getattr(vision, key)
    return tuple(value[int(index)] if index else value)
