"""How tightly a pushed box's centre turns: the measurement behind the face penalty the record judged (and removed).

Two fish start at the attacking points of a box in open water, and push it as B_SYN
does at the push controller's largest speed difference (the outer fish at ``speed``,
the inner one at the S set's 0.01 m/s, theta in the PB set); the simulator runs with
its noise, disturbance and wakes as in every trial. The centre's path radius is
L^2 / (2 y) from its lateral displacement y after L = 0.4 m of travel.

    PYTHONPATH=. python docs/experiments/2026-12-22-face-and-hold/turn_radius.py
"""

from __future__ import annotations

import dataclasses
import math
import statistics

from core import behaviours
from core.config import Config
from core.geometry import Pose
from core.regions import task_regions
from core.world import Scenario
from hw.sim.world import SimWorld

TRAVEL_M = 0.4


def radius(config: Config, speed: float, seed: int, aim: float | None = None) -> float:
    if aim is not None:
        config = dataclasses.replace(
            config, control=dataclasses.replace(config.control, push_angle_gain=aim)
        )
    box = Pose(1.6, 1.1, 0.0)
    regions = task_regions(box, config)
    fish = tuple(Pose(s.point.x, s.point.y, 0.0) for s in (regions.left, regions.right))
    world = SimWorld(config, seed=seed)
    world.reset(Scenario("turn radius", box, (3.0, 0.3), fish), seed=seed)
    theta = 0.9  # the goal to the right, in the PB set: the left fish pushes fastest
    dt = 1.0 / config.control.rate_hz
    try:
        while world.time_s < 30.0:
            truth = world.truth()
            b = truth.box
            r = task_regions(b, config)
            f = truth.fish_poses
            world.act(
                [
                    behaviours.push(f[0], r.left, b, speed, config, 0.0, theta),
                    behaviours.push(f[1], r.right, b, 0.01, config, 0.0, theta),
                ]
            )
            world.advance(dt)
            b = world.truth().box
            travel = math.hypot(b.x - box.x, b.y - box.y)
            if travel >= TRAVEL_M:
                lateral = -(b.y - box.y)  # to the right of the start heading
                return travel**2 / (2.0 * lateral)
    finally:
        world.close()
    return math.inf


def main() -> None:
    config = Config.default()
    for speed in (0.08, 0.12, 0.16):
        rs = [radius(config, speed, seed) for seed in range(10)]
        print(
            f"outer fish at {speed:.2f} m/s: centre radius median {statistics.median(rs):.3f} m "
            f"(min {min(rs):.3f}, max {max(rs):.3f}, 10 seeds)"
        )
    rs = [radius(config, 0.08, seed, aim=0.0) for seed in range(10)]
    print(f"outer fish at 0.08 m/s, no aim (push_angle_gain 0): median {statistics.median(rs):.3f} m")


if __name__ == "__main__":
    main()
