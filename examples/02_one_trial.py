"""02 — one simulated trial of the paper's scenario, its metrics and its top view.

:func:`trials.episode.run_trial` builds the built-in simulator
(:class:`hw.sim.world.SimWorld`: pymunk bodies, fish that glide and cannot swim
backwards, waves, a noisy and late camera), resets it from the scenario with a seed and
runs the controller in simulated time, as fast as the machine allows, until the box's
true centre is within ``cca.goal_radius_m`` of the goal or ``episode.time_limit_s``
has passed. The same seed gives the same trial, bit for bit.

Run (from the repository root)::

    python examples/02_one_trial.py [OUT_DIR]

OUT_DIR (default: a new temporary directory) receives ``02_trial.json`` (the metrics)
and ``02_trial.png`` (the top view).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from core.config import Config
from core.scenarios import paper
from trials.episode import run_trial
from trials.plot import plot_trial


def main() -> None:
    parser = argparse.ArgumentParser(
        description="One simulated trial of the paper's scenario, its metrics and its top view."
    )
    parser.add_argument("out_dir", nargs="?", help="where to write the files (default: a temp dir)")
    out = Path(parser.parse_args().out_dir or tempfile.mkdtemp(prefix="boxfish-02-"))
    out.mkdir(parents=True, exist_ok=True)

    config = Config.default()
    # seed: the world's random generator (camera noise, currents, wakes); the layout is
    # the paper's whatever the seed. record_trace keeps the poses for the plot.
    result = run_trial(config, paper(), seed=0, record_trace=True)

    # The metrics, exactly the keys of `boxfish trial --json`. realtime_factor is the
    # one value that depends on the machine (simulated seconds per wall-clock second).
    metrics = result.to_json()
    print(json.dumps(metrics, indent=2))
    saved = out / "02_trial.json"
    saved.write_text(json.dumps(metrics, indent=2) + "\n")

    # Compute, then plot: the box's and the fish's paths from the recorded trace.
    png = plot_trial(result, out / "02_trial.png")
    outcome = "success" if result.success else "no success"
    print(f"{outcome} in {result.time_s:.1f} s of simulated time; wrote {saved} and {png}")


if __name__ == "__main__":
    main()
