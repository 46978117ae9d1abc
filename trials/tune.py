"""Automatic tuning against the closed-loop simulator, validated on held-out layouts.

:class:`Search` searches a :class:`trials.space.Space` with Optuna, ask and tell: the
configuration in force (the *baseline*) is evaluated first, then one generation at a
time — a CMA-ES population (TPE when the space has choices), ``4 + 3 ln n``
candidates for ``n`` parameters — runs in parallel through a
:class:`trials.executor.TrialPool`, until ``budget`` candidates are evaluated.

**The objective.** Every candidate (and the baseline) runs the same ``K`` random layouts,
seeds ``seed .. seed+K-1`` (a paired comparison), and scores

    score = (k + 0.9 * mean(q)) / K

with ``k`` the successes and, per trial, ``q = 0.5 + 0.5 (1 - t / T)`` for a success in
``t`` s (time limit ``T``) and ``q = 0.5 max(0, 1 - d_end / d_start)`` for a failure
that left the box ``d_end`` from the goal it started ``d_start`` from. The second term
is below one success (``0.9 / K``): it only orders candidates with the same ``k``, by
speed and by how far a failure got, so flat stretches of ``k/K`` do not leave the
search blind.

**The study on disk.** A study folder holds Optuna's storage (``study.journal``, or any
Optuna storage URL: ``sqlite:///…``, ``postgresql://…`` for several machines) with
what the study was made for (space, K, seeds, method, baseline) as a user attribute; a
study is resumed only for the same, and refused with the difference named otherwise.

**Held-out validation** (:meth:`Search.validate`): the best candidate and the baseline
run ``M`` layouts from seeds no candidate was scored on, paired; Wilson intervals,
median times and the exact McNemar p-value of the difference (:mod:`trials.stats`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import statistics
import subprocess
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.config import Config, ConfigError, config_to_dict
from core.scenarios import resolve
from trials.batch import TrialTask
from trials.executor import TrialPool
from trials.results import TrialResult
from trials.space import Space
from trials.stats import mcnemar_exact, wilson_interval

__all__ = [
    "Candidate",
    "Holdout",
    "Search",
    "Side",
    "TuneSettings",
    "generation_size",
    "score",
    "tuned_preset",
]

STUDY_NAME = "boxfish-tune"
TIE_WEIGHT = 0.9
"""The tie-breaking term's weight, in successes (< 1: it never outweighs one)."""
MAX_BUDGET = 100_000
MAX_TRIALS = 100_000

Progress = Callable[[int, int], None]
"""Called with ``(trials done, trials planned)`` of the run under way."""


# ------------------------------------------------------------------ settings


@dataclass(frozen=True)
class TuneSettings:
    """What a search runs.

    Attributes:
        budget: candidates to evaluate (the baseline comes on top).
        per_candidate: layouts per candidate, ``K``.
        seed: the first training seed.
        holdout: held-out layouts, ``M``.
        holdout_seed: the first held-out seed (default ``seed + 1_000_000``).
        method: ``defaults`` or ``paper``: the baseline's method.
        time_limit_s: per-trial limit [s]; None = the config's ``episode.time_limit_s``.
    """

    budget: int = 48
    per_candidate: int = 50
    seed: int = 100_000
    holdout: int = 400
    holdout_seed: int | None = None
    method: str = "defaults"
    time_limit_s: float | None = None

    @property
    def first_holdout_seed(self) -> int:
        return self.seed + 1_000_000 if self.holdout_seed is None else self.holdout_seed

    @property
    def train_seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.per_candidate))

    @property
    def holdout_seeds(self) -> list[int]:
        h = self.first_holdout_seed
        return list(range(h, h + self.holdout))

    def validate(self) -> TuneSettings:
        """Raise ConfigError naming the option at fault; return self."""
        if not 1 <= self.budget <= MAX_BUDGET:
            raise ConfigError("budget", f"must be 1-{MAX_BUDGET} candidates, got {self.budget}")
        if not 1 <= self.per_candidate <= MAX_TRIALS:
            raise ConfigError(
                "trials-per-candidate", f"must be 1-{MAX_TRIALS}, got {self.per_candidate}"
            )
        if not 1 <= self.holdout <= MAX_TRIALS:
            raise ConfigError("holdout", f"must be 1-{MAX_TRIALS} layouts, got {self.holdout}")
        if self.seed < 0:
            raise ConfigError("seed", f"must be >= 0, got {self.seed}")
        h = self.first_holdout_seed
        if h < 0:
            raise ConfigError("holdout-seed", f"must be >= 0, got {h}")
        if h < self.seed + self.per_candidate and self.seed < h + self.holdout:
            raise ConfigError(
                "holdout-seed",
                f"held-out seeds {h}-{h + self.holdout - 1} overlap the training seeds "
                f"{self.seed}-{self.seed + self.per_candidate - 1}",
            )
        if self.time_limit_s is not None and not 0 < self.time_limit_s <= 3600:
            raise ConfigError("time-limit", f"must be in (0, 3600] s, got {self.time_limit_s}")
        return self


