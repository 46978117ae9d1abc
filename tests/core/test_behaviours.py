"""Behaviours against what the fish is seen to do (the motion commands of B_FP/B_SYN)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from core import behaviours
from core.config import Config
from core.controller import Controller
from core.decision import Situation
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


# --- behaviours for the failure modes (issue 20) -------------------------------------


def _cca(config: Config, **cca) -> Config:
    return dataclasses.replace(config, cca=dataclasses.replace(config.cca, **cca))


def _at_left_point(box: Pose, along: float, lateral: float) -> Pose:
    """A head ``along`` [m] in front of the left attacking point (negative: behind) and
    ``lateral`` [m] to its left, along the box heading."""
    return Pose(*task_regions(box, CFG).left.point.to_world(along, lateral), box.heading)


def test_a_waiting_fish_fallen_behind_creeps_back_to_the_face() -> None:
    box = Pose(1.6, 1.1, 0.0)
    side = task_regions(box, CFG).left
    behind = _at_left_point(box, -0.04, 0.0)
    on = _at_left_point(box, 0.0, 0.0)
    holding = _control(hold_station=True)
    assert behaviours.wait(behind, side, box, _control(hold_station=False)).speed == 0.0
    creep = behaviours.wait(behind, side, box, holding)
    assert creep.speed == pytest.approx(CFG.control.contact_gain * 0.04)
    # at the face it stays stopped: nothing to close
    assert behaviours.wait(on, side, box, holding).speed == 0.0


def test_an_engaged_fish_keeps_its_point_against_a_little_drift() -> None:
    # fish 0 waits at its point (NSYN: fish 1 is far away); then it drifts 1.34 region
    # radii back and aside (its heading still meets the box): with the paper's region it
    # has left it, with the held region (cca.hold_region_factor = 2) it still waits
    box = Pose(1.6, 1.1, 0.0)
    far = Pose(0.6, 1.0, 0.0)  # behind the right point, a metre away
    goal = (2.9, 1.1)
    r = CFG.attack_region_radius
    drifted = _at_left_point(box, -1.2 * r, 0.6 * r)

    def second(config: Config) -> Situation:
        c = Controller(config)
        first = c.step(_seen(box, (_at_left_point(box, -0.01, 0.0), far), goal))
        assert first.fish[0].situation is Situation.NSYN
        return c.step(_seen(box, (drifted, far), goal)).fish[0].situation

    assert second(_cca(CFG, hold_region_factor=1.0)) not in (Situation.SYN, Situation.NSYN)
    assert second(_cca(CFG, hold_region_factor=2.0)) is Situation.NSYN
    # arriving there afresh is not in the region: the hold is for a fish already engaged
    fresh = Controller(_cca(CFG, hold_region_factor=2.0)).step(_seen(box, (drifted, far), goal))
    assert fresh.fish[0].situation not in (Situation.SYN, Situation.NSYN)


def test_a_pair_without_progress_goes_one_at_a_time() -> None:
    # both fish keep the same poses far from their points (no progress): after stuck_s
    # the one with the larger cost gives way (stops) and the roles are kept
    box = Pose(1.6, 1.1, 0.0)
    fish = (Pose(0.5, 0.4, 0.0), Pose(0.3, 1.9, 0.0))
    config = _control(stuck_s=10.0)
    c = Controller(config)
    decisions = []
    for k in range(220):
        o = Observation(0.1 * k, k, Tracked(box), (Tracked(fish[0]), Tracked(fish[1])), (2.9, 1.1))
        decisions.append(c.step(o))
    before, after = decisions[90], decisions[110]
    assert all("give way" not in f.behaviour for f in before.fish)
    waiting = [f for f in after.fish if "give way" in f.behaviour]
    assert len(waiting) == 1 and waiting[0].command.speed == 0.0
    assert waiting[0].cost == max(f.cost for f in after.fish)
    assert [f.role for f in after.fish] == [f.role for f in decisions[100].fish]
    # it gives way for stuck_s at most, then the pair starts over
    assert all("give way" not in f.behaviour for f in decisions[-1].fish)
    # off (0): nobody ever gives way
    c = Controller(_control(stuck_s=0.0))
    for k in range(160):
        o = Observation(0.1 * k, k, Tracked(box), (Tracked(fish[0]), Tracked(fish[1])), (2.9, 1.1))
        assert all("give way" not in f.behaviour for f in c.step(o).fish)
