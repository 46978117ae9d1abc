"""Behaviours against what the fish is seen to do (the motion commands of B_FP/B_SYN)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from core import behaviours
from core.config import Config
from core.controller import Controller
from core.geometry import LEFT, Arc, Circle, Path, Pose
from core.regions import task_regions
from core.world import Observation, Tracked

CFG = Config.default()


def _control(**control) -> Config:
    return dataclasses.replace(CFG, control=dataclasses.replace(CFG.control, **control))


def _seen(box: Pose, fish: tuple[Pose, Pose], goal: tuple[float, float]) -> Observation:
    """The camera's view of a box and two fish, all still."""
    return Observation(0.0, 0, Tracked(box), (Tracked(fish[0]), Tracked(fish[1])), goal)


def _left_arc(r: float) -> Path:
    """A quarter circle to the left of radius ``r`` from the origin, heading +x."""
    arc = Arc(Circle(0.0, r, r, LEFT), -math.pi / 2.0, math.pi / 2.0)
    return Path((arc,), Pose(0.0, 0.0, 0.0), Pose(r, r, math.pi / 2.0), "L")


def test_a_gliding_fish_turns_for_the_speed_it_swims_at() -> None:
    # pure pursuit on a circle asks for exactly its curvature; the fish is commanded
    # 0.05 m/s but still glides at 0.12 m/s from a faster gear: turning at 0.05 / r it
    # would swim a circle of 2.4 r, outside the arc
    r = 0.3
    fish = Pose(0.0, 0.0, 0.0)
    slow = behaviours.follow_path(fish, _left_arc(r), 0.05, CFG)
    gliding = behaviours.follow_path(fish, _left_arc(r), 0.05, CFG, swimming=0.12)
    assert slow.speed == gliding.speed == pytest.approx(0.05)
    assert slow.turn_rate == pytest.approx(0.05 / r, rel=1e-6)
    assert gliding.turn_rate == pytest.approx(0.12 / r, rel=1e-6)
    # a fish slower than its command (speeding up) turns for the command
    starting = behaviours.follow_path(fish, _left_arc(r), 0.05, CFG, swimming=0.02)
    assert starting.turn_rate == pytest.approx(slow.turn_rate)


def test_the_turn_cap_follows_the_speed_seen() -> None:
    f = CFG.fish
    assert behaviours.limit(0.02, 1.0, CFG).turn_rate == pytest.approx(0.02 / f.min_turn_radius_m)
    gliding = behaviours.limit(0.02, 1.0, CFG, swimming=0.1)
    assert gliding.speed == pytest.approx(0.02)
    assert gliding.turn_rate == pytest.approx(min(0.1 / f.min_turn_radius_m, f.max_turn_rate_rad_s))
    # never more than the sharpest turn, and a bad estimate is ignored
    assert behaviours.limit(0.02, 9.0, CFG, swimming=5.0).turn_rate == pytest.approx(
        f.max_turn_rate_rad_s
    )
    assert behaviours.limit(0.02, 1.0, CFG, swimming=math.nan).turn_rate == pytest.approx(
        0.02 / f.min_turn_radius_m
    )


def test_the_controller_reads_the_swimming_speed_from_the_camera() -> None:
    # both fish far from the box, the first on a path that starts with a turn: seen
    # swimming fast along its heading it turns harder than seen still; seen swimming
    # sideways or backwards (a tracker's noise) counts as still
    box = Pose(1.6, 1.1, 0.0)
    fish = (Pose(0.9, 0.6, math.pi / 2.0), Pose(0.5, 1.8, 0.0))

    def turn(vel: tuple[float, float]) -> float:
        o = Observation(
            0.0, 0, Tracked(box), (Tracked(fish[0], velocity=vel), Tracked(fish[1])), (2.8, 1.1)
        )
        return Controller(CFG).step(o).fish[0].command.turn_rate

    still = turn((0.0, 0.0))
    assert still != 0.0
    assert abs(turn((0.0, 0.25))) > abs(still)
    assert turn((0.25, 0.0)) == pytest.approx(still)
    assert turn((0.0, -0.25)) == pytest.approx(still)


