"""The recovery experiment of docs/experiments/2026-12-22-fish-fit.md.

Two logs made as tests/trials/test_fit.py makes them (its GearSequence through
trials.episode.Episode, 8 x 6 m tank, fish unlike the defaults and each other: truth.toml
here, noisy camera), fitted with trials.fit from the logs and the default model alone,
replayed open-loop; prints the JSON the note quotes.

    PYTHONPATH=. .venv/bin/python docs/experiments/2026-12-22-fish-fit/recovery.py OUT_DIR
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests" / "trials"))

import test_fit as T  # noqa: E402  (the tests' gear sequence: one copy)

from core.config import Config  # noqa: E402
from hw.sim.world import SimWorld  # noqa: E402
from trials.fit import fit_logs, validate  # noqa: E402
from trials.log import read_log  # noqa: E402


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    start = T.big_tank(Config())
    true = T.true_config(start)
    t0 = time.perf_counter()
    logs = [
        T.swim(SimWorld(true, seed=10 + i), true, i, T.full_plan(), out / f"fish{i}.jsonl", 10 + i)
        for i in (0, 1)
    ]
    t1 = time.perf_counter()
    result = fit_logs(logs, base=start)
    t2 = time.perf_counter()
    check = validate(logs, result.config(start), start)
    t3 = time.perf_counter()
    rows = {}
    for f in result.fish:
        m, s = true.fish_for(f.index), start.fish_for(f.index)
        u = f.uncertainty
        rows[str(f.index)] = {
            "speed": [
                {
                    "gear": g,
                    "true": m.speed_table_mm_s[g],
                    "fitted": f.speed_table_mm_s[g],
                    "se": u["speed_table_mm_s"][g],
                    "start": s.speed_table_mm_s[g],
                }
                for g in range(16)
            ],
            "turn": [
                {
                    "gear": g,
                    "true": m.turn_table_rad_s[g],
                    "fitted": f.turn_table_rad_s[g],
                    "se": u["turn_table_rad_s"][g],
                    "start": s.turn_table_rad_s[g],
                }
                for g in range(15)
            ],
            "scalars": {
                k: {
                    "true": getattr(m, k),
                    "fitted": getattr(f, k),
                    "se": u[k],
                    "start": getattr(s, k),
                }
                for k in ("sharp_turn_factor", "speed_tau_s", "turn_tau_s")
            },
        }
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    doc = {
        "commit": commit,
        "seconds": {"logs": t1 - t0, "fit": t2 - t1, "validate": t3 - t2},
        "log_s": [round(float(read_log(p).ticks[-1].time_s), 1) for p in logs],
        "recovery": rows,
        "fit": result.to_json(),
        "validation": check.to_json(),
    }
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
