"""Starting layouts: the paper's, seeded random ones, and ones read from TOML.

Pure: the random generator comes in as an argument.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from core.config import Config, ConfigError, finite_number
from core.geometry import Pose, rectangle_corners
from core.tomlfile import in_file, read_toml
from core.world import Scenario

__all__ = [
    "check_inside",
    "paper",
    "random_scenario",
    "load_scenario",
    "scenario_from_dict",
    "resolve",
]


def paper() -> Scenario:
    """The scenario of the paper's Fig. 11: goal in the top-left corner."""
    return Scenario(
        name="paper",
        box=Pose(2.0, 1.0, math.radians(90.0)),
        goal=(0.4, 1.8),
        fish=(Pose(2.8, 0.5, math.radians(135.0)), Pose(1.2, 0.3, 0.0)),
    )


def random_scenario(rng: np.random.Generator, config: Config, name: str = "random") -> Scenario:
    """Box, goal and fish drawn inside the tank with margins.

    The box keeps clear of the walls by its half-diagonal plus two comfortable radii
    (room for a fish to swim a forbidden circle onto either end's attacking points);
    the goal lies at least 0.8 m from the box and a goal radius plus half a box length
    from the walls (so the box can reach it); fish start clear of the box, of each
    other and of the walls.
    """
    t, b = config.tank, config.box
    rc = config.comfortable_radius
    half_diag = 0.5 * math.hypot(b.length_m, b.width_m)
    box_m = half_diag + 2.0 * rc
    goal_m = max(config.cca.goal_radius_m, 0.5 * b.length_m) + 0.15
    fish_m = rc + 0.05
    small = f"tank.length_m, tank.width_m: the {t.length_m:g} x {t.width_m:g} m tank"
    if min(t.length_m, t.width_m) <= 2.0 * max(box_m, goal_m, fish_m):
        # rng.uniform(lo, hi) with lo > hi would draw outside the tank
        raise ConfigError(
            "scenario", f"{small} is too small for a random layout of this box and fish"
        )
    for _ in range(10_000):
        bx = rng.uniform(box_m, t.length_m - box_m)
        by = rng.uniform(box_m, t.width_m - box_m)
        bh = rng.uniform(-math.pi, math.pi)
        gx = rng.uniform(goal_m, t.length_m - goal_m)
        gy = rng.uniform(goal_m, t.width_m - goal_m)
        if math.hypot(gx - bx, gy - by) < 0.8:
            continue
        box = Pose(bx, by, bh)
        fish: list[Pose] = []
        for _k in range(200):
            fx = rng.uniform(fish_m, t.length_m - fish_m)
            fy = rng.uniform(fish_m, t.width_m - fish_m)
            fh = rng.uniform(-math.pi, math.pi)
            if math.hypot(fx - bx, fy - by) < half_diag + config.fish.length_m + 0.1:
                continue
            if any(math.hypot(fx - f.x, fy - f.y) < config.fish.length_m + 0.15 for f in fish):
                continue
            # the tail must be inside the tank too
            tx = fx - config.fish.length_m * math.cos(fh)
            ty = fy - config.fish.length_m * math.sin(fh)
            if not (0.05 < tx < t.length_m - 0.05 and 0.05 < ty < t.width_m - 0.05):
                continue
            fish.append(Pose(fx, fy, fh))
            if len(fish) == 2:
                break
        if len(fish) == 2:
            return Scenario(name, box, (gx, gy), tuple(fish))
    raise ConfigError("scenario", f"{small} is too crowded: no random layout found in 10000 draws")


def _pose(data: object, key: str) -> Pose:
    if not isinstance(data, dict):
        raise ConfigError(key, "must be a table with x, y, heading_deg")
    unknown = set(data) - {"x", "y", "heading_deg"}
    if unknown:
        raise ConfigError(f"{key}.{sorted(unknown)[0]}", "unknown key (known: heading_deg, x, y)")
    for name in ("x", "y", "heading_deg"):
        if name not in data:
            raise ConfigError(f"{key}.{name}", "missing")
    x = finite_number(data["x"], f"{key}.x")
    y = finite_number(data["y"], f"{key}.y")
    heading = finite_number(data["heading_deg"], f"{key}.heading_deg")
    if not -360.0 <= heading <= 360.0:
        raise ConfigError(f"{key}.heading_deg", f"must be in [-360, 360], got {heading!r}")
    return Pose(x, y, math.radians(heading))


