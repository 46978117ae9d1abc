"""Role assignment by eq. (3).

    WL(i) = len(LP, P_i) + C * NL_obj        WR(j) = len(RP, P_j) + C * NR_obj
    F     = |WL(i) - WR(j)| + k (WL(i) + WR(j))

len is the length of the path CCA plans (feasible if one exists, else semi-feasible),
N_obj is 1 when that path is obstructed. A fish already in its attacking region with a
feasible direction costs its straight distance to the point: it only has to close in.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from core.config import Config
from core.decision import AttackSide, Role
from core.geometry import Pose
from core.paths import Plan, obstacles_for, plan_path, via_poses
from core.regions import TaskRegions, task_regions
from core.situations import in_fad

__all__ = [
    "Role",
    "Assignment",
    "assign_roles",
    "approach_cost",
    "best_assignment",
    "both_assignments",
]


@dataclass(frozen=True, slots=True)
class Assignment:
    """Which fish takes which attacking point: fish indices and eq. (3) costs."""

    left: int
    right: int
    WL: float
    WR: float
    cost: float

    def role_of(self, fish: int) -> Role:
        return Role.LEFT if fish == self.left else Role.RIGHT

    def index_of(self, role: Role) -> int:
        return self.left if role is Role.LEFT else self.right


def approach_cost(
    fish: Pose, side: AttackSide, plan: Callable[[], Plan], box: Pose, config: Config
) -> float:
    """W of eq. (3) for one fish and one attacking point [m]."""
    if in_fad(fish, side, box, config):
        return fish.distance_to(side.point.x, side.point.y)
    p = plan()
    return p.length + (config.cca.C if p.obstructed else 0.0)


def eq3(wl: float, wr: float, k: float) -> float:
    return abs(wl - wr) + k * (wl + wr)


def both_assignments(
    costs: dict[tuple[int, Role], float], k: float
) -> tuple[Assignment, Assignment]:
    """Both assignments of two fish (fish 0 left first) with their F, from W for every
    (fish, role)."""
    wl, wr = costs[(0, Role.LEFT)], costs[(1, Role.RIGHT)]
    a = Assignment(0, 1, wl, wr, eq3(wl, wr, k))
    wl, wr = costs[(1, Role.LEFT)], costs[(0, Role.RIGHT)]
    return a, Assignment(1, 0, wl, wr, eq3(wl, wr, k))


def best_assignment(costs: dict[tuple[int, Role], float], k: float) -> Assignment:
    """The assignment of two fish minimising F, from W for every (fish, role)."""
    a, b = both_assignments(costs, k)
    return a if a.cost <= b.cost else b


def assign_roles(fish: Sequence[Pose], box: Pose, config: Config) -> Assignment:
    """Evaluate both assignments of two fish and return the cheaper (eq. 3)."""
    if len(fish) != 2:
        raise ValueError(f"assign_roles needs exactly two fish, got {len(fish)}")
    regions: TaskRegions = task_regions(box, config)
    vias = via_poses(box, config) if config.cca.via_paths else ()
    costs: dict[tuple[int, Role], float] = {}
    for i in (0, 1):
        obs = obstacles_for(fish[i], (fish[1 - i],), box, config)
        for role in (Role.LEFT, Role.RIGHT):
            side = regions.side(role)
            f = fish[i]
            costs[(i, role)] = approach_cost(
                f,
                side,
                functools.partial(
                    plan_path,
                    f,
                    side,
                    obs,
                    config.comfortable_radius,
                    vias,
                    prefer_clear=config.cca.prefer_clear_path,
                ),
                box,
                config,
            )
    return best_assignment(costs, config.cca.k)
