"""The contract between the controller and any world it drives (simulator or tank).

A world is observed, commanded and advanced (the Robotarium pattern):

    obs = world.reset(scenario, seed=1)
    while True:
        decision = controller.step(obs)
        world.act(decision.commands)
        world.advance(1 / config.control.rate_hz)
        obs = world.observe()

Everything here is plain frozen data in SI units; the outer layers implement
:class:`World`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from core.geometry import Pose

__all__ = ["MotionCommand", "Observation", "Scenario", "Tracked", "World", "STOP"]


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