def generation_size(n_params: int) -> int:
    """CMA-ES's default population, ``4 + floor(3 ln n)`` (TPE's generations too)."""
    return 4 + int(3 * math.log(max(1, n_params)))


# ------------------------------------------------------------------ scoring


def _start_distances(config: Config, seeds: Sequence[int]) -> dict[int, float]:
    out = {}
    for s in seeds:
        sc = resolve("random", config, s)
        out[s] = math.hypot(sc.goal[0] - sc.box.x, sc.goal[1] - sc.box.y)
    return out


def score(
    results: Sequence[TrialResult], starts: Mapping[int, float], time_limit_s: float
) -> float:
    """The objective of a candidate's trials (module docstring)."""
    if not results:
        return 0.0
    qs = []
    for r in results:
        if r.success:
            qs.append(0.5 + 0.5 * max(0.0, 1.0 - r.time_s / time_limit_s))
        else:
            d0 = starts.get(r.seed, 0.0)
            qs.append(0.5 * max(0.0, 1.0 - r.final_distance_m / d0) if d0 > 0 else 0.0)
    k = sum(r.success for r in results)
    return (k + TIE_WEIGHT * sum(qs) / len(qs)) / len(results)


def _median(xs: Sequence[float]) -> float | None:
    return statistics.median(xs) if xs else None


@dataclass(frozen=True)
class Candidate:
    """One evaluated configuration of the search.

    Attributes:
        number: its Optuna trial number (evaluation order; the baseline is 0).
        values: the parameter values (by name).
        successes: successes on the training layouts.
        trials: training layouts (``K``).
        score: the objective.
        median_time_s: median time of the successes [s], None without any.
        baseline: this is the configuration the search started from.
    """

    number: int
    values: dict[str, Any]
    successes: int
    trials: int
    score: float
    median_time_s: float | None
    baseline: bool = False

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    def control_keys(self) -> dict[str, Any]:
        """The ``[control]`` keys it sets (what a preset carries besides the sets)."""
        return {k.partition(".")[2]: v for k, v in self.values.items() if k.startswith("control.")}


@dataclass(frozen=True)
class Side:
    """One configuration's held-out figures."""

    successes: int
    trials: int
    median_time_s: float | None

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    @property
    def ci(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.trials)

    def to_json(self) -> dict[str, Any]:
        return {
            "success": self.rate,
            "successes": self.successes,
            "trials": self.trials,
            "ci": list(self.ci),
            "median_time_s": self.median_time_s,
        }


