"""The executor benchmark runs and reports (its figures are in docs/performance.md)."""

from __future__ import annotations

import pytest

from core.config import Config
from trials.executor_bench import bench_executors

pytestmark = pytest.mark.slow


def test_the_executor_benchmark_runs_both_sides_and_reports() -> None:
    out = bench_executors(Config(), trials=2, rounds=1, workers=1)
    assert out["trials"] == 2 and out["rounds"] == 1
    assert len(out["local_pool_s"]) == len(out["dask_s"]) == 1
    assert out["local_pool_median_s"] > 0 and out["dask_median_s"] > 0
    assert out["dask_over_local"] is not None
    # the same seeds give the same trials on either executor
    assert out["same_results"] is True
