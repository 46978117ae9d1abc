"""``boxfish plan``: the controller's decision for one scenario, printed and drawn."""

from __future__ import annotations

import argparse
import json
import math

from core.config import Config
from core.controller import Controller
from core.decision import Decision
from core.scenarios import resolve
from core.world import Observation, Scenario, Tracked


def scenario_observation(scenario: Scenario, time_s: float = 0.0) -> Observation:
    """A perfect observation of a scenario's starting layout."""
    return Observation(
        time_s=time_s,
        frame=0,
        box=Tracked(scenario.box),
        fish=tuple(Tracked(p) for p in scenario.fish),
        goal=scenario.goal,
    )


def decision_summary(decision: Decision, config: Config) -> dict:
    """A JSON-ready summary of a decision (what `plan` prints)."""
    from hw.gears import to_gears  # the one gear mapping (edge of the core)

    def gears(cmd) -> list[int]:
        g = to_gears(cmd, config.fish)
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
                "gears": gears(f.command),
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
    controller = Controller(config)
    decision = controller.step(scenario_observation(scenario))
    summary = decision_summary(decision, config)
    summary["scenario"] = scenario.name
    if args.png:
        from trials.plot import plot_decision

        plot_decision(decision, scenario.fish, config, args.png)
        summary["png"] = args.png
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"scenario {scenario.name}: box at ({scenario.box.x:.2f}, {scenario.box.y:.2f}) m, "
        f"heading {math.degrees(scenario.box.heading):.0f} deg; goal ({scenario.goal[0]:.2f}, "
        f"{scenario.goal[1]:.2f}) m; theta {summary['theta_deg']:.1f} deg"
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
