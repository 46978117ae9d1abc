"""Headless trials: metrics, JSON keys, log, plot, batch == serial, the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from console.cli import main
from core.config import Config
from core.decision import Decision, FishDecision, Role, Situation
from core.geometry import LEFT, RIGHT, comfortable_circle
from core.presets import save_preset
from core.scenarios import paper, resolve
from core.world import MotionCommand, Observation
from trials.batch import run_batch
from trials.episode import run_trial
from trials.log import read_log
from trials.plot import plot_trial
from trials.results import BatchResult, TrialResult
from trials.stats import wilson_interval

CFG = Config.default()
TRIAL_KEYS = {
    "success",
    "time_s",
    "final_distance_m",
    "final_heading_error_deg",
    "sync_gap_s",
    "box_path_m",
    "efficiency",
    "situation_counts",
    "role_changes",
    "wall_contacts",
    "realtime_factor",
    "faults",
    "scenario",
    "seed",
}


class Straight:
    """A stand-in controller: both fish swim straight on at a constant speed, always
    reported as FP with fixed roles."""

    def __init__(self, config: Config, speed: float = 0.1) -> None:
        self.config = config
        self.speed = speed
        self.ticks = 0

    def reset(self) -> None:
        self.ticks = 0

    def preview(self, obs: Observation) -> Decision:
        ticks = self.ticks
        try:
            return self.step(obs)
        finally:
            self.ticks = ticks

    def step(self, obs: Observation) -> Decision:
        self.ticks += 1
        rc = self.config.comfortable_radius
        fish = []
        for i, t in enumerate(obs.fish):
            assert t is not None
            fish.append(
                FishDecision(
                    index=i,
                    role=Role.LEFT if i == 0 else Role.RIGHT,
                    situation=Situation.FP,
                    path=None,
                    comfortable=(
                        comfortable_circle(t.pose, rc, LEFT),
                        comfortable_circle(t.pose, rc, RIGHT),
                    ),
                    cost=1.0,
                    command=MotionCommand(self.speed, 0.0),
                    behaviour="straight on",
                )
            )
        return Decision(
            time_s=obs.time_s,
            goal=obs.goal,
            box=obs.box.pose if obs.box else None,
            sides=None,
            fish=tuple(fish),
            WL=1.0,
            WR=1.0,
            assignment_cost=1.0,
            theta=0.0,
            fuzzy=(),
            goal_reached=False,
        )


def straight(config: Config) -> Straight:
    """Module-level factory, so worker processes can unpickle it."""
    return Straight(config)


def test_trial_json_has_exactly_the_documented_keys() -> None:
    r = run_trial(CFG, paper(), seed=1, time_limit_s=2.0, controller_factory=straight)
    d = r.to_json()
    assert set(d) == TRIAL_KEYS
    assert set(d["situation_counts"]) == {"SYN", "NSYN", "NFAD", "FP", "NFP"}
    json.dumps(d)  # serialisable
    assert d["scenario"] == "paper" and d["seed"] == 1
    # 2 s at 10 Hz: 20 ticks of two fish, all FP in the stand-in
    assert d["situation_counts"]["FP"] == 40 and d["time_s"] == pytest.approx(2.0)
    assert d["success"] is False and d["sync_gap_s"] is None
    assert d["realtime_factor"] > 0.0  # measured (its size is a benchmark's)


def test_metrics_of_a_box_pushed_into_the_goal() -> None:
    # box just short of the goal, fish behind it pushing straight: success, path ~ 0.2 m
    sc = resolve("paper", CFG)
    from core.geometry import Pose
    from core.world import Scenario

    off = CFG.box.attack_offset
    rear = 1.0 - 0.5 * CFG.box.length_m - 0.002
    sc = Scenario(
        "line",
        Pose(1.0, 1.1, 0.0),
        (1.35, 1.1),
        (Pose(rear, 1.1 + off, 0.0), Pose(rear, 1.1 - off, 0.0)),
    )
    r = run_trial(CFG, sc, seed=0, time_limit_s=20.0, controller_factory=straight)
    assert r.success
    assert r.final_distance_m <= CFG.cca.goal_radius_m
    assert 0.19 <= r.box_path_m <= 0.3
    assert r.efficiency == pytest.approx(1.0, abs=0.05)
    assert abs(r.final_heading_error_deg) < 20.0
    # 0.2 m at ~0.1 m/s, after the drive's lag
    assert 1.5 <= r.time_s <= 4.0
    assert r.wall_contacts == 0
    assert r.trace is not None and r.trace.box[0].x == pytest.approx(1.0, abs=0.01)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(9, 10)
    assert (lo, hi) == (pytest.approx(0.5958, abs=1e-4), pytest.approx(0.9821, abs=1e-4))
    assert wilson_interval(0, 20)[0] == 0.0
    assert wilson_interval(20, 20)[1] == 1.0


def deterministic(b: BatchResult) -> dict:
    d = b.to_json()
    d.pop("wall_time_s")
    for t in d["per_trial"]:
        t.pop("realtime_factor")
    return d


def test_parallel_batch_equals_the_serial_one() -> None:
    seen: list[tuple[int, int]] = []
    par = run_batch(
        CFG, 4, seed=10, workers=2, time_limit_s=4.0, progress=lambda d, n, r: seen.append((d, n))
    )
    ser = run_batch(CFG, 4, seed=10, workers=1, time_limit_s=4.0)
    assert deterministic(par) == deterministic(ser)
    assert par == ser  # dataclass equality ignores the wall-clock fields
    assert [r.seed for r in par.results] == [10, 11, 12, 13]
    assert [r.scenario for r in par.results] == [f"random-{s}" for s in (10, 11, 12, 13)]
    assert seen[-1] == (4, 4) and len(seen) == 4
    assert 0.0 <= par.success_ci[0] <= par.success_rate <= par.success_ci[1] <= 1.0


def test_batch_aggregate_over_successful_trials() -> None:
    def result(ok: bool, t: float) -> TrialResult:
        return TrialResult("s", 0, ok, t, 0.0, 0.0, None, 0.0, 0.0, {}, 0, 0, 1.0)

    b = BatchResult.aggregate(0, [result(True, 10.0), result(False, 180.0), result(True, 30.0)])
    assert b.success_rate == pytest.approx(2 / 3)
    assert b.median_time_s == 20.0  # the failed trial's 180 s is not a time to goal
    assert b.p90_time_s == pytest.approx(28.0)
    none = BatchResult.aggregate(0, [result(False, 180.0)])
    assert none.median_time_s is None and none.p90_time_s is None


class Peeking(Straight):
    """Reads the log while the trial runs: every earlier tick must already be on disk."""

    log: Path

    def step(self, obs: Observation) -> Decision:
        lines = self.log.read_text().splitlines()
        # header + one line per earlier tick, each complete JSON
        assert len(lines) == 1 + self.ticks
        for line in lines:
            json.loads(line)
        return super().step(obs)


def test_log_is_flushed_json_lines_and_replays(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"

    def factory(config: Config) -> Peeking:
        c = Peeking(config)
        c.log = log
        return c

    r = run_trial(CFG, paper(), seed=3, time_limit_s=3.0, log_path=log, controller_factory=factory)
    lines = log.read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert records[0]["type"] == "header" and records[0]["seed"] == 3
    assert [x["type"] for x in records[1:-1]] == ["tick"] * 30
    assert records[-1]["type"] == "result" and records[-1]["time_s"] == r.time_s
    tick = records[1]
    assert set(tick) >= {"t", "obs", "decision", "truth"}
    f0 = tick["decision"]["fish"][0]
    assert f0["gears"] == [5, 7, 0] and f0["situation"] == "FP" and f0["role"] == "Left"
    assert len(tick["obs"]["fish"]) == 2
    # read back, and a crashed run's half-written last line is ignored
    back = read_log(log)
    assert back.result is not None and len(back.ticks) == 30
    assert back.config == CFG
    trace = back.trace()
    assert r.trace is not None
    assert trace.box[:30] == r.trace.box[:30]
    log.write_text("\n".join(lines[:10]) + "\n" + lines[10][: len(lines[10]) // 2])
    crashed = read_log(log)
    assert crashed.result is None and len(crashed.ticks) == 9
    with pytest.raises(ValueError):
        bad = tmp_path / "bad.jsonl"
        bad.write_text('{"type": "tick"}\n')
        read_log(bad)


def test_plot_from_result_and_from_log(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    r = run_trial(CFG, paper(), seed=0, time_limit_s=3.0, log_path=log, controller_factory=straight)
    for src, name in ((r, "a.png"), (log, "b.png")):
        out = plot_trial(src, tmp_path / name)
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    bare = run_trial(
        CFG, paper(), time_limit_s=1.0, controller_factory=straight, record_trace=False
    )
    with pytest.raises(ValueError):
        plot_trial(bare, tmp_path / "c.png")


# ------------------------------------------------------------------------ the CLI


def test_cli_trial_json_plot_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png, log = tmp_path / "t.png", tmp_path / "t.jsonl"
    rc = main(
        ["trial", "--scenario", "paper", "--time-limit", "2", "--json"]
        + ["--plot", str(png), "--log", str(log)]
    )
    out = json.loads(capsys.readouterr().out)
    assert set(out) == TRIAL_KEYS
    assert rc == (0 if out["success"] else 1)
    assert png.exists() and log.exists()
    assert main(["trial", "--preset", "no-such-preset", "--time-limit", "1"]) == 2
    assert "preset not found" in capsys.readouterr().err
    preset = save_preset(CFG.fuzzy, "mine", tmp_path)
    assert main(["trial", "--preset", str(preset), "--time-limit", "1", "--json"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["time_s"] == pytest.approx(1.0)


def test_cli_batch(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "short.toml"
    cfg.write_text("[episode]\ntime_limit_s = 3.0\n")
    rc = main(
        ["batch", "--config", str(cfg), "--trials", "3", "--seed", "5", "--workers", "2", "--json"]
    )
    captured = capsys.readouterr()
    assert rc == 0
    out = json.loads(captured.out)
    assert out["trials"] == 3 and len(out["per_trial"]) == 3
    assert out["time_stats_over"] == "successful trials"
    assert all(math.isclose(t["time_s"], 3.0) or t["success"] for t in out["per_trial"])
    assert "3/3" in captured.err and "\r" in captured.err
    assert main(["batch", "--config", str(cfg), "--trials", "1", "--workers", "1"]) == 0
    assert "success rate" in capsys.readouterr().out


@pytest.mark.slow
def test_paper_scenario_succeeds() -> None:
    r = run_trial(CFG, paper(), seed=0)
    assert r.success, r.to_json()
    assert r.final_distance_m <= CFG.cca.goal_radius_m
    assert r.time_s <= 60.0, r.to_json()
    # both fish push (SYN) for most of the push, and the heading error is measured along
    # the face that was pushed (the paper layout is pushed from a long side)
    counts = r.situation_counts
    assert counts["SYN"] > counts["NSYN"] + counts["NFAD"], counts
    assert abs(r.final_heading_error_deg) < 30.0, r.to_json()


def test_a_controller_that_is_done_ends_the_episode_with_its_result_logged(
    tmp_path: Path,
) -> None:
    """Episode.finish: the outcome is done (not success, not a time limit), the result
    record is written, and the episode decides nothing more."""
    from hw.sim.world import SimWorld
    from trials.episode import Episode, Outcome, default_controller

    cfg = Config()
    world = SimWorld(cfg, seed=3)
    log = tmp_path / "done.jsonl"
    ep = Episode(world, default_controller(cfg), cfg, log_path=log)
    ep.reset(paper(), 3)
    for _ in range(5):
        assert ep.control() is not None
        ep.advance(ep.period_s)
    ep.finish()
    assert ep.outcome is Outcome.DONE and ep.over
    assert ep.control() is None
    ep.finish()  # once over, nothing more happens
    result = ep.result()
    assert not result.success and result.time_s == pytest.approx(0.5)
    logged = read_log(log)
    assert logged.result is not None and len(logged.ticks) == 5
    world.close()
