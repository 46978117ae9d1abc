"""The CCA decision tree (Fig. 5): criteria 1-4 and its five leaves.

Criterion 1 (attacking region) splits IAR from NIAR; criterion 2 (feasible attacking
direction) splits IAR into FAD and NFAD; criterion 3 (synchronisation) splits FAD into
SYN and NSYN; criterion 4 (feasible path) splits NIAR into FP and NFP. Every state
reaches exactly one leaf.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from core.config import Config
from core.decision import AttackSide, Role, Situation
from core.geometry import Path, Pose
from core.paths import Plan, obstacles_for, plan_path, via_poses
from core.regions import attack_side, feasible_direction, in_region

__all__ = [
    "Situation",
    "Classification",
    "classify",
    "classify_in_region",
    "classify_with",
    "in_fad",
]


@dataclass(frozen=True, slots=True)
class Classification:
    situation: Situation
    path: Path | None
    """The path the fish would follow (FP: the shortest feasible; NFP:
    :attr:`core.paths.Plan.path`, the shortest semi-feasible or, with
    ``cca.prefer_clear_path``, the shortest clear one); None in the attacking region."""
    plan: Plan | None
    in_region: bool
    fad: bool


def in_fad(
    fish: Pose, side: AttackSide, box: Pose, config: Config, angle: float | None = None
) -> bool:
    """Criteria 1 and 2 together: in the attacking region with a feasible direction
    (within ``angle`` [rad] of the box heading when given, else the feasible angle)."""
    return in_region(fish, side, config) and feasible_direction(fish, box, config, angle)


def classify_in_region(fad: bool, other_fad: bool) -> Classification:
    """Criteria 2-3 for a fish in its attacking region, given whether it and the other
    fish have a feasible direction (FAD): SYN, NSYN or NFAD."""
    if fad:
        sit = Situation.SYN if other_fad else Situation.NSYN
        return Classification(sit, None, None, True, True)
    return Classification(Situation.NFAD, None, None, True, False)


def classify_with(
    fish: Pose,
    side: AttackSide,
    other_fad: bool,
    box: Pose,
    plan_fn: Callable[[], Plan],
    config: Config,
) -> Classification:
    """The decision tree with the other fish's FAD status and a planner given.

    ``plan_fn()`` is called only in the NIAR branch (planning is the costly part).
    """
    if in_region(fish, side, config):
        return classify_in_region(feasible_direction(fish, box, config), other_fad)
    plan: Plan = plan_fn()
    if plan.feasible is not None:
        return Classification(Situation.FP, plan.feasible, plan, False, False)
    return Classification(Situation.NFP, plan.path, plan, False, False)


def classify(fish: Pose, other: Pose, box: Pose, role: Role, config: Config) -> Classification:
    """Classify one fish of ``role`` given the other fish (whose role is the other one).

    Args:
        fish: head pose of the fish to classify.
        other: head pose of the other fish.
        box: box pose (centre, pushing heading).
        role: the attacking point this fish goes for.
        config: the configuration.
    """
    side = attack_side(box, role, config)
    other_side = attack_side(box, role.other, config)
    other_fad = in_fad(other, other_side, box, config)
    obs = obstacles_for(fish, (other,), box, config)
    vias = via_poses(box, config) if config.cca.via_paths else ()
    return classify_with(
        fish,
        side,
        other_fad,
        box,
        lambda: plan_path(
            fish,
            side,
            obs,
            config.comfortable_radius,
            vias,
            prefer_clear=config.cca.prefer_clear_path,
            slack=config.cca.arrival_slack,
            slack_price=config.cca.C,
        ),
        config,
    )