@dataclass(frozen=True)
class Holdout:
    """The paired held-out comparison of the best candidate with the baseline.

    Attributes:
        first_seed: the first held-out seed (``trials`` consecutive ones).
        best, baseline: each side's figures.
        only_best, only_baseline: the discordant pairs.
        p_value: exact McNemar p-value of the difference.
    """

    first_seed: int
    best: Side
    baseline: Side
    only_best: int
    only_baseline: int
    p_value: float

    @property
    def better(self) -> bool:
        """The candidate beats the baseline on held-out layouts (p < 0.05)."""
        return self.p_value < 0.05 and self.only_best > self.only_baseline

    def verdict(self) -> str:
        b, a = self.best, self.baseline
        if self.better:
            head = "beats the baseline on held-out layouts"
        elif self.p_value < 0.05:
            head = "is WORSE than the baseline on held-out layouts"
        else:
            head = "does NOT beat the baseline on held-out layouts"
        return (
            f"the best candidate {head}: {100 * b.rate:.1f} % vs {100 * a.rate:.1f} % "
            f"on {b.trials} layouts (seeds {self.first_seed}-{self.first_seed + b.trials - 1}), "
            f"{self.only_best} / {self.only_baseline} discordant, p = {self.p_value:.3g}"
        )


# ------------------------------------------------------------------ the search


class StudyError(ConfigError):
    """A study folder that cannot be used for this search (named difference)."""


