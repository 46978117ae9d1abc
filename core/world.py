"""The contract between the controller and any world it drives (simulator or tank).

A world is observed, commanded and advanced (the Robotarium pattern):

    obs = world.reset(scenario, seed=1)
    while True:
        decision = controller.step(obs)
        world.act(decision.commands)
        world.advance(1 / config.control.rate_hz)
        obs = world.observe()

Everything here is plain frozen data in SI units; the outer layers implement
:class:`World` and :class:`Controller`. What only some worlds can do is a small
protocol of its own, tested with ``isinstance`` (each is ``runtime_checkable``):
:class:`KnowsTruth` (the simulator's true poses), :class:`Posable` (objects placed by
hand), :class:`CountsWallContacts` and :class:`LatchesStop` (a stop that holds until
``resume()``, as the tank's radio does). The camera of a hardware world is
``hw.capabilities.HasCamera``: its types are the vision code's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

from core.geometry import Pose

if TYPE_CHECKING:
    from core.config import Config, ControlConfig
    from core.decision import Decision
    from core.fuzzy import FuzzyController

__all__ = [
    "STOP",
    "Controller",
    "ControllerFactory",
    "CountsWallContacts",
    "GroundTruth",
    "KnowsTruth",
    "LatchesStop",
    "MotionCommand",
    "Observation",
    "PoseTarget",
    "Posable",
    "Retunable",
    "TakesGains",
    "Scenario",
    "Tracked",
    "World",
]


@dataclass(frozen=True, slots=True)
class Tracked:
    """One observed object: its pose and how sure the camera is of it.

    ``velocity`` is the tracker's estimate [m/s] in the tank frame; ``confidence`` is
    0-1 (0 = lost, the pose is the last known one).
    """

    pose: Pose
    confidence: float = 1.0
    velocity: tuple[float, float] = (0.0, 0.0)
    angular_velocity: float = 0.0

    @property
    def lost(self) -> bool:
        return self.confidence <= 0.0


@dataclass(frozen=True, slots=True)
class Observation:
    """What the controller sees at one instant.

    Attributes:
        time_s: capture time of the camera frame the poses come from [s].
        frame: camera frame number.
        box: the box (centre, pushing heading), or None if never seen.
        fish: one entry per fish, in fish-index order (None if never seen).
        goal: goal position in the tank frame [m] (set by the operator).
    """

    time_s: float
    frame: int
    box: Tracked | None
    fish: tuple[Tracked | None, ...]
    goal: tuple[float, float]


@dataclass(frozen=True, slots=True)
class MotionCommand:
    """The controller's order to one fish: forward speed [m/s] (never negative) and
    turn rate [rad/s] (positive = left, CCW). ``hw.gears`` maps it to radio gears."""

    speed: float
    turn_rate: float


STOP = MotionCommand(0.0, 0.0)


@dataclass(frozen=True)
class Scenario:
    """A starting layout: plain data, so operators can also set it by hand."""

    name: str
    box: Pose
    goal: tuple[float, float]
    fish: tuple[Pose, ...] = field(default_factory=tuple)


@runtime_checkable
class World(Protocol):
    """Anything the session loop can drive: the simulator or the real tank."""

    @property
    def time_s(self) -> float:
        """The world's clock [s]: simulated time, or seconds since reset on the tank."""
        ...

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        """Start over from ``scenario`` (the tank ignores poses it cannot set)."""
        ...

    def observe(self) -> Observation:
        """The latest observation available now (what the camera gives)."""
        ...

    def act(self, commands: Sequence[MotionCommand]) -> None:
        """Send one command per fish; they hold until the next call."""
        ...

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass: integrate physics, or wait on the real clock."""
        ...

    def set_goal(self, goal: tuple[float, float]) -> None:
        """Move the goal (the operator dragged it)."""
        ...

    def stop_all(self, reason: str) -> None:
        """Stop every fish at once (STOP button, watchdog)."""
        ...

    def close(self) -> None: ...


# ------------------------------------------------------------- optional capabilities


class GroundTruth(Protocol):
    """The true state of a world that knows it (the simulator), not what the camera
    sees: the box pose, each fish's head pose and forward speed [m/s]."""

    @property
    def box(self) -> Pose: ...

    @property
    def fish_poses(self) -> tuple[Pose, ...]: ...

    @property
    def fish_speeds(self) -> tuple[float, ...]: ...


@runtime_checkable
class KnowsTruth(Protocol):
    """A world that knows the true poses (the simulator, the hardware-in-the-loop
    world, a replayed simulator log). Success is judged on the truth where there is one."""

    def truth(self) -> GroundTruth: ...


PoseTarget = Literal["box", 0, 1]
"""What an operator can place by hand: the box or fish 0 or 1."""


@runtime_checkable
class Posable(Protocol):
    """A world whose box and fish can be placed by hand (the simulator)."""

    def set_pose(self, obj: PoseTarget, pose: Pose) -> None: ...


@runtime_checkable
class CountsWallContacts(Protocol):
    """A world that counts contacts of the box or a fish with the tank walls."""

    @property
    def wall_contacts(self) -> int: ...


@runtime_checkable
class LatchesStop(Protocol):
    """A world whose stop holds until it is released (the tank: after STOP, pause or a
    reset, the radio sends stop frames until ``resume()``)."""

    def resume(self) -> None: ...


# ------------------------------------------------------------------- controllers


class Controller(Protocol):
    """What drives the fish: one observation in, one decision out
    (``core.controller.Controller`` is the paper's; tests use stand-ins)."""

    def step(self, obs: Observation) -> Decision:
        """Decide one tick (the controller's state moves on)."""
        ...

    def preview(self, obs: Observation) -> Decision:
        """What :meth:`step` would decide, the controller's state left as it was."""
        ...

    def reset(self) -> None:
        """Forget everything learnt in the last episode."""
        ...


@runtime_checkable
class Retunable(Protocol):
    """A controller whose fuzzy controllers can be replaced while it runs (the fuzzy
    workbench)."""

    def set_fuzzy(
        self, sync: FuzzyController | None = None, push: FuzzyController | None = None
    ) -> None: ...


@runtime_checkable
class TakesGains(Protocol):
    """A controller whose control gains (``[control]``) can be replaced while it runs
    (the Fuzzy tab's Auto-tune applying a candidate)."""

    def set_control(self, control: ControlConfig) -> None: ...


ControllerFactory = Callable[["Config"], Controller]
"""Builds a controller from the configuration. For batches run in worker processes it
must be picklable (a module-level function or class)."""
