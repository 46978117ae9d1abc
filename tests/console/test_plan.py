"""``boxfish plan`` and the console agree on a start (issue 21, 5.10).

``plan`` printed theta 26.6 deg where the console showed +25.3 deg for the paper's
layout: ``plan`` decided on the layout's exact poses, the console on what the
simulator's camera model sees of them. Now ``plan`` decides as the console does
(:func:`console.cmd_plan.first_decision`); these tests show the disagreement's cause
and check the agreement on a real session.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from conftest import snapshot as wait_snapshot

from console import cli
from console.cmd_plan import first_decision, scenario_observation
from console.commands import Reset
from console.session import Session
from console.snapshot import RunState
from core.config import Config
from core.controller import Controller, goal_bearing
from core.geometry import wrap_angle
from core.scenarios import resolve

CFG = Config.default()


def test_the_cause_was_the_seen_heading_not_the_layouts() -> None:
    scen = resolve("paper", CFG, 0)
    exact = Controller(CFG).step(scenario_observation(scen))
    seen, obs = first_decision(CFG, scen, 0)
    assert obs.box is not None
    assert math.degrees(exact.theta) == pytest.approx(26.57, abs=0.01)
    noise = wrap_angle(obs.box.pose.heading - scen.box.heading)
    assert abs(math.degrees(noise)) > 0.5  # the camera's noise on the box's heading ...
    # ... and the bearing to the goal from where the box is seen are all the difference
    # (the same face is pushed, so theta moves with them)
    shift = wrap_angle(goal_bearing(obs.box.pose, scen.goal) - goal_bearing(scen.box, scen.goal))
    assert seen.face == exact.face
    assert wrap_angle(seen.theta - exact.theta) == pytest.approx(noise - shift, abs=1e-9)
    assert abs(noise) > 5 * abs(shift)  # mostly the heading


@pytest.mark.parametrize(("scenario", "seed"), [("paper", 0), ("random", 7)])
def test_plan_prints_the_theta_the_console_shows(
    scenario: str, seed: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = Session(CFG, scenario=scenario, seed=seed)
    s.start()
    try:
        snap = wait_snapshot(s, lambda x: x.decision is not None, "the first decision")
    finally:
        s.close()
    assert snap.decision is not None
    png = tmp_path / "plan.png"
    args = ["plan", "--scenario", scenario, "--seed", str(seed), "--png", str(png), "--json"]
    assert cli.main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["theta_deg"] == round(math.degrees(snap.decision.theta), 2)
    assert [f["situation"] for f in out["fish"]] == [f.situation.value for f in snap.decision.fish]
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the text says it in the console's words
    assert cli.main(args[:-1]) == 0
    text = capsys.readouterr().out
    assert f"theta {math.degrees(snap.decision.theta):+.1f} deg as the console shows it" in text


def test_a_reset_in_the_console_agrees_with_plan_too() -> None:
    s = Session(CFG)
    s.start()
    try:
        wait_snapshot(s, lambda x: x.decision is not None, "the first decision")
        s.submit(Reset("paper", 3))
        snap = wait_snapshot(
            s,
            lambda x: x.seed == 3 and x.state is RunState.READY and x.decision is not None,
            "the reset to seed 3",
        )
    finally:
        s.close()
    decision, _obs = first_decision(CFG, resolve("paper", CFG, 3), 3)
    assert snap.decision is not None
    assert decision.theta == pytest.approx(snap.decision.theta, abs=1e-12)
