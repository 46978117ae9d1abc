"""Diagnostics of a trial: SYN breaks, box motion, path growth, near misses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from console.cli import main
from core.config import Config
from core.decision import Decision, FishDecision, Role, Situation
from core.geometry import LEFT, RIGHT, Arc, Line, Pose, comfortable_circle
from core.geometry import Path as GPath
from core.regions import attack_side
from core.scenarios import paper
from core.world import MotionCommand, Observation
from trials.batch import run_batch
from trials.diagnose import (
    GROWTH_CAUSES,
    SYN_ENDS,
    WAIT_ENDS,
    Diagnostics,
    aggregate,
    format_report,
)
from trials.episode import run_trial

CFG = Config.default()
BOX = Pose(1.6, 1.1, 0.0)
GOAL = (2.6, 1.1)
OBS = Observation(time_s=0.0, frame=0, box=None, fish=(None, None), goal=GOAL)


def line(length: float) -> GPath:
    """A straight path of ``length`` along +x from the origin."""
    start, end = Pose(0.0, 0.0, 0.0), Pose(length, 0.0, 0.0)
    return GPath((Line(start.xy, end.xy),), start, end, "S")


def decision(
    situations: tuple[Situation, Situation],
    *,
    paths: tuple[GPath | None, GPath | None] = (None, None),
    roles: tuple[Role, Role] = (Role.LEFT, Role.RIGHT),
    face: int = 0,
    box: Pose = BOX,
    goal_reached: bool = False,
) -> Decision:
    fish = tuple(
        FishDecision(
            index=i,
            role=roles[i],
            situation=situations[i],
            path=paths[i],
            comfortable=(
                comfortable_circle(box, CFG.comfortable_radius, LEFT),
                comfortable_circle(box, CFG.comfortable_radius, RIGHT),
            ),
            cost=0.0,
            command=MotionCommand(0.0, 0.0),
            behaviour="",
        )
        for i in (0, 1)
    )
    sides = (attack_side(box, Role.LEFT, CFG), attack_side(box, Role.RIGHT, CFG))
    return Decision(
        time_s=0.0,
        goal=GOAL,
        box=box,
        sides=sides,
        fish=fish,
        WL=0.0,
        WR=0.0,
        assignment_cost=0.0,
        theta=0.0,
        fuzzy=(),
        goal_reached=goal_reached,
        face=face,
    )


def at_points(box: Pose = BOX) -> tuple[Pose, Pose]:
    """Both heads at their attacking points, along the box heading."""
    return (attack_side(box, Role.LEFT, CFG).point, attack_side(box, Role.RIGHT, CFG).point)


SYN2 = (Situation.SYN, Situation.SYN)


@pytest.mark.parametrize(
    ("offset", "end"),
    [
        ((-0.12, 0.0, 0.0), "fell behind"),
        ((-0.02, 0.11, 0.0), "slid sideways"),
        ((0.0, 0.0, 1.2), "turned away"),
        ((0.06, 0.0, 0.0), "ahead of face"),
    ],
)
def test_a_syn_break_is_named_by_where_the_leaving_fish_is(
    offset: tuple[float, float, float], end: str
) -> None:
    d = Diagnostics(CFG)
    left, right = at_points()
    d.tick(0.0, OBS, decision(SYN2), BOX, (left, right))
    d.tick(0.1, OBS, decision(SYN2), BOX, (left, right))
    du, dv, dh = offset
    x, y = left.to_world(du, dv)
    moved = Pose(x, y, left.heading + dh)
    d.tick(0.2, OBS, decision((Situation.NFP, Situation.NSYN)), BOX, (moved, right))
    r = d.result()
    assert r["syn_episodes"] == 1 and r["first_syn_s"] == 0.0
    assert r["syn_s"] == pytest.approx(0.2)
    assert r["syn_ends"] == {k: int(k == end) for k in SYN_ENDS}


def test_a_syn_episode_ending_at_the_goal_or_on_another_face() -> None:
    left, right = at_points()
    d = Diagnostics(CFG)
    d.tick(0.0, OBS, decision(SYN2), BOX, (left, right))
    d.tick(0.1, OBS, decision((Situation.NSYN, Situation.NSYN), goal_reached=True), BOX, None)
    assert sum(d.result()["syn_ends"].values()) == 0
    d = Diagnostics(CFG)
    d.tick(0.0, OBS, decision(SYN2), BOX, (left, right))
    d.tick(0.1, OBS, decision((Situation.FP, Situation.FP), face=1), BOX, (left, right))
    assert d.result()["syn_ends"]["face switch"] == 1


@pytest.mark.parametrize(
    ("then", "offset", "end"),
    [
        (Situation.SYN, (0.0, 0.0, 0.0), "both pushing"),
        (Situation.NFP, (-0.12, 0.0, 0.0), "fell behind"),
        (Situation.NFAD, (0.0, 0.0, 1.2), "turned away"),
        (Situation.NFP, (-0.02, 0.11, 0.0), "slid sideways"),
    ],
)
def test_a_wait_ends_with_both_pushing_or_a_lost_place(
    then: Situation, offset: tuple[float, float, float], end: str
) -> None:
    d = Diagnostics(CFG)
    left, right = at_points()
    waiting = (Situation.NSYN, Situation.FP)
    d.tick(0.0, OBS, decision((Situation.FP, Situation.FP)), BOX, (left, right))
    d.tick(0.1, OBS, decision(waiting), BOX, (left, right))
    d.tick(0.2, OBS, decision(waiting), BOX, (left, right))
    du, dv, dh = offset
    x, y = left.to_world(du, dv)
    moved = Pose(x, y, left.heading + dh)
    other = Situation.SYN if then is Situation.SYN else Situation.FP
    d.tick(0.3, OBS, decision((then, other)), BOX, (moved, right))
    r = d.result()
    assert r["waits"] == 1
    assert r["wait_ends"] == {k: int(k == end) for k in WAIT_ENDS}
    # a wait cut short by the goal is not a lost one
    g = Diagnostics(CFG)
    g.tick(0.0, OBS, decision(waiting), BOX, (left, right))
    g.tick(0.1, OBS, decision((Situation.FP, Situation.FP), goal_reached=True), BOX, None)
    assert g.result()["waits"] == 1 and sum(g.result()["wait_ends"].values()) == 0


def test_close_approach_counts_only_two_approaching_fish_side_by_side() -> None:
    d = Diagnostics(CFG)
    fp = (Situation.FP, Situation.NFP)
    near = (Pose(0.5, 0.5, 0.0), Pose(0.5, 0.6, 0.0))  # 0.10 m apart
    apart = (Pose(0.5, 0.5, 0.0), Pose(0.5, 0.7, 0.0))  # 0.20 m apart
    for k in range(3):
        d.tick(0.1 * k, OBS, decision(fp), BOX, near)
    d.tick(0.3, OBS, decision(fp), BOX, apart)
    d.tick(0.4, OBS, decision((Situation.NSYN, Situation.FP)), BOX, near)
    assert d.result()["approach_close_s"] == pytest.approx(0.3)


def test_box_motion_is_split_by_who_moves_it() -> None:
    d = Diagnostics(CFG)
    far = (Pose(0.3, 0.3, 0.0), Pose(0.3, 1.9, 0.0))
    fp = (Situation.FP, Situation.FP)
    step = Pose(BOX.x + 0.01, BOX.y, 0.0)
    d.tick(0.0, OBS, decision(SYN2), BOX, at_points())
    d.tick(0.1, OBS, decision(fp), step, at_points())  # the SYN decision moved it
    d.tick(0.2, OBS, decision(fp), Pose(BOX.x + 0.03, BOX.y, 0.0), at_points())
    d.tick(0.3, OBS, decision(fp), Pose(BOX.x + 0.07, BOX.y, 0.0), far)
    m = d.result()["box_motion_m"]
    assert m == pytest.approx({"SYN": 0.01, "touching": 0.02, "free": 0.04}, abs=1e-9)


def test_path_growth_counts_only_new_length_and_names_the_cause() -> None:
    fp = (Situation.FP, Situation.FP)
    a, b = Pose(0.5, 0.5, 0.0), Pose(0.5, 1.5, 0.0)
    a2 = Pose(0.6, 0.5, 0.0)  # fish 0 swam 0.1 m
    d = Diagnostics(CFG)
    d.tick(0.0, OBS, decision(fp, paths=(line(1.0), line(1.0))), BOX, (a, b))
    # fish 0 followed its path (0.9 m left): nothing; fish 1 stood still, path +0.5 m
    d.tick(0.1, OBS, decision(fp, paths=(line(0.9), line(1.5))), BOX, (a2, b))
    g = d.result()["path_growth_m"]
    assert g["replanned"] == pytest.approx(0.5) and sum(g.values()) == pytest.approx(0.5)
    # roles swap: both paths are new
    swapped = (Role.RIGHT, Role.LEFT)
    d.tick(0.2, OBS, decision(fp, paths=(line(2.0), line(2.5)), roles=swapped), BOX, (a2, b))
    assert d.result()["path_growth_m"]["role swap"] == pytest.approx(1.1 + 1.0)
    # a face switch is named before a role swap
    d.tick(0.3, OBS, decision(fp, paths=(line(3.0), line(2.5)), face=2), BOX, (a2, b))
    assert d.result()["path_growth_m"]["face switch"] == pytest.approx(1.0)
    # leaving the attacking region: the whole new path
    d2 = Diagnostics(CFG)
    d2.tick(0.0, OBS, decision(SYN2), BOX, at_points())
    arc = Arc(comfortable_circle(a, 0.3, LEFT), -1.5707963, 1.0)
    loop = GPath((arc,), a, a, "L")
    left_region = decision((Situation.NFP, Situation.NSYN), paths=(loop, None))
    d2.tick(0.1, OBS, left_region, BOX, at_points())
    assert d2.result()["path_growth_m"]["left region"] == pytest.approx(loop.length)
    assert set(d2.result()["path_growth_m"]) == set(GROWTH_CAUSES)


def test_closest_approach_and_wall_gap() -> None:
    d = Diagnostics(CFG)
    fp = (Situation.FP, Situation.FP)
    for k, x in enumerate((1.6, 2.3, 2.95)):
        d.tick(0.1 * k, OBS, decision(fp), Pose(x, 1.1, 0.0), None)
    r = d.result()
    assert r["closest_m"] == pytest.approx(0.3) and r["closest_at_s"] == pytest.approx(0.1)
    # the last box: front corners at x = 2.95 + 0.1825 of a 3.2 m tank
    assert r["final_wall_gap_m"] == pytest.approx(3.2 - 2.95 - CFG.box.length_m / 2, abs=1e-6)


def test_aggregate_splits_successes_and_failures() -> None:
    def diag(first: float | None, closest: float) -> dict:
        d = Diagnostics(CFG).result()
        d.update(first_syn_s=first, closest_m=closest, syn_s=1.0)
        return d

    agg = aggregate(
        [(1, True, diag(10.0, 0.1)), (2, False, diag(None, 0.2)), (3, False, diag(30.0, 0.5))],
        0.15,
    )
    assert agg["success"]["trials"] == 1 and agg["failure"]["trials"] == 2
    assert agg["failure"]["never_syn"] == 1 and agg["failure"]["first_syn_s_median"] == 30.0
    assert agg["failure"]["within_two_radii"] == 1  # 0.2 < 2 x 0.15
    text = format_report(agg)
    assert "success (1)" in text and "failure (2)" in text and "within 2 goal radii" in text
    assert "NSYN waits" in text and "ended: both pushing" in text and "approaching within" in text
    empty = aggregate([(1, True, diag(10.0, 0.1))], 0.15)
    assert empty["failure"] == {"trials": 0} and "failure modes" in format_report(empty)
    assert "failure (0)" in format_report(empty)


def test_paper_trial_diagnostics() -> None:
    r = run_trial(CFG, paper(), seed=0, diagnose=True, record_trace=False)
    assert r.success and r.diagnostics is not None
    d = r.diagnostics
    assert d["first_syn_s"] is not None and d["first_syn_s"] < r.time_s
    # at most one short break (a head sliding off the face as the box turns)
    assert d["syn_s"] > 10.0 and sum(d["syn_ends"].values()) <= 1
    # every wait ended with the other fish arriving
    assert d["waits"] >= 1 and d["wait_ends"]["both pushing"] == d["waits"]
    # the fish push the box most of its way
    m = d["box_motion_m"]
    assert m["SYN"] > m["touching"] + m["free"]
    assert d["closest_m"] < 2 * CFG.cca.goal_radius_m
    assert "diagnostics" in r.to_json()
    # diagnosing does not change the trial
    plain = run_trial(CFG, paper(), seed=0, record_trace=False)
    assert plain == r and "diagnostics" not in plain.to_json()


def test_parallel_batch_diagnostics_equal_serial() -> None:
    par = run_batch(CFG, 2, seed=3, workers=2, time_limit_s=15.0, diagnose=True)
    ser = run_batch(CFG, 2, seed=3, workers=1, time_limit_s=15.0, diagnose=True)
    assert [r.diagnostics for r in par.results] == [r.diagnostics for r in ser.results]
    assert par.diagnostics(0.15) == ser.diagnostics(0.15) is not None
    assert run_batch(CFG, 1, seed=3, workers=1, time_limit_s=1.0).diagnostics(0.15) is None


def test_cli_diagnose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "short.toml"
    cfg.write_text("[episode]\ntime_limit_s = 5.0\n")
    main(["trial", "--config", str(cfg), "--scenario", "random", "--diagnose"])
    assert "diagnose: first SYN" in capsys.readouterr().out
    main(["trial", "--config", str(cfg), "--diagnose", "--json"])
    assert "syn_ends" in json.loads(capsys.readouterr().out)["diagnostics"]
    rc = main(["batch", "--config", str(cfg), "--trials", "2", "--workers", "1", "--diagnose"])
    assert rc == 0 and "path growth, replanned" in capsys.readouterr().out
    main(["batch", "--config", str(cfg), "--trials", "2", "--workers", "1", "--diagnose", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["diagnostics"]["failure"]["trials"] + out["diagnostics"]["success"]["trials"] == 2
    assert main(["trial", "--hil", "--diagnose"]) == 2
    assert "simulator only" in capsys.readouterr().err
