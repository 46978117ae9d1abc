"""What the controller adds to the paper for random layouts: any face of the box, paths
round the box through via poses, roles and faces kept near the box, the paper's wait,
turning away from a wall, path keeping."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import behaviours
from core.config import Config
from core.controller import Controller, _Track
from core.decision import Role, Situation
from core.geometry import Arc, Line, Pose, wrap_angle
from core.paths import (
    clearance,
    is_free,
    obstacles_for,
    plan_path,
    via_path,
    via_poses,
)
from core.regions import attack_side, task_regions
from core.world import STOP, Observation, Tracked

CFG = Config.default()


def obs(box: Pose, fish: tuple[Pose, Pose], goal, t: float = 0.0) -> Observation:
    return Observation(t, 0, Tracked(box), (Tracked(fish[0]), Tracked(fish[1])), goal)


def _with(**cca) -> Config:
    return dataclasses.replace(CFG, cca=dataclasses.replace(CFG.cca, **cca))


def _control(**control) -> Config:
    return dataclasses.replace(CFG, control=dataclasses.replace(CFG.control, **control))


FAR = (Pose(0.4, 0.3, 0.0), Pose(0.4, 1.9, 0.0))


@pytest.mark.parametrize(
    ("goal", "heading_deg", "size"),
    [
        ((2.9, 1.1), 0.0, (CFG.box.length_m, CFG.box.width_m)),  # ahead: the rear face
        ((1.6, 2.0), 90.0, (CFG.box.width_m, CFG.box.length_m)),  # to its left: a side
        ((1.6, 0.2), -90.0, (CFG.box.width_m, CFG.box.length_m)),  # to its right
        ((0.3, 1.1), 180.0, (CFG.box.length_m, CFG.box.width_m)),  # behind: the front
    ],
)
def test_the_face_pointing_at_the_goal_is_pushed(goal, heading_deg, size) -> None:
    box = Pose(1.6, 1.1, 0.0)
    d = Controller(CFG).step(obs(box, FAR, goal))
    assert d.box is not None
    assert math.degrees(wrap_angle(d.box.heading)) == pytest.approx(heading_deg)
    assert d.box_size(CFG.box) == pytest.approx(size)
    assert wrap_angle(d.box.heading - box.heading - d.face * math.pi / 2) == pytest.approx(0.0)
    assert abs(d.theta) < math.radians(1.0)
    # the attacking points lie on that face: half the box's extent behind the centre
    assert d.sides is not None
    for s in d.sides:
        along, _ = d.box.to_local(s.point.x, s.point.y)
        assert along == pytest.approx(-size[0] / 2.0)


def test_two_faces_means_either_end() -> None:
    box = Pose(1.6, 1.1, 0.0)
    d = Controller(_with(push_faces=2)).step(obs(box, FAR, (1.6, 2.0)))
    assert d.box is not None and abs(wrap_angle(d.box.heading)) in (
        pytest.approx(0.0),
        pytest.approx(math.pi),
    )


def test_bad_face_count_is_refused() -> None:
    from core.config import ConfigError

    with pytest.raises(ConfigError, match="cca.push_faces"):
        _with(push_faces=3).validate()


def _engaged(box: Pose, cfg: Config = CFG) -> tuple[Pose, Pose]:
    r = task_regions(box, cfg)
    return tuple(Pose(*s.point.to_world(-0.02, 0.0), s.point.heading) for s in (r.left, r.right))  # type: ignore[return-value]


def test_the_face_is_kept_while_engaged_until_far_off_the_goal() -> None:
    box = Pose(1.6, 1.1, 0.0)
    c = Controller(CFG)
    fish = _engaged(box)
    # goal 50 deg to the left: another face is better by 40, but the fish are pushing
    g50 = (1.6 + 1.2 * math.cos(math.radians(50)), 1.1 + 1.2 * math.sin(math.radians(50)))
    d = c.step(obs(box, fish, g50))
    assert d.box is not None and d.box.heading == pytest.approx(0.0)
    # 70 deg off: better by more than twice the margin (40 deg): the face changes
    g70 = (1.6 + 1.0 * math.cos(math.radians(70)), 1.1 + 1.0 * math.sin(math.radians(70)))
    d = c.step(obs(box, fish, g70, t=0.1))
    assert d.box is not None and d.box.heading == pytest.approx(math.pi / 2)


def test_a_box_at_a_wall_is_not_pushed_into_it() -> None:
    t = CFG.tank
    box = Pose(t.length_m - CFG.box.length_m / 2 - 0.01, 1.1, 0.0)  # nose at the wall
    goal = (t.length_m - 0.3, 1.9)  # ahead and to the left: the rear face would be best
    d = Controller(CFG).step(obs(box, _engaged(box), goal))
    assert d.box is not None
    assert abs(wrap_angle(d.box.heading)) > math.radians(45.0)


@pytest.mark.parametrize(
    ("push_deg", "blocked"),
    [(0.0, True), (40.0, True), (50.0, False), (80.0, False), (90.0, False), (180.0, False)],
)
def test_a_push_along_a_wall_slides_the_box(push_deg: float, blocked: bool) -> None:
    # the box's front corners touch the right wall: a push within 45 deg of the wall's
    # normal drives it into the wall, one more nearly along the wall slides it along
    t = CFG.tank
    h = math.radians(push_deg)
    hl, hw = CFG.box.length_m / 2, CFG.box.width_m / 2
    reach = max(hl * math.cos(h) + s * hw * math.sin(h) for s in (1.0, -1.0))
    box = Pose(t.length_m - reach - 0.01, 1.1, h)
    assert Controller._blocked(box, CFG) is blocked
    # a box in open water is never blocked
    assert not Controller._blocked(Pose(1.6, 1.1, h), CFG)


def test_role_lock_near_the_box() -> None:
    box = Pose(1.6, 1.1, 0.0)
    r = task_regions(box, CFG)
    goal = (2.9, 1.1)
    # fish 0 near the left point (inside the lock, not in FAD), fish 1 far off
    near = Pose(*r.left.point.to_world(-0.4, 0.0), 0.0)
    c = Controller(CFG)
    d = c.step(obs(box, (near, Pose(0.3, 0.3, 0.0)), goal))
    assert d.fish[0].role is Role.LEFT
    # fish 1 jumps next to the right point: a swap could be cheaper, but fish 0 is close
    d = c.step(obs(box, (near, Pose(*r.right.point.to_world(-0.3, 0.0), 0.0)), goal, t=0.1))
    assert d.fish[0].role is Role.LEFT


def _joined(path) -> bool:
    end = path.start.xy
    for seg in path.segments:
        start = seg.start if isinstance(seg, Line) else seg.pose_at(0.0).xy
        if math.hypot(start[0] - end[0], start[1] - end[1]) > 1e-6:
            return False
        end = seg.end if isinstance(seg, Line) else seg.pose_at(seg.length).xy
    return math.hypot(end[0] - path.end.x, end[1] - path.end.y) < 1e-6


def test_via_path_goes_round_the_box() -> None:
    box = Pose(1.6, 1.1, 0.0)
    side = attack_side(box, Role.LEFT, CFG)
    fish = Pose(2.1, 1.15, math.pi)  # in front of the box, facing it
    o = obstacles_for(fish, (Pose(0.2, 2.0, 0.0),), box, CFG)
    rc = CFG.comfortable_radius
    direct = plan_path(fish, side, o, rc)
    assert direct.clear is None  # every direct path meets the box
    plan = plan_path(fish, side, o, rc, via_poses(box, CFG))
    p = plan.feasible
    assert p is not None and "+" in p.kind
    assert clearance(p, o) == (True, True)
    assert _joined(p)
    assert p.end.xy == pytest.approx(side.point.xy)
    assert wrap_angle(p.pose_at(p.length).heading - box.heading) == pytest.approx(0.0, abs=1e-9)
    assert p.length == pytest.approx(sum(s.length for s in p.segments))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(0.8, 2.4),
    st.floats(0.8, 1.4),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.floats(0.45, 0.9),
    st.floats(-math.pi, math.pi),
)
def test_via_paths_are_free_joined_and_end_at_the_point(bx, by, bh, a, r, fh) -> None:
    box = Pose(bx, by, bh)
    fish = Pose(bx + r * math.cos(a), by + r * math.sin(a), fh)
    side = attack_side(box, Role.RIGHT, CFG)
    o = obstacles_for(fish, (Pose(0.1, 0.1, 0.0),), box, CFG)
    p = via_path(fish, side, o, CFG.comfortable_radius, via_poses(box, CFG))
    if p is not None:
        assert clearance(p, o)[1]
        assert _joined(p)
        assert all(isinstance(s, Arc | Line) for s in p.segments)


def test_via_poses_ring_the_box_inside_the_tank() -> None:
    box = Pose(1.6, 1.1, 0.3)
    vias = via_poses(box, CFG)
    assert len(vias) == 16
    r = 0.5 * math.hypot(CFG.box.length_m, CFG.box.width_m) + CFG.comfortable_radius
    for v in vias:
        assert math.hypot(v.x - box.x, v.y - box.y) == pytest.approx(r)
        radial = math.atan2(v.y - box.y, v.x - box.x)
        assert abs(wrap_angle(v.heading - radial)) == pytest.approx(math.pi / 2)
    # near a corner the ring loses the poses the walls cut off, but not all of them
    # (a count of poses, not of time)
    near_wall = via_poses(Pose(0.7, 0.7, 0.0), CFG)
    m = CFG.tank.wall_margin_m + CFG.comfortable_radius
    assert 0 < len(near_wall) < len(vias)
    assert all(v.x >= m and v.y >= m for v in near_wall)


def test_a_waiting_fish_stops_wherever_its_head_is() -> None:
    # B_NSYN as in the paper (control.hold_station off): the fish in position stops to
    # wait for the other; with it on, one fallen behind creeps back (test_behaviours)
    box = Pose(1.6, 1.1, 0.0)
    side = attack_side(box, Role.LEFT, CFG)
    paper_wait = Config.paper()
    for behind_m in (0.005, 0.05, 0.5):
        head = Pose(*side.point.to_world(-behind_m, 0.0), 0.0)
        assert behaviours.wait(head, side, box, paper_wait) == STOP


def test_a_fish_at_a_wall_may_turn_away_from_it() -> None:
    t = CFG.tank
    # 3 cm from the right wall (inside the margin), heading 10 deg into it, northward
    fish = Pose(t.length_m - 0.03, 0.6, math.radians(80.0))
    box = Pose(1.6, 1.1, math.pi)  # rear face towards the fish's side of the tank
    side = attack_side(box, Role.LEFT, CFG)
    o = obstacles_for(fish, (Pose(0.2, 2.0, 0.0),), box, CFG)
    plan = plan_path(fish, side, o, CFG.comfortable_radius)
    assert plan.clear is not None and plan.clear.kind.startswith("L")
    # but a path that swings further into the wall than the fish already is is refused
    assert all(p.kind.startswith("L") for p in plan.paths if clearance(p, o)[0])


def _short_way_to_the_right_point(box: Pose):
    """The right point of ``box`` and a pose 0.7 m behind and 0.45 m to the left of it,
    60 deg to the right: its feasible path there is an LSL of about 0.85 m."""
    side = attack_side(box, Role.RIGHT, CFG)
    return side, Pose(*side.point.to_world(-0.7, 0.45), math.radians(-60.0))


def test_a_fish_that_strays_from_a_short_path_keeps_it_rather_than_loop() -> None:
    # a fish on the last half metre of its path turns 50 deg off it (more than
    # control.replan_heading_deg, less than keep_factor times it): from there every fresh
    # plan is a loop of about 2 m, so it keeps the rest of the path it was on
    box, goal = Pose(1.6, 1.1, 0.0), (2.9, 1.1)
    side, start = _short_way_to_the_right_point(box)

    def run(cfg: Config):
        c = Controller(cfg)
        first = c.step(obs(box, (start, FAR[1]), goal)).fish[0]
        assert first.role is Role.RIGHT and first.situation is Situation.FP
        path = first.path
        assert path is not None and path.length < 1.0
        on = path.pose_at(0.3)
        c.step(obs(box, (on, FAR[1]), goal, 0.1))
        q = path.pose_at(path.length - 0.4)
        strayed = Pose(q.x, q.y, q.heading + math.radians(50.0))
        return c.step(obs(box, (strayed, FAR[1]), goal, 0.2)).fish[0], strayed

    kept, strayed = run(CFG)
    fresh = plan_path(
        strayed, side, obstacles_for(strayed, (FAR[1],), box, CFG), CFG.comfortable_radius
    )
    assert fresh.path is not None and fresh.path.length > 1.9  # what replanning gives
    assert kept.situation is Situation.FP
    assert kept.path is not None and kept.path.length == pytest.approx(0.4, abs=0.03)
    assert kept.path.end == side.point
    # with the hysteresis off, the fish replans the loop
    off = _control(keep_factor=0.0)
    replanned, _ = run(off)
    assert replanned.path is not None and replanned.path.length > 1.9


def test_a_path_blocked_by_the_other_fish_is_kept_while_every_fresh_plan_costs_more() -> None:
    # the other fish lies across the rest of a short free path: the rest, obstructed,
    # costs its length + C (eq. 3); a fresh free path longer than that is not taken,
    # a shorter one is
    box = Pose(1.6, 1.1, 0.0)
    side, start = _short_way_to_the_right_point(box)
    alone = obstacles_for(start, (FAR[1],), box, CFG)
    path = plan_path(start, side, alone, CFG.comfortable_radius).feasible
    assert path is not None and path.length < 1.0
    on = path.pose_at(0.3)
    q = path.pose_at(0.4)
    other = Pose(*q.to_world(0.0, -0.1), q.heading - math.pi / 2.0)
    blocked = obstacles_for(on, (other,), box, CFG)
    rest = path.remaining(0.3)
    assert not is_free(rest, blocked) and is_free(rest, blocked, other_fish=False)
    track = _Track(Role.RIGHT, path, 0.3, side.point, True)
    planned = plan_path(on, side, blocked, CFG.comfortable_radius)
    by_length = sorted(planned.paths, key=lambda p: p.length)
    long_free = dataclasses.replace(planned, feasible=by_length[-1])
    short_free = dataclasses.replace(planned, feasible=by_length[0])
    assert by_length[-1].length > rest.length + CFG.cca.C > by_length[0].length

    c, kept = Controller(CFG)._follow(on, side, lambda: long_free, track, blocked)
    assert c.situation is Situation.NFP and c.path is not None
    assert c.path.length == pytest.approx(rest.length) and kept.path is path
    c, _ = Controller(CFG)._follow(on, side, lambda: short_free, track, blocked)
    assert c.situation is Situation.FP and c.path is by_length[0]
    off = _control(keep_factor=0.0)
    c, _ = Controller(off)._follow(on, side, lambda: long_free, track, blocked)
    assert c.situation is Situation.FP and c.path is by_length[-1]


def test_a_fish_at_a_wall_with_every_path_blocked_makes_room_first() -> None:
    # 12 cm from the left wall, facing it, the box beside it: every comfortable-circle
    # path meets the wall or the box (NFP). With make_room the fish heads for open
    # water two comfortable radii behind its attacking point; the paper's fish follows
    # the blocked path and avoids what it meets
    box = Pose(1.0, 0.6, math.pi / 2.0)
    fish = (Pose(0.12, 0.6, math.pi), Pose(3.0, 1.8, 0.0))
    o = obs(box, fish, (3.0, 1.2))
    d = Controller(CFG).step(o).fish[0]
    assert d.situation is Situation.NFP
    assert d.behaviour.startswith("make room: head behind the box")
    paper = Controller(_control(make_room=False)).step(o).fish[0]
    assert paper.situation is Situation.NFP and paper.behaviour.startswith("follow")
    # the staging point is open water: two comfortable radii inside the tank, where a
    # fish can swim its circles
    m = 2.0 * CFG.comfortable_radius
    for role in (Role.LEFT, Role.RIGHT):
        x, y = Controller(CFG)._staging_point(task_regions(box, CFG).side(role))
        assert m <= x <= CFG.tank.length_m - m and m <= y <= CFG.tank.width_m - m
    assert m <= x <= CFG.tank.length_m - m and m <= y <= CFG.tank.width_m - m


@pytest.mark.parametrize(
    ("turned_deg", "hold_deg", "kept"), [(50, 60, True), (50, 0, False), (65, 60, False)]
)
def test_an_engaged_pusher_keeps_its_feasible_direction_to_the_hold_angle(
    turned_deg: float, hold_deg: float, kept: bool
) -> None:
    box = Pose(1.6, 1.1, 0.0)
    goal = (2.9, 1.1)
    c = Controller(_with(hold_angle_deg=float(hold_deg)))
    fish = _engaged(box)
    d = c.step(obs(box, fish, goal))
    assert [f.situation for f in d.fish] == [Situation.SYN, Situation.SYN]
    # the box turns under fish 0 (or the fish turns on the face): past the paper's 45 deg
    f0 = fish[0]
    turned = (Pose(f0.x, f0.y, math.radians(turned_deg)), fish[1])
    d = c.step(obs(box, turned, goal, t=0.1))
    want = Situation.SYN if kept else Situation.NFAD
    assert d.fish[0].situation is want
    # a fish that was not engaged gets the paper's feasible angle: it does not push
    d = Controller(_with(hold_angle_deg=float(hold_deg))).step(obs(box, turned, goal))
    assert d.fish[0].situation not in (Situation.SYN, Situation.NSYN)