def scenario_from_dict(data: dict, config: Config, name: str = "file") -> Scenario:
    """A scenario from plain data (a TOML table)::

        name = "corner"
        goal = [0.4, 1.8]
        box = { x = 2.0, y = 1.0, heading_deg = 90 }
        fish = [ { x = 2.8, y = 0.5, heading_deg = 135 }, { x = 1.2, y = 0.3, heading_deg = 0 } ]

    Positions must lie inside the tank; errors name the key.
    """
    known = {"name", "goal", "box", "fish"}
    for k in data:
        if k not in known:
            raise ConfigError(f"scenario.{k}", f"unknown key (known: {', '.join(sorted(known))})")
    for k in ("goal", "box", "fish"):
        if k not in data:
            raise ConfigError(f"scenario.{k}", "missing")
    goal = data["goal"]
    if not (isinstance(goal, list) and len(goal) == 2):
        raise ConfigError("scenario.goal", "must be [x, y]")
    gx, gy = (finite_number(v, f"scenario.goal[{i}]") for i, v in enumerate(goal))
    box = _pose(data["box"], "scenario.box")
    fish_data = data["fish"]
    if not (isinstance(fish_data, list) and len(fish_data) == 2):
        raise ConfigError("scenario.fish", "needs exactly two fish")
    fish = tuple(_pose(f, f"scenario.fish[{i}]") for i, f in enumerate(fish_data))
    label = data.get("name", name)
    if not isinstance(label, str):
        raise ConfigError("scenario.name", f"must be a string, got {label!r:.40}")
    scenario = Scenario(label, box, (gx, gy), fish)
    check_inside(scenario, config)
    return scenario


def check_inside(scenario: Scenario, config: Config) -> None:
    """The goal, the whole box and each fish's head lie inside ``config``'s tank.

    Raises:
        ConfigError: ``scenario.goal``/``scenario.box``/``scenario.fish[i]``: outside the
            tank.
    """
    t = config.tank

    def inside(x: float, y: float) -> bool:
        return 0.0 < x < t.length_m and 0.0 < y < t.width_m

    if not inside(*scenario.goal):
        raise ConfigError("scenario.goal", "outside the tank")
    corners = rectangle_corners(scenario.box, config.box.length_m, config.box.width_m)
    if not all(inside(*c) for c in corners):
        raise ConfigError("scenario.box", "box not inside the tank")
    for i, f in enumerate(scenario.fish):
        if not inside(f.x, f.y):
            raise ConfigError(f"scenario.fish[{i}]", "outside the tank")


def load_scenario(path: str | os.PathLike[str], config: Config) -> Scenario:
    """The scenario in a TOML file (:func:`scenario_from_dict`), named after the file
    unless it sets ``name``.

    Raises:
        ConfigError: the file is missing or malformed, or a key is unknown or bad.
    """
    p = Path(path)
    data = read_toml(p, "file", key="scenario")
    try:
        return scenario_from_dict(data, config, name=p.stem)
    except ConfigError as e:
        raise in_file(e, p) from None


def resolve(name: str, config: Config, seed: int = 0) -> Scenario:
    """``paper``, ``random`` (seeded) or the path of a TOML scenario file."""
    if name == "paper":
        scenario = paper()
        try:
            check_inside(scenario, config)
        except ConfigError as e:
            raise ConfigError(e.key, f"{e.message} (the paper's layout)") from None
        return scenario
    if name == "random":
        return random_scenario(np.random.default_rng(seed), config, name=f"random-{seed}")
    if name.endswith(".toml") or os.path.exists(name):
        return load_scenario(name, config)
    raise ConfigError("scenario", f"unknown scenario {name!r} (paper, random, or a .toml file)")