def _pushing(lateral: float, heading: float = 0.0):
    """A box heading +x, its left attacking point, and a head at the rear face
    ``lateral`` [m] left of the point's line, ``heading`` [rad] off the box heading."""
    box = Pose(1.5, 1.0, 0.0)
    side = task_regions(box, CFG).left
    head = Pose(side.point.x, side.point.y + lateral, heading)
    return box, side, head


def test_a_pushing_head_off_its_line_aims_back_onto_it() -> None:
    cc = CFG.control
    box, side, head = _pushing(0.06)
    # hand-solved: aim 4 rad/m * 0.06 m = 0.24 rad to the right, turn at 1.5 / s
    cmd = behaviours.push(head, side, box, 0.1, CFG)
    assert cmd.speed == pytest.approx(0.1)
    assert cmd.turn_rate == pytest.approx(-cc.heading_gain * cc.push_line_gain * 0.06)
    # on the line, it only turns toward the box heading
    box, side, head = _pushing(0.0, math.radians(10.0))
    assert behaviours.push(head, side, box, 0.1, CFG).turn_rate == pytest.approx(
        -cc.heading_gain * math.radians(10.0)
    )
    # half a metre off, the aim is capped at 40 deg: a head already 30 deg to the right
    # turns 10 deg further (uncapped it would aim 115 deg off and turn its hardest)
    box, side, head = _pushing(0.5, math.radians(-30.0))
    far = behaviours.push(head, side, box, 0.3, CFG)
    assert far.turn_rate == pytest.approx(-cc.heading_gain * math.radians(10.0))


def test_the_slow_pusher_turns_for_the_speed_the_box_carries_it_at() -> None:
    cc = CFG.control
    box, side, head = _pushing(0.06)
    slow = behaviours.push(head, side, box, 0.01, CFG)
    carried = behaviours.push(head, side, box, 0.01, CFG, swimming=0.1)
    assert slow.turn_rate == pytest.approx(-0.01 / CFG.fish.min_turn_radius_m)
    assert carried.turn_rate == pytest.approx(-cc.heading_gain * cc.push_line_gain * 0.06)
    assert carried.speed == slow.speed == pytest.approx(0.01)


def test_for_a_turn_the_pushers_aim_away_from_it() -> None:
    cc = CFG.control
    box, side, head = _pushing(0.0)
    # goal 0.2 rad to the right: aim 0.5 * 0.2 = 0.1 rad to the left of the box heading
    assert behaviours.push(head, side, box, 0.14, CFG, theta=0.2).turn_rate == pytest.approx(
        cc.heading_gain * cc.push_angle_gain * 0.2
    )
    assert behaviours.push(head, side, box, 0.14, CFG, theta=-0.2).turn_rate == pytest.approx(
        -cc.heading_gain * cc.push_angle_gain * 0.2
    )
    # capped at push_angle_max_deg
    assert behaviours.push(head, side, box, 0.14, CFG, theta=1.5).turn_rate == pytest.approx(
        cc.heading_gain * math.radians(cc.push_angle_max_deg)
    )
    off = _control(push_angle_gain=0.0)
    assert behaviours.push(head, side, box, 0.14, off, theta=0.5).turn_rate == pytest.approx(0.0)


def test_an_approaching_fish_swims_no_slower_than_the_floor() -> None:
    # 35 cm behind its point with the other fish about 2 m from its own, the sync
    # controller slows the nearer fish to 34 mm/s; it swims at the floor instead
    # (control.approach_speed_min_m_s)
    box = Pose(1.6, 1.1, 0.0)
    x, y = task_regions(box, CFG).left.point.to_world(-0.35, 0.0)
    fish = (Pose(x, y, 0.0), Pose(0.3, 0.2, math.pi))
    o = _seen(box, fish, (2.9, 1.1))
    d = Controller(CFG).step(o)
    floor = CFG.control.approach_speed_min_m_s
    assert d.fuzzy[0].outputs["VL"] == pytest.approx(0.0342, abs=1e-4)
    assert d.fuzzy[0].outputs["VL"] < floor
    assert d.fish[0].command.speed == pytest.approx(floor)
