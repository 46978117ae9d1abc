"""The paper's method as a baseline: every key beyond Section III declares its paper
value and why, ``Config.paper()`` sets them, and the paper-value switches do what the
paper says (no path keeping, no preference for clear paths, no role lock)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from core.config import (
    NOT_IN_PAPER,
    CCAConfig,
    Config,
    ConfigError,
    ControlConfig,
    extensions,
    load_config,
    method_config,
    with_key,
    with_paper_method,
)
from core.controller import Controller
from core.decision import Role
from core.geometry import Pose
from core.paths import obstacles_for, plan_path
from core.regions import attack_side
from core.world import Observation, Tracked

PAPER_PARAMETERS = {
    "cca.comfortable_factor": 1.2,  # "1.2 length of the minimum turn radius"
    "cca.attack_region_factor": 0.25,  # "radius of 1/4 length of the box"
    "cca.feasible_angle_deg": 45.0,  # "in our experiment, we select 45 deg"
}
"""The method's keys that are the paper's own parameters, at the paper's values."""


def test_every_method_key_is_the_papers_or_declares_its_provenance() -> None:
    declared = {e.key for e in extensions()}
    for section, cls in (("cca", CCAConfig), ("control", ControlConfig)):
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            if key in PAPER_PARAMETERS:
                assert getattr(getattr(Config(), section), f.name) == PAPER_PARAMETERS[key]
                assert key not in declared
            else:
                assert key in declared, f"{key} goes beyond the paper but declares nothing"
    for e in extensions():
        assert e.why and len(e.why) < 140, e.key  # one line
        assert e.doc, f"{e.key} has no docstring in the schema"
        if e.requires is not None:
            assert e.requires in declared, f"{e.key} requires an unknown {e.requires}"
            assert not e.has_paper_value or e.paper == e.default, e.key


def test_no_seed_statistics_in_the_schema() -> None:
    # figures live in docs/ with the command that produced them, not in docstrings
    for e in extensions():
        for text in (e.doc, e.why):
            assert "seed" not in text.lower() and " % " not in text, e.key


def test_paper_sets_every_key_with_a_paper_value_and_keeps_the_rest() -> None:
    paper, default = Config.paper(), Config.default()
    assert paper == with_paper_method(default) and paper.validate() is paper
    changed = 0
    for e in extensions():
        section, name = e.key.split(".")
        value = getattr(getattr(paper, section), name)
        if e.has_paper_value:
            assert value == e.paper, e.key
            changed += value != e.default
        else:
            assert e.paper is NOT_IN_PAPER and value == e.default, e.key
    assert changed >= 5  # the paper is not the defaults
    assert paper.cca.push_faces == 1 and not paper.control.keep_paths
    # the world, the fish and the fuzzy sets are the same: only the method differs
    assert (paper.tank, paper.fish, paper.sim, paper.fuzzy) == (
        default.tank, default.fish, default.sim, default.fuzzy,
    )  # fmt: skip


def test_a_config_file_applies_over_the_methods_base(tmp_path: Path) -> None:
    lab = tmp_path / "lab.toml"
    lab.write_text("[control]\ncontact_gain = 0.5\n[tank]\nlength_m = 3.0\n")
    c = load_config(lab, method_config("paper"))
    assert c.control.contact_gain == 0.5 and c.tank.length_m == 3.0  # the file's keys
    assert c.cca.push_faces == 1 and not c.control.keep_paths  # the paper's
    assert method_config("defaults") == Config.default()
    with pytest.raises(ConfigError, match="unknown method 'fast'"):
        method_config("fast")


def test_with_key_names_what_is_wrong() -> None:
    c = Config.default()
    assert with_key(c, "control.contact_gain", 0.0).control.contact_gain == 0.0
    for key in ("control.nope", "nosuch.key", "control", "control."):
        with pytest.raises(ConfigError) as e:
            with_key(c, key, 1.0)
        assert e.value.key == key
    with pytest.raises(ConfigError, match=r"control\.contact_gain"):
        with_key(c, "control.contact_gain", -1.0)


