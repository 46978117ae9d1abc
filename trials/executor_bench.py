"""The executor benchmark: one batch on local worker processes and on a local Dask
cluster, side by side (``boxfish bench --executors``).

A Dask cluster of ``workers`` worker processes (one thread each) is started once on
loopback, as a lab's cluster would already be running; then each round runs the same
batch on a fresh local process pool and through a fresh connection to the cluster,
alternating, so both see the same machine. Reported: each side's wall times, their
medians and the ratio Dask / local, and whether both gave the same trials.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from core.config import Config
from trials.batch import run_batch
from trials.executor import TrialPool

__all__ = ["bench_executors"]


def bench_executors(
    config: Config, *, trials: int = 200, rounds: int = 3, workers: int = 2, seed: int = 0
) -> dict[str, Any]:
    """Time ``trials`` random trials per round on each executor (module docstring)."""
    from distributed import LocalCluster

    local_s: list[float] = []
    dask_s: list[float] = []
    same = True
    make: Any = LocalCluster  # its stubs make the context manager a coroutine
    with make(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never the default 8787 someone else uses
        host="127.0.0.1",
    ) as cluster:
        for _ in range(rounds):
            t0 = time.perf_counter()
            with TrialPool(workers) as pool:
                a = run_batch(config, trials, seed=seed, pool=pool)
            local_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            with TrialPool(scheduler=cluster.scheduler_address) as pool:
                b = run_batch(config, trials, seed=seed, pool=pool)
            dask_s.append(time.perf_counter() - t0)
            same = same and a.results == b.results
    lm, dm = statistics.median(local_s), statistics.median(dask_s)
    return {
        "trials": trials,
        "rounds": rounds,
        "workers": workers,
        "local_pool_s": [round(x, 2) for x in local_s],
        "dask_s": [round(x, 2) for x in dask_s],
        "local_pool_median_s": round(lm, 2),
        "dask_median_s": round(dm, 2),
        "dask_over_local": round(dm / lm, 3) if lm > 0 else None,
        "same_results": same,
    }
