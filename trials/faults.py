"""What a batch with random faults reports: the watchdog's promise and the cost of faults.

:func:`fault_figures` reads the per-fault objects of each trial
(:meth:`hw.faults.FaultyWorld.report`) and pairs the trials with faults against the same
seeds without them (:func:`trials.ablation.compare`, McNemar).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from trials.results import TrialResult

__all__ = ["fault_figures"]


def _spread(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "median": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"n": len(values), "median": float(np.median(a)), "max": float(a.max())}


def fault_figures(
    with_faults: Sequence[TrialResult], without: Sequence[TrialResult], watchdog_s: float
) -> dict[str, Any]:
    """The fault batch's figures.

    Args:
        with_faults: the trials with faults injected.
        without: the same seeds, in the same order, without faults.
        watchdog_s: the promise [s] (``radio.watchdog_s``).

    Returns:
        A JSON-ready dict: ``trials``, ``faults`` (how many), ``by_kind``, ``blinding``
        (how many of the faults blinded the controller), ``violations`` (commands to move
        a fish more than ``watchdog_s`` after a blinding fault began, while it lasted:
        the promise is 0), ``trials_with_violations``, ``undetected_blinding`` (blinding
        faults the guard never stopped for, though they lasted past ``watchdog_s``),
        ``detected_after_s`` and ``stopped_after_s`` (median and max of the time from a
        fault's start [s]), ``recovered`` / ``not_recovered`` (faults that cleared before
        the run ended), ``success_rate_with_faults``, ``success_rate_without_faults`` and
        ``paired`` (:func:`trials.ablation.compare`: the faults as the variant).
    """
    from trials.ablation import compare

    faults = [f for r in with_faults for f in r.faults]
    by_kind = Counter(f["kind"] for f in faults)
    blind = [f for f in faults if f["blinding"]]
    detected = [f["detected_s"] - f["start_s"] for f in blind if f["detected_s"] is not None]
    stopped = [f["stopped_s"] - f["start_s"] for f in blind if f["stopped_s"] is not None]
    undetected = sum(
        1
        for f in blind
        if f["detected_s"] is None and f["duration_s"] > watchdog_s and f["recovered"] is not None
    )
    paired = compare(list(without), list(with_faults))
    n = len(with_faults)
    return {
        "watchdog_s": watchdog_s,
        "trials": n,
        "faults": len(faults),
        "by_kind": dict(sorted(by_kind.items())),
        "blinding": len(blind),
        "violations": sum(f["violations"] for f in faults),
        "trials_with_violations": sum(
            1 for r in with_faults if any(f["violations"] for f in r.faults)
        ),
        "undetected_blinding": undetected,
        "detected_after_s": _spread(detected),
        "stopped_after_s": _spread(stopped),
        "recovered": sum(1 for f in faults if f["recovered"] is True),
        "not_recovered": sum(1 for f in faults if f["recovered"] is False),
        "success_rate_with_faults": sum(r.success for r in with_faults) / n if n else 0.0,
        "success_rate_without_faults": sum(r.success for r in without) / n if n else 0.0,
        "paired": paired,
    }