def test_the_cli_runs_the_papers_method(tmp_path: Path) -> None:
    code = "from console.cli import main; raise SystemExit(main())"
    run = [sys.executable, "-c", code, "trial", "--scenario", "paper", "--time-limit", "2"]
    ok = subprocess.run([*run, "--method", "paper", "--json"], capture_output=True, text=True)
    assert ok.returncode in (0, 1), ok.stderr
    assert '"time_s": 2.0' in ok.stdout
    bad = subprocess.run([*run, "--method", "fast"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--method" in bad.stderr and "fast" in bad.stderr


# --------------------------------------------------------- the paper-value switches


def _seen(pose: Pose, velocity: tuple[float, float] = (0.0, 0.0)) -> Tracked:
    return Tracked(pose, 1.0, velocity)


def test_without_a_preference_the_blocked_fish_follows_the_shortest_semi_feasible_path() -> None:
    cfg = Config.default()
    box = Pose(1.6, 1.1, 0.0)
    side = attack_side(box, Role.LEFT, cfg)
    # beside the box with the other fish in the way: no path is free; the shortest
    # meets the box, a longer one meets only the other fish
    fish, other = Pose(2.23, 1.56, -0.99), Pose(1.85, 1.49, -0.76)
    obs = obstacles_for(fish, (other,), box, cfg)
    rc = cfg.comfortable_radius
    preferring = plan_path(fish, side, obs, rc, prefer_clear=True)
    paper = plan_path(fish, side, obs, rc, prefer_clear=False)
    assert paper.feasible is None and paper.clear is not None and paper.semi is not None
    assert paper.path is paper.semi  # the paper's B_NFP: the shortest semi-feasible path
    assert preferring.path is preferring.clear
    assert paper.semi.length < preferring.clear.length


def test_a_removed_extension_is_refused_with_a_reason(tmp_path: Path) -> None:
    lab = tmp_path / "old.toml"
    lab.write_text("[control]\ngive_way_m = 0.06\n")
    with pytest.raises(ConfigError) as e:
        load_config(lab)
    assert e.value.key == "control.give_way_m"
    assert "removed" in str(e.value) and "old.toml" in str(e.value)


def _obs(fish: tuple[Pose, Pose], box: Pose, goal: tuple[float, float], t: float) -> Observation:
    return Observation(t, int(t * 10), _seen(box), (_seen(fish[0]), _seen(fish[1])), goal)


def test_without_path_keeping_the_fish_replans_every_tick() -> None:
    box, goal = Pose(1.6, 1.1, 0.0), (2.8, 1.1)
    fish = (Pose(0.5, 0.5, 0.3), Pose(0.6, 1.8, -0.3))
    kept = Controller(Config.default())
    fresh = Controller(with_key(Config.default(), "control.keep_paths", False))
    first = [c.step(_obs(fish, box, goal, 0.0)) for c in (kept, fresh)]
    # one tick later, a few centimetres off the path: kept follows the rest of its path,
    # the paper's fish takes the shortest path from where it is now
    moved = tuple(
        Pose(
            f.x + 0.03 * math.cos(f.heading + 1.0),
            f.y + 0.03 * math.sin(f.heading + 1.0),
            f.heading,
        )
        for f in fish
    )  # noqa: E501
    second = [c.step(_obs(moved, box, goal, 0.1)) for c in (kept, fresh)]
    for i in (0, 1):
        was, k, p = first[0].fish[i].path, second[0].fish[i].path, second[1].fish[i].path
        assert was is not None and k is not None and p is not None
        assert p.start == moved[i]  # planned from the pose now
        assert k.start != moved[i] and k.end == was.end  # the rest of the path it had
        _s, off = was.project(k.start.x, k.start.y, 0.0, was.length)
        assert off < 1e-9
