"""``boxfish plan``: the controller's decision for one scenario, printed and drawn.

The decision is the one the console shows for the same scenario and seed before Start
(:func:`first_decision`): the controller sees the start through the simulator's camera
model, as it does in every run, not the layout's exact poses. (``plan`` used to decide
on the exact poses; the camera's noise on the box's heading, about a degree on the
paper's layout with seed 0, was why it printed theta 26.6 deg where the console showed
+25.3 deg.) The text says the heading seen beside the layout's.
"""

from __future__ import annotations

import argparse
import json
import math

from core.config import Config
from core.decision import Decision
from core.scenarios import resolve
from core.world import Observation, Scenario, Tracked

__all__ = [
    "decision_summary",
    "first_decision",
    "load_run_config",
    "run",
    "scenario_observation",
]


def scenario_observation(scenario: Scenario, time_s: float = 0.0) -> Observation:
    """A perfect observation of a scenario's starting layout."""
    return Observation(
        time_s=time_s,
        frame=0,
        box=Tracked(scenario.box),
        fish=tuple(Tracked(p) for p in scenario.fish),
        goal=scenario.goal,
    )


def first_decision(config: Config, scenario: Scenario, seed: int) -> tuple[Decision, Observation]:
    """The decision the console shows before Start, and the observation it is made on.

    What :class:`console.session.Session` does on a reset, with the same parts: the
    simulator built for ``seed`` (:func:`console.session.default_world_factory`), an
    episode reset to ``scenario`` with ``seed``, the world observed again, and the
    controller's preview of that observation.
    """
    from console.session import default_world_factory
    from trials.episode import Episode, default_controller

    world = default_world_factory("sim", config, seed)
    try:
        controller = default_controller(config)
        episode = Episode(world, controller, config, record_trace=False)
        episode.reset(scenario, seed)
        obs = episode.observe()
        return controller.preview(obs), obs
    finally:
        world.close()


def decision_summary(decision: Decision, config: Config) -> dict:
    """A JSON-ready summary of a decision (what `plan` prints)."""
    from hw.gears import to_gears  # the one gear mapping (edge of the core)

    def gears(cmd, index: int) -> list[int]:
        g = to_gears(cmd, config.fish_for(index))
        return [g.speed_gear, g.direction_gear, g.turn_mode]

    return {
        "time_s": decision.time_s,
        "theta_deg": round(math.degrees(decision.theta), 2),
        "WL": round(decision.WL, 4),
        "WR": round(decision.WR, 4),
        "assignment_cost": round(decision.assignment_cost, 4),
        "goal_reached": decision.goal_reached,
        "fish": [
            {
                "fish": f.index,
                "role": f.role.value,
                "situation": f.situation.value,
                "path_kind": f.path.kind if f.path is not None else None,
                "path_length_m": round(f.path.length, 4) if f.path is not None else None,
                "W": round(f.cost, 4),
                "speed_m_s": round(f.command.speed, 4),
                "turn_rate_rad_s": round(f.command.turn_rate, 4),
                "gears": gears(f.command, f.index),
                "behaviour": f.behaviour,
            }
            for f in decision.fish
        ],
    }


def load_run_config(args: argparse.Namespace) -> Config:
    """The config for a command: --config file, then --preset's fuzzy tuning."""
    from core.presets import load_run_config as load

    return load(
        getattr(args, "config", None),
        getattr(args, "preset", None),
        getattr(args, "method", None) or "defaults",
    )


def run(args: argparse.Namespace) -> int:
    config = load_run_config(args)
    scenario = resolve(args.scenario, config, args.seed)
    decision, obs = first_decision(config, scenario, args.seed)
    summary = decision_summary(decision, config)
    summary["scenario"] = scenario.name
    seen = obs.box.pose if obs.box is not None else None
    summary["box_heading_seen_deg"] = (
        round(math.degrees(seen.heading), 2) if seen is not None else None
    )
    if args.png:
        from trials.plot import plot_decision

        fish = tuple(f.pose if f is not None else None for f in obs.fish)
        plot_decision(decision, fish, config, args.png)
        summary["png"] = args.png
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    heading = f"heading {math.degrees(scenario.box.heading):.0f} deg"
    if seen is not None:
        heading += f" (seen {math.degrees(seen.heading):.1f})"
    print(
        f"scenario {scenario.name} (seed {args.seed}): box at ({scenario.box.x:.2f}, "
        f"{scenario.box.y:.2f}) m, {heading}; goal ({scenario.goal[0]:.2f}, "
        f"{scenario.goal[1]:.2f}) m; theta {summary['theta_deg']:+.1f} deg as the console "
        "shows it"
    )
    print(
        f"roles by eq. (3): WL = {decision.WL:.3f} m, WR = {decision.WR:.3f} m, "
        f"F = {decision.assignment_cost:.3f}"
    )
    for f in summary["fish"]:
        length = f"{f['path_length_m']:.3f} m ({f['path_kind']})" if f["path_length_m"] else "-"
        print(
            f"  fish {f['fish']}: role {f['role']:<5}  situation {f['situation']:<4}"
            f"  path {length:<16}"
            f"  speed {f['speed_m_s'] * 1000:5.1f} mm/s  turn {f['turn_rate_rad_s']:+.3f} rad/s"
            f"  gears {tuple(f['gears'])}"
        )
    if args.png:
        print(f"top view written to {args.png}")
    return 0
