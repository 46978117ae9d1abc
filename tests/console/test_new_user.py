"""What a new user hit (issue 21, section 5), without a browser: the header's clock after
success and its measured rate after Reset and Start (4, 5), and what ``boxfish bench``
says about its targets (13). The browser's side is in test_new_user_browser.py.

The session here runs on a clock the test moves by hand (``conftest.HandClock``), so the
measured rate is arithmetic on that clock, not a figure of this machine.
"""

from __future__ import annotations

import html
import re

import pytest
from conftest import GUARD_S, HandClock, snapshot, summary
from test_session import _caught_up

from console.commands import Pause, Reset, SetSpeed, Start, Step
from console.session import Session
from console.snapshot import RunState, Snapshot, Speed
from console.status import header_clock_s, measured_rate_text, status_html
from core.config import Config
from core.world import STOP
from trials.results import TrialResult

CONFIG = Config.default()


def header(snap: Snapshot) -> str:
    """The first line of the status the Run tab shows, as text."""
    m = re.search(r"<div><span.*?</div>", status_html(snap))
    assert m is not None, status_html(snap)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", "", m.group(0))).split())


def built(state: RunState, time_s: float, **kwargs: object) -> Snapshot:
    """A snapshot of the simulator at world time ``time_s`` [s] in ``state``."""
    return Snapshot(
        seq=1,
        state=state,
        speed=Speed.X1,
        world_kind="sim",
        scenario="paper",
        seed=0,
        time_s=time_s,
        goal=(0.4, 1.8),
        observation=None,
        decision=None,
        truth=None,
        commands=(STOP, STOP),
        gears=None,
        actual_speed=(0.0, 0.0),
        **kwargs,  # type: ignore[arg-type]
    )


def result(success: bool, time_s: float) -> TrialResult:
    return TrialResult(
        scenario="paper",
        seed=0,
        success=success,
        time_s=time_s,
        final_distance_m=0.1,
        final_heading_error_deg=0.0,
        sync_gap_s=None,
        box_path_m=1.0,
        efficiency=1.0,
        situation_counts={},
        role_changes=0,
        wall_contacts=0,
    )


# ------------------------------------------------------------- 4: the header's clock


def test_the_header_shows_the_success_time_while_the_fish_glide_on() -> None:
    """`SUCCESS 39.4 s` while the goal was reached at 37.2 s: the world's clock runs on
    while the fish coast to rest; the header's stops at the success."""
    snap = built(
        RunState.SUCCESS, 39.4, success_time_s=37.2, result=result(True, 37.2), message="goal"
    )
    assert header_clock_s(snap) == 37.2
    assert header(snap).startswith("SUCCESS 37.2 s · paper (seed 0)"), header(snap)
    assert "39.4" not in header(snap)


def test_the_header_stops_at_the_time_limit_and_runs_otherwise() -> None:
    timeout = built(RunState.TIMEOUT, 182.6, result=result(False, 180.0))
    assert header(timeout).startswith("TIMEOUT 180.0 s"), header(timeout)
    for state in (RunState.READY, RunState.RUNNING, RunState.PAUSED, RunState.STOPPED):
        snap = built(state, 12.3)
        assert header_clock_s(snap) == 12.3 and " 12.3 s " in header(snap), header(snap)


# ------------------------------------------------------------ 5: the measured rate


def test_the_header_shows_a_measured_rate_only_while_running_and_once_there_is_one() -> None:
    assert measured_rate_text(built(RunState.RUNNING, 5.0, realtime_factor=0.98)) == (
        " (×1.0 measured)"
    )
    assert header(built(RunState.RUNNING, 5.0, realtime_factor=0.98)).endswith(
        "Simulator · 1x (×1.0 measured)"
    )
    for snap in (
        built(RunState.RUNNING, 0.5),  # no measurement yet
        built(RunState.READY, 0.0, realtime_factor=0.1),  # whatever a snapshot carries
        built(RunState.SUCCESS, 30.0, success_time_s=30.0, realtime_factor=1.0),
    ):
        assert measured_rate_text(snap) == "", snap.state
        assert "measured" not in header(snap) and header(snap).endswith("· 1x"), header(snap)


def run_for(s: Session, clock: HandClock, wall_s: float) -> Snapshot:
    """Move the clock by ``wall_s`` [s] in steps the loop keeps up with, each caught up."""
    steps = round(wall_s / 0.1)
    for k in range(steps):
        clock.advance(0.1)
        _caught_up(s, f"the world to catch up after clock step {k + 1} of {steps}")
    return s.flush(GUARD_S)


