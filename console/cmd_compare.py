"""``boxfish compare BASE.json NEW.json``: two batches on the same seeds, paired.

Each file is the output of ``boxfish batch --json`` (with or without ``--diagnose``).
The comparison is :func:`trials.ablation.compare`, seed by seed: successes with Wilson
intervals, the trials only one side won and the exact McNemar p-value, which side was
faster on the trials both won, and medians and p90s; with ``--diagnose`` on both sides
also the failure modes side by side. Bad input is one line naming the file.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from trials.ablation import compare
from trials.modes import MODES

__all__ = ["load_batch", "paired", "run"]


class BatchFileError(ValueError):
    """A file that is not a ``boxfish batch --json`` output."""


def load_batch(path: str) -> dict[str, Any]:
    """Read a batch JSON; BatchFileError names the file and what is wrong."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise BatchFileError(f"{path}: cannot read it ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise BatchFileError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except RecursionError:
        raise BatchFileError(f"{path}: not JSON (nested too deep)") from None
    except json.JSONDecodeError as e:
        raise BatchFileError(f"{path}: not JSON (line {e.lineno}: {e.msg})") from None
    trials = data.get("per_trial") if isinstance(data, dict) else None
    if not isinstance(trials, list) or not trials:
        raise BatchFileError(f"{path}: no 'per_trial' list (is it `boxfish batch --json`?)")
    for k, t in enumerate(trials):
        if not (isinstance(t, dict) and {"seed", "success", "time_s"} <= t.keys()):
            raise BatchFileError(f"{path}: per_trial[{k}] lacks seed, success or time_s")
    return data


def _p90(times: list[float]) -> float | None:
    """The 90th percentile as :class:`trials.results.BatchResult` reports it."""
    return float(np.percentile(times, 90.0)) if times else None


def paired(base: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """The paired comparison of two loaded batches (:func:`trials.ablation.compare`,
    with ``defaults`` = ``base``), the p90 of each, and the failure modes of each
    when both ran with ``--diagnose``.

    Raises:
        BatchFileError: the two batches are not on the same seeds.
    """

    def results(d: dict[str, Any]) -> list[SimpleNamespace]:
        return [
            SimpleNamespace(**{k: t[k] for k in ("seed", "success", "time_s")})
            for t in d["per_trial"]
        ]

    a, b = results(base), results(new)
    if [r.seed for r in a] != [r.seed for r in b]:
        raise BatchFileError(
            f"the two batches are on different seeds ({a[0].seed}.. x{len(a)} and "
            f"{b[0].seed}.. x{len(b)}): a paired comparison needs the same ones"
        )
    out = compare(a, b)  # type: ignore[arg-type]
    base_times = [r.time_s for r in a if r.success]
    out["base"] = {
        "successes": sum(r.success for r in a),
        "success_rate": sum(r.success for r in a) / len(a),
        "median_time_s": statistics.median(base_times) if base_times else None,
        "p90_time_s": _p90(base_times),
    }
    out["p90_time_s"] = _p90([r.time_s for r in b if r.success])
    modes = [d.get("diagnostics", {}).get("modes") for d in (base, new)]
    if all(m is not None for m in modes):
        out["modes"] = {
            kind: {m: [modes[0][kind][m]["count"], modes[1][kind][m]["count"]] for m in MODES}
            for kind in ("failed", "slow")
        }
    return out


def _fmt(x: float | None, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def run(args: argparse.Namespace) -> int:
    try:
        base, new = load_batch(args.base), load_batch(args.new)
        out = paired(base, new)
    except BatchFileError as e:
        print(f"boxfish: compare: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    n, b = out["trials"], out["base"]
    lo, hi = out["success_ci"]
    print(f"{n} paired trials from seed {new['per_trial'][0]['seed']}")
    print(
        f"  success   base {b['successes']}/{n} ({b['success_rate']:.1%})   "
        f"new {out['successes']}/{n} ({out['success_rate']:.1%}, 95% {lo:.1%} - {hi:.1%})"
    )
    print(
        f"  only base won {out['only_defaults']}, only new won {out['only_variant']}: "
        f"McNemar p = {out['p_success']:.3g}"
    )
    print(
        f"  time [s]  base median {_fmt(b['median_time_s'])} p90 {_fmt(b['p90_time_s'])}   "
        f"new median {_fmt(out['median_time_s'])} p90 {_fmt(out['p90_time_s'])}"
    )
    print(
        f"  both won {out['both_succeeded']}: new faster on {out['variant_faster']}, base on "
        f"{out['defaults_faster']} (p = {out['p_time']:.3g}), median change "
        f"{_fmt(out['median_time_change_s'], '+.1f')} s"
    )
    if "modes" in out:
        print("  failure modes (base -> new)   failed      slow")
        for m in MODES:
            f, s = out["modes"]["failed"][m], out["modes"]["slow"][m]
            if any(f) or any(s):
                print(f"    {m:<13} {f[0]:>12} -> {f[1]:<4} {s[0]:>4} -> {s[1]}")
    return 0
