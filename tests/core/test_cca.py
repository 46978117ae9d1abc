"""Task regions, semi-feasible/feasible paths, the decision tree and role assignment."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config
from core.decision import Role, Situation
from core.geometry import Pose, wrap_angle
from core.paths import is_free, obstacles_for, plan_path, semi_feasible_paths, via_poses
from core.regions import (
    attack_side,
    feasible_direction,
    heading_ray_hits_box,
    in_attack_region,
    task_regions,
)
from core.roles import assign_roles
from core.situations import classify, in_fad

CFG = Config.default()
BOX = Pose(2.0, 1.0, math.pi / 2)  # the paper's box: heading +y


def test_attacking_points_and_forbidden_circles_hand_solved() -> None:
    r = task_regions(BOX, CFG)
    rear = 1.0 - 0.365 / 2
    # heading +y: the box's left is -x; offset = width / 4 = 0.065
    assert r.left.point.xy == pytest.approx((2.0 - 0.065, rear))
    assert r.right.point.xy == pytest.approx((2.0 + 0.065, rear))
    assert r.left.point.heading == pytest.approx(math.pi / 2)
    assert r.left.region_radius == pytest.approx(0.365 / 4)
    rc = 1.2 * CFG.fish.min_turn_radius_m
    fl, fr = r.left.forbidden
    assert (fl.cx, fl.cy, fl.radius, fl.turn) == pytest.approx((1.935 - rc, rear, rc, 1))
    assert (fr.cx, fr.cy, fr.radius, fr.turn) == pytest.approx((1.935 + rc, rear, rc, -1))


def test_attack_offset_is_configurable() -> None:
    cfg = Config.default().replace(box=CFG.box.__class__(attack_offset_m=0.1))
    assert attack_side(BOX, Role.RIGHT, cfg).point.x == pytest.approx(2.1)


def test_attacking_region_is_the_semicircle_behind_the_point() -> None:
    side = attack_side(BOX, Role.LEFT, CFG)
    p = side.point
    assert in_attack_region(p.x, p.y - 0.05, side)
    assert in_attack_region(p.x + 0.05, p.y - 0.05, side)
    assert not in_attack_region(p.x, p.y + 0.01, side)  # in front of the rear face
    assert in_attack_region(p.x, p.y + 0.01, side, face_tolerance=0.03)  # touching it
    assert not in_attack_region(p.x, p.y + 0.04, side, face_tolerance=0.03)
    assert not in_attack_region(p.x, p.y - 0.1, side)  # beyond the radius (0.091)


def test_fad_needs_angle_and_ray() -> None:
    side = attack_side(BOX, Role.LEFT, CFG)
    p = side.point
    at = Pose(p.x, p.y - 0.05, math.pi / 2)
    assert feasible_direction(at, BOX, CFG)
    assert feasible_direction(Pose(at.x, at.y, math.pi / 2 + math.radians(44)), BOX, CFG)
    assert not feasible_direction(Pose(at.x, at.y, math.pi / 2 + math.radians(46)), BOX, CFG)
    # within 45 deg but the ray misses the box: far to the side
    off = Pose(p.x - 0.5, p.y - 0.05, math.pi / 2)
    assert not heading_ray_hits_box(off, BOX, CFG)
    assert not feasible_direction(off, BOX, CFG)


def test_fish_exactly_at_attacking_point() -> None:
    side = attack_side(BOX, Role.LEFT, CFG)
    paths = semi_feasible_paths(side.point, side, CFG.comfortable_radius)
    assert paths[0].length == pytest.approx(0.0, abs=1e-9)
    assert in_fad(side.point, side, BOX, CFG)
    c = classify(side.point, Pose(0.3, 0.3, 0.0), BOX, Role.LEFT, CFG)
    assert c.situation is Situation.NSYN


def test_straight_approach_path_length() -> None:
    side = attack_side(BOX, Role.LEFT, CFG)
    p = side.point
    fish = Pose(p.x, p.y - 0.8, math.pi / 2)
    paths = semi_feasible_paths(fish, side, CFG.comfortable_radius)
    assert len(paths) == 4
    assert paths[0].length == pytest.approx(0.8)
    obs = obstacles_for(fish, (Pose(3.0, 2.0, 0.0),), BOX, CFG)
    assert is_free(paths[0], obs)


def test_path_through_the_box_is_not_free() -> None:
    side = attack_side(BOX, Role.LEFT, CFG)
    fish = Pose(1.935, 1.6, -math.pi / 2)  # in front of the box, facing it
    obs = obstacles_for(fish, (Pose(3.0, 2.0, 0.0),), BOX, CFG)
    for p in semi_feasible_paths(fish, side, CFG.comfortable_radius):
        pts = p.sample(0.01)
        inside = any(
            abs(BOX.to_local(*q)[0]) < 0.18 and abs(BOX.to_local(*q)[1]) < 0.13 for q in pts[:-10]
        )
        if inside:
            assert not is_free(p, obs)


def _at(side, dy=-0.04, dh=0.0) -> Pose:
    p = side.point
    x, y = p.to_world(dy, 0.0)
    return Pose(x, y, p.heading + dh)


def test_every_leaf_on_constructed_cases() -> None:
    r = task_regions(BOX, CFG)
    left, right = _at(r.left), _at(r.right)
    far = Pose(0.5, 0.3, 0.0)
    assert classify(left, right, BOX, Role.LEFT, CFG).situation is Situation.SYN
    assert classify(right, left, BOX, Role.RIGHT, CFG).situation is Situation.SYN
    assert classify(left, far, BOX, Role.LEFT, CFG).situation is Situation.NSYN
    wrong = _at(r.left, dh=math.pi)
    assert classify(wrong, far, BOX, Role.LEFT, CFG).situation is Situation.NFAD
    behind = Pose(1.9, 0.2, math.pi / 2)
    c = classify(behind, far, BOX, Role.LEFT, CFG)
    assert c.situation is Situation.FP and c.path is not None
    assert c.path.end.xy == pytest.approx(r.left.point.xy)
    # touching the front face: every path starts inside the grown box -> no feasible path
    front = Pose(1.95, 1.0 + 0.365 / 2 + 0.01, 0.0)
    c = classify(front, far, BOX, Role.LEFT, CFG)
    assert c.situation is Situation.NFP and c.path is not None


fish_poses = st.builds(
    Pose,
    st.floats(0.05, 3.15),
    st.floats(0.05, 2.15),
    st.one_of(st.floats(-math.pi, math.pi), st.sampled_from([math.pi, -math.pi])),
)


def _near_point(draw_side):
    return draw_side


@st.composite
def states(draw):
    box = Pose(
        draw(st.floats(0.6, 2.6)), draw(st.floats(0.6, 1.6)), draw(st.floats(-math.pi, math.pi))
    )
    role = draw(st.sampled_from([Role.LEFT, Role.RIGHT]))
    # half the time put the fish near its attacking point, to reach the IAR leaves
    if draw(st.booleans()):
        side = attack_side(box, role, CFG)
        back = draw(st.floats(0.0, 0.12))
        lat = draw(st.floats(-0.1, 0.1))
        x, y = side.point.to_world(-back, lat)
        fish = Pose(x, y, box.heading + draw(st.floats(-math.pi, math.pi)))
    else:
        fish = draw(fish_poses)
    if draw(st.booleans()):
        side = attack_side(box, role.other, CFG)
        x, y = side.point.to_world(-draw(st.floats(0.0, 0.1)), draw(st.floats(-0.05, 0.05)))
        other = Pose(x, y, box.heading + draw(st.floats(-1.0, 1.0)))
    else:
        other = draw(fish_poses)
    return fish, other, box, role


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(states())
def test_leaves_are_exclusive_and_complete(state) -> None:
    fish, other, box, role = state
    side = attack_side(box, role, CFG)
    other_side = attack_side(box, role.other, CFG)
    tol = CFG.cca.face_tolerance_m
    iar = in_attack_region(fish.x, fish.y, side, tol)
    fad = iar and feasible_direction(fish, box, CFG)
    other_fad = in_attack_region(other.x, other.y, other_side, tol) and feasible_direction(
        other, box, CFG
    )
    vias = via_poses(box, CFG) if CFG.cca.via_paths else ()  # as the controller plans
    obstacles = obstacles_for(fish, (other,), box, CFG)
    slack = math.radians(CFG.cca.arrival_slack_deg)
    plan = plan_path(
        fish, side, obstacles, CFG.comfortable_radius, vias, slack=slack, slack_price=CFG.cca.C
    )
    leaves = {
        Situation.SYN: iar and fad and other_fad,
        Situation.NSYN: iar and fad and not other_fad,
        Situation.NFAD: iar and not fad,
        Situation.FP: (not iar) and plan.feasible is not None,
        Situation.NFP: (not iar) and plan.feasible is None,
    }
    assert sum(leaves.values()) == 1
    c = classify(fish, other, box, role, CFG)
    assert leaves[c.situation]
    if c.situation in (Situation.FP, Situation.NFP):
        assert c.path is not None
        e = c.path.end
        assert e.xy == pytest.approx(side.point.xy, abs=1e-6)
        # along the box heading, or cca.arrival_slack_deg off it
        off = abs(wrap_angle(e.heading - box.heading))
        assert off < 1e-9 or off == pytest.approx(slack)
    else:
        assert c.path is None


@settings(max_examples=100, deadline=None)
@given(fish_poses, st.floats(0.6, 2.6), st.floats(0.6, 1.6), st.floats(-math.pi, math.pi))
def test_feasible_path_is_the_shortest_free_one(fish, bx, by, bh) -> None:
    box = Pose(bx, by, bh)
    side = attack_side(box, Role.LEFT, CFG)
    obs = obstacles_for(fish, (Pose(0.2, 0.2, 0.0),), box, CFG)
    plan = plan_path(fish, side, obs, CFG.comfortable_radius)
    lengths = [p.length for p in plan.paths]
    assert all(a <= b + 1e-9 for a, b in zip(lengths, lengths[1:]))
    assert 2 <= len(plan.paths) <= 4
    assert plan.semi is not None and plan.semi.length == pytest.approx(lengths[0])
    if plan.feasible is not None:
        assert is_free(plan.feasible, obs)
        shorter = [p for p in plan.paths if p.length < plan.feasible.length - 1e-12]
        assert not any(is_free(p, obs) for p in shorter)


def test_role_assignment_symmetric_and_swapped() -> None:
    # heading +y: the left attacking point is on the -x side
    a = Pose(1.2, 0.3, math.pi / 2)
    b = Pose(2.8, 0.3, math.pi / 2)
    asg = assign_roles((a, b), BOX, CFG)
    assert (asg.left, asg.right) == (0, 1)
    swapped = assign_roles((b, a), BOX, CFG)
    assert (swapped.left, swapped.right) == (1, 0)
    assert swapped.cost == pytest.approx(asg.cost)
    assert asg.WL == pytest.approx(asg.WR, rel=1e-6)  # mirror images: equal costs
    k = CFG.cca.k
    assert asg.cost == pytest.approx(abs(asg.WL - asg.WR) + k * (asg.WL + asg.WR))


def test_role_assignment_prefers_the_cheaper_total() -> None:
    # fish 0 right behind the right point, fish 1 far on the left: 0 -> Right
    r = task_regions(BOX, CFG)
    x, y = r.right.point.to_world(-0.5, 0.0)
    near_right = Pose(x, y, math.pi / 2)
    far_left = Pose(0.8, 0.3, math.pi / 2)
    asg = assign_roles((near_right, far_left), BOX, CFG)
    assert asg.right == 0 and asg.left == 1


def test_obstructed_path_costs_C() -> None:
    front = Pose(1.95, 1.0 + 0.365 / 2 + 0.01, 0.0)  # every path starts in the grown box
    behind = Pose(2.07, 0.3, math.pi / 2)
    asg = assign_roles((front, behind), BOX, CFG)
    side = attack_side(BOX, asg.role_of(0), CFG)
    plan = plan_path(front, side, obstacles_for(front, (behind,), BOX, CFG), CFG.comfortable_radius)
    w0 = asg.WL if asg.left == 0 else asg.WR
    assert plan.obstructed
    assert w0 == pytest.approx(plan.length + CFG.cca.C)


@settings(max_examples=200, deadline=None)
@given(fish_poses, st.floats(0.6, 2.6), st.floats(0.6, 1.6), st.floats(-math.pi, math.pi))
def test_word_lengths_equal_built_path_lengths(fish, bx, by, bh) -> None:
    from core.paths import build_path, word_lengths

    side = attack_side(Pose(bx, by, bh), Role.RIGHT, CFG)
    rc = CFG.comfortable_radius
    from core.geometry import LEFT, comfortable_circle, csc_path

    words = word_lengths(fish, side, rc)
    assert {w.kind for w in words} == {
        k
        for k, t1, t2 in (("LSL", 1, 1), ("LSR", 1, -1), ("RSL", -1, 1), ("RSR", -1, -1))
        if csc_path(
            fish,
            comfortable_circle(fish, rc, t1),
            side.forbidden[0 if t2 == LEFT else 1],
            side.point,
        )
        is not None
    }
    for w in words:
        p = build_path(fish, side, rc, w)
        ref = csc_path(
            fish,
            comfortable_circle(fish, rc, w.t1),
            side.forbidden[0 if w.t2 == LEFT else 1],
            side.point,
        )
        assert ref is not None
        assert p.length == pytest.approx(w.length, abs=1e-9)
        assert ref.length == pytest.approx(w.length, abs=1e-9)
        assert p.kind == w.kind
        for s in (0.0, 0.3 * p.length, 0.7 * p.length, p.length):
            assert p.point_at(s) == pytest.approx(ref.point_at(s), abs=1e-7)


def test_arrival_slack_takes_the_short_path_that_ends_off_the_box_heading() -> None:
    """0.3 m behind its point, 5 cm to the side and 20 deg off: the paper's path ends along
    the box heading and needs a loop (1.96 m); with cca.arrival_slack_deg 20 the path may
    end 20 deg off it (still a feasible heading at the point) and is 0.31 m."""
    side = attack_side(BOX, Role.LEFT, CFG)
    p = side.point
    x, y = p.to_world(-0.3, -0.05)
    fish = Pose(x, y, p.heading - math.radians(20))
    obs = obstacles_for(fish, (Pose(0.3, 0.3, 0.0),), BOX, CFG)
    rc = CFG.comfortable_radius
    paper = plan_path(fish, side, obs, rc)
    slack = plan_path(fish, side, obs, rc, slack=math.radians(20), slack_price=CFG.cca.C)
    assert paper.feasible is not None and slack.feasible is not None
    assert paper.feasible.length == pytest.approx(1.958, abs=1e-3)
    assert slack.feasible.length == pytest.approx(0.314, abs=1e-3)
    end = slack.feasible.end
    assert (end.x, end.y) == pytest.approx((p.x, p.y))
    assert math.degrees(wrap_angle(end.heading - p.heading)) == pytest.approx(20.0)
    assert slack.path is slack.feasible and not slack.obstructed
    # priced at C: a path that saves less than C keeps the paper's arrival
    dear = plan_path(fish, side, obs, rc, slack=math.radians(20), slack_price=2.0)
    assert dear.feasible is not None
    assert dear.feasible.length == pytest.approx(paper.feasible.length)


@settings(max_examples=100, deadline=None)
@given(fish_poses, st.floats(0.6, 2.6), st.floats(0.6, 1.6), st.floats(-math.pi, math.pi))
def test_arrival_slack_never_plans_longer_and_only_saves_more_than_its_price(
    fish, bx, by, bh
) -> None:
    from core.paths import shortest_length

    box = Pose(bx, by, bh)
    side = attack_side(box, Role.RIGHT, CFG)
    obs = obstacles_for(fish, (Pose(0.2, 0.2, 0.0),), box, CFG)
    rc, s, c = CFG.comfortable_radius, math.radians(20), CFG.cca.C
    paper = plan_path(fish, side, obs, rc)
    slack = plan_path(fish, side, obs, rc, slack=s, slack_price=c)
    bound = shortest_length(fish, side, rc, s, c)
    assert bound <= min(p.length for p in slack.paths) + 1e-9
    if slack.feasible is not None:
        assert bound <= slack.feasible.length + 1e-9
        off = abs(wrap_angle(slack.feasible.end.heading - side.point.heading))
        assert off == pytest.approx(0.0, abs=1e-9) or off == pytest.approx(s)
    if paper.feasible is not None and not paper.feasible.kind.count("+"):
        assert slack.feasible is not None
        assert slack.feasible.length <= paper.feasible.length + 1e-9
        if slack.feasible.length < paper.feasible.length - 1e-9:
            assert slack.feasible.length + c < paper.feasible.length + 1e-9
