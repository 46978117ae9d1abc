"""The controller end to end on one observation, and the purity of core/."""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config
from core.controller import Controller, box_theta
from core.decision import Role, Situation
from core.geometry import Pose, wrap_angle
from core.regions import task_regions
from core.scenarios import paper
from core.world import Observation, Tracked

CFG = Config.default()


def obs(box: Pose, fish: tuple[Pose, Pose], goal=(0.4, 1.8), t: float = 0.0) -> Observation:
    return Observation(t, 0, Tracked(box), (Tracked(fish[0]), Tracked(fish[1])), goal)


def test_paper_decision() -> None:
    s = paper()
    d = Controller(CFG).step(obs(s.box, s.fish, s.goal))
    assert {f.role for f in d.fish} == {Role.LEFT, Role.RIGHT}
    assert d.sides is not None
    for f in d.fish:
        assert f.situation in (Situation.FP, Situation.NFP)
        assert f.path is not None
        target = d.sides[0] if f.role is Role.LEFT else d.sides[1]
        assert f.path.end.xy == pytest.approx(target.point.xy)
        assert f.command.speed > 0
    # theta: box heading 90 deg, goal bearing atan2(0.8, -1.6) = 153.4 deg; pushed from
    # its right long side (push_faces = 4) the pushing heading is 180 deg
    bearing = math.degrees(math.atan2(0.8, -1.6))
    assert math.degrees(d.theta) == pytest.approx(180 - bearing)
    assert d.face == 1 and d.box_size(CFG.box) == (CFG.box.width_m, CFG.box.length_m)
    rear = dataclasses.replace(CFG, cca=dataclasses.replace(CFG.cca, push_faces=1))
    d1 = Controller(rear).step(obs(s.box, s.fish, s.goal))
    assert math.degrees(d1.theta) == pytest.approx(90 - bearing)
    assert d.fuzzy and d.fuzzy[0].controller == "sync"
    assert len(d.fuzzy[0].firing) == 9


def test_both_in_fad_push_with_the_push_controller() -> None:
    box = Pose(2.0, 1.0, math.pi / 2)
    r = task_regions(box, CFG)
    fish = tuple(Pose(*s.point.to_world(-0.03, 0.0), s.point.heading) for s in (r.left, r.right))
    d = Controller(CFG).step(obs(box, fish))  # type: ignore[arg-type]
    assert [f.situation for f in d.fish] == [Situation.SYN, Situation.SYN]
    assert [t.controller for t in d.fuzzy] == ["sync", "push"]
    push = d.fuzzy[1]
    # theta < 0 (box points right of the goal bearing): the right fish pushes harder
    assert d.theta < 0
    left = next(f for f in d.fish if f.role is Role.LEFT)
    right = next(f for f in d.fish if f.role is Role.RIGHT)
    assert right.command.speed > left.command.speed
    assert push.outputs["VR"] > push.outputs["VL"]


@pytest.mark.parametrize("seed", [20000, 20013, 20014])
def test_counting_a_crossing_gives_the_fish_paths_that_do_not_cross(seed: int) -> None:
    """On these layouts eq. (3) alone sends the fish along paths that cross; counting the
    crossing as an obstruction (cca.count_crossing) the other assignment wins, and its
    paths do not cross."""
    from core.geometry import paths_cross
    from core.scenarios import resolve

    sc = resolve("random", CFG, seed)
    o = obs(sc.box, sc.fish, sc.goal)  # type: ignore[arg-type]

    def first(count: bool):
        config = CFG.replace(cca=dataclasses.replace(CFG.cca, count_crossing=count))
        d = Controller(config).preview(o)
        paths = [f.path for f in d.fish]
        assert paths[0] is not None and paths[1] is not None
        return d.fish[0].role, paths_cross(paths[0], paths[1]), d.assignment_cost

    role, crossed, cost = first(False)
    role2, crossed2, cost2 = first(True)
    assert crossed and not crossed2
    assert role2 is not role
    # eq. (3) itself is unchanged: the other assignment costs more by it, less than C
    assert cost < cost2 < cost + CFG.cca.C


def test_goal_reached_stops_every_fish_and_latches() -> None:
    s = paper()
    c = Controller(CFG)
    d = c.step(obs(Pose(0.45, 1.75, 2.0), s.fish, s.goal))
    assert d.goal_reached and all(f.command.speed == 0 and f.command.turn_rate == 0 for f in d.fish)
    d = c.step(obs(Pose(0.7, 1.6, 2.0), s.fish, s.goal))  # drifted out: still done
    assert d.goal_reached
    d = c.step(obs(Pose(0.7, 1.6, 2.0), s.fish, (2.5, 0.5)))  # a new goal: go again
    assert not d.goal_reached


