"""Task regions of the CCA (Fig. 4): attacking points and regions, forbidden circles,
the box region and the tank walls, all built from the box pose and the config."""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.config import Config
from core.decision import AttackSide, Role
from core.geometry import Pose, comfortable_circles, rectangle_corners, wrap_angle

__all__ = [
    "TaskRegions",
    "attack_side",
    "task_regions",
    "in_attack_region",
    "in_region",
    "heading_ray_hits_box",
    "feasible_direction",
    "in_box",
]


def attack_side(box: Pose, role: Role, config: Config) -> AttackSide:
    """The attacking point of ``role`` on the box's rear face and its regions.

    The left point lies ``box.attack_offset`` to the left of the centre line (seen
    along the box heading), the right one as far to the right. Its forbidden circles
    are the comfortable circles through the point tangent to the box heading.
    """
    off = config.box.attack_offset if role is Role.LEFT else -config.box.attack_offset
    x, y = box.to_world(-config.box.length_m / 2.0, off)
    point = Pose(x, y, box.heading)
    rc = config.comfortable_radius
    return AttackSide(
        role=role,
        point=point,
        region_radius=config.attack_region_radius,
        forbidden=comfortable_circles(point, rc),
    )


@dataclass(frozen=True, slots=True)
class TaskRegions:
    box: Pose
    left: AttackSide
    right: AttackSide

    def side(self, role: Role) -> AttackSide:
        return self.left if role is Role.LEFT else self.right


def task_regions(box: Pose, config: Config) -> TaskRegions:
    return TaskRegions(
        box, attack_side(box, Role.LEFT, config), attack_side(box, Role.RIGHT, config)
    )


def in_attack_region(x: float, y: float, side: AttackSide, face_tolerance: float = 0.0) -> bool:
    """Criterion 1: inside the semicircle of ``region_radius`` behind the attacking point
    (its flat side on the rear face; points on the face, or up to ``face_tolerance``
    [m] in front of it, count as inside)."""
    p = side.point
    dx, dy = x - p.x, y - p.y
    if dx * dx + dy * dy > side.region_radius * side.region_radius:
        return False
    return dx * math.cos(p.heading) + dy * math.sin(p.heading) <= face_tolerance + 1e-9


def in_box(x: float, y: float, box: Pose, config: Config, inflate: float = 0.0) -> bool:
    """Whether a point lies in the box rectangle grown by ``inflate`` on every side [m]."""
    u, v = box.to_local(x, y)
    return (
        abs(u) <= config.box.length_m / 2.0 + inflate
        and abs(v) <= config.box.width_m / 2.0 + inflate
    )


def heading_ray_hits_box(fish: Pose, box: Pose, config: Config) -> bool:
    """Whether the ray from the fish's head along its heading meets the box boundary."""
    u0, v0 = box.to_local(fish.x, fish.y)
    rel = fish.heading - box.heading
    du, dv = math.cos(rel), math.sin(rel)
    hl, hw = config.box.length_m / 2.0, config.box.width_m / 2.0
    # slab test of the ray (u0, v0) + t (du, dv), t >= 0, against [-hl, hl] x [-hw, hw]
    t_lo, t_hi = 0.0, math.inf
    for p0, d, h in ((u0, du, hl), (v0, dv, hw)):
        if abs(d) < 1e-12:
            if abs(p0) > h:
                return False
            continue
        t1, t2 = (-h - p0) / d, (h - p0) / d
        if t1 > t2:
            t1, t2 = t2, t1
        t_lo, t_hi = max(t_lo, t1), min(t_hi, t2)
        if t_lo > t_hi:
            return False
    return True


def in_region(fish: Pose, side: AttackSide, config: Config) -> bool:
    """Criterion 1 for a fish's head with the configured face tolerance."""
    return in_attack_region(fish.x, fish.y, side, config.cca.face_tolerance_m)


def feasible_direction(fish: Pose, box: Pose, config: Config, angle: float | None = None) -> bool:
    """Criterion 2 (FAD): heading within the feasible angle of the box heading (or
    ``angle`` [rad] when given), and the heading ray meets the box."""
    limit = config.cca.feasible_angle if angle is None else angle
    if abs(wrap_angle(fish.heading - box.heading)) > limit:
        return False
    return heading_ray_hits_box(fish, box, config)


def box_corners(box: Pose, config: Config, inflate: float = 0.0):
    """Corners of the box grown by ``inflate`` [m], CCW from the rear right."""
    return rectangle_corners(
        box, config.box.length_m + 2 * inflate, config.box.width_m + 2 * inflate
    )
