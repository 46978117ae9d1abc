"""The Fuzzy tab's Auto-tune: a :class:`trials.tune.Search` run from the console.

No viser here (the folder is built by :mod:`console.workbench`) and no tuning logic
either: the search, its space and its held-out validation are :mod:`trials.tune` and
:mod:`trials.space`, the trials run on a :class:`trials.executor.TrialPool` whose
worker processes run at a lower priority (``nice``) than the console, like Evaluate,
so the live trial keeps its pace. :class:`AutoTuner` drives one search at a time from
a daemon thread and publishes a frozen :class:`TuneStatus` the render thread draws.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.config import Config, FuzzyConfig

__all__ = ["AutoTuner", "TuneStatus"]

logger = logging.getLogger(__name__)

PoolFactory = Callable[[], Any]
"""Makes the :class:`trials.executor.TrialPool` a search runs on."""


@dataclass(frozen=True)
class TuneStatus:
    """Where the console's search is (published by :class:`AutoTuner`).

    Attributes:
        running: a search or a validation is under way.
        phase: ``search``, ``held-out`` or ``""``.
        done, total: trials finished of those planned in this phase.
        scores: (candidate index, score) of every candidate; index 0 is the baseline.
        baseline, best: :class:`trials.tune.Candidate` (None before they are known).
        best_fuzzy: the best candidate's fuzzy tuning.
        best_control: the control keys it changed.
        sets_png: the best candidate's sets over the baseline's (PNG bytes).
        holdout: the last :class:`trials.tune.Holdout`, for ``holdout_of``.
        holdout_of: the candidate number it validated.
        space: the space searched; study: its folder.
        message, error: what happened last.
        serial: increases with every published status.
    """

    running: bool = False
    phase: str = ""
    done: int = 0
    total: int = 0
    scores: tuple[tuple[int, float], ...] = ()
    baseline: Any = None
    best: Any = None
    best_fuzzy: FuzzyConfig | None = None
    best_control: dict[str, Any] = field(default_factory=dict)
    sets_png: bytes | None = None
    holdout: Any = None
    holdout_of: int | None = None
    space: str = ""
    study: str = ""
    budget: int = 0
    message: str = ""
    error: str | None = None
    serial: int = 0

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 0.0


class AutoTuner:
    """One search at a time, in the background (module docstring).

    Args:
        pool_factory: makes the pool the trials run on (default: local processes, one
            per CPU, at ``nice`` 10).
        runs_dir: where studies go (``runs/tune-console-<date>``).
        own_pool: close the pool with the tuner (False: the caller shares it, e.g. the
            console's Dask cluster, and closes it).
    """

    def __init__(
        self,
        pool_factory: PoolFactory | None = None,
        runs_dir: str = "runs",
        *,
        own_pool: bool = True,
    ) -> None:
        self._pool_factory = pool_factory or _default_pool
        self._own_pool = own_pool
        self.runs_dir = Path(runs_dir)
        self._status = TuneStatus()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()
        self._search: Any = None
        self._pool: Any = None

    @property
    def status(self) -> TuneStatus:
        return self._status

    @property
    def running(self) -> bool:
        return self._status.running

    def _publish(self, **changes: Any) -> None:
        s = self._status
        self._status = dataclasses.replace(s, serial=s.serial + 1, **changes)

    def start(
        self,
        config: Config,
        space: str,
        *,
        budget: int,
        per_candidate: int,
        seed: int = 100_000,
        time_limit_s: float | None = None,
    ) -> bool:
        """Start a search from ``config`` (the tuning in force is its baseline); False
        if one is running.

        Raises:
            ConfigError: a bad space or settings (naming what), before anything runs.
        """
        from trials.space import load_space
        from trials.tune import Search, TuneSettings

        with self._lock:
            if self._status.running:
                return False
            settings = TuneSettings(
                budget=budget, per_candidate=per_candidate, seed=seed, time_limit_s=time_limit_s
            ).validate()
            sp = load_space(space, config)
            study = self.runs_dir / f"tune-console-{_dt.datetime.now():%Y%m%d-%H%M%S-%f}"
            search = Search(config, sp, settings, study)
            self._search = search
            self._cancel.clear()
            self._publish(
                running=True,
                phase="search",
                done=0,
                total=search.planned_trials(),
                scores=(),
                baseline=None,
                best=None,
                best_fuzzy=None,
                best_control={},
                sets_png=None,
                holdout=None,
                holdout_of=None,
                space=space,
                study=str(study),
                budget=budget,
                message=f"searching {len(sp.params)} parameters ({space})…",
                error=None,
            )
            self._launch(self._search_loop)
        return True

    def validate(self, holdout: int, holdout_seed: int | None = None) -> bool:
        """Run the best candidate and the baseline on ``holdout`` held-out layouts;
        False if something is running or there is no candidate.

        Raises:
            ConfigError: a bad M or held-out seed.
        """
        with self._lock:
            search = self._search
            if self._status.running or search is None or search.best is None:
                return False
            settings = dataclasses.replace(
                search.settings, holdout=holdout, holdout_seed=holdout_seed
            ).validate()
            search.settings = settings
            self._cancel.clear()
            self._publish(
                running=True,
                phase="held-out",
                done=0,
                total=2 * holdout,
                message=f"validating on {holdout} held-out layouts…",
                error=None,
            )
            self._launch(self._validate)
        return True

    def _launch(self, body: Callable[[], None]) -> None:
        """Run ``body`` on the tuner's thread, inside :meth:`_guard` (under the lock)."""
        self._thread = threading.Thread(
            target=self._guard, args=(body,), name="boxfish-autotune", daemon=True
        )
        self._thread.start()

    def cancel(self) -> None:
        """Stop now (a generation cut off never counts)."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> TuneStatus:
        with self._lock:
            t = self._thread
        if t is not None:
            t.join(timeout)
        return self._status

    def best_config(self) -> Config | None:
        """The best candidate's whole configuration (None before one)."""
        s = self._search
        best = s.best if s is not None else None
        return s.config_of(best.values) if s is not None and best is not None else None

    def preset_parts(self) -> tuple[FuzzyConfig, dict[str, Any], dict[str, Any]] | None:
        """What a preset of the best candidate holds (fuzzy, control keys, provenance)."""
        from trials.tune import tuned_preset

        s = self._search
        best = s.best if s is not None else None
        if s is None or best is None:
            return None
        st = self._status
        holdout = st.holdout if st.holdout_of == best.number else None
        config, control, prov = tuned_preset(s, best, holdout)
        return config.fuzzy, control, prov

    def close(self) -> None:
        """Cancel, and stop the workers without waiting for the trials they run."""
        self.cancel()
        self.wait(5.0)
        if self._pool is not None and self._own_pool:
            self._pool.close(wait=False)
        self._pool = None

    # --- the thread ---------------------------------------------------------------
    def _pool_now(self) -> Any:
        if self._pool is None:
            self._pool = self._pool_factory()
        return self._pool

    def _guard(self, body: Callable[[], None]) -> None:
        from trials.executor import Cancelled

        t0 = time.perf_counter()
        try:
            body()
        except Cancelled:
            n = self._search.evaluated if self._search is not None else 0
            self._publish(running=False, phase="", message=f"cancelled ({n} candidates kept)")
        except Exception as e:  # the tuner thread's boundary: report it in the folder
            logger.exception("auto-tune failed")
            detail = "".join(traceback.format_exception_only(type(e), e)).strip()
            self._publish(running=False, phase="", error=detail, message=f"failed: {detail}")
        else:
            self._publish(
                running=False,
                phase="",
                message=self._status.message + f" ({time.perf_counter() - t0:.0f} s)",
            )

    def _search_loop(self) -> None:
        search = self._search
        finished = 0  # trials of the steps already shown

        def progress(done: int, _n: int) -> None:
            self._publish(done=finished + done)

        def on_step(got: list[Any]) -> None:
            nonlocal finished
            finished += len(got) * search.settings.per_candidate
            self._show_candidates(search)

        search.run(self._pool_now(), progress=progress, on_step=on_step, cancel=self._cancel)
        best = search.best
        self._publish(
            message=(
                f"{search.evaluated} candidates: best {best.successes}/{best.trials} on the "
                f"training layouts (baseline {search.baseline.successes}/{best.trials})"
                if best is not None and search.baseline is not None
                else "no candidate"
            )
        )

    def _show_candidates(self, search: Any) -> None:
        cands = search.candidates()
        best = search.best
        changes: dict[str, Any] = {
            "scores": tuple((i, c.score) for i, c in enumerate(cands)),
            "baseline": search.baseline,
            "best": best,
            "done": sum(c.trials for c in cands),
        }
        if best is not None and (
            self._status.best is None or best.number != self._status.best.number
        ):
            config = search.config_of(best.values)
            changes["best_fuzzy"] = config.fuzzy
            changes["best_control"] = best.control_keys()
            changes["sets_png"] = _sets_png(search.config.fuzzy, config.fuzzy)
        self._publish(**changes)

    def _validate(self) -> None:
        search = self._search
        best = search.best

        def progress(done: int, _n: int) -> None:
            self._publish(done=done)

        holdout = search.validate(self._pool_now(), best, progress=progress, cancel=self._cancel)
        self._publish(holdout=holdout, holdout_of=best.number, message=holdout.verdict())


def _default_pool() -> Any:
    from trials.executor import TrialPool

    return TrialPool(max(2, _cpus()), nice=10)


def _cpus() -> int:
    import os

    return os.cpu_count() or 1


def _sets_png(baseline: FuzzyConfig, best: FuzzyConfig) -> bytes | None:
    import tempfile

    from trials.tune_plot import plot_sets

    try:
        with tempfile.TemporaryDirectory() as d:
            p = plot_sets(baseline, best, Path(d) / "sets.png")
            return p.read_bytes()
    except (OSError, ValueError):
        logger.exception("drawing the best candidate's sets")
        return None
