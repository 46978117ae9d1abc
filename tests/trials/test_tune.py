"""The tuning search (:mod:`trials.tune`) and ``boxfish tune``: settings, the study on
disk and its refusals, resuming, held-out validation, the preset it saves. A few tiny
searches (K = 2 layouts, 25 simulated seconds, trials run in this process)."""

from __future__ import annotations

import json
import shutil
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from console import cli
from core.config import Config, ConfigError, with_key
from core.presets import apply_preset, load_provenance, save_preset
from trials.batch import TrialTask
from trials.executor import Cancelled, TrialPool
from trials.results import TrialResult
from trials.space import Space, load_space
from trials.tune import (
    TIE_WEIGHT,
    Search,
    StudyError,
    TuneSettings,
    commit,
    generation_size,
    score,
    tuned_preset,
)

SEED = 100_006
"""First training seed (the two layouts 100006 and 100007)."""
TIME_LIMIT_S = 25.0
SPACE = '[tune]\n"control.heading_gain" = [1.0, 2.5]\n"control.contact_gain" = [0.5, 2.0]\n'
BUDGET, K, HOLDOUT = 2, 2, 2


class RecordingPool:
    """A :class:`TrialPool` (run here, in order) that keeps every call's tasks and
    results."""

    def __init__(self) -> None:
        self.pool = TrialPool(1)
        self.calls: list[tuple[list[TrialTask], list[TrialResult]]] = []

    def run(
        self,
        tasks: Sequence[TrialTask],
        progress: Callable[..., None] | None = None,
        cancel: threading.Event | None = None,
    ) -> list[TrialResult]:
        results = self.pool.run(tasks, progress, cancel)
        self.calls.append((list(tasks), results))
        return results


@dataclass
class Tiny:
    root: Path
    config: Config
    space: Space
    settings: TuneSettings
    search: Search
    pool: RecordingPool
    steps: list[list[Any]]

    @property
    def study(self) -> Path:
        return self.root / "study"

    def copy_study(self, tmp_path: Path) -> Path:
        """A copy of the study folder, for a test that adds to it."""
        return Path(shutil.copytree(self.study, tmp_path / "study"))


def settings(**kw: Any) -> TuneSettings:
    base: dict[str, Any] = dict(
        budget=BUDGET, per_candidate=K, seed=SEED, holdout=HOLDOUT, time_limit_s=TIME_LIMIT_S
    )
    return TuneSettings(**{**base, **kw})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Tiny:
    """The baseline and one generation of two candidates over two control keys."""
    root = tmp_path_factory.mktemp("tune")
    path = root / "space.toml"
    path.write_text(SPACE, encoding="utf-8")
    config = Config()
    space = load_space(path, config)
    s = settings()
    search = Search(config, space, s, root / "study")
    pool = RecordingPool()
    steps: list[list[Any]] = []
    search.run(pool, on_step=steps.append)  # type: ignore[arg-type]
    return Tiny(root, config, space, s, search, pool, steps)


# ------------------------------------------------------------------ settings


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        (dict(budget=0), "budget"),
        (dict(budget=-3), "budget"),
        (dict(per_candidate=0), "trials-per-candidate"),
        (dict(holdout=0), "holdout"),
        (dict(seed=-1), "seed"),
        (dict(seed=100, per_candidate=10, holdout_seed=105), "holdout-seed"),
        (dict(seed=100, per_candidate=10, holdout=10, holdout_seed=91), "holdout-seed"),
        (dict(seed=100, per_candidate=10, holdout=50, holdout_seed=60), "holdout-seed"),
        (dict(holdout_seed=-5), "holdout-seed"),
        (dict(time_limit_s=0.0), "time-limit"),
    ],
)
def test_bad_settings_are_refused_naming_the_option(
    kw: dict[str, Any], key: str, tmp_path: Path
) -> None:
    bad = TuneSettings(**kw)
    with pytest.raises(ConfigError) as e:
        bad.validate()
    assert e.value.key == key, str(e.value)
    # a search refuses them before it makes a study folder
    space = load_space("control", Config())
    with pytest.raises(ConfigError) as e2:
        Search(Config(), space, bad, tmp_path / "study")
    assert e2.value.key == key
    assert not (tmp_path / "study").exists()


