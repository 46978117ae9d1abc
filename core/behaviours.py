"""Behaviours of the five situations (Section III-C-2), as motion commands.

Every command passes through :func:`limit`: speed in ``[0, max_speed]`` (fish cannot
swim backwards) and a turn rate that never asks for a radius below the fish's minimum
turn radius (``|turn_rate| <= speed / min_turn_radius``) nor a rate above its
sharpest turn.
"""

from __future__ import annotations

import math

from core.config import Config
from core.decision import AttackSide
from core.geometry import Path, Pose, wrap_angle
from core.paths import Obstacles, nearest_obstacle
from core.world import STOP, MotionCommand

__all__ = [
    "avoid",
    "follow_path",
    "head_to",
    "leave_region",
    "limit",
    "pursuit_curvature",
    "push",
    "wait",
]


def limit(speed: float, turn_rate: float, config: Config, swimming: float = 0.0) -> MotionCommand:
    """Clamp a wish to what the fish can do: 0 <= speed <= max, |omega| <= v / r_min,
    with v the larger of the commanded speed and ``swimming`` (the speed the fish is
    seen to swim [m/s]: a fish gliding down from a faster gear turns as tightly as its
    speed allows)."""
    f = config.fish
    v = min(max(speed, 0.0), f.max_speed_m_s)
    if not math.isfinite(v):
        v = 0.0
    moving = min(max(v, swimming), f.max_speed_m_s) if math.isfinite(swimming) else v
    w_cap = min(moving / f.min_turn_radius_m, f.max_turn_rate_rad_s)
    w = max(-w_cap, min(w_cap, turn_rate)) if math.isfinite(turn_rate) else 0.0
    return MotionCommand(v, w)


def pursuit_curvature(fish: Pose, target: tuple[float, float]) -> float:
    """Pure-pursuit curvature [1/m] that brings the head to ``target``: 2 sin(alpha) / d."""
    dx, dy = target[0] - fish.x, target[1] - fish.y
    d = math.hypot(dx, dy)
    if d < 1e-9:
        return 0.0
    alpha = wrap_angle(math.atan2(dy, dx) - fish.heading)
    return 2.0 * math.sin(alpha) / d


def follow_path(
    fish: Pose, path: Path, speed: float, config: Config, swimming: float = 0.0
) -> MotionCommand:
    """B_FP: track ``path`` by pure pursuit at ``speed`` [m/s].

    The path is replanned from the current pose every tick, so the look-ahead point is
    measured from its start; past the path's end the point continues along the final
    heading (the box heading), so the fish arrives aligned. The turn rate is the
    pursuit curvature times the speed the fish swims at: the larger of ``speed`` and
    ``swimming`` (the speed seen [m/s]), so a fish still gliding from a faster gear
    into an arc turns onto the arc instead of outside it.
    """
    ld = config.control.lookahead_m
    if path.length >= ld:
        target = path.point_at(ld)
    else:
        end = path.end
        extra = ld - path.length
        target = (end.x + extra * math.cos(end.heading), end.y + extra * math.sin(end.heading))
    kappa = pursuit_curvature(fish, target)
    moving = max(speed, swimming)
    return limit(speed, moving * kappa, config, moving)