def test_no_box_means_stop_with_a_reason() -> None:
    s = paper()
    o = Observation(0.0, 0, None, (Tracked(s.fish[0]), Tracked(s.fish[1])), s.goal)
    d = Controller(CFG).step(o)
    assert all(f.command.speed == 0 for f in d.fish)
    assert "camera" in d.note


def test_roles_do_not_flap_under_small_perturbations() -> None:
    s = paper()
    c = Controller(CFG)
    first = c.step(obs(s.box, s.fish, s.goal))
    roles = [f.role for f in first.fish]
    for k in range(20):
        jitter = 0.01 * math.sin(k)
        f0 = Pose(s.fish[0].x + jitter, s.fish[0].y - jitter, s.fish[0].heading + jitter)
        f1 = Pose(s.fish[1].x - jitter, s.fish[1].y, s.fish[1].heading - jitter)
        d = c.step(obs(s.box, (f0, f1), s.goal, t=0.1 * k))
        assert [f.role for f in d.fish] == roles
    assert c.role_changes == 0


fish_poses = st.builds(Pose, st.floats(0.1, 3.1), st.floats(0.1, 2.1), st.floats(-math.pi, math.pi))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    fish_poses, fish_poses, st.floats(0.6, 2.6), st.floats(0.6, 1.6), st.floats(-math.pi, math.pi)
)
def test_commands_respect_the_fish(f0: Pose, f1: Pose, bx: float, by: float, bh: float) -> None:
    d = Controller(CFG).step(obs(Pose(bx, by, bh), (f0, f1), goal=(0.3, 0.3)))
    for f in d.fish:
        v, w = f.command.speed, f.command.turn_rate
        assert 0.0 <= v <= CFG.fish.max_speed_m_s
        assert abs(w) <= v / CFG.fish.min_turn_radius_m + 1e-12
        assert abs(w) <= CFG.fish.max_turn_rate_rad_s + 1e-12
    assert -math.pi < d.theta <= math.pi
    assert d.box is not None
    assert d.theta == pytest.approx(box_theta(d.box, (0.3, 0.3)))
    quarter = wrap_angle(d.box.heading - bh) / (math.pi / 2.0)
    assert quarter == pytest.approx(round(quarter), abs=1e-9)  # one of the four faces


def test_box_pushed_from_the_end_facing_the_goal_unless_configured() -> None:
    import dataclasses

    box = Pose(2.0, 1.0, 0.0)  # heading +x, goal behind it at -x
    far = (Pose(0.5, 0.3, 0.0), Pose(0.5, 1.9, 0.0))
    d = Controller(CFG).step(obs(box, far, goal=(0.4, 1.0)))
    assert d.box is not None and d.box.heading == pytest.approx(math.pi)
    assert d.theta == pytest.approx(0.0)
    fixed = dataclasses.replace(CFG, cca=dataclasses.replace(CFG.cca, push_faces=1))
    d = Controller(fixed).step(obs(box, far, goal=(0.4, 1.0)))
    assert d.box is not None and d.box.heading == pytest.approx(0.0)
    assert abs(d.theta) == pytest.approx(math.pi)


def test_theta_sign_and_wrap() -> None:
    box = Pose(1.0, 1.0, math.pi - 0.1)
    assert box_theta(box, (0.0, 1.0)) == pytest.approx(-0.1)
    box = Pose(1.0, 1.0, -math.pi + 0.1)
    assert box_theta(box, (0.0, 1.0)) == pytest.approx(0.1)
    assert wrap_angle(box_theta(Pose(0, 0, 0.3), (1.0, 0.0))) == pytest.approx(0.3)


FORBIDDEN = {"viser", "cv2", "serial", "pymunk", "time", "threading", "asyncio", "socket", "random"}


def test_core_is_pure() -> None:
    core = Path(__file__).resolve().parents[2] / "core"
    for py in core.glob("*.py"):
        tree = ast.parse(py.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module.split(".")[0]]
            for n in names:
                assert n not in FORBIDDEN, f"{py.name} imports {n}"
                assert n not in ("hw", "console"), f"{py.name} imports {n} (core must not)"