def test_good_settings_and_their_seeds() -> None:
    s = TuneSettings(seed=100, per_candidate=10, holdout=5, holdout_seed=110).validate()
    assert s.train_seeds == list(range(100, 110)) and s.holdout_seeds == list(range(110, 115))
    assert TuneSettings(seed=100, per_candidate=10, holdout=5, holdout_seed=95).validate()
    d = TuneSettings().validate()
    assert d.first_holdout_seed == d.seed + 1_000_000
    assert not set(d.train_seeds) & set(d.holdout_seeds)
    assert [generation_size(n) for n in (1, 2, 9, 25)] == [4, 6, 10, 13]


# ------------------------------------------------------------------ the score


def result(seed: int, success: bool, time_s: float, final_m: float) -> TrialResult:
    return TrialResult(
        scenario=f"random-{seed}", seed=seed, success=success, time_s=time_s,
        final_distance_m=final_m, final_heading_error_deg=0.0, sync_gap_s=None,
        box_path_m=1.0, efficiency=1.0, situation_counts={}, role_changes=0, wall_contacts=0,
    )  # fmt: skip


def test_the_score_counts_successes_and_breaks_ties_below_one_success() -> None:
    starts = {1: 2.0, 2: 2.0, 3: 1.0}
    fast = [result(1, True, 5.0, 0.05), result(2, False, 25.0, 1.0)]
    slow = [result(1, True, 20.0, 0.05), result(2, False, 25.0, 1.0)]
    stuck = [result(1, True, 5.0, 0.05), result(2, False, 25.0, 3.0)]  # further than it started
    assert score(fast, starts, 25.0) == pytest.approx((1 + TIE_WEIGHT * (0.9 + 0.25) / 2) / 2)
    assert score(stuck, starts, 25.0) == pytest.approx((1 + TIE_WEIGHT * 0.9 / 2) / 2)
    assert score(slow, starts, 25.0) == pytest.approx((1 + TIE_WEIGHT * (0.6 + 0.25) / 2) / 2)
    # faster, or nearer the goal after a failure, scores higher
    assert score(fast, starts, 25.0) > score(slow, starts, 25.0)
    assert score(fast, starts, 25.0) > score(stuck, starts, 25.0)
    for rs in (fast, slow, stuck):
        assert 1 / 2 <= score(rs, starts, 25.0) <= (1 + TIE_WEIGHT) / 2
    # one more success outweighs any tie-break
    none = [result(1, False, 25.0, 0.0), result(3, False, 25.0, 0.0)]
    assert score(none, starts, 25.0) == pytest.approx(TIE_WEIGHT * 0.5 / 2)
    assert score(none, starts, 25.0) < score(slow, starts, 25.0)
    assert score([], starts, 25.0) == 0.0


# ------------------------------------------------------------------ a tiny search


def test_the_baseline_comes_first_on_the_same_seeds_as_the_candidates(tiny: Tiny) -> None:
    search, cands = tiny.search, tiny.search.candidates()
    assert len(cands) == 1 + BUDGET and search.evaluated == BUDGET and search.done
    base = cands[0]
    assert base.number == 0 and base.baseline and search.baseline == base
    assert base.values == tiny.space.values(tiny.space.baseline_units())
    assert base.values == {"control.heading_gain": 1.5, "control.contact_gain": 1.0}
    assert not any(c.baseline for c in cands[1:])
    assert [c.number for c in cands] == list(range(1 + BUDGET))
    assert search.best in cands[1:]
    assert [len(s) for s in tiny.steps] == [1, BUDGET]
    # one call for the baseline, one for the generation: every candidate on seeds S, S+1
    seeds = [SEED, SEED + 1]
    assert len(tiny.pool.calls) == 2
    (base_tasks, base_results), (gen_tasks, gen_results) = tiny.pool.calls
    assert [t.seed for t in base_tasks] == seeds
    assert all(t.config == tiny.config for t in base_tasks)
    assert [t.seed for t in gen_tasks] == seeds * BUDGET
    assert all(t.time_limit_s == TIME_LIMIT_S for t in base_tasks + gen_tasks)
    for i, c in enumerate(cands[1:]):
        for name, v in c.values.items():
            lo, hi = {"control.heading_gain": (1.0, 2.5), "control.contact_gain": (0.5, 2.0)}[name]
            assert lo <= v <= hi
        want = search.config_of(c.values)
        assert all(t.config == want for t in gen_tasks[i * K : (i + 1) * K])
        assert want.control.heading_gain == c.values["control.heading_gain"]
    assert len({tuple(sorted(c.values.items())) for c in cands}) == len(cands)
    # each candidate's figures are those of its own trials
    per = [base_results] + [gen_results[i * K : (i + 1) * K] for i in range(BUDGET)]
    for c, rs in zip(cands, per, strict=True):
        assert [r.seed for r in rs] == seeds
        assert c.trials == K and c.successes == sum(r.success for r in rs)
        assert c.successes / K <= c.score <= (c.successes + TIE_WEIGHT) / K
        times = sorted(r.time_s for r in rs if r.success)
        if times:
            assert c.median_time_s == pytest.approx(sum(times) / len(times))  # K = 2
        else:
            assert c.median_time_s is None


