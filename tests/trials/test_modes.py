"""The failure-mode classifier on constructed trials of each mode, and in a batch."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from console.cli import main
from core.config import Config
from trials.diagnose import Diagnostics, aggregate, format_modes
from trials.modes import MODES, SLOW_S, WINDOW_S, Sample, classify

CFG = Config.default()
R = CFG.cca.goal_radius_m
WALL = CFG.cca.wall_block_m
GOAL = (2.6, 1.1)
DT = 0.1
END = 180.0


def trial(
    goal_m: list[float] | float = 1.0,
    *,
    end: float = END,
    wall_gap_m: float = 0.5,
    pushing: float = 0.0,
    engaged: float = 0.0,
    close: float = 0.0,
    lost_every_s: float | None = None,
) -> list[Sample]:
    """A constructed trial of ``end`` seconds: the box's distance to the goal
    interpolated through ``goal_m`` (the box moving along y = 1.1 toward the goal),
    and the last ``pushing``/``engaged``/``close`` fraction of every 10 s flagged."""
    n = round(end / DT)
    ds = goal_m if isinstance(goal_m, list) else [goal_m, goal_m]
    out = []
    for k in range(n):
        t = k * DT
        u = k / max(n - 1, 1) * (len(ds) - 1)
        j = min(int(u), len(ds) - 2)
        d = ds[j] + (ds[j + 1] - ds[j]) * (u - j)
        phase = (t % 10.0) / 10.0
        lost = 0
        if lost_every_s is not None and k % round(lost_every_s / DT) == 0:
            lost = 1
        out.append(
            Sample(
                t=t,
                goal_m=d,
                box=(GOAL[0] - d, GOAL[1]),
                wall_gap_m=wall_gap_m,
                pushing=phase >= 1.0 - pushing,
                engaged=phase >= 1.0 - max(engaged, pushing),
                close=phase >= 1.0 - close,
                lost_waits=lost,
            )
        )
    return out


def name(samples: list[Sample], success: bool = False, time_s: float = END) -> str | None:
    got = classify(
        samples, success=success, time_s=time_s, goal_radius_m=R, wall_block_m=WALL, goal=GOAL
    )
    return None if got is None else got[0]


def test_a_fast_success_has_no_mode() -> None:
    assert name(trial([1.0, 0.1], end=40.0), success=True, time_s=40.0) is None
    assert name(trial([1.0, 0.1], end=SLOW_S), success=True, time_s=SLOW_S) is None


def test_near_miss_passed_beside_the_goal_and_drew_away() -> None:
    s = trial([1.5, 0.2, 0.8], pushing=0.8)
    got = classify(s, success=False, time_s=END, goal_radius_m=R, wall_block_m=WALL, goal=GOAL)
    assert got is not None
    mode, detail = got
    assert mode == "near miss"
    assert detail["closest_m"] == pytest.approx(0.2, abs=0.01)
    assert detail["at_s"] == pytest.approx(END / 2, abs=1.0)
    assert detail["where"][0] == pytest.approx(GOAL[0] - 0.2, abs=0.01)
    # came near but never drew away again: not a near miss (it is pushing at the end)
    assert name(trial([1.5, 0.25], pushing=0.8)) == "slow push"
    # a slow success that passed the goal once and came back: named a near miss too
    assert name(trial([1.5, 0.2, 0.8, 0.1], end=120.0), success=True, time_s=120.0) == "near miss"


def test_which_side_a_near_miss_passed_on() -> None:
    # the box moves along +x with the goal 0.2 m to its left (+y): it passes right
    s = [
        Sample(0.1 * k, math.hypot(2.6 - x, 0.2), (x, 0.9), 0.5, True, True, False)
        for k, x in enumerate([1.5 + 0.02 * k for k in range(150)])
    ]
    got = classify(s, success=False, time_s=15.0, goal_radius_m=R, wall_block_m=WALL, goal=GOAL)
    assert got is not None and got[0] == "near miss"
    assert got[1]["passed"] == "right of the goal"


def test_held_at_wall_needs_most_of_the_window_at_a_wall_without_progress() -> None:
    assert name(trial(1.0, wall_gap_m=0.5 * WALL, pushing=0.6)) == "held at wall"
    # at a wall but the box still comes closer to the goal: not held
    assert name(trial([1.5, 1.0, 0.4], wall_gap_m=0.5 * WALL, pushing=0.6)) == "slow push"
    # only the first part of the trial at a wall: the window (last minute) decides
    s = trial(1.0, pushing=0.6)
    early = [
        Sample(x.t, x.goal_m, x.box, 0.5 * WALL, x.pushing, x.engaged, x.close)
        if x.t < END - WINDOW_S
        else x
        for x in s
    ]
    assert name(early) == "slow push"


def test_fish_locked_tipped_out_circling_and_other() -> None:
    assert name(trial(1.0, close=0.4)) == "fish locked"
    assert name(trial(1.0, engaged=0.6, lost_every_s=10.0)) == "tipped out"
    # lost waits but pushing much of the time: a slow push, not tipped out
    assert name(trial(1.0, pushing=0.6, lost_every_s=10.0)) == "slow push"
    assert name(trial(1.0, engaged=0.2)) == "circling"
    # engaged (waiting) most of the time but hardly pushing: other
    assert name(trial(1.0, engaged=0.8, pushing=0.1)) == "other"


def test_no_ticks_is_other() -> None:
    assert name([]) == "other"


def test_diagnostics_records_the_mode_and_the_table_counts_seeds() -> None:
    d = Diagnostics(CFG)
    d.samples.extend(trial(1.0, engaged=0.2))
    r = d.result(False, END)
    assert r["mode"] == "circling" and r["mode_detail"]["share"] > 0.5
    fast = Diagnostics(CFG).result(True, 30.0)
    assert fast["mode"] is None and fast["mode_detail"] is None
    assert "mode" not in Diagnostics(CFG).result()
    agg = aggregate([(7, False, r), (8, True, fast), (9, False, r)], R)
    assert agg["modes"]["failed"]["circling"] == {"count": 2, "seeds": [7, 9]}
    assert sum(agg["modes"]["slow"][m]["count"] for m in MODES) == 0
    assert "circling" in format_modes(agg["modes"]) and "7, 9" in format_modes(agg["modes"])


def test_batch_json_gives_modes_and_the_png_one_trial_of_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "short.toml"
    cfg.write_text("[episode]\ntime_limit_s = 8.0\n")
    png = tmp_path / "modes.png"
    args = ["batch", "--config", str(cfg), "--trials", "2", "--workers", "1", "--seed", "20000"]
    rc = main([*args, "--diagnose", "--json", "--modes-png", str(png)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    modes = out["diagnostics"]["modes"]
    failed = sum(modes["failed"][m]["count"] for m in MODES)
    assert failed == sum(1 for t in out["per_trial"] if not t["success"]) == 2
    for t in out["per_trial"]:
        assert t["diagnostics"]["mode"] in MODES
        assert t["seed"] in modes["failed"][t["diagnostics"]["mode"]]["seeds"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main([*args, "--modes-png", str(png)]) == 2
    assert "--modes-png needs --diagnose" in capsys.readouterr().err
