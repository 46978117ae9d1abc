"""The excitation (trials.excite): its plan, its safety on the simulator, its log."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from core.config import Config
from core.geometry import Pose
from hw.gears import STOP_GEARS, STRAIGHT, to_gears
from hw.sim.world import SimWorld
from trials.excite import (
    ExciteController,
    ExciteSafety,
    excitation_plan,
    excitation_scenario,
    run_excitation,
)
from trials.log import read_log
from trials.redecide import redecide


@pytest.fixture(scope="module")
def config() -> Config:
    return Config()


def test_every_step_round_trips_and_the_plan_visits_every_reachable_gear(config: Config) -> None:
    model = config.fish_for(0)
    plan = excitation_plan(model, seed=3)
    for s in plan.steps:
        assert to_gears(s.command, model) == s.gears, s.name
    assert plan.speed_gears == frozenset(range(15))  # 15's speed is 14's: a tie goes to 14
    normal = {d for d, mode in plan.direction_gears if mode == 0}
    sharp = {d for d, mode in plan.direction_gears if mode == 1}
    assert normal == set(range(15))
    # sharp mode is chosen only beyond the strongest normal gear on each side
    assert sharp == {0, 1, 13, 14}
    assert any(u.startswith("speed gear 15:") for u in plan.unreachable)
    assert len(plan.unreachable) == 1 + 10
    # each turning direction gear at three speeds, glides from several speeds
    for d in range(15):
        speeds = {s.gears.speed_gear for s in plan.steps if s.gears.direction_gear == d}
        assert len(speeds - {0}) >= 3 if d != STRAIGHT else len(speeds) == 15
    glides = [s for s in plan.steps if s.kind == "glide"]
    assert len(glides) >= 6 and all(s.hold_s >= 6 * model.speed_tau_s - 1e-9 for s in glides)
    assert all(s.hold_s >= 5 * model.speed_tau_s - 1e-9 for s in plan.steps)


def test_a_table_without_ties_gets_every_speed_gear(config: Config) -> None:
    table = list(config.fish.speed_table_mm_s)
    table[15] = table[14] + 10.0
    model = dataclasses.replace(config.fish, speed_table_mm_s=tuple(table))
    plan = excitation_plan(model, seed=0)
    assert plan.speed_gears == frozenset(range(16))
    assert not any(u.startswith("speed gear") for u in plan.unreachable)


def test_the_plan_is_seeded(config: Config) -> None:
    model = config.fish_for(1)
    a, b = excitation_plan(model, seed=5), excitation_plan(model, seed=5)
    c = excitation_plan(model, seed=6)
    assert a.steps == b.steps and a.steps != c.steps
    # the holds follow the model's time constants
    slow = dataclasses.replace(model, speed_tau_s=1.2)
    assert excitation_plan(slow, seed=5).total_s > a.total_s
    with pytest.raises(ValueError, match="hold_scale"):
        excitation_plan(model, hold_scale=0.0)


def test_the_whole_plan_runs_and_its_log_reads_back(config: Config, tmp_path) -> None:
    log = tmp_path / "excite.jsonl"
    world = SimWorld(config, seed=11)
    r = run_excitation(world, config, 1, seed=11, log_path=log)
    assert r.outcome == "done"
    assert r.progress.done and r.progress.steps_done == r.progress.total
    assert not r.progress.skipped
    plan = excitation_plan(config.fish_for(1), seed=11)
    assert set(r.speed_gears) == set(plan.speed_gears)
    assert set(r.direction_gears) == set(plan.direction_gears)
    margin = 2 * config.fish.length_m
    assert r.closest_wall_m >= margin
    got = read_log(log)
    assert got.result is not None and not got.notes
    assert got.scenario.name == "excite-fish1"
    sent = {f.gears for t in got.ticks for f in t.fish[1:2] if f.gears is not None}
    held = {(t.fish[0].gears) for t in got.ticks}
    assert held == {STOP_GEARS}  # the other fish is held stopped
    assert {g.speed_gear for g in sent} >= set(plan.speed_gears)
    assert {(g.direction_gear, g.turn_mode) for g in sent} >= set(plan.direction_gears)
    assert any("recover" in t.fish[1].behaviour for t in got.ticks)
    assert all(t.fish[1].behaviour.startswith("excite: ") for t in got.ticks)
    # the header says how to make the controller again: the run decides the same again
    assert got.header["excite"]["fish"] == 1 and got.header["excite"]["seed"] == 11
    again = redecide(got)
    assert again.mismatches == () and len(again.decisions) == len(got.ticks)


def _starts(config: Config, n: int) -> list[Pose]:
    """Starts at the edge of the safe area (near walls and in its corners, facing the
    wall or along it: 1 cm beyond the margin and the camera's allowance, ExciteSafety's
    ``slack_m``) and seeded ones inside it."""
    t, m = config.tank, 2 * config.fish.length_m + ExciteSafety().slack_m + 0.01
    lo_x, hi_x, lo_y, hi_y = m, t.length_m - m, m, t.width_m - m
    edge = [
        Pose(lo_x, lo_y, math.radians(225)),
        Pose(hi_x, lo_y, math.radians(-45)),
        Pose(hi_x, hi_y, math.radians(45)),
        Pose(lo_x, hi_y, math.radians(135)),
        Pose(lo_x, 0.5 * t.width_m, math.pi),
        Pose(hi_x, 0.5 * t.width_m, 0.0),
        Pose(0.5 * t.length_m, lo_y, -math.pi / 2),
        Pose(0.5 * t.length_m, hi_y, math.pi / 2),
        Pose(lo_x, lo_y, 0.0),
        Pose(hi_x, hi_y, math.pi / 2),
        Pose(lo_x + 0.2, hi_y, math.pi),
        Pose(hi_x - 0.2, lo_y, 0.0),
    ]
    rng = np.random.default_rng(2026)
    while len(edge) < n:
        edge.append(
            Pose(rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y), rng.uniform(-math.pi, math.pi))
        )
    return edge[:n]


def test_the_fish_never_leaves_the_wall_margin_from_50_starts(config: Config) -> None:
    """50 seeded starts, each running a different window of 8 steps of the real plan
    (together every step of it, several times over), the TRUE head pose checked every
    control tick."""
    margin = 2 * config.fish.length_m
    model = config.fish_for(0)
    worst = math.inf
    for i, start in enumerate(_starts(config, 50)):
        plan = excitation_plan(model, seed=i).window(7 * i, 8)
        world = SimWorld(config, seed=i)
        closest = [math.inf]

        def on_tick(c: ExciteController, t: float, wall: float, closest=closest) -> bool:
            closest[0] = min(closest[0], wall)
            return True

        r = run_excitation(
            world,
            config,
            0,
            plan=plan,
            seed=i,
            scenario=excitation_scenario(config, 0, start),
            on_tick=on_tick,
        )
        assert r.outcome == "done", (i, start, r.progress)
        assert not r.progress.skipped, (i, r.progress.skipped)
        assert closest[0] >= margin, (i, start, closest[0])
        worst = min(worst, closest[0], r.closest_wall_m)
    assert worst >= margin


@pytest.mark.parametrize(
    "start",
    # (the parked box and the other fish take the two lower corners)
    [Pose(0.3, 1.9, math.radians(135)), Pose(2.9, 1.9, math.radians(45)), Pose(1.6, 1.85, 1.5)],
)
def test_a_fish_started_in_the_margin_gets_no_closer_and_comes_out(
    config: Config, start: Pose
) -> None:
    margin = 2 * config.fish.length_m
    t = config.tank
    start_wall = min(start.x, t.length_m - start.x, start.y, t.width_m - start.y)
    plan = excitation_plan(config.fish_for(1), seed=1).window(20, 3)
    walls: list[float] = []
    r = run_excitation(
        SimWorld(config, seed=1),
        config,
        1,
        plan=plan,
        scenario=excitation_scenario(config, 1, start),
        on_tick=lambda c, tt, wall: walls.append(wall) or True,
    )
    assert r.outcome == "done"
    assert min(walls) >= start_wall - 0.02
    assert walls[-1] >= margin


def test_the_time_limit_and_a_stop_end_it_with_the_fish_stopped(config: Config, tmp_path) -> None:
    # the run ends at the first control tick that sees the limit (or the stop), within two:
    # counted in control ticks of the simulator's clock (10 per simulated second), in the
    # run's duration and in its log
    rate = config.control.rate_hz
    world = SimWorld(config, seed=2)
    r = run_excitation(world, config, 0, seed=2, time_limit_s=12.0, log_path=tmp_path / "a.jsonl")
    log = read_log(tmp_path / "a.jsonl")
    assert r.outcome == "time limit" and log.result is not None
    periods = round(r.duration_s * rate)
    assert 12.0 * rate <= periods < 12.0 * rate + 2 and len(log.ticks) == periods
    assert world.gears[0] == STOP_GEARS

    world = SimWorld(config, seed=2)
    r = run_excitation(
        world, config, 0, seed=2, on_tick=lambda c, t, w: t < 6.0, log_path=tmp_path / "b.jsonl"
    )
    periods = round(r.duration_s * rate)
    assert r.outcome == "stopped" and 6.0 * rate <= periods < 6.0 * rate + 2
    assert len(read_log(tmp_path / "b.jsonl").ticks) == periods + 1  # the stopping tick too
    assert world.gears == (STOP_GEARS, STOP_GEARS)
    assert not r.progress.done and r.progress.steps_done >= 1


def test_a_fish_the_camera_loses_is_stopped_and_its_step_held_again(config: Config) -> None:
    from core.world import Observation

    c = ExciteController(config, 0, seed=0)
    world = SimWorld(config, seed=0)
    obs = world.reset(excitation_scenario(config, 0), seed=0)
    d = c.step(obs)
    assert d.fish[0].command.speed > 0 and d.fish[1].command.speed == 0
    assert d.box is None and d.note == f"excitation of fish 0: step 1/{c.progress.total}"
    blind = Observation(obs.time_s + 1.0, obs.frame + 25, obs.box, (None, obs.fish[1]), obs.goal)
    d = c.step(blind)
    assert d.fish[0].command.speed == 0 and c.progress.segment == "waiting"
    # preview leaves the state as it was
    before = c.progress
    c.preview(obs)
    assert c.progress == before


@pytest.mark.parametrize(("speed", "lags"), [(1.3, 1.0), (0.8, 2.0), (1.2, 2.0)])
def test_a_fish_unlike_its_model_is_kept_off_the_walls_too(
    config: Config, speed: float, lags: float
) -> None:
    """The fish to be fitted is not its starting model: the simulator swims a fish with
    the speed table times ``speed`` and both lags times ``lags`` while the excitation
    plans with the defaults (8 of the starts, the same windows of the real plan)."""
    f = config.fish
    true = dataclasses.replace(
        f,
        speed_table_mm_s=tuple(v * speed for v in f.speed_table_mm_s),
        speed_tau_s=f.speed_tau_s * lags,
        turn_tau_s=f.turn_tau_s * lags,
    )
    world_config = config.replace(fish=true)
    margin = 2 * f.length_m
    for i, start in enumerate(_starts(config, 8)):
        plan = excitation_plan(config.fish_for(0), seed=i).window(7 * i, 8)
        walls: list[float] = []
        r = run_excitation(
            SimWorld(world_config, seed=i),
            config,
            0,
            plan=plan,
            seed=i,
            scenario=excitation_scenario(config, 0, start),
            on_tick=lambda c, t, wall, walls=walls: walls.append(wall) or True,
        )
        assert r.outcome == "done" and not r.progress.skipped, (i, r.progress)
        assert min(walls) >= margin, (i, start, min(walls))


@pytest.mark.parametrize("kind", ["camera-freeze", "camera-blackout"])
def test_a_camera_fault_stops_the_fish_in_the_log_as_the_guard_does_and_it_goes_on(
    config: Config, kind: str, tmp_path
) -> None:
    from hw.faults import FaultyWorld, parse_fault

    fault = parse_fault(f"{kind}:8:3")
    world = FaultyWorld(SimWorld(config, seed=3), [fault], watchdog_s=config.radio.watchdog_s)
    log = tmp_path / "f.jsonl"
    plan = excitation_plan(config.fish_for(0), seed=3).window(0, 6)
    r = run_excitation(world, config, 0, plan=plan, seed=3, log_path=log)
    assert r.outcome == "done"
    assert world.report(r.duration_s)[0]["violations"] == 0
    ticks = read_log(log).ticks
    during = [t for t in ticks if 8.0 + config.radio.watchdog_s <= t.time_s < 11.0]
    assert during and all(t.fish[0].command.speed == 0.0 for t in during)
    assert any("stopped" in t.fish[0].behaviour for t in during)


def _lab_fish(base: Config) -> Config:
    """Fish unlike the defaults and each other (the fit's ground truth, issue 23): fish
    0's speed table x0.8 and bent, turns x1.2, sharp 1.7, both lags doubled; fish 1's
    speeds x0.9 bent the other way, turns x0.85, sharp 1.4, lags x1.5 and x2.5."""
    from core.config import config_from_dict, config_to_dict

    b = base.fish
    d = config_to_dict(base)
    d["fish"].update(
        speed_table_mm_s=[
            0.8 * v * (1 + 0.15 * math.sin(math.pi * g / 15))
            for g, v in enumerate(b.speed_table_mm_s)
        ],
        turn_table_rad_s=[1.2 * v for v in b.turn_table_rad_s],
        sharp_turn_factor=1.7,
        speed_tau_s=2 * b.speed_tau_s,
        turn_tau_s=2 * b.turn_tau_s,
    )
    d["fish"]["1"] = {
        "speed_table_mm_s": [
            0.9 * v * (1 - 0.1 * math.sin(math.pi * g / 15))
            for g, v in enumerate(b.speed_table_mm_s)
        ],
        "turn_table_rad_s": [0.85 * v for v in b.turn_table_rad_s],
        "sharp_turn_factor": 1.4,
        "speed_tau_s": 1.5 * b.speed_tau_s,
        "turn_tau_s": 2.5 * b.turn_tau_s,
    }
    return config_from_dict(d)


@pytest.mark.parametrize("fish", [0, 1])
def test_each_fish_by_its_own_model_gets_every_step_kept_off_the_walls(
    config: Config, fish: int
) -> None:
    """Per-fish models (``[fish.1]``): the plan's holds and the predictions are the
    fish's own; slow fish whose longest steps fit nowhere get them held shorter (down to
    three time constants) before they are skipped. Windows of 10 steps from 8 starts."""
    lab = _lab_fish(config)
    model = lab.fish_for(fish)
    assert model != lab.fish_for(1 - fish)
    margin = 2 * model.length_m
    for i, start in enumerate(_starts(config, 8)):
        plan = excitation_plan(model, seed=i).window(11 * i, 10)
        walls: list[float] = []
        r = run_excitation(
            SimWorld(lab, seed=i),
            lab,
            fish,
            plan=plan,
            seed=i,
            scenario=excitation_scenario(lab, fish, start),
            # a window starts with a swim to where its first step fits, and these fish
            # turn slowly: more time than the default limit gives a window
            time_limit_s=10.0 * plan.total_s + 300.0,
            on_tick=lambda c, t, wall, walls=walls: walls.append(wall) or True,
        )
        assert r.outcome == "done", (i, r.progress)
        # only the fastest straight steps may fit nowhere (even held three time
        # constants, 3.6 s for fish 0's doubled lag): skipped, and said so
        others = [x for x in r.progress.skipped if not re.match(r"speed gear 1[0-5]: fits", x)]
        assert not others, (i, r.progress.skipped)
        assert min(walls) >= margin, (i, start, min(walls))
