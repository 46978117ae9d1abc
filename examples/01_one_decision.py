"""01 — one decision of the controller, printed and drawn.

The controller is a pure function of what the camera sees (plus a little memory kept
between ticks): give it one :class:`core.world.Observation` and it returns one
:class:`core.decision.Decision` holding everything it worked out — the task regions,
each fish's role (eq. (3)), situation (the decision tree), planned path and command.

Here the observation is a perfect one of the paper's scenario (Fig. 11: the goal in
the top-left corner). Nothing moves: no world, no simulator.

Run (from the repository root)::

    python examples/01_one_decision.py [OUT_DIR]

OUT_DIR (default: a new temporary directory) receives ``01_decision.png``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

from core.config import Config
from core.controller import Controller
from core.scenarios import paper
from core.world import Observation, Tracked
from trials.plot import plot_decision


def main() -> None:
    parser = argparse.ArgumentParser(
        description="One decision of the controller, printed and drawn."
    )
    parser.add_argument("out_dir", nargs="?", help="where to write the PNG (default: a temp dir)")
    out = Path(parser.parse_args().out_dir or tempfile.mkdtemp(prefix="boxfish-01-"))

    # The project's configuration (Config.paper() would give the paper's method alone).
    config = Config.default()
    scenario = paper()  # box, goal and the two fish's head poses, SI units, tank frame

    # What the camera would report: each object's pose with full confidence.
    obs = Observation(
        time_s=0.0,
        frame=0,
        box=Tracked(scenario.box),
        fish=tuple(Tracked(pose) for pose in scenario.fish),
        goal=scenario.goal,
    )

    controller = Controller(config)
    decision = controller.step(obs)  # one tick: roles, situations, paths, commands

    print(f"theta (box heading - goal bearing) = {math.degrees(decision.theta):.1f} deg")
    print(
        f"eq. (3): WL = {decision.WL:.3f} m, WR = {decision.WR:.3f} m, "
        f"F = {decision.assignment_cost:.3f}"
    )
    for fd in decision.fish:
        path = f"{fd.path.kind} path of {fd.path.length:.3f} m" if fd.path else "no path"
        print(
            f"fish {fd.index}: role {fd.role.value:<5} situation {fd.situation.value:<4} "
            f"{path}; command {fd.command.speed * 1000:.0f} mm/s, "
            f"{fd.command.turn_rate:+.3f} rad/s ({fd.behaviour})"
        )
    for trace in decision.fuzzy:  # the fuzzy controllers evaluated this tick
        outputs = ", ".join(f"{k} = {v * 1000:.0f} mm/s" for k, v in trace.outputs.items())
        print(f"fuzzy {trace.controller}: {outputs}")

    # Compute, then plot: the plotter only draws what the decision already holds.
    png = plot_decision(decision, scenario.fish, config, out / "01_decision.png")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
