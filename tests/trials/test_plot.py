"""The one plotter's pictures: the palette's colours and its legend in both PNGs.

Each picture is written for real and read back; a legend entry is checked by its
colour in the image, so a situation that the layout does not have (its ring is drawn
nowhere in the tank) can only be there because the legend shows it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from console.cmd_plan import scenario_observation
from core.config import Config
from core.controller import Controller
from core.decision import Role, Situation
from core.scenarios import paper
from trials.episode import run_trial
from trials.palette import PALETTE, RGB
from trials.plot import decision_png, plot_decision, plot_trial, telemetry_png

CFG = Config.default()
PNG = b"\x89PNG\r\n\x1a\n"


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3).astype(int)


def count(img: np.ndarray, rgb: RGB, tol: int = 6) -> int:
    """Pixels within ``tol`` of ``rgb`` in every channel."""
    return int((np.abs(img - np.array(rgb)).max(axis=1) <= tol).sum())


def test_plan_png_draws_every_mark_and_its_legend(tmp_path: Path) -> None:
    scen = paper()
    decision = Controller(CFG).step(scenario_observation(scen))
    out = plot_decision(decision, scen.fish, CFG, tmp_path / "plan.png")
    data = out.read_bytes()
    assert data[:8] == PNG
    img = pixels(data)
    present = {f.situation for f in decision.fish}
    assert present == {Situation.FP}, present  # the others only appear in the legend
    for s, rgb in PALETTE.situation:
        assert count(img, rgb) > 20, f"the {s.value} ring's colour {rgb} is not in the picture"
    for rgb in (*PALETTE.fish, *PALETTE.fish_dark, PALETTE.left, PALETTE.right, PALETTE.goal):
        assert count(img, rgb) > 20, rgb
    # the legend's text column widens the picture beside the tank (3.2 m by 2.2 m)
    w, h = Image.open(io.BytesIO(data)).size
    assert w / h > 3.2 / 2.2 * 1.2


def test_decision_png_with_trails_is_the_same_drawing(tmp_path: Path) -> None:
    scen = paper()
    decision = Controller(CFG).step(scenario_observation(scen))
    trail = np.array([[0.5, 0.5], [1.0, 0.6], [1.5, 0.4]])
    data = decision_png(decision, scen.fish, CFG, trails=(trail, trail + 0.1, trail + 0.3))
    assert data[:8] == PNG
    img = pixels(data)
    for k in (0, 1, None):
        assert count(img, PALETTE.trail(k), tol=4) > 20, k
    # a fish not seen is left out, not an error
    assert decision_png(decision, (scen.fish[0], None), CFG)[:8] == PNG


def test_trial_png_has_the_palette_and_a_legend(tmp_path: Path) -> None:
    r = run_trial(CFG, paper(), seed=0, time_limit_s=3.0)
    data = plot_trial(r, tmp_path / "trial.png").read_bytes()
    img = pixels(data)
    for role in (Role.LEFT, Role.RIGHT):
        assert count(img, PALETTE.side(role)) > 20, role
    for k in (0, 1, None):
        assert count(img, PALETTE.trail(k), tol=4) > 20, k
    assert count(img, PALETTE.goal) > 20
    # no situation rings in a run's picture, nor in its legend
    assert count(img, PALETTE.of_situation(Situation.NSYN)) == 0


def test_telemetry_png_draws_the_three_charts() -> None:
    t = np.linspace(0.0, 10.0, 101)
    speed = (t, 50 + 0 * t, 40 + t, 100 + 0 * t, 90 + t)
    box = (t, 30 - 2 * t, 2.0 - 0.1 * t)
    situation = (t, np.full_like(t, 3.0), np.where(t < 5, -1.0, 0.0))
    data = telemetry_png(speed, box, situation, [s.value for s in Situation])
    img = pixels(data)
    for rgb in (*PALETTE.fish_dark, PALETTE.box, PALETTE.goal):
        assert count(img, rgb) > 15, rgb


def test_telemetry_png_of_no_samples_is_a_picture() -> None:
    z = np.zeros(1)
    assert telemetry_png((z,) * 5, (z,) * 3, (z, z - 1, z - 1), ["SYN"])[:8] == PNG


@pytest.mark.parametrize("bad", [[], [(0.0, 0.0)]])
def test_trails_too_short_are_skipped(bad: list[tuple[float, float]]) -> None:
    scen = paper()
    decision = Controller(CFG).step(scenario_observation(scen))
    arr = np.array(bad, dtype=float).reshape(-1, 2)
    assert decision_png(decision, scen.fish, CFG, trails=(arr, arr, arr))[:8] == PNG
