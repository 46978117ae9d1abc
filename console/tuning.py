"""The fuzzy workbench's model: the tuning in force, its edits, and scoring it.

No viser here (the GUI is :mod:`console.workbench`) and no fuzzy logic either: every
edit builds a new spec with :func:`core.fuzzy.replace_set`,
:func:`~core.fuzzy.replace_universe` or :func:`~core.fuzzy.replace_consequent`, which
validate it, and the controllers are :class:`core.fuzzy.FuzzyController`.

- :class:`Tuning` is one frozen state of the workbench: the fuzzy configuration in
  force, the last saved (or loaded) preset it is compared with, and that preset's name.
  Each ``with_*`` method returns a new Tuning or raises :class:`ConfigError` naming the
  key; the old one is untouched, so a refused edit leaves the last valid sets in force.
- :class:`Evaluator` scores a tuning on N seeded random trials against a baseline with
  the same seeds (a paired comparison), with :func:`trials.batch.run_batch` in worker
  processes driven from one background thread, so the console stays responsive.
- :class:`Figures` and :class:`Comparison` are its results.

Units: the spec is SI (W [m], V [m/s], theta [rad]); :func:`unit_of` gives the display
unit the console shows a variable in (m, mm/s, deg).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from core.config import Config, ConfigError, FuzzyConfig
from core.fuzzy import DEFUZZ_METHODS, FuzzyController
from core.fuzzy_spec import (
    ControllerSpec,
    SetSpec,
    VariableSpec,
    paper_push_rules,
    paper_sync_rules,
    replace_consequent,
    replace_set,
    replace_universe,
    validate_spec,
)

__all__ = [
    "CONTROLLERS",
    "Comparison",
    "ControllerName",
    "DisplayUnit",
    "EvalStatus",
    "Evaluator",
    "Figures",
    "Tuning",
    "consequent_options",
    "parse_consequent",
    "refusal",
    "structure",
    "unit_of",
]

logger = logging.getLogger(__name__)

ControllerName = Literal["sync", "push"]
CONTROLLERS: tuple[ControllerName, ...] = ("sync", "push")
TITLES: dict[str, str] = {"sync": "Synchronisation", "push": "Pushing"}
DEFUZZ_LABELS: dict[str, str] = {
    "centre_average": "centre average · eq. (4)",
    "centroid": "centroid · Mamdani",
}


# ------------------------------------------------------------------------- units


@dataclass(frozen=True, slots=True)
class DisplayUnit:
    """How the console shows a variable: ``shown = SI value * scale``."""

    label: str
    scale: float
    step: float
    """Input step in the shown unit."""

    def show(self, si: float) -> float:
        return si * self.scale

    def si(self, shown: float) -> float:
        """The SI value of a shown one; degrees go through :func:`math.radians` so
        that +-180 deg is exactly +-pi (the universe edge)."""
        if self.label == "deg":
            return math.radians(shown)
        return shown / self.scale


_UNITS: dict[str, DisplayUnit] = {
    "W": DisplayUnit("m", 1.0, 0.01),
    "V": DisplayUnit("mm/s", 1000.0, 1.0),
    "theta": DisplayUnit("deg", 180.0 / math.pi, 0.5),
}
_PLAIN = DisplayUnit("", 1.0, 0.01)


def unit_of(variable: str) -> DisplayUnit:
    """Display unit of a variable by its name: W* [m], V* [mm/s], theta [deg]."""
    if variable == "theta":
        return _UNITS["theta"]
    return _UNITS.get(variable[:1], _PLAIN)


# ----------------------------------------------------------------------- helpers


def refusal(error: ConfigError) -> str:
    """What the operator reads when an edit is refused."""
    return f"Refused — {error}. The last valid sets stay in force."


def structure(fuzzy: FuzzyConfig) -> tuple[Any, ...]:
    """What the editor's layout depends on: variables, set labels and shapes, rule
    antecedents and output labels. Equal structures need no rebuild of the GUI."""
    out: list[Any] = []
    for name in CONTROLLERS:
        spec: ControllerSpec = getattr(fuzzy, name)
        for role in ("inputs", "outputs"):
            table: dict[str, VariableSpec] = getattr(spec, role)
            out.append(
                (
                    name,
                    role,
                    tuple(
                        (v, tuple((lab, s.shape) for lab, s in var.sets.items()))
                        for v, var in table.items()
                    ),
                )
            )
        out.append((name, tuple(tuple(r.when.items()) for r in spec.rules)))
    return tuple(out)


def consequent_options(spec: ControllerSpec) -> list[dict[str, str]]:
    """Every combination of output labels (one per output), in spec order."""
    outs = list(spec.outputs)
    labels = [tuple(spec.outputs[o].sets) for o in outs]
    return [dict(zip(outs, combo, strict=True)) for combo in itertools.product(*labels)]


def format_consequent(then: Mapping[str, str]) -> str:
    """``{"VL": "F", "VR": "S"}`` -> ``"VL F · VR S"`` (the dropdown's text)."""
    return " · ".join(f"{o} {lab}" for o, lab in then.items())


def parse_consequent(text: str, spec: ControllerSpec) -> dict[str, str]:
    """Inverse of :func:`format_consequent` for ``spec``'s outputs.

    Raises:
        ConfigError: not one of the combinations the spec allows.
    """
    for combo in consequent_options(spec):
        if format_consequent(combo) == text:
            return combo
    raise ConfigError("rules.then", f"not a consequent of this controller: {text!r}")


def _paper_rules(name: ControllerName):
    return paper_sync_rules() if name == "sync" else paper_push_rules()


# ------------------------------------------------------------------------ tuning


@dataclass(frozen=True)
class Tuning:
    """One state of the workbench.

    Attributes:
        fuzzy: the tuning in force (sets, rules, defuzzification).
        saved: the last saved or loaded preset, else the paper defaults; what
            "unsaved changes" and the evaluation's baseline refer to.
        preset: that preset's name, None for the paper defaults.
        revision: increases with every change of ``fuzzy`` (for redraws).
    """

    fuzzy: FuzzyConfig
    saved: FuzzyConfig = field(default_factory=FuzzyConfig)
    preset: str | None = None
    revision: int = 0

    # --- what it is -------------------------------------------------------------
    @property
    def dirty(self) -> bool:
        """Whether the tuning in force differs from :attr:`saved`."""
        return self.fuzzy != self.saved

    @property
    def baseline_label(self) -> str:
        return f"preset “{self.preset}”" if self.preset else "paper defaults"

    def spec(self, name: ControllerName) -> ControllerSpec:
        return getattr(self.fuzzy, name)

    def controller(self, name: ControllerName) -> FuzzyController:
        """A controller built from the tuning (validated by core)."""
        f = self.fuzzy
        return FuzzyController(name, self.spec(name), f.defuzz, f.centroid_resolution)

    def controllers(self) -> tuple[FuzzyController, FuzzyController]:
        """(sync, push)."""
        return (self.controller("sync"), self.controller("push"))

    # --- edits ------------------------------------------------------------------
    def _with(self, **fuzzy: Any) -> Tuning:
        new = dataclasses.replace(self.fuzzy, **fuzzy)
        new.validate("fuzzy")
        return dataclasses.replace(self, fuzzy=new, revision=self.revision + 1)

    def with_spec(self, name: ControllerName, spec: ControllerSpec) -> Tuning:
        validate_spec(spec, f"fuzzy.{name}")
        return self._with(**{name: spec})

    def with_points(
        self, name: ControllerName, variable: str, label: str, points: Sequence[float]
    ) -> Tuning:
        """Set ``label`` of ``variable`` to new breakpoints [SI], keeping its shape.

        Raises:
            ConfigError: unknown variable or set, a wrong number of points, points out
                of order or outside the universe, or a gap in an input's coverage.
        """
        spec = self.spec(name)
        var = _variable(spec, name, variable)
        if label not in var.sets:
            raise ConfigError(
                f"{_vkey(spec, name, variable)}.sets.{label}",
                f"variable {variable!r} has no set {label!r}",
            )
        old = var.sets[label]
        pts = tuple(float(p) for p in points)
        if not all(math.isfinite(p) for p in pts):
            raise ConfigError(
                f"{_vkey(spec, name, variable)}.sets.{label}.points",
                f"variable {variable!r}, set {label!r}: points must be finite numbers",
            )
        new = replace_set(spec, variable, label, SetSpec(old.shape, pts), key=f"fuzzy.{name}")
        return self._with(**{name: new})

    def with_point(
        self, name: ControllerName, variable: str, label: str, index: int, value: float
    ) -> Tuning:
        """Move one breakpoint (``index`` 0 = a) of a set to ``value`` [SI]."""
        spec = self.spec(name)
        old = _variable(spec, name, variable).sets.get(label)
        if old is None or not 0 <= index < len(old.points):
            raise ConfigError(
                f"{_vkey(spec, name, variable)}.sets.{label}.points",
                f"variable {variable!r}: no point {index} in set {label!r}",
            )
        pts = list(old.points)
        pts[index] = value
        return self.with_points(name, variable, label, pts)

    def with_universe(self, name: ControllerName, variable: str, lo: float, hi: float) -> Tuning:
        """Set a variable's universe to [lo, hi] [SI].

        Breakpoints on the old edges follow the edge (a shoulder stays a shoulder, so
        widening an input's universe leaves no gap); the other sets stay where they are.

        Raises:
            ConfigError: lo >= hi, or a set would fall outside the universe, or a gap.
        """
        spec = self.spec(name)
        _variable(spec, name, variable)  # names an unknown variable
        key = f"fuzzy.{name}"
        lo, hi = float(lo), float(hi)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ConfigError(
                f"{_vkey(spec, name, variable)}.universe",
                f"variable {variable!r}: bounds must be finite",
            )
        if not lo < hi:
            raise ConfigError(
                f"{_vkey(spec, name, variable)}.universe",
                f"variable {variable!r}: universe needs lo < hi, got ({lo:g}, {hi:g})",
            )
        out = replace_universe(spec, variable, (lo, hi), key=key, follow_edges=True)
        return self._with(**{name: out})

    def with_consequent(self, name: ControllerName, rule: int, then: Mapping[str, str]) -> Tuning:
        """Rule ``rule`` (0-based) gives ``then`` (output -> set label)."""
        spec = self.spec(name)
        for output, label in then.items():
            spec = replace_consequent(spec, rule, output, label, key=f"fuzzy.{name}")
        return self._with(**{name: spec})

    def with_paper_rules(self, name: ControllerName) -> Tuning:
        """The paper's consequents for every rule (Section III-D).

        Raises:
            ConfigError: the rule table's antecedents are not the paper's (a preset
                with other sets), so the paper's rules do not apply.
        """
        spec = self.spec(name)
        paper = _paper_rules(name)
        if [r.when for r in spec.rules] != [r.when for r in paper]:
            raise ConfigError(
                f"fuzzy.{name}.rules",
                "these rules' antecedents are not the paper's; reset to paper defaults instead",
            )
        for i, r in enumerate(paper):
            for output, label in r.then.items():
                spec = replace_consequent(spec, i, output, label, key=f"fuzzy.{name}")
        return self._with(**{name: spec})

    def with_fuzzy(self, fuzzy: FuzzyConfig) -> Tuning:
        """The whole fuzzy tuning replaced, as an edit (a tuned candidate applied)."""
        fuzzy.validate("fuzzy")
        return dataclasses.replace(self, fuzzy=fuzzy, revision=self.revision + 1)

    def with_defuzz(self, method: str) -> Tuning:
        if method not in DEFUZZ_METHODS:
            raise ConfigError("fuzzy.defuzz", f"must be one of {DEFUZZ_METHODS}, got {method!r}")
        return self._with(defuzz=method)

    # --- presets ---------------------------------------------------------------------
    def saved_as(self, name: str) -> Tuning:
        """After saving the tuning in force as preset ``name``."""
        return dataclasses.replace(self, saved=self.fuzzy, preset=name)

    def loaded(self, name: str | None, fuzzy: FuzzyConfig) -> Tuning:
        """After loading preset ``name`` (None: the paper defaults)."""
        fuzzy.validate("fuzzy")
        return Tuning(fuzzy=fuzzy, saved=fuzzy, preset=name, revision=self.revision + 1)


def _vkey(spec: ControllerSpec, name: str, variable: str) -> str:
    """Dotted key of a variable, as core's validation names it."""
    role = "inputs" if variable in spec.inputs else "outputs"
    return f"fuzzy.{name}.{role}.{variable}"


def _variable(spec: ControllerSpec, name: str, variable: str) -> VariableSpec:
    if variable in spec.inputs:
        return spec.inputs[variable]
    if variable in spec.outputs:
        return spec.outputs[variable]
    known = ", ".join(map(repr, [*spec.inputs, *spec.outputs]))
    raise ConfigError(f"fuzzy.{name}.{variable}", f"no variable {variable!r} (known: {known})")


# -------------------------------------------------------------------- evaluation


@dataclass(frozen=True, slots=True)
class Figures:
    """What one tuning scored on a set of trials.

    Attributes:
        trials: trials run.
        successes: trials whose box reached the goal.
        success_rate: successes / trials.
        success_ci: 95 % Wilson interval of the success rate.
        median_time_s: median time to the goal over the successful trials [s].
        median_sync_gap_s: median gap between the fish's first arrivals in their
            attacking regions, over trials where both arrived [s].
    """

    trials: int
    successes: int
    success_rate: float
    success_ci: tuple[float, float]
    median_time_s: float | None
    median_sync_gap_s: float | None

    @staticmethod
    def of(results: Sequence[Any]) -> Figures:
        """Figures of :class:`trials.results.TrialResult` s (aggregated by trials.results)."""
        from trials.results import BatchResult

        agg = BatchResult.aggregate(0, list(results))
        gaps = [r.sync_gap_s for r in results if r.sync_gap_s is not None]
        return Figures(
            trials=agg.trials,
            successes=sum(1 for r in results if r.success),
            success_rate=agg.success_rate,
            success_ci=agg.success_ci,
            median_time_s=agg.median_time_s,
            median_sync_gap_s=float(np.median(gaps)) if gaps else None,
        )


@dataclass(frozen=True, slots=True)
class Comparison:
    """A tuning against its baseline on the same seeds (paired).

    Attributes:
        first_seed: trial i used the random scenario and world seeded ``first_seed + i``.
        current: the tuning's figures; ``baseline`` the baseline's, on the same trials.
        only_current: trials the tuning won and the baseline lost (paired, discordant).
        only_baseline: trials the baseline won and the tuning lost.
        current_label: what the tuning was; ``baseline_label`` the baseline.
        same: the tuning was the baseline (one run counted for both).
    """

    first_seed: int
    current: Figures
    baseline: Figures
    only_current: int
    only_baseline: int
    current_label: str
    baseline_label: str
    same: bool = False

    @staticmethod
    def of(
        first_seed: int,
        current: Sequence[Any],
        baseline: Sequence[Any],
        *,
        current_label: str = "this tuning",
        baseline_label: str = "baseline",
        same: bool = False,
    ) -> Comparison:
        """Compare per-trial results in seed order (equal lengths, same seeds)."""
        if [r.seed for r in current] != [r.seed for r in baseline]:
            raise ValueError("a paired comparison needs the same seeds on both sides")
        pairs = list(zip(current, baseline, strict=True))
        return Comparison(
            first_seed=first_seed,
            current=Figures.of(current),
            baseline=Figures.of(baseline),
            only_current=sum(1 for c, b in pairs if c.success and not b.success),
            only_baseline=sum(1 for c, b in pairs if b.success and not c.success),
            current_label=current_label,
            baseline_label=baseline_label,
            same=same,
        )


@dataclass(frozen=True, slots=True)
class EvalStatus:
    """Where an evaluation is (published by :class:`Evaluator`, read by the GUI).

    Attributes:
        running: trials are being run.
        done: trials finished (both tunings counted); ``total`` of how many.
        comparison: results so far (over the pairs finished), None before the first.
        trials: N, the trials per tuning asked for.
        message: what happened last (finished, cancelled, failed...).
        error: the failure, if it failed.
        wall_s: wall time so far [s].
        serial: increases with each published status (for redraws).
    """

    running: bool = False
    done: int = 0
    total: int = 0
    comparison: Comparison | None = None
    trials: int = 0
    message: str = ""
    error: str | None = None
    wall_s: float = 0.0
    serial: int = 0

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 0.0


BatchFn = Callable[..., Any]


def _default_batch(*args: Any, **kwargs: Any) -> Any:
    from trials.batch import run_batch

    return run_batch(*args, **kwargs)


class Evaluator:
    """Runs paired evaluations in the background, one at a time.

    The trials run in ``workers`` processes (:func:`trials.batch.run_batch`) driven from
    one daemon thread, in chunks of ``chunk`` seeds alternating between the tuning and
    its baseline, so partial paired results appear as it goes and a cancel takes
    effect within one chunk. The worker processes run at a lower priority (nice
    ``nice``) than the console so the live trial keeps its pace. Per-trial results
    are cached by tuning, so evaluating variations against one baseline runs the
    baseline once.

    Args:
        config: the configuration; only its fuzzy tuning is replaced per evaluation.
        workers: worker processes (default: the CPU count, at least 2).
        chunk: seeds per chunk (default 4 per worker, at least 8).
        nice: niceness added to the worker processes (Linux; 0 = none).
        batch: the batch runner (tests may inject one); ``trials.batch.run_batch``.
    """

    def __init__(
        self,
        config: Config,
        *,
        workers: int | None = None,
        chunk: int | None = None,
        nice: int = 10,
        batch: BatchFn | None = None,
    ) -> None:
        self.config = config
        self.workers = workers if workers is not None else max(2, os.cpu_count() or 1)
        self.chunk = chunk if chunk is not None else max(8, 4 * self.workers)
        self.nice = nice
        self._batch = batch or _default_batch
        self._lock = threading.Lock()
        self._status = EvalStatus()
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()
        self._cache: list[tuple[FuzzyConfig, float | None, dict[int, Any]]] = []

    @property
    def status(self) -> EvalStatus:
        return self._status

    @property
    def running(self) -> bool:
        return self._status.running

    def start(
        self,
        current: FuzzyConfig,
        baseline: FuzzyConfig,
        *,
        trials: int,
        seed: int = 0,
        time_limit_s: float | None = None,
        current_label: str = "this tuning",
        baseline_label: str = "baseline",
    ) -> bool:
        """Start an evaluation; False if one is already running.

        Raises:
            ValueError: ``trials`` < 1 or ``seed`` < 0.
        """
        if trials < 1:
            raise ValueError(f"trials must be >= 1, got {trials}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        with self._lock:
            if self._status.running:
                return False
            self._cancel.clear()
            same = current == baseline
            total = trials if same else 2 * trials
            self._publish(
                running=True,
                done=0,
                total=total,
                comparison=None,
                trials=trials,
                message=f"running {trials} trials per tuning…",
                error=None,
                wall_s=0.0,
            )
            self._thread = threading.Thread(
                target=self._run,
                args=(
                    current,
                    baseline,
                    trials,
                    seed,
                    time_limit_s,
                    current_label,
                    baseline_label,
                    same,
                ),
                name="boxfish-evaluate",
                daemon=True,
            )
            self._thread.start()
        return True

    def cancel(self) -> None:
        """Stop after the chunk under way (its results are kept)."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> EvalStatus:
        """Block until the evaluation under way ends [s of timeout]."""
        # start() publishes running=True and starts the thread under the lock: a caller
        # that saw it running must not get the thread before it has started
        with self._lock:
            t = self._thread
        if t is not None:
            t.join(timeout)
        return self._status

    def close(self) -> None:
        self.cancel()

    # --- the evaluation thread ---------------------------------------------------
    def _publish(self, **changes: Any) -> None:
        s = self._status
        self._status = dataclasses.replace(s, serial=s.serial + 1, **changes)

    def _cached(self, fuzzy: FuzzyConfig, time_limit_s: float | None) -> dict[int, Any]:
        for f, tl, results in self._cache:
            if tl == time_limit_s and f == fuzzy:
                return results
        results: dict[int, Any] = {}
        self._cache.append((fuzzy, time_limit_s, results))
        del self._cache[:-6]
        return results

    def _lower_priority(self) -> None:
        # Linux applies setpriority to one thread when given its id, and processes
        # forked from this thread (the pool's workers) inherit it; elsewhere it would
        # renice the whole console, so it is skipped.
        if self.nice > 0 and sys.platform.startswith("linux"):
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)
            except OSError:
                pass

    def _run(
        self,
        current: FuzzyConfig,
        baseline: FuzzyConfig,
        trials: int,
        seed: int,
        time_limit_s: float | None,
        current_label: str,
        baseline_label: str,
        same: bool,
    ) -> None:
        self._lower_priority()
        t0 = time.perf_counter()
        seeds = list(range(seed, seed + trials))
        sides = [current] if same else [current, baseline]
        caches = [self._cached(f, time_limit_s) for f in sides]
        done = sum(1 for cache in caches for s in seeds if s in cache)
        self._publish(done=done)
        try:
            for k in range(0, trials, self.chunk):
                part = seeds[k : k + self.chunk]
                for fuzzy, cache in zip(sides, caches, strict=True):
                    missing = [s for s in part if s not in cache]
                    # run_batch takes consecutive seeds; run each consecutive stretch
                    for run in _stretches(missing):
                        if self._cancel.is_set():
                            raise _Cancelled
                        self._run_stretch(fuzzy, cache, run, time_limit_s, t0)
                finished = seeds[: k + len(part)]
                cur = [caches[0][s] for s in finished]
                base = [caches[-1][s] for s in finished]
                self._publish(
                    comparison=Comparison.of(
                        seed,
                        cur,
                        base,
                        current_label=current_label,
                        baseline_label=baseline_label,
                        same=same,
                    ),
                    wall_s=time.perf_counter() - t0,
                )
            self._publish(
                running=False,
                wall_s=time.perf_counter() - t0,
                message=f"{trials} trials per tuning in {time.perf_counter() - t0:.0f} s",
            )
        except _Cancelled:
            n = self._status.comparison.current.trials if self._status.comparison else 0
            self._publish(
                running=False,
                wall_s=time.perf_counter() - t0,
                message=f"cancelled after {n} paired trials",
            )
        except Exception as e:  # the evaluator thread's boundary: report it in the panel
            logger.exception("evaluation failed")
            detail = "".join(traceback.format_exception_only(type(e), e)).strip()
            self._publish(running=False, error=detail, message=f"evaluation failed: {detail}")

    def _run_stretch(
        self,
        fuzzy: FuzzyConfig,
        cache: dict[int, Any],
        seeds: list[int],
        time_limit_s: float | None,
        t0: float,
    ) -> None:
        config = dataclasses.replace(self.config, fuzzy=fuzzy)

        def progress(_done: int, _total: int, result: Any) -> None:
            cache[result.seed] = result
            self._publish(done=self._status.done + 1, wall_s=time.perf_counter() - t0)

        out = self._batch(
            config,
            len(seeds),
            seed=seeds[0],
            workers=self.workers,
            progress=progress,
            time_limit_s=time_limit_s,
        )
        for r in out.results:  # a runner that reports no progress still fills the cache
            cache[r.seed] = r


class _Cancelled(Exception):
    pass


def _stretches(seeds: Sequence[int]) -> list[list[int]]:
    """Consecutive runs of sorted ints: [1, 2, 3, 7, 8] -> [[1, 2, 3], [7, 8]]."""
    out: list[list[int]] = []
    for s in seeds:
        if out and out[-1][-1] + 1 == s:
            out[-1].append(s)
        else:
            out.append([s])
    return out