def _fingerprint(config: Config) -> str:
    blob = json.dumps(config_to_dict(config), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def default_study_dir(now: _dt.datetime | None = None) -> Path:
    """``runs/tune-<date>-<time>``."""
    now = now or _dt.datetime.now()
    return Path("runs") / f"tune-{now:%Y%m%d-%H%M%S}"


class Search:
    """A tuning search over ``space`` from the baseline ``config`` (module docstring).

    Args:
        config: the baseline configuration.
        space: what is searched (built over ``config``).
        settings: budget, K, seeds, method.
        study_dir: the study folder (created).
        resume: continue the study in ``study_dir``; without it an existing study
            there is refused.
        storage: an Optuna storage URL instead of the folder's journal file.

    Raises:
        StudyError: a study exists and ``resume`` is off, none exists and ``resume`` is
            on, or it was made for another space, K, seeds, method or baseline.
        ConfigError: bad settings.
    """

    def __init__(
        self,
        config: Config,
        space: Space,
        settings: TuneSettings,
        study_dir: str | os.PathLike[str],
        *,
        resume: bool = False,
        storage: str | None = None,
    ) -> None:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.config = config
        self.space = space
        self.settings = settings.validate()
        self.study_dir = Path(study_dir)
        self.time_limit_s = settings.time_limit_s or config.episode.time_limit_s
        self.popsize = generation_size(len(space.params))
        self._starts: dict[int, float] | None = None
        self.meta = {
            "space": space.describe(),
            "per_candidate": settings.per_candidate,
            "seed": settings.seed,
            "method": settings.method,
            "time_limit_s": self.time_limit_s,
            "baseline": _fingerprint(config),
        }
        self.where = self._where(storage)
        """The study's folder, or its storage URL without the password."""
        self.study = self._open(storage, resume)

    # --- the study ------------------------------------------------------------
    def _storage(self, url: str | None) -> Any:
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        if url is not None:
            return url
        self.study_dir.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(self.study_dir / "study.journal")))

    def _exists(self, url: str | None) -> bool:
        """A boxfish study is there (one a Ctrl-C cut off before it recorded what it
        was made for, with no trial, counts as none)."""
        import optuna

        if url is None and not (self.study_dir / "study.journal").exists():
            return False
        try:
            # reading the journal may fail too (not UTF-8, not a journal, a folder)
            storage: Any = self._storage(None) if url is None else url
            names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
            if STUDY_NAME not in names:
                return False
            study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
        except Exception as e:  # an unreachable or broken storage: one line, named
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise StudyError("storage", f"cannot open {self._where(url)}: {first}") from None
        return "boxfish" in study.user_attrs or bool(study.trials)

    def _where(self, url: str | None) -> str:
        """The study's place, for messages (a URL's password left out)."""
        return redact(url) if url is not None else str(self.study_dir)

    def _open(self, url: str | None, resume: bool) -> Any:
        import optuna

        exists = self._exists(url)
        where = self._where(url)
        if exists and not resume:
            raise StudyError(
                "study",
                f"a study exists in {where}: pass --resume to continue it, or another --study",
            )
        if resume and not exists:
            raise StudyError("study", f"no study to resume in {where}")
        storage = self._storage(url)
        sampler = self._sampler()
        study = optuna.create_study(
            study_name=STUDY_NAME,
            storage=storage,
            sampler=sampler,
            direction="maximize",
            load_if_exists=True,
        )
        if resume:
            recorded = study.user_attrs.get("boxfish")
            if recorded is None:
                raise StudyError("study", f"{where} holds no boxfish study")
            diff = self._difference(recorded)
            if diff is not None:
                raise StudyError(
                    "study", f"the study in {where} was made for another search: {diff}"
                )
            # a generation cut off by a kill never counts; on a shared storage the
            # running trials may be another machine's, so they are left alone
            from optuna.trial import TrialState

            if url is None:
                for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                    study.tell(t.number, state=TrialState.FAIL)
        else:
            study.set_user_attr("boxfish", self.meta)
        return study

    def _difference(self, recorded: Mapping[str, Any]) -> str | None:
        diff = self.space.difference(recorded.get("space", {}))
        if diff is not None:
            return f"space: {diff}"
        names = {
            "per_candidate": "--trials-per-candidate",
            "seed": "--seed",
            "method": "--method",
            "time_limit_s": "the time limit",
            "baseline": "the baseline configuration (config file or preset)",
        }
        for k, what in names.items():
            if recorded.get(k) != self.meta[k]:
                return f"{what} was {recorded.get(k)!r}, here {self.meta[k]!r}"
        return None

    def _sampler(self) -> Any:
        import optuna

        if self.space.has_choices:
            return optuna.samplers.TPESampler(seed=self.settings.seed, multivariate=True)
        return optuna.samplers.CmaEsSampler(seed=self.settings.seed, popsize=self.popsize)

    def _distributions(self) -> dict[str, Any]:
        from optuna.distributions import CategoricalDistribution, FloatDistribution

        return {
            p.name: CategoricalDistribution(list(p.lo))
            if p.kind == "choice"
            else FloatDistribution(-1.0, 1.0)
            for p in self.space.params
        }

    # --- what is known ------------------------------------------------------------
    def candidates(self) -> list[Candidate]:
        """Every evaluated candidate (the baseline first), in evaluation order."""
        from optuna.trial import TrialState

        out = []
        for t in self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            a = t.user_attrs
            out.append(
                Candidate(
                    number=t.number,
                    values=self.space.values(t.params),
                    successes=int(a["successes"]),
                    trials=int(a["trials"]),
                    score=float(t.value if t.value is not None else 0.0),
                    median_time_s=a.get("median_time_s"),
                    baseline=bool(a.get("baseline", False)),
                )
            )
        return out

    @property
    def baseline(self) -> Candidate | None:
        return next((c for c in self.candidates() if c.baseline), None)

    @property
    def best(self) -> Candidate | None:
        """The best-scoring candidate (not the baseline), the earliest among equals."""
        others = [c for c in self.candidates() if not c.baseline]
        return max(others, key=lambda c: (c.score, -c.number)) if others else None

    @property
    def evaluated(self) -> int:
        """Candidates evaluated so far (not counting the baseline)."""
        return sum(1 for c in self.candidates() if not c.baseline)

    @property
    def done(self) -> bool:
        return self.evaluated >= self.settings.budget and self.baseline is not None

    def planned_trials(self) -> int:
        """Training trials still to run."""
        k = self.settings.per_candidate
        left = max(0, self.settings.budget - self.evaluated)
        return k * (left + (0 if self.baseline is not None else 1))

    def config_of(self, values: Mapping[str, Any]) -> Config:
        return self.space.apply(self.config, values)

    # --- running ------------------------------------------------------------------
    def _evaluate(
        self,
        configs: Sequence[Config],
        pool: TrialPool,
        progress: Progress | None,
        cancel: threading.Event | None,
    ) -> list[tuple[list[TrialResult], float]]:
        seeds = self.settings.train_seeds
        if self._starts is None:
            self._starts = _start_distances(self.config, seeds)
        tasks = [TrialTask(c, s, self.time_limit_s) for c in configs for s in seeds]
        cb = None if progress is None else (lambda d, n, _r: progress(d, n))
        results = pool.run(tasks, cb, cancel)
        k = len(seeds)
        out = []
        for i in range(len(configs)):
            rs = results[i * k : (i + 1) * k]
            out.append((rs, score(rs, self._starts, self.time_limit_s)))
        return out

    def _tell(self, trial: Any, rs: Sequence[TrialResult], value: float, baseline: bool) -> None:
        trial.set_user_attr("successes", sum(r.success for r in rs))
        trial.set_user_attr("trials", len(rs))
        trial.set_user_attr("median_time_s", _median([r.time_s for r in rs if r.success]))
        if baseline:
            trial.set_user_attr("baseline", True)
        self.study.tell(trial, value)

    def step(
        self,
        pool: TrialPool,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> list[Candidate]:
        """Evaluate the baseline (when it is not yet) or one generation; returns what it
        evaluated ([] when the budget is spent). A cancel leaves the generation's trials
        failed (they never count) and raises :class:`trials.executor.Cancelled`."""
        from optuna.trial import TrialState

        base_units = self.space.baseline_units()
        if self.baseline is None:
            self.study.enqueue_trial(base_units)
            asked = [self.study.ask(self._distributions())]
        else:
            n = min(self.popsize, self.settings.budget - self.evaluated)
            if n <= 0:
                return []
            asked = [self.study.ask(self._distributions()) for _ in range(n)]
        try:
            # a trial is the baseline by its parameters (on a shared storage another
            # machine may have taken the enqueued one), and runs the baseline itself
            is_base = [t.params == base_units for t in asked]
            configs = [
                self.config if b else self.config_of(self.space.values(t.params))
                for t, b in zip(asked, is_base, strict=True)
            ]
            evaluated = self._evaluate(configs, pool, progress, cancel)
        except BaseException:
            for t in asked:
                self.study.tell(t, state=TrialState.FAIL)
            raise
        for t, b, (rs, value) in zip(asked, is_base, evaluated, strict=True):
            self._tell(t, rs, value, b)
        numbers = {t.number for t in asked}
        return [c for c in self.candidates() if c.number in numbers]

    def run(
        self,
        pool: TrialPool,
        *,
        progress: Progress | None = None,
        on_step: Callable[[list[Candidate]], None] | None = None,
        stop: threading.Event | None = None,
        cancel: threading.Event | None = None,
    ) -> None:
        """Steps until the budget is spent or ``stop`` is set (checked between
        generations: the one in flight finishes)."""
        while not self.done and not (stop is not None and stop.is_set()):
            got = self.step(pool, progress, cancel)
            if on_step is not None:
                on_step(got)
            if not got:
                break

    def validate(
        self,
        pool: TrialPool,
        candidate: Candidate | None = None,
        *,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> Holdout:
        """The candidate (default :attr:`best`) against the baseline on the held-out
        seeds, paired.

        Raises:
            ValueError: no candidate was evaluated yet.
        """
        cand = candidate or self.best
        if cand is None:
            raise ValueError("no candidate to validate: the search has evaluated none")
        seeds = self.settings.holdout_seeds
        configs = (self.config_of(cand.values), self.config)
        tasks = [TrialTask(c, s, self.time_limit_s) for c in configs for s in seeds]
        cb = None if progress is None else (lambda d, n, _r: progress(d, n))
        rs = pool.run(tasks, cb, cancel)
        m = len(seeds)
        best, base = rs[:m], rs[m:]
        only_best = sum(1 for a, b in zip(best, base, strict=True) if a.success and not b.success)
        only_base = sum(1 for a, b in zip(best, base, strict=True) if b.success and not a.success)

        def side(xs: Sequence[TrialResult]) -> Side:
            return Side(
                sum(r.success for r in xs), len(xs), _median([r.time_s for r in xs if r.success])
            )

        return Holdout(
            first_seed=seeds[0],
            best=side(best),
            baseline=side(base),
            only_best=only_best,
            only_baseline=only_base,
            p_value=mcnemar_exact(only_best, only_base),
        )

    def importances(self) -> dict[str, float]:
        """Optuna's parameter importances (its default, PED-ANOVA) over the evaluated candidates; {}
        with fewer than three or when every score is equal."""
        import optuna

        cands = self.candidates()
        if len(cands) < 3 or len({c.score for c in cands}) < 2:
            return {}
        try:
            imp = optuna.importance.get_param_importances(self.study)
        except (RuntimeError, ValueError):
            return {}
        return {k: float(v) for k, v in imp.items()}


# ------------------------------------------------------------------ the result


def redact(url: str) -> str:
    """A storage URL without its password (``postgresql://u:***@host/db``)."""
    import re

    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


def commit() -> str:
    """The checkout's commit (``unknown`` outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
            check=False,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def tuned_preset(
    search: Search, candidate: Candidate, holdout: Holdout | None
) -> tuple[Config, dict[str, Any], dict[str, Any]]:
    """What a preset of ``candidate`` holds: its configuration, the ``[control]`` keys
    the space changed, and its provenance record."""
    config = search.config_of(candidate.values)
    control = candidate.control_keys()
    base = search.baseline
    s = search.settings
    prov: dict[str, Any] = {
        "made_by": "boxfish tune",
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "commit": commit(),
        "method": s.method,
        "space": search.space.name,
        "params": {k: _plain(v) for k, v in candidate.values.items()},
        "budget": s.budget,
        "evaluated": search.evaluated,
        "trials_per_candidate": s.per_candidate,
        "train_seeds": [s.seed, s.seed + s.per_candidate - 1],
        "train_success": candidate.success_rate,
        "baseline_train_success": base.success_rate if base else None,
        "study": search.where,
    }
    if holdout is not None:
        prov.update(
            {
                "holdout_seeds": [holdout.first_seed, holdout.first_seed + holdout.best.trials - 1],
                "holdout_success": holdout.best.rate,
                "holdout_ci": list(holdout.best.ci),
                "baseline_holdout_success": holdout.baseline.rate,
                "baseline_holdout_ci": list(holdout.baseline.ci),
                "p_value": holdout.p_value,
                "better": holdout.better,
                "verdict": holdout.verdict(),
            }
        )
    else:
        prov["verdict"] = "not validated on held-out layouts"
    return config, control, prov


def _plain(v: Any) -> Any:
    return float(v) if isinstance(v, float) else v


@dataclass
class Report:
    """The figures of a finished tuning run (the ``--json`` keys)."""

    search: Search
    holdout: Holdout | None
    preset: Path | None
    wall_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        base, best, h = self.search.baseline, self.search.best, self.holdout
        out: dict[str, Any] = {
            "space": self.search.space.name,
            "baseline": {
                "train_success": base.success_rate if base else None,
                "train_score": base.score if base else None,
                "holdout_success": h.baseline.rate if h else None,
                "holdout_ci": list(h.baseline.ci) if h else None,
                "median_time_s": h.baseline.median_time_s if h else None,
            },
            "best": {
                "number": best.number if best else None,
                "params": {k: _plain(v) for k, v in best.values.items()} if best else None,
                "train_success": best.success_rate if best else None,
                "train_score": best.score if best else None,
                "holdout_success": h.best.rate if h else None,
                "holdout_ci": list(h.best.ci) if h else None,
                "median_time_s": h.best.median_time_s if h else None,
            },
            "p_value": h.p_value if h else None,
            "better": h.better if h else False,
            "verdict": h.verdict() if h else "not validated",
            "preset": str(self.preset) if self.preset else None,
            "evaluations": len(self.search.candidates()),
            "trials_per_candidate": self.search.settings.per_candidate,
            "holdout_trials": h.best.trials if h else 0,
            "wall_s": self.wall_s,
        }
        out.update(self.extra)
        return out


def describe_params(space: Space) -> list[str]:
    """One line per parameter: name, bounds, baseline (``--list-space``)."""
    lines = []
    for p in space.params:
        if p.kind == "choice":
            lines.append(f"{p.name}  choice of {list(p.lo)}  (now {p.base})")
        else:
            also = f"  moves {len(p.moves)} set points" if p.moves else ""
            lines.append(f"{p.name}  [{p.lo:.6g}, {p.hi:.6g}]  (now {p.base:.6g}){also}")
    return lines
