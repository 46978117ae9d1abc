"""04 — a small batch, its success rate with a Wilson interval, and a paired comparison.

:func:`trials.batch.run_batch` runs trial ``i`` on the ``random`` layout drawn with
seed ``seed + i``, in a simulator seeded ``seed + i``, in worker processes; the
results do not depend on how many workers ran them. Running two configurations on the
*same* seeds pairs the trials: layout by layout, only the pairs where exactly one of
them succeeded say anything about which is better, and McNemar's exact test
(:func:`trials.stats.mcnemar_exact`) asks how likely that split is if both were
equally good.

The comparison here is the project's defaults (``Config.default()``) against the
paper's own method (``Config.paper()``: every key that goes beyond the paper at its
paper value, see ``docs/deviations.md``). It is a demonstration, not a measurement:
six layouts and a 60 s time limit (``episode.time_limit_s`` is 180 s) keep it to
seconds, and with n discordant pairs no p-value can go below 2 / 2**n. Real
comparisons run hundreds of seeds never used to choose anything (``boxfish ablate``).

Run (from the repository root)::

    python examples/04_batch_statistics.py [OUT_DIR]

OUT_DIR (default: a new temporary directory) receives ``04_batch.json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from core.config import Config
from trials.batch import run_batch
from trials.results import TrialResult
from trials.stats import mcnemar_exact, wilson_interval

TRIALS = 6
SEED = 0
TIME_LIMIT_S = 60.0


def main() -> None:
    parser = argparse.ArgumentParser(
        description="A small batch: success rates, Wilson intervals, a paired comparison."
    )
    parser.add_argument("out_dir", nargs="?", help="where to write the JSON (default: a temp dir)")
    out = Path(parser.parse_args().out_dir or tempfile.mkdtemp(prefix="boxfish-04-"))
    out.mkdir(parents=True, exist_ok=True)

    configs = {"defaults": Config.default(), "paper": Config.paper()}
    batches = {}
    for name, config in configs.items():
        # workers=None: one worker process per CPU
        batch = run_batch(config, TRIALS, seed=SEED, workers=None, time_limit_s=TIME_LIMIT_S)
        batches[name] = batch
        wins = sum(r.success for r in batch.results)
        lo, hi = wilson_interval(wins, batch.trials)  # = batch.success_ci
        print(
            f"{name:>8}: {wins}/{batch.trials} succeeded, rate {batch.success_rate:.2f}, "
            f"95 % Wilson interval [{lo:.2f}, {hi:.2f}]"
        )

    # Pair the trials seed by seed: run_batch returns them in seed order, so pair i is
    # the same layout (and the same world seed) under both configurations.
    pairs = list(zip(batches["defaults"].results, batches["paper"].results, strict=True))
    if any(ra.seed != rb.seed for ra, rb in pairs):
        raise RuntimeError("not a paired comparison: the seeds differ")

    def shown(r: TrialResult) -> str:
        return f"{r.time_s:.1f} s" if r.success else "-"

    print("seed  defaults  paper   (time to the goal)")
    for ra, rb in pairs:
        print(f"{ra.seed:>4}  {shown(ra):>8}  {shown(rb):>6}")
    only_a = sum(1 for ra, rb in pairs if ra.success and not rb.success)
    only_b = sum(1 for ra, rb in pairs if rb.success and not ra.success)
    p = mcnemar_exact(only_a, only_b)
    print(f"discordant pairs: only defaults {only_a}, only paper {only_b}; McNemar p = {p:.3f}")

    report = {
        "trials": TRIALS,
        "seed": SEED,
        "time_limit_s": TIME_LIMIT_S,
        "batches": {name: batch.to_json() for name, batch in batches.items()},
        "mcnemar": {"only_defaults": only_a, "only_paper": only_b, "p": p},
    }
    path = out / "04_batch.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
