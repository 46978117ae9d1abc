"""Many seeded episodes at once, in worker processes, aggregated.

Trial ``i`` of a batch from seed ``S`` is the ``random`` scenario drawn with seed
``S + i`` in a world seeded ``S + i``, run by :func:`trials.episode.run_trial`: the
results do not depend on how many workers ran them (only the wall time and the
real-time factors do). :func:`run_trials` is the seam every many-trial job goes
through — a batch, the workbench's Evaluate, an ablation, a tuning run — so that they
share one definition of a trial and one executor (:class:`trials.executor.TrialPool`:
local worker processes or a Dask cluster).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from core.config import Config
from core.scenarios import resolve
from core.world import ControllerFactory
from hw.faults import Fault, random_faults
from trials.episode import run_trial
from trials.executor import TrialPool
from trials.results import BatchResult, TrialResult

__all__ = ["TrialTask", "run_batch", "run_task", "run_trials"]

Progress = Callable[[int, int, TrialResult], None]
"""Called after each finished trial with ``(done, total, result)``."""


@dataclass(frozen=True)
class TrialTask:
    """One random-layout trial to run: the configuration, the seed of the layout and
    of the world, and how to run it (picklable: it crosses to worker processes)."""

    config: Config
    seed: int
    time_limit_s: float | None = None
    controller_factory: ControllerFactory | None = None
    diagnose: bool = False
    faults: tuple[Fault, ...] = ()


def run_task(task: TrialTask) -> TrialResult:
    """Run one task (module level, so worker processes can run it)."""
    scenario = resolve("random", task.config, task.seed)
    return run_trial(
        task.config,
        scenario,
        seed=task.seed,
        time_limit_s=task.time_limit_s,
        controller_factory=task.controller_factory,
        record_trace=False,
        diagnose=task.diagnose,
        faults=task.faults,
    )


def run_trials(
    tasks: Sequence[TrialTask],
    *,
    workers: int | None = None,
    progress: Progress | None = None,
    pool: TrialPool | None = None,
) -> list[TrialResult]:
    """Run every task; the results in task order.

    Args:
        tasks: what to run.
        workers: local worker processes when no ``pool`` is given; None = one per CPU;
            1 or less runs here, in order.
        progress: called after each finished trial (in the calling thread).
        pool: where to run them (:class:`trials.executor.TrialPool`: local processes
            or a Dask cluster); default a local pool of ``workers`` for this call.
    """
    if pool is not None:
        return pool.run(tasks, progress)
    n = (os.cpu_count() or 1) if workers is None else workers
    with TrialPool(min(n, max(1, len(tasks)))) as own:
        return own.run(tasks, progress)


def run_batch(
    config: Config,
    trials: int,
    seed: int = 0,
    workers: int | None = None,
    progress: Progress | None = None,
    *,
    time_limit_s: float | None = None,
    controller_factory: ControllerFactory | None = None,
    diagnose: bool = False,
    pool: TrialPool | None = None,
    inject_faults: bool = False,
) -> BatchResult:
    """Run ``trials`` random trials from ``seed`` and aggregate them.

    Args:
        config: the configuration.
        trials: number of trials (>= 1).
        seed: first seed.
        workers: worker processes; None = one per CPU; 1 or less runs serially here.
        progress: called after each finished trial with ``(done, total, result)``.
        time_limit_s: per-trial time limit [s]; default ``config.episode.time_limit_s``.
        controller_factory: as in :func:`trials.episode.run_trial`; must be picklable.
        diagnose: as in :func:`trials.episode.run_trial` (each result's ``diagnostics``).
        pool: where to run them (:func:`run_trials`).
        inject_faults: inject :func:`hw.faults.random_faults` (drawn from each trial's
            seed) into every trial, and run the same seeds without them too: the result's
            ``faults`` (:func:`trials.faults.fault_figures`) compares the two, paired.

    Raises:
        ValueError: ``trials`` < 1.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    wall0 = time.perf_counter()
    tasks = [
        TrialTask(config, seed + i, time_limit_s, controller_factory, diagnose)
        for i in range(trials)
    ]
    if not inject_faults:
        results = run_trials(tasks, workers=workers, progress=progress, pool=pool)
        return BatchResult.aggregate(seed, results, time.perf_counter() - wall0)
    from trials.faults import fault_figures

    limit = config.episode.time_limit_s if time_limit_s is None else time_limit_s
    faulty = [
        dataclasses.replace(t, faults=random_faults(t.seed, horizon_s=min(60.0, 0.8 * limit)))
        for t in tasks
    ]
    done = run_trials([*faulty, *tasks], workers=workers, progress=progress, pool=pool)
    with_faults, without = done[:trials], done[trials:]
    figures = fault_figures(with_faults, without, config.radio.watchdog_s)
    return dataclasses.replace(
        BatchResult.aggregate(seed, with_faults, time.perf_counter() - wall0), faults=figures
    )