def test_after_reset_and_start_no_rate_is_shown_until_a_new_one_is_measured(
    clocked: tuple[Session, HandClock],
) -> None:
    """For ~2 s after Reset the header showed `1x (×0.1 measured)`: the rate of what ran
    before (the last run, or a single step measured over the idle time before it). Now
    each Start, Reset and speed measures afresh, and a step measures nothing."""
    s, clock = clocked
    s.submit(SetSpeed(Speed.X2))
    s.submit(Start())
    assert s.flush(GUARD_S).realtime_factor == 0.0
    first = run_for(s, clock, 2.2)
    assert first.state is RunState.RUNNING, summary(first)
    assert first.realtime_factor == pytest.approx(2.0, abs=0.1), summary(first)

    # Reset and Start: nothing until two seconds of the new run have been measured
    s.submit(Reset())
    s.submit(Start())
    snap = s.flush(GUARD_S)
    assert snap.state is RunState.RUNNING and snap.realtime_factor == 0.0, snap.realtime_factor
    assert "measured" not in header(snap), header(snap)
    snap = run_for(s, clock, 1.5)
    assert snap.realtime_factor == 0.0 and "measured" not in header(snap), header(snap)
    snap = run_for(s, clock, 0.7)
    assert snap.realtime_factor == pytest.approx(2.0, abs=0.1), summary(snap)
    assert re.search(r"· 2x \(×[12]\.\d measured\)$", header(snap)), header(snap)

    # a single step after a long pause is no measurement, and the next Start shows none
    s.submit(Pause())
    clock.advance(5.0)
    s.flush(GUARD_S)
    s.submit(Step())
    clock.advance(0.1)
    snapshot(s, lambda x: x.state is RunState.PAUSED and not x.message.startswith("single"),
             "the single step done")  # fmt: skip
    s.submit(Start())
    snap = s.flush(GUARD_S)
    assert snap.realtime_factor == 0.0 and "measured" not in header(snap), header(snap)
    # a new speed measures afresh too
    run_for(s, clock, 2.2)
    s.submit(SetSpeed(Speed.X1))
    snap = s.flush(GUARD_S)
    assert snap.realtime_factor == 0.0 and header(snap).endswith("· 1x"), header(snap)


# ------------------------------------------------- 13: which bench target was missed


def bench_result(step_us: float, speedup: float) -> dict:
    """The figures of :func:`console.cmd_bench.bench` that its targets judge."""
    return {
        "control_step_us": step_us,
        "speedup_sync_vs_skfuzzy": speedup,
        "targets": {"control_step_us_max": 200.0, "speedup_min": 100.0},
    }


def test_bench_names_each_missed_target_with_the_figure_and_the_target() -> None:
    from console.cmd_bench import missed_text, targets_missed

    assert targets_missed(bench_result(120.0, 250.0)) == []
    assert missed_text([]) == "none"
    slow = targets_missed(bench_result(250.5, 250.0))
    assert slow == [{"figure": "control_step_us", "measured": 250.5, "max": 200.0}]
    assert missed_text(slow) == "control_step_us 250.5 > 200.0 (max)"
    both = targets_missed(bench_result(250.5, 80.3))
    assert both == [
        {"figure": "control_step_us", "measured": 250.5, "max": 200.0},
        {"figure": "speedup_sync_vs_skfuzzy", "measured": 80.3, "min": 100.0},
    ]
    assert missed_text(both) == (
        "control_step_us 250.5 > 200.0 (max); speedup_sync_vs_skfuzzy 80.3 < 100.0 (min)"
    )
    # on the limit is met; a figure that is not a number is not
    assert targets_missed(bench_result(200.0, 100.0)) == []
    nan = targets_missed(bench_result(float("nan"), 150.0))
    assert [m["figure"] for m in nan] == ["control_step_us"]


def test_bench_prints_which_targets_it_missed(capsys: pytest.CaptureFixture[str]) -> None:
    """The real benchmark, briefly: whatever this machine measures, ``targets_met`` and
    ``targets_missed`` agree, in the JSON and in the text."""
    import json

    from console.cli import main

    assert main(["bench", "--repeat", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    missed = out["targets_missed"]
    assert out["targets_met"] is (missed == [])
    for m in missed:
        bound = "max" if "max" in m else "min"
        assert m["measured"] == out[m["figure"]] and set(m) == {"figure", "measured", bound}
    assert main(["bench", "--repeat", "100"]) == 0
    lines = {
        k.strip(): v.strip()
        for k, _, v in (line.partition(":") for line in capsys.readouterr().out.splitlines())
    }
    met = lines["targets_met"]
    assert met in ("True", "False")
    if met == "True":
        assert lines["targets_missed"] == "none"
    else:
        one = r"\w+ [\d.e+inf]+ [<>] [\d.]+ \((max|min)\)"
        assert re.fullmatch(f"{one}(; {one})*", lines["targets_missed"]), lines["targets_missed"]