def test_a_spent_budget_evaluates_nothing_more(tiny: Tiny) -> None:
    calls = len(tiny.pool.calls)
    assert tiny.search.planned_trials() == 0
    assert tiny.search.step(tiny.pool) == []  # type: ignore[arg-type]
    assert len(tiny.pool.calls) == calls


def test_a_second_search_in_the_folder_is_refused(tiny: Tiny, tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="--resume") as e:
        Search(tiny.config, tiny.space, tiny.settings, tiny.study)
    assert e.value.key == "study" and str(tiny.study) in str(e.value)
    with pytest.raises(StudyError, match="no study to resume") as e:
        Search(tiny.config, tiny.space, tiny.settings, tmp_path / "empty", resume=True)
    assert e.value.key == "study"


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ("space", "it tunes control.contact_gain, this one does not"),
        ("bounds", "control.heading_gain: its upper bound is 2.5, here 2.0"),
        ("K", "--trials-per-candidate was 2, here 3"),
        ("seed", f"--seed was {SEED}, here {SEED + 1}"),
        ("time limit", "the time limit was 25.0, here 30.0"),
        ("method", "--method was 'defaults', here 'paper'"),
        ("baseline", "the baseline configuration"),
    ],
)
def test_resuming_another_search_is_refused_naming_the_difference(
    change: str, named: str, tiny: Tiny, tmp_path: Path
) -> None:
    config, space, s = tiny.config, tiny.space, tiny.settings
    if change == "space":
        path = tmp_path / "one.toml"
        path.write_text('[tune]\n"control.heading_gain" = [1.0, 2.5]\n', encoding="utf-8")
        space = load_space(path, config)
    elif change == "bounds":
        path = tmp_path / "space.toml"
        path.write_text(SPACE.replace("2.5]", "2.0]"), encoding="utf-8")
        space = load_space(path, config)
    elif change == "K":
        s = settings(per_candidate=3)
    elif change == "seed":
        s = settings(seed=SEED + 1)
    elif change == "time limit":
        s = settings(time_limit_s=30.0)
    elif change == "method":
        s = settings(method="paper")
    else:
        config = with_key(config, "control.rate_hz", 5.0)
    before = tiny.search.candidates()
    with pytest.raises(StudyError) as e:
        Search(config, space, s, tiny.study, resume=True)
    assert e.value.key == "study"
    assert "made for another search" in str(e.value) and named in str(e.value), str(e.value)
    assert tiny.search.candidates() == before


def test_resuming_with_a_larger_budget_continues_the_study(tiny: Tiny, tmp_path: Path) -> None:
    study = tiny.copy_study(tmp_path)
    before = tiny.search.candidates()
    more = Search(tiny.config, tiny.space, settings(budget=BUDGET + 2), study, resume=True)
    assert more.candidates() == before and more.evaluated == BUDGET and not more.done
    assert more.planned_trials() == 2 * K
    pool = RecordingPool()
    more.run(pool)  # type: ignore[arg-type]
    after = more.candidates()
    assert after[: len(before)] == before
    assert [c.number for c in after] == list(range(len(before) + 2))
    assert more.evaluated == BUDGET + 2 and more.done and more.baseline == before[0]
    # only the two new candidates ran (the baseline is not run again)
    assert [[t.seed for t in tasks] for tasks, _ in pool.calls] == [[SEED, SEED + 1] * 2]
    old = {tuple(sorted(c.values.items())) for c in before}
    assert all(tuple(sorted(c.values.items())) not in old for c in after[len(before) :])
    # a stop set before the run evaluates nothing more
    stop = threading.Event()
    stop.set()
    again = Search(tiny.config, tiny.space, settings(budget=BUDGET + 6), study, resume=True)
    idle = RecordingPool()
    again.run(idle, stop=stop)  # type: ignore[arg-type]
    assert idle.calls == [] and again.candidates() == after


