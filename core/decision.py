"""What one control step decides: frozen data holding everything the console draws."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

from core.geometry import Circle, Path, Pose, comfortable_circles
from core.world import MotionCommand, Observation

if TYPE_CHECKING:
    from collections.abc import Sequence

    from core.config import BoxConfig

__all__ = [
    "AttackSide",
    "Decision",
    "FishDecision",
    "FuzzyTrace",
    "Role",
    "Situation",
    "unplanned",
]


class Role(Enum):
    """Which attacking point a fish is responsible for."""

    LEFT = "Left"
    RIGHT = "Right"

    # identity hash (members are singletons and compare by identity): Enum's own
    # __hash__ is a Python call, and the controller keys its per-tick tables by role
    __hash__ = object.__hash__

    @property
    def other(self) -> Role:
        return Role.RIGHT if self is Role.LEFT else Role.LEFT


class Situation(Enum):
    """The five leaves of the CCA decision tree (Fig. 5)."""

    SYN = "SYN"
    """In the attacking region with a feasible direction, and so is the other fish."""
    NSYN = "NSYN"
    """In the attacking region with a feasible direction; the other fish is not."""
    NFAD = "NFAD"
    """In the attacking region without a feasible attacking direction."""
    FP = "FP"
    """Outside the attacking region, a feasible (free) path exists."""
    NFP = "NFP"
    """Outside the attacking region, no feasible path exists."""


@dataclass(frozen=True, slots=True)
class AttackSide:
    """One attacking point with the regions built around it (Fig. 4)."""

    role: Role
    point: Pose
    """Attacking point on the rear face, heading = box heading."""
    region_radius: float
    """Radius of the semicircular attacking region behind ``point`` [m]."""
    forbidden: tuple[Circle, Circle]
    """The two forbidden-region circles through the point: (turning left, turning right)."""


@dataclass(frozen=True, slots=True)
class FuzzyTrace:
    """One evaluation of a fuzzy controller: inputs, outputs and each rule's strength."""

    controller: str
    """``"sync"`` or ``"push"``."""
    inputs: dict[str, float]
    outputs: dict[str, float]
    firing: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class FishDecision:
    index: int
    role: Role
    situation: Situation
    path: Path | None
    """The path the fish follows (feasible, else semi-feasible), None when pushing/waiting."""
    comfortable: tuple[Circle, Circle]
    """The fish's two comfortable circles (left, right)."""
    cost: float
    """Its W of eq. (3): planned path length + C * obstructed [m]."""
    command: MotionCommand
    behaviour: str
    """A short human-readable description of what it does this tick."""


@dataclass(frozen=True, slots=True)
class Decision:
    time_s: float
    goal: tuple[float, float]
    box: Pose | None
    sides: tuple[AttackSide, AttackSide] | None
    """(left, right) attacking sides, None when the box is not seen."""
    fish: tuple[FishDecision, ...]
    """Per fish, in fish-index order."""
    WL: float
    WR: float
    assignment_cost: float
    theta: float
    """Box heading minus goal bearing, wrapped [rad] (positive: box points left of goal)."""
    fuzzy: tuple[FuzzyTrace, ...]
    """The evaluations made this tick (sync and/or push)."""
    goal_reached: bool
    note: str = ""
    """Why the fish are stopped, when they are (lost box, goal reached...)."""
    face: int = 0
    """The face pushed, in quarter turns counter-clockwise: ``box.heading`` is the
    observed box heading + face * 90 deg (``cca.push_faces``)."""

    def box_size(self, box: BoxConfig) -> tuple[float, float]:
        """The box's (length along ``box.heading``, width across) [m]: the configured
        size, swapped when a long side is pushed."""
        return (box.width_m, box.length_m) if self.face % 2 else (box.length_m, box.width_m)

    @property
    def commands(self) -> tuple[MotionCommand, ...]:
        return tuple(f.command for f in self.fish)


def unplanned(
    obs: Observation,
    comfortable_radius: float,
    commands: Sequence[MotionCommand],
    behaviours: Sequence[str],
    *,
    roles: Sequence[Role] = (Role.LEFT, Role.RIGHT),
    note: str = "",
    WL: float = 0.0,
    WR: float = 0.0,
    assignment_cost: float = 0.0,
) -> Decision:
    """A decision that plans nothing: no box or sides, each fish NFP with its comfortable
    circles, no path, cost 0, its command and behaviour (the controller's stop while
    the camera misses something, an excitation's step). A fish the camera does not see
    is drawn at the origin."""
    fish = []
    for i, tracked in enumerate(obs.fish):
        pose = tracked.pose if tracked is not None else Pose(0.0, 0.0, 0.0)
        fish.append(
            FishDecision(
                index=i,
                role=roles[i],
                situation=Situation.NFP,
                path=None,
                comfortable=comfortable_circles(pose, comfortable_radius),
                cost=0.0,
                command=commands[i],
                behaviour=behaviours[i],
            )
        )
    return Decision(
        time_s=obs.time_s,
        goal=obs.goal,
        box=None,
        sides=None,
        fish=tuple(fish),
        WL=WL,
        WR=WR,
        assignment_cost=assignment_cost,
        theta=0.0,
        fuzzy=(),
        goal_reached=False,
        note=note,
    )
