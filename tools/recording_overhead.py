"""What recording costs the session thread: its step times with recording on and off.

Runs the console's session (no browser) on the simulator at full speed, the same
seeded layouts with recording off and on, one after the other in each round (so a
busy machine weighs on both alike), and prints the median and 99th percentile of the
session thread's step times (:meth:`console.session.Session.tick_times_ms`: one
display step of the run, the controller's tick with it when one falls due) and the
ratio on / off.

    python tools/recording_overhead.py [--rounds 3] [--layouts 4] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from console.commands import Reset, SetSpeed, Start
from console.recorder import RunsFolder
from console.session import Session
from console.snapshot import RunState, Speed
from core.config import Config

_END = (RunState.SUCCESS, RunState.TIMEOUT)


def run_one(config: Config, seed: int, runs: RunsFolder | None) -> tuple[list[float], int]:
    """One random layout to its end; the session thread's step times [ms] and the
    records it wrote (0 when not recording)."""
    s = Session(config, scenario="random", seed=seed, runs=runs)
    s.start()
    try:
        s.wait_for(lambda x: x.decision is not None, 60.0)
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Reset("random", seed))
        s.submit(Start())
        s.wait_for(lambda x: x.state in _END, 600.0)
        snap = s.flush(60.0)
        while runs is not None and not (snap.recording is not None and snap.recording.closed):
            snap = s.flush(60.0)  # each flush publishes the recorder's state anew
        written = snap.recording.written if snap.recording is not None else 0
        return s.tick_times_ms(), written
    finally:
        s.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--rounds", type=int, default=3, help="rounds of off/on (default 3)")
    p.add_argument("--layouts", type=int, default=4, help="random layouts per round (4)")
    p.add_argument("--seed", type=int, default=0, help="first layout's seed (0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.layouts < 1:
        p.error("--rounds and --layouts must be at least 1")
    config = Config.default()
    off: list[float] = []
    on: list[float] = []
    records = 0
    with tempfile.TemporaryDirectory(prefix="boxfish-overhead-") as tmp:
        runs = RunsFolder(Path(tmp) / "runs", keep=1000, max_mb=1e5)
        for _ in range(args.rounds):
            for k in range(args.layouts):
                seed = args.seed + k
                off.extend(run_one(config, seed, None)[0])
                times, written = run_one(config, seed, runs)
                on.extend(times)
                records += written
    a, b = np.asarray(off), np.asarray(on)
    out = {
        "steps_off": int(a.size),
        "steps_on": int(b.size),
        "records_written": records,
        "median_ms_off": round(float(np.median(a)), 4),
        "median_ms_on": round(float(np.median(b)), 4),
        "p99_ms_off": round(float(np.percentile(a, 99)), 4),
        "p99_ms_on": round(float(np.percentile(b, 99)), 4),
    }
    out["median_ratio_on_off"] = round(out["median_ms_on"] / out["median_ms_off"], 3)
    out["p99_ratio_on_off"] = round(out["p99_ms_on"] / out["p99_ms_off"], 3)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
