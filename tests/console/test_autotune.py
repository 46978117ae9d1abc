"""The Fuzzy tab's Auto-tune without a browser: :class:`console.autotune.AutoTuner` on a
small pool, and the actions of :class:`console.autotune_view.AutoTuneView` (start,
validate, apply, save) through the workbench's operator gate.

Every search here is tiny (budget 2, K 2, M 2, trials cut at 8 s simulated) and runs on
two worker processes; every wait is for a status the tuner publishes (its ``serial``,
``running``, ``done``) or for the session to have applied what was sent
(:meth:`Session.flush`), never for time.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import GUARD_S, make_console, wait_until

from console.app import Console
from console.autotune import AutoTuner, TuneStatus
from console.commands import Reset, SetControl
from console.snapshot import RunState
from core.config import Config, ConfigError, FuzzyConfig, config_from_dict
from trials.executor import TrialPool

BUDGET, K, M = 2, 2, 2
TIME_LIMIT_S = 8.0


class Where:
    """Stands for the markdown next to a control: the view writes its outcome here."""

    content = ""


def small_pool() -> TrialPool:
    return TrialPool(2, nice=10)


def _statuses(tuner: AutoTuner) -> list[TuneStatus]:
    """Record every status ``tuner`` publishes from now on (in publication order)."""
    seen: list[TuneStatus] = []
    publish = tuner._publish  # noqa: SLF001

    def record(**changes: Any) -> None:
        publish(**changes)
        seen.append(tuner.status)

    tuner._publish = record  # type: ignore[method-assign]  # noqa: SLF001
    return seen


def _finished(tuner: AutoTuner, what: str) -> TuneStatus:
    """Wait for the search or validation under way to end; its last status."""
    status = tuner.wait(GUARD_S)
    assert not status.running, f"waited {GUARD_S:g} s (hang guard) for {what}; saw {status}"
    return status


# ------------------------------------------------------------------ the tuner alone


@pytest.fixture
def tuner(tmp_path: Path) -> Iterator[AutoTuner]:
    t = AutoTuner(small_pool, runs_dir=str(tmp_path / "runs"))
    yield t
    t.close()


def test_a_search_publishes_the_baseline_first_then_the_candidates(
    tuner: AutoTuner, tmp_path: Path
) -> None:
    seen = _statuses(tuner)
    config = Config.default()
    assert tuner.start(config, "control", budget=BUDGET, per_candidate=K, time_limit_s=TIME_LIMIT_S)
    status = _finished(tuner, "the search")
    assert status.error is None, status.error
    assert status.phase == "" and status.space == "control" and status.budget == BUDGET
    # the serial grows with every status, and every status but the last is running
    serials = [s.serial for s in seen]
    assert serials == sorted(set(serials)) and seen[-1] is status
    assert all(s.running for s in seen[:-1])
    # one trial per layout: the baseline's K and each candidate's K
    assert status.total == K * (BUDGET + 1) and status.done == status.total
    # the first status with scores has the baseline alone: index 0, its own score
    first = next(s for s in seen if s.scores)
    assert len(first.scores) == 1 and first.best is None
    assert first.baseline is not None and first.baseline.baseline
    assert first.scores[0] == (0, first.baseline.score)
    # then the candidates, after it, the baseline still first
    assert [i for i, _ in status.scores] == list(range(BUDGET + 1))
    assert status.scores[0] == (0, status.baseline.score) == first.scores[0]
    assert status.baseline == first.baseline and status.baseline.trials == K
    best = status.best
    assert best is not None and not best.baseline and best.trials == K
    assert (best.number, best.score) in status.scores[1:]
    assert best.score == max(v for _, v in status.scores[1:])
    # what the best candidate is, as a configuration: its fuzzy tuning (the control
    # space leaves the sets alone) and the gains it changed
    assert status.best_fuzzy == config.fuzzy
    assert status.best_control and all(
        status.best_control[k.partition(".")[2]] == v for k, v in best.values.items()
    )
    assert "2 candidates" in status.message
    # the study went to the runs folder given
    assert Path(status.study).parent == tmp_path / "runs" and Path(status.study).is_dir()


def test_cancel_mid_search_stops_it_and_keeps_whole_generations(tuner: AutoTuner) -> None:
    # a budget far beyond what runs before the cancel: it is cancelled mid-search
    assert tuner.start(
        Config.default(), "control", budget=200, per_candidate=K, time_limit_s=TIME_LIMIT_S
    )
    wait_until(
        lambda: tuner.status.done > 0, "the first trial of the search", seen=lambda: tuner.status
    )
    # one search at a time
    assert not tuner.start(Config.default(), "control", budget=BUDGET, per_candidate=K)
    tuner.cancel()
    status = _finished(tuner, "the cancelled search to stop")
    assert not status.running and status.phase == "" and status.error is None
    assert "cancelled" in status.message, status.message
    # a generation cut off never counts: only the candidates of whole ones are shown
    kept = max(0, len(status.scores) - 1)
    assert f"({kept} candidates kept)" in status.message and kept < 200
    # and a new search can start afterwards
    assert tuner.start(
        Config.default(), "control", budget=1, per_candidate=1, time_limit_s=TIME_LIMIT_S
    )
    assert _finished(tuner, "the next search").error is None


def test_validate_runs_the_best_candidate_on_held_out_layouts(tuner: AutoTuner) -> None:
    # nothing to validate before a search
    assert not tuner.validate(M)
    assert tuner.start(
        Config.default(), "control", budget=BUDGET, per_candidate=K, time_limit_s=TIME_LIMIT_S
    )
    searched = _finished(tuner, "the search")
    assert searched.best is not None and searched.holdout is None
    assert searched.holdout_of is None
    with pytest.raises(ConfigError) as e:
        tuner.validate(0)
    assert e.value.key == "holdout"
    assert tuner.status.serial == searched.serial  # refused before anything ran
    assert tuner.validate(M)
    status = _finished(tuner, "the held-out validation")
    assert status.error is None, status.error
    assert status.holdout is not None and status.holdout_of == searched.best.number
    h = status.holdout
    assert h.best.trials == h.baseline.trials == M
    assert h.first_seed == 100_000 + 1_000_000  # the held-out seeds, not the training ones
    assert status.total == status.done == 2 * M
    assert status.message.startswith(h.verdict())
    # the search's figures are kept
    assert status.scores == searched.scores and status.best == searched.best
    # the preset of the best candidate carries the verdict
    parts = tuner.preset_parts()
    assert parts is not None
    _fuzzy, control, prov = parts
    assert control == status.best_control
    assert prov["verdict"] == h.verdict() and prov["space"] == "control"


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"space": "control", "budget": 0, "per_candidate": K}, "budget"),
        ({"space": "control", "budget": BUDGET, "per_candidate": 0}, "trials-per-candidate"),
        ({"space": "nowhere", "budget": BUDGET, "per_candidate": K}, "space"),
    ],
)
def test_bad_settings_are_refused_before_anything_runs(
    tuner: AutoTuner, tmp_path: Path, kwargs: dict[str, Any], key: str
) -> None:
    before = tuner.status
    with pytest.raises(ConfigError) as e:
        tuner.start(Config.default(), **kwargs)
    assert e.value.key == key and key in str(e.value)
    assert tuner.status is before and not tuner.running
    assert tuner.wait(0.0) is before  # no thread was started
    assert not (tmp_path / "runs").exists()  # no study either


# ------------------------------------------------------------------ through the console


@pytest.fixture(scope="module")
def console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    c = make_console()
    c.workbench.evaluate_time_limit_s = TIME_LIMIT_S
    yield c
    c.close()


OPERATOR = 1
"""A client id: the loopback console trusts every one (a browser's stands here)."""


@pytest.fixture
def bench(console: Console, tmp_path: Path) -> Iterator[Console]:
    """The console on the paper defaults and the default gains, its presets in a fresh
    folder, and a fresh tuner (small pool, studies in tmp) as its Auto-tune's."""
    wb = console.workbench
    assert console.panel.access.is_operator(OPERATOR)
    wb.presets_dir = str(tmp_path / "presets")
    assert wb.reset_to_paper(OPERATOR)
    console.session.submit(SetControl(Config.default().control))
    console.session.submit(Reset("paper", 0))
    snap = console.session.flush(GUARD_S)  # both applied
    assert snap.state is RunState.READY and snap.time_s == 0.0, snap
    assert console.session.config.control == Config.default().control
    tuner = AutoTuner(small_pool, runs_dir=str(tmp_path / "runs"))
    old = wb.autotuner
    wb.autotuner = wb.autotune.tuner = tuner
    yield console
    tuner.close()
    wb.autotuner = wb.autotune.tuner = old


def _search(console: Console, space: str) -> TuneStatus:
    """A tiny search started through the view, as an operator; its final status."""
    where = Where()
    assert console.workbench.autotune.start(OPERATOR, space, BUDGET, K, where=where)
    assert where.content == ""
    status = _finished(console.workbench.autotuner, f"the {space} search")
    assert status.error is None and status.best is not None, status
    return status


def test_apply_puts_the_candidates_gains_in_force(bench: Console) -> None:
    wb, session = bench.workbench, bench.session
    before = session.config
    status = _search(bench, "control")
    assert status.best_control
    where = Where()
    assert wb.autotune.apply(OPERATOR, where=where)
    assert f"Candidate #{status.best.number} in force" in where.content
    session.flush(GUARD_S)  # the SetControl is applied
    want = config_from_dict({"control": status.best_control}, base=before).control
    assert want != before.control
    assert session.config.control == want
    for k, v in status.best_control.items():
        assert getattr(session.config.control, k) == v
    ctrl = session._controller  # noqa: SLF001 (what the loop steps)
    assert ctrl.config.control == want
    # the control space leaves the sets alone
    assert wb.tuning.fuzzy == status.best_fuzzy == before.fuzzy
    # and the next search starts from the gains in force, and Evaluate runs with them
    assert wb.config_in_force().control == want
    assert wb.evaluator.config.control == want


def test_loading_a_tuned_preset_puts_its_gains_in_force_too(bench: Console) -> None:
    wb, session = bench.workbench, bench.session
    status = _search(bench, "control")
    where = Where()
    assert wb.autotune.save(OPERATOR, "tuned-gains", where=where), where.content
    session.submit(SetControl(Config.default().control))
    session.flush(GUARD_S)
    assert session.config.control == Config.default().control
    assert wb.load(OPERATOR, "tuned-gains", where=where), where.content
    session.flush(GUARD_S)
    want = config_from_dict({"control": status.best_control}, base=Config.default()).control
    assert session.config.control == want and want != Config.default().control
    assert wb.evaluator.config.control == want


def test_apply_puts_the_candidates_sets_in_force(bench: Console) -> None:
    wb, session = bench.workbench, bench.session
    control = session.config.control
    paper = wb.tuning
    status = _search(bench, "fuzzy")
    assert status.best_fuzzy is not None and status.best_fuzzy != paper.fuzzy
    assert status.best_control == {} and status.sets_png is not None
    assert status.sets_png.startswith(b"\x89PNG")
    assert wb.autotune.apply(OPERATOR, where=Where())
    assert wb.tuning.fuzzy == status.best_fuzzy
    assert wb.tuning.revision > paper.revision and wb.tuning.dirty
    sent = wb.controllers
    assert sent[0].spec == status.best_fuzzy.sync and sent[1].spec == status.best_fuzzy.push
    session.flush(GUARD_S)
    ctrl = session._controller  # noqa: SLF001
    assert (ctrl.sync, ctrl.push) == sent
    assert session.config.control == control  # no gains in this space


def test_save_as_preset_writes_the_provenance_and_never_overwrites(
    bench: Console, tmp_path: Path
) -> None:
    wb = bench.workbench
    status = _search(bench, "control")
    where = Where()
    served = wb._presets_serial  # noqa: SLF001
    assert wb.autotune.save(OPERATOR, "tuned-a", where=where)
    path = Path(wb.presets_dir) / "tuned-a.toml"
    assert path.is_file() and "Saved preset" in where.content
    assert wb._presets_serial > served  # noqa: SLF001 (the preset lists refresh)
    doc = tomllib.loads(path.read_text())
    prov = doc["provenance"]
    assert prov["space"] == "control" and prov["verdict"] == "not validated on held-out layouts"
    assert prov["budget"] == BUDGET and prov["trials_per_candidate"] == K
    assert doc["control"] == status.best_control
    assert FuzzyConfig() == wb.tuning.fuzzy  # saving puts nothing in force
    # the same name again is refused, the file untouched
    written = path.read_bytes()
    again = Where()
    assert not wb.autotune.save(OPERATOR, "tuned-a", where=again)
    assert "Refused" in again.content and "exists" in again.content
    assert path.read_bytes() == written
    # validated, the verdict is the held-out one
    assert wb.autotune.validate(OPERATOR, M, where=Where())
    validated = _finished(wb.autotuner, "the held-out validation")
    assert validated.holdout_of == status.best.number
    assert wb.autotune.save(OPERATOR, "tuned-b", where=Where())
    prov_b = tomllib.loads((Path(wb.presets_dir) / "tuned-b.toml").read_text())["provenance"]
    assert prov_b["verdict"] == validated.holdout.verdict()
    assert prov_b["holdout_seeds"] == [1_100_000, 1_100_000 + M - 1]


def test_save_as_preset_refuses_a_path_for_a_name(bench: Console, tmp_path: Path) -> None:
    """The field says "letters, digits, - _ ." (like the workbench's own Save as): a
    path typed there must not write a file elsewhere on the console's machine."""
    wb = bench.workbench
    _search(bench, "control")
    elsewhere = tmp_path / "elsewhere" / "escaped.toml"
    elsewhere.parent.mkdir()
    where = Where()
    saved = wb.autotune.save(OPERATOR, str(elsewhere), where=where)
    assert not elsewhere.exists(), "a preset name that is a path wrote outside presets_dir"
    assert not saved and "Refused" in where.content


def test_the_view_refuses_bad_settings_and_a_second_search(bench: Console) -> None:
    wb = bench.workbench
    tuner = wb.autotuner
    before = tuner.status
    where = Where()
    assert not wb.autotune.start(OPERATOR, "control", 0, K, where=where)
    assert "Refused" in where.content and "budget" in where.content
    assert not wb.autotune.start(OPERATOR, "everything", BUDGET, K, where=where)
    assert "Unknown space" in where.content
    assert tuner.status is before and not tuner.running
    # nothing to validate, apply or save yet
    for action in (
        lambda w: wb.autotune.validate(OPERATOR, M, where=w),
        lambda w: wb.autotune.apply(OPERATOR, where=w),
        lambda w: wb.autotune.save(OPERATOR, "nothing", where=w),
    ):
        w = Where()
        assert not action(w) and "⚠" in w.content
    assert not Path(wb.presets_dir, "nothing.toml").exists()
    # while one runs, a second is refused
    assert wb.autotune.start(OPERATOR, "control", 200, K, where=where)
    second = Where()
    assert not wb.autotune.start(OPERATOR, "control", BUDGET, K, where=second)
    assert "already running" in second.content
    wb.autotune.tuner.cancel()
    assert "cancelled" in _finished(tuner, "the cancelled search").message


def test_the_gate_refuses_an_unknown_client(bench: Console) -> None:
    """``None`` is no browser: even the loopback console refuses it every action."""
    wb = bench.workbench
    tuner = wb.autotuner
    assert not bench.panel.access.is_operator(None)
    before, tuning = tuner.status, wb.tuning
    refused = len(bench.panel.gate.refused)
    assert not wb.autotune.start(None, "control", BUDGET, K)
    assert tuner.status is before and not tuner.running
    # with a candidate there, the other actions are refused too
    status = _search(bench, "control")
    control = bench.session.config.control
    assert not wb.autotune.validate(None, M)
    assert not wb.autotune.apply(None)
    assert not wb.autotune.save(None, "by-nobody")
    assert tuner.status is status and wb.tuning is tuning
    bench.session.flush(GUARD_S)
    assert bench.session.config.control == control
    assert not Path(wb.presets_dir, "by-nobody.toml").exists()
    assert [w for c, w in bench.panel.gate.refused[refused:] if c is None] == [
        "start auto-tuning",
        "validate a tuned candidate",
        "apply a tuned candidate",
        "save a tuned preset",
    ]