def test_a_cancelled_generation_never_counts_and_resume_goes_on(tiny: Tiny, tmp_path: Path) -> None:
    study = tiny.copy_study(tmp_path)
    before = tiny.search.candidates()
    more = Search(tiny.config, tiny.space, settings(budget=BUDGET + 1), study, resume=True)
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled):
        more.step(TrialPool(1), cancel=cancel)
    assert more.candidates() == before
    again = Search(tiny.config, tiny.space, settings(budget=BUDGET + 1), study, resume=True)
    got = again.step(RecordingPool())  # type: ignore[arg-type]
    assert len(got) == 1 and again.candidates()[: len(before)] == before
    assert again.done


# ------------------------------------------------------------------ held out


def test_validation_pairs_the_best_with_the_baseline_on_held_out_seeds(tiny: Tiny) -> None:
    search = tiny.search
    best = search.best
    assert best is not None
    pool = RecordingPool()
    progress: list[tuple[int, int]] = []
    h = search.validate(pool, progress=lambda d, n: progress.append((d, n)))  # type: ignore[arg-type]
    held = [SEED + 1_000_000 + i for i in range(HOLDOUT)]
    assert h.first_seed == held[0]
    assert h.best.trials == h.baseline.trials == HOLDOUT
    ((tasks, results),) = pool.calls
    assert [t.seed for t in tasks] == held * 2
    assert all(t.config == search.config_of(best.values) for t in tasks[:HOLDOUT])
    assert all(t.config == tiny.config for t in tasks[HOLDOUT:])
    assert not set(held) & set(tiny.settings.train_seeds)
    ours, theirs = results[:HOLDOUT], results[HOLDOUT:]
    assert h.best.successes == sum(r.success for r in ours)
    assert h.baseline.successes == sum(r.success for r in theirs)
    assert h.only_best == sum(a.success and not b.success for a, b in zip(ours, theirs))
    assert h.only_baseline == sum(b.success and not a.success for a, b in zip(ours, theirs))
    assert 0.0 <= h.p_value <= 1.0
    assert h.better == (h.p_value < 0.05 and h.only_best > h.only_baseline)
    for side in (h.best, h.baseline):
        lo, hi = side.ci
        assert 0.0 <= lo <= side.rate <= hi <= 1.0
    assert "held-out layouts" in h.verdict() and f"{held[0]}-{held[-1]}" in h.verdict()
    assert progress == [(i, 2 * HOLDOUT) for i in range(1, 2 * HOLDOUT + 1)]


def test_validating_before_any_candidate_is_refused(tmp_path: Path) -> None:
    space = load_space("control", Config())
    search = Search(Config(), space, settings(), tmp_path / "study")
    with pytest.raises(ValueError, match="no candidate"):
        search.validate(RecordingPool())  # type: ignore[arg-type]


def test_the_tuned_preset_carries_its_provenance_and_control_values(
    tiny: Tiny, tmp_path: Path
) -> None:
    search = tiny.search
    best = search.best
    assert best is not None
    holdout = search.validate(RecordingPool())  # type: ignore[arg-type]
    config, control, prov = tuned_preset(search, best, holdout)
    assert control == {
        "heading_gain": best.values["control.heading_gain"],
        "contact_gain": best.values["control.contact_gain"],
    }
    presets = tmp_path / "presets"
    path = save_preset(config.fuzzy, "tiny", presets, control=control, provenance=prov,
                       force=False)  # fmt: skip
    assert path == presets / "tiny.toml"
    got = load_provenance("tiny", presets)
    assert got["space"] == str(tiny.root / "space.toml")
    assert got["budget"] == BUDGET and got["evaluated"] == BUDGET
    assert got["trials_per_candidate"] == K
    assert got["train_seeds"] == [SEED, SEED + K - 1]
    assert got["holdout_seeds"] == [SEED + 1_000_000, SEED + 1_000_000 + HOLDOUT - 1]
    assert got["p_value"] == holdout.p_value and got["better"] == holdout.better
    assert got["commit"] == commit() and got["commit"]
    assert got["params"] == best.values
    assert got["train_success"] == best.success_rate
    assert got["holdout_success"] == holdout.best.rate
    loaded = apply_preset(Config(), "tiny", presets)
    assert loaded.control.heading_gain == best.values["control.heading_gain"]
    assert loaded.control.contact_gain == best.values["control.contact_gain"]
    assert loaded == config
    with pytest.raises(ConfigError, match="exists") as e:
        save_preset(config.fuzzy, "tiny", presets, control=control, provenance=prov,
                    force=False)  # fmt: skip
    assert e.value.key == "preset"
    assert load_provenance("tiny", presets) == got