def push(
    fish: Pose,
    side: AttackSide,
    box: Pose,
    speed: float,
    config: Config,
    swimming: float = 0.0,
    theta: float = 0.0,
) -> MotionCommand:
    """B_SYN: push at ``speed`` while turning the head toward the box heading and back
    onto the attacking point's line.

    The head aims ``control.push_line_gain`` rad per metre it is off the line back
    toward it (at most ``control.push_line_max_deg``), and turns toward its aim at
    ``control.heading_gain``: a head that has slid along the face to the centre pushes
    through the box's centre, and the speeds of the push controller no longer turn the
    box.

    For a turn it also aims ``control.push_angle_gain`` times ``theta`` (at most
    ``control.push_angle_max_deg``) off the box heading, away from the turn: for a goal
    to the right (theta > 0), to the left. It then pushes the stern sideways as well as
    forward, and the box turns the way the speeds turn it, on about half the radius.

    The turn is capped for the larger of ``speed`` and ``swimming`` (the speed seen
    [m/s]): the slower fish of a turn is carried along by the box faster than its
    command.
    """
    cc = config.control
    # offset of the head from the attacking point in the box frame: along (negative =
    # behind the rear face) and lateral (+ = left)
    along, lateral = side.point.to_local(fish.x, fish.y)
    line_max = math.radians(cc.push_line_max_deg)
    back = max(-line_max, min(line_max, cc.push_line_gain * lateral))
    cap = math.radians(cc.push_angle_max_deg)
    aim = max(-cap, min(cap, cc.push_angle_gain * theta))
    heading_err = wrap_angle(box.heading + aim - back - fish.heading)
    # keep contact: a fish that has fallen behind the face closes the gap
    speed = speed + cc.contact_gain * max(0.0, -along)
    return limit(speed, cc.heading_gain * heading_err, config, swimming)


def leave_region(fish: Pose, side: AttackSide, box: Pose, config: Config) -> MotionCommand:
    """B_NFAD: swim out of the attacking region, turning away from the box."""
    away = math.atan2(fish.y - box.y, fish.x - box.x)
    err = wrap_angle(away - fish.heading)
    v = config.control.nfad_speed_m_s
    return limit(v, math.copysign(config.fish.max_turn_rate_rad_s, err), config)


def head_to(fish: Pose, target: tuple[float, float], speed: float, config: Config) -> MotionCommand:
    """Swim toward a point by pure pursuit at ``speed`` [m/s]."""
    return limit(speed, speed * pursuit_curvature(fish, target), config)


def wait(
    fish: Pose, side: AttackSide, box: Pose, config: Config, swimming: float = 0.0
) -> MotionCommand:
    """B_NSYN: the fish in position stops to wait for the other fish (and glides on);
    with ``control.hold_station`` a fish fallen behind the face creeps back to it as a
    pusher closes its gap (:func:`push` at speed 0)."""
    if not config.control.hold_station:
        return STOP
    return push(fish, side, box, 0.0, config, swimming, 0.0)


def avoid(
    fish: Pose,
    cmd: MotionCommand,
    obs: Obstacles,
    config: Config,
    toward: tuple[float, float] | None = None,
) -> MotionCommand:
    """B_NFP's obstacle avoidance: when an obstacle is nearer than ``obstacle_near_m``
    and ahead, steer along its surface instead of into it.

    The fish turns toward the tangent of the obstacle's surface on the side of
    ``toward`` (the path's look-ahead point), more strongly the closer it is. The
    side follows from the geometry, not from the sign of a noisy bearing, so it does
    not flip from tick to tick at an obstacle dead ahead.
    """
    r = config.cca.obstacle_near_m
    if r <= 0.0:
        return cmd
    d, pt = nearest_obstacle(fish, obs, config)
    if d >= r:
        return cmd
    to_obstacle = math.atan2(pt[1] - fish.y, pt[0] - fish.x)
    bearing = wrap_angle(to_obstacle - fish.heading)
    if abs(bearing) >= math.pi / 2:
        return cmd  # behind or beside: the fish swims away from it anyway
    away = to_obstacle + math.pi
    goal_dir = (
        math.atan2(toward[1] - fish.y, toward[0] - fish.x) if toward is not None else fish.heading
    )
    # off "away" (60 deg by default): along the surface but drifting into open water, so
    # a fish at a wall gains the room its comfortable circles need
    off = math.radians(config.control.avoid_angle_deg)
    tangents = (wrap_angle(away + off), wrap_angle(away - off))
    desired = min(tangents, key=lambda t: abs(wrap_angle(goal_dir - t)))
    strength = 1.0 - d / r
    err = wrap_angle(desired - fish.heading)
    w_max = config.fish.max_turn_rate_rad_s
    turn = (1.0 - strength) * cmd.turn_rate + strength * math.copysign(w_max, err)
    # keep enough speed to turn: the turn rate is capped at speed / min_turn_radius
    speed = max(config.control.nfad_speed_m_s, cmd.speed)
    return limit(speed, turn, config)