# ------------------------------------------------------------------ the command line


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, f"expected one line, got {lines!r}"
    return lines[0]


def test_boxfish_tune_end_to_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("space.toml").write_text(SPACE, encoding="utf-8")
    study = tmp_path / "study"
    argv = ["tune", "--space", "space.toml", "--budget", "1", "--trials-per-candidate", "2",
            "--holdout", "2", "--time-limit", "25", "--study", str(study), "--name", "tiny",
            "--workers", "1", "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert set(out["baseline"]) >= {"train_success", "holdout_success", "holdout_ci"}
    assert set(out["best"]) >= {"params", "train_success", "holdout_success", "holdout_ci",
                                "median_time_s"}  # fmt: skip
    for key in ("p_value", "better", "preset", "evaluations", "wall_s"):
        assert key in out, key
    assert set(out["best"]["params"]) == {"control.heading_gain", "control.contact_gain"}
    assert out["evaluations"] == 2 and out["trials_per_candidate"] == 2
    assert out["holdout_trials"] == 2
    assert 0.0 <= out["p_value"] <= 1.0 and isinstance(out["better"], bool)
    for side in ("baseline", "best"):
        lo, hi = out[side]["holdout_ci"]
        assert 0.0 <= lo <= out[side]["holdout_success"] <= hi <= 1.0
        assert out[side]["train_success"] in (0.0, 0.5, 1.0)
    assert isinstance(out["wall_s"], float)
    preset = tmp_path / "presets" / "tiny.toml"
    assert preset.is_file() and Path(out["preset"]).resolve() == preset
    prov = load_provenance("tiny", tmp_path / "presets")
    assert prov["space"] == "space.toml" and prov["budget"] == 1
    for picture in ("search.png", "sets.png"):
        p = study / picture
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", picture
    # the same name again, without --force: refused before any work, in one line
    journal = (study / "study.journal").read_bytes()
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    line = one_line(captured.err)
    assert line.startswith("boxfish: ") and "'tiny'" in line and "--force" in line
    assert captured.out == ""
    assert (study / "study.journal").read_bytes() == journal
    # a budget of 0
    assert cli.main(["tune", "--budget", "0", "--study", str(tmp_path / "other")]) == 2
    captured = capsys.readouterr()
    assert one_line(captured.err).startswith("boxfish: config error: budget: ")
    assert captured.out == "" and not (tmp_path / "other").exists()


def test_a_study_cut_off_before_it_recorded_anything_counts_as_none(tmp_path: Path) -> None:
    """A Ctrl-C between creating the journal and recording the study's settings leaves
    an empty study: a new search may start there, and a resume is refused."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    study = tmp_path / "study"
    study.mkdir()
    storage = JournalStorage(JournalFileBackend(str(study / "study.journal")))
    optuna.create_study(study_name="boxfish-tune", storage=storage, direction="maximize")
    config = Config()
    space = load_space("control", config)
    with pytest.raises(ConfigError, match="no study to resume"):
        Search(config, space, settings(), study, resume=True)
    search = Search(config, space, settings(), study)
    assert search.study.user_attrs["boxfish"]["per_candidate"] == settings().per_candidate


def test_a_storage_url_is_named_without_its_password() -> None:
    from trials.tune import redact

    assert (
        redact("postgresql://lab:s3cret@db.example/tune") == "postgresql://lab:***@db.example/tune"
    )
    assert redact("sqlite:///runs/tune.db") == "sqlite:///runs/tune.db"
