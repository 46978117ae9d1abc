"""The fuzzy workbench without a browser: edits and their validation, presets through
the workbench, surfaces against ``evaluate``, the operator gate, paired evaluations."""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import GUARD_S, free_port, make_console, snapshot, wait_until

from console.app import Console
from console.commands import Reset
from console.snapshot import RunState
from console.tuning import (
    Comparison,
    Evaluator,
    Tuning,
    format_consequent,
    parse_consequent,
    refusal,
    unit_of,
)
from console.workbench_render import colormap, compute_surface, membership_data, rules_html
from core.config import Config, ConfigError, FuzzyConfig
from core.decision import FuzzyTrace
from core.fuzzy import Variable
from core.fuzzy_spec import paper_sync_rules
from core.presets import save_preset

PAPER = Tuning(FuzzyConfig())


# ------------------------------------------------------------------ edits, validation


def test_a_valid_edit_gives_a_new_tuning_and_leaves_the_old_one() -> None:
    t = PAPER.with_point("sync", "WL", "M", 1, 1.2)
    assert t.spec("sync").inputs["WL"].sets["M"].points == (0.3, 1.2, 1.8)
    assert PAPER.spec("sync").inputs["WL"].sets["M"].points == (0.3, 0.9, 1.8)
    assert t.revision == PAPER.revision + 1 and t.dirty and not PAPER.dirty
    # only WL changed: WR keeps the paper's sets
    assert t.spec("sync").inputs["WR"] == PAPER.spec("sync").inputs["WR"]
    # and the controller built from it differs where the set matters
    old, new = PAPER.controller("sync"), t.controller("sync")
    assert new.evaluate(WL=1.0, WR=0.9) != old.evaluate(WL=1.0, WR=0.9)


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        # b above c: unordered breakpoints
        (lambda t: t.with_point("sync", "WL", "M", 1, 2.5), "fuzzy.sync.inputs.WL.sets.M.points",
         "a <= b <= c"),
        # beyond the universe's upper edge
        (lambda t: t.with_point("sync", "WL", "L", 3, 3.5), "fuzzy.sync.inputs.WL.sets.L.points",
         "outside the universe"),
        # a trapezoid's d below its c
        (lambda t: t.with_point("sync", "WR", "S", 3, 0.25), "fuzzy.sync.inputs.WR.sets.S.points",
         "a <= b <= c <= d"),
        # NM now ends where NS starts, both 0 there (and NB ended before): no rule fires
        (lambda t: t.with_point("push", "theta", "NM", 2, -0.45), "fuzzy.push.inputs.theta.sets",
         "no set covers x = -0.45"),
        (lambda t: t.with_point("push", "theta", "Z", 0, math.nan),
         "fuzzy.push.inputs.theta.sets.Z.points", "finite"),
        (lambda t: t.with_universe("sync", "VL", 0.1, 0.05), "fuzzy.sync.outputs.VL.universe",
         "lo < hi"),
        # shrinking theta's universe: NB's shoulder follows the edge past its own c
        (lambda t: t.with_universe("push", "theta", -0.6, math.pi),
         "fuzzy.push.inputs.theta.sets.NB.points", "a <= b <= c <= d"),
        # shrinking VL's universe under a set that does not touch the edge
        (lambda t: t.with_universe("sync", "VL", 0.0, 0.1),
         "fuzzy.sync.outputs.VL.sets.M.points", "outside the universe"),
        (lambda t: t.with_consequent("sync", 0, {"VL": "X"}), "fuzzy.sync.rules[0].then.VL",
         "no set 'X'"),
        (lambda t: t.with_consequent("sync", 9, {"VL": "S"}), "fuzzy.sync.rules[9]", "no rule 9"),
        (lambda t: t.with_defuzz("mean_of_max"), "fuzzy.defuzz", "centre_average"),
    ],
)  # fmt: skip
def test_invalid_edits_are_refused_naming_the_key(edit: Any, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        edit(PAPER)
    assert err.value.key == key, str(err.value)
    assert words in str(err.value)
    text = refusal(err.value)
    assert text.startswith("Refused") and key in text and "last valid sets stay in force" in text


def test_universe_edges_carry_the_shoulders() -> None:
    wide = PAPER.with_universe("sync", "WL", 0.0, 4.0)
    wl = wide.spec("sync").inputs["WL"]
    assert wl.universe == (0.0, 4.0)
    assert wl.sets["L"].points == (0.9, 1.8, 4.0, 4.0)  # the shoulder follows the edge
    assert wl.sets["M"].points == (0.3, 0.9, 1.8)  # inner sets stay
    assert wide.controller("sync").evaluate(WL=3.5, WR=1.0)  # no gap at 3.5 m
    narrow = PAPER.with_universe("push", "VL", 0.0, 0.18)
    assert narrow.spec("push").outputs["VL"].sets["F"].points == (0.08, 0.115, 0.18, 0.18)
    back = wide.with_universe("sync", "WL", 0.0, 3.0)
    assert back.spec("sync") == PAPER.spec("sync")


def test_consequents_and_reset_to_paper_rules() -> None:
    t = PAPER.with_consequent("sync", 4, {"VL": "M", "VR": "S"})
    assert t.spec("sync").rules[4].then == {"VL": "M", "VR": "S"}
    assert t.spec("sync").rules[3] == paper_sync_rules()[3]
    back = t.with_paper_rules("sync")
    assert back.spec("sync") == PAPER.spec("sync") and not back.dirty
    text = format_consequent({"VL": "M", "VR": "S"})
    assert text == "VL M · VR S" and parse_consequent(text, t.spec("sync")) == {
        "VL": "M",
        "VR": "S",
    }
    with pytest.raises(ConfigError):
        parse_consequent("VL Q · VR S", t.spec("sync"))


def test_display_units_round_trip_the_universe_edges() -> None:
    deg = unit_of("theta")
    assert deg.label == "deg" and deg.si(180.0) == math.pi and deg.si(-180.0) == -math.pi
    assert unit_of("VL").label == "mm/s" and unit_of("VL").si(30.0) == 0.03
    assert unit_of("WR").label == "m"


# ----------------------------------------------------------------- plots and viewers


def test_membership_data_samples_the_breakpoints_and_marks_the_input() -> None:
    var = Variable.from_spec("WL", PAPER.spec("sync").inputs["WL"])
    x, s, m, l_, line = membership_data(var, unit_of("WL"), marker=1.25)
    for label, ys in zip(var.terms, (s, m, l_), strict=True):
        mf = var.terms[label]
        for p in mf.points:  # every breakpoint is a sample, at its exact membership
            i = int(np.flatnonzero(x == p)[0])
            assert ys[i] == pytest.approx(mf(p))
        np.testing.assert_allclose(ys, mf.sample(x))
    at = np.flatnonzero(~np.isnan(line))
    assert list(x[at]) == [1.25, 1.25] and list(line[at]) == [0.0, 1.0]
    assert np.all(np.diff(x) >= 0)
    speed = Variable.from_spec("VL", PAPER.spec("sync").outputs["VL"])
    xs, *_rest, none = membership_data(speed, unit_of("VL"))
    assert xs[-1] == pytest.approx(200.0) and np.all(np.isnan(none))  # mm/s, no marker


def test_rule_viewer_shows_each_rules_firing() -> None:
    ctrl = PAPER.controller("sync")
    trace = ctrl.evaluate_trace(WL=0.8, WR=0.5)
    page = rules_html("sync", PAPER.spec("sync"), paper_sync_rules(), trace)
    for k, w in enumerate(trace.firing):
        assert f'data-rule="{k}" data-firing="{w:.4f}"' in page
        assert f"width:{100.0 * w:.1f}%" in page
    assert "VL " in page and 'class="ed"' not in page  # nothing edited
    edited = PAPER.with_consequent("sync", 0, {"VL": "S"})
    assert 'class="ed"' in rules_html("sync", edited.spec("sync"), paper_sync_rules(), trace)
    blank = FuzzyTrace("sync", {"WL": 0.0, "WR": 0.0}, {"VL": 0.0, "VR": 0.0}, ())
    assert 'data-firing="0.0000"' in rules_html("sync", PAPER.spec("sync"), paper_sync_rules(),
                                                blank)  # fmt: skip
    # the table names the snapshot it shows (what a browser test waits for), if told
    assert "data-seq" not in page
    named = rules_html("sync", PAPER.spec("sync"), paper_sync_rules(), trace, seq=41)
    assert '<table class="wbt" data-controller="sync" data-seq="41">' in named


def test_rule_viewer_marks_new_rules_weights_products_and_probes() -> None:
    spec = PAPER.spec("sync")
    trace = PAPER.controller("sync").evaluate_trace(WL=0.8, WR=0.5)
    page = rules_html("sync", spec, paper_sync_rules(), trace)
    assert "data-new" not in page and "data-probe" not in page and "<th>weight</th>" not in page
    marked = rules_html("sync", spec, paper_sync_rules(), trace, fresh=(2, 7), probe=True)
    assert marked.count('data-new="1"') == 2 and 'data-rule="2" data-firing' in marked
    assert '<table class="wbt" data-controller="sync" data-probe="1">' in marked
    weighed = dataclasses.replace(spec, rules=(
        dataclasses.replace(spec.rules[0], weight=0.25), *spec.rules[1:]),
        and_method="product")  # fmt: skip
    page = rules_html("sync", weighed, paper_sync_rules(), trace)
    assert "<th>weight</th>" in page and "<td>0.25</td>" in page and "AND = product" in page


def test_probing_and_the_evaluate_baseline_are_refused_where_they_must_be(
    bench: Console,
) -> None:
    wb, op = bench.workbench, _operator(bench)
    assert wb.probe(op, "sync", {"WL": 1.0, "WR": 0.2}) and "sync" in wb.probing
    assert wb.probe(op, "push", {"theta": 0.3}) and wb.probing["push"] == {"theta": 0.3}
    # a bad probe is a one-line refusal, and nothing changes
    for bad in ({"WL": 1.0}, {"WL": math.nan, "WR": 0.0}):
        assert not wb.probe(op, "sync", bad)
    assert wb.probing["sync"] == {"WL": 1.0, "WR": 0.2}
    assert wb.release(op, "sync") and wb.release(op, "push") and wb.probing == {}
    # a baseline preset that does not exist, or is not a name, is refused
    assert not wb.evaluate(op, 1, baseline="no-such-preset")
    assert not wb.evaluate(op, 1, baseline="../../etc/passwd")
    assert not wb.evaluator.running


@pytest.mark.parametrize("defuzz", ["centre_average", "centroid"])
def test_surface_equals_evaluate_on_its_grid(defuzz: str) -> None:
    t = PAPER.with_defuzz(defuzz).with_point("sync", "WL", "M", 1, 1.1)
    sync = t.controller("sync")
    s = compute_surface(sync, grid2=13)
    wl, wr = s.grid["WL"], s.grid["WR"]
    assert wl[0] == 0.0 and wl[-1] == 3.0 and len(wr) == 13
    for i, a in enumerate(wl):
        for j, b in enumerate(wr):
            out = sync.evaluate(WL=float(a), WR=float(b))
            assert s.values["VL"][i, j] == out["VL"] and s.values["VR"][i, j] == out["VR"]
    # the heat map shows those values: a pixel inside a grid cell has its colour
    hm = s.heatmap
    assert hm is not None
    for out in ("VL", "VR"):
        for i, j in ((0, 12), (6, 3), (12, 0), (9, 9)):
            px, py = hm.pixel(out, float(wl[i]) + 0.05, float(wr[j]) - 0.05)
            expect = colormap(np.array([s.values[out][i, j]]), 0.0, 0.2)[0]
            got = hm.image[py, px]
            assert np.all(np.abs(got.astype(int) - expect) <= 1) or np.all(
                np.abs(got.astype(int) - (expect * 0.55).astype(int)) <= 1  # an iso-line
            ), (out, i, j, got, expect)
    push = t.controller("push")
    c = compute_surface(push, grid1=37)
    assert c.heatmap is None
    for k, th in enumerate(c.grid["theta"]):
        out = push.evaluate(theta=float(th))
        assert c.values["VL"][k] == out["VL"] and c.values["VR"][k] == out["VR"]


# ---------------------------------------------------------- through the workbench


@pytest.fixture(scope="module")
def console() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


@pytest.fixture
def bench(console: Console, tmp_path: Path) -> Console:
    """The console back on the paper defaults, with its presets in a fresh folder."""
    console.workbench.presets_dir = str(tmp_path)
    assert console.workbench.reset_to_paper(_operator(console))
    console.session.submit(Reset("paper", 0))
    snapshot(console.session, lambda s: s.state is RunState.READY and s.time_s == 0.0, "the reset")
    return console


def _operator(console: Console) -> int:
    # the loopback console trusts every client id; 1 stands for a browser
    assert console.panel.access.is_operator(1)
    return 1


def _in_force(console: Console) -> tuple[Any, Any]:
    """The session controller's fuzzy controllers, once it has taken the ones the
    workbench sent last."""
    sent = console.workbench.controllers
    ctrl = console.session._controller  # noqa: SLF001 (what the loop steps)
    wait_until(
        lambda: (ctrl.sync, ctrl.push) == sent,
        "the session stepping with the controllers the workbench sent",
    )
    assert ctrl.sync is sent[0] and ctrl.push is sent[1]
    return ctrl.sync, ctrl.push


POINTS = [(0.2, 0.4), (0.95, 0.9), (1.3, 2.2), (2.6, 0.1)]


def _outputs(sync: Any) -> list[dict[str, float]]:
    return [sync.evaluate(WL=a, WR=b) for a, b in POINTS]


def test_preset_round_trip_through_the_workbench(bench: Console, tmp_path: Path) -> None:
    wb = bench.workbench
    op = _operator(bench)
    assert wb.change(op, lambda t: t.with_point("sync", "WL", "M", 1, 1.25))
    assert wb.change(op, lambda t: t.with_consequent("sync", 4, {"VL": "M", "VR": "F"}))
    assert wb.change(op, lambda t: t.with_defuzz("centroid"))
    tuned_sync, _ = _in_force(bench)
    assert tuned_sync.defuzz == "centroid"
    tuned = _outputs(tuned_sync)
    assert wb.tuning.dirty and wb.tuning.preset is None

    assert wb.save(op, "wide-m")
    assert (tmp_path / "wide-m.toml").is_file()
    assert wb.tuning.preset == "wide-m" and not wb.tuning.dirty
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, nothing left over

    assert wb.reset_to_paper(op)
    paper_sync, _ = _in_force(bench)
    assert _outputs(paper_sync) != tuned and wb.tuning.preset is None

    assert wb.load(op, "wide-m")
    loaded_sync, _ = _in_force(bench)
    assert _outputs(loaded_sync) == tuned
    assert wb.tuning.fuzzy == FuzzyConfig(
        defuzz="centroid", sync=wb.tuning.spec("sync"), push=FuzzyConfig().push
    )
    assert not wb.tuning.dirty and wb.tuning.preset == "wide-m"
    # the evaluation baseline is the preset now
    assert wb.tuning.saved == wb.tuning.fuzzy


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[fuzzy]\ndefuzz = 'mode'\n", "fuzzy.defuzz"),
        ("[fuzzy]\ncentroid_resolution = 3\n", "fuzzy.centroid_resolution"),
        ("[fuzzy]\nspeed = 1\n", "fuzzy.speed"),
        ("fuzzy = [", "preset"),  # not TOML
        ("name = 'x'\n", "fuzzy"),  # no [fuzzy] table
    ],
)
def test_a_bad_preset_is_refused_and_nothing_changes(
    bench: Console, tmp_path: Path, text: str, key: str
) -> None:
    wb = bench.workbench
    op = _operator(bench)
    assert wb.change(op, lambda t: t.with_point("sync", "WR", "L", 0, 1.0))
    before = wb.tuning
    sync_before, push_before = _in_force(bench)
    (tmp_path / "broken.toml").write_text(text)

    class Where:
        content = ""

    where = Where()
    assert not wb.load(op, "broken", where=where)
    assert key in where.content and "Nothing changed" in where.content
    assert wb.tuning is before
    sync_now, push_now = _in_force(bench)
    assert sync_now is sync_before and push_now is push_before


def test_an_out_of_range_preset_names_the_set(bench: Console, tmp_path: Path) -> None:
    import tomllib

    import tomli_w

    wb = bench.workbench
    data = tomllib.loads(save_preset(FuzzyConfig(), "fine", tmp_path).read_text())
    data["fuzzy"]["sync"]["inputs"]["WL"]["sets"]["M"]["points"] = [0.3, 0.9, 9.0]
    (tmp_path / "far.toml").write_text(tomli_w.dumps(data))

    class Where:
        content = ""

    before = wb.tuning
    assert not wb.load(_operator(bench), "far", where=Where)
    assert "fuzzy.sync.inputs.WL.sets.M.points" in Where.content
    assert "outside the universe" in Where.content
    assert wb.tuning is before


def test_console_preset_starts_with_the_preset_in_force(tmp_path: Path) -> None:
    """``boxfish console --preset NAME``: the command line's path, then the console."""
    from console.app import _config_from_args
    from console.cli import build_parser
    from core.presets import apply_preset

    tuned = PAPER.with_point("push", "VR", "F", 1, 0.12).with_defuzz("centroid")
    save_preset(tuned.fuzzy, "lab-1", tmp_path)
    args = build_parser().parse_args(["console", "--preset", "lab-1"])
    args.port = free_port()
    assert args.preset == "lab-1"
    config = _config_from_args(args)
    config = config.replace(console=dataclasses.replace(config.console, presets_dir=str(tmp_path)))
    config = apply_preset(config, args.preset)  # as console.app.run does
    c = Console(config, preset=args.preset)
    try:
        t = c.workbench.tuning
        assert t.preset == "lab-1" and not t.dirty and t.fuzzy == tuned.fuzzy
        snapshot(c.session, lambda s: s.decision is not None, "the first decision")
        ctrl = c.session._controller  # noqa: SLF001
        assert ctrl.push.spec == tuned.spec("push") and ctrl.sync.defuzz == "centroid"
        assert (
            "lab-1" in c.workbench.header.content and 'data-dirty="0"' in c.workbench.header.content
        )
    finally:
        c.close()


def test_a_preset_with_other_sets_rebuilds_the_plots(bench: Console, tmp_path: Path) -> None:
    """Five theta sets instead of seven: new plots, rule table and curves."""
    from core.fuzzy_spec import ControllerSpec, RuleSpec, SetSpec, VariableSpec

    pi = math.pi
    theta = VariableSpec(
        (-pi, pi),
        {
            "NB": SetSpec("trapezoid", (-pi, -pi, -0.8, -0.3)),
            "NS": SetSpec("triangle", (-0.8, -0.3, 0.0)),
            "Z": SetSpec("triangle", (-0.3, 0.0, 0.3)),
            "PS": SetSpec("triangle", (0.0, 0.3, 0.8)),
            "PB": SetSpec("trapezoid", (0.3, 0.8, pi, pi)),
        },
    )
    then = {"NB": ("S", "F"), "NS": ("S", "M"), "Z": ("M", "M"), "PS": ("M", "S"),
            "PB": ("F", "S")}  # fmt: skip
    paper = FuzzyConfig()
    push = ControllerSpec(
        inputs={"theta": theta},
        outputs=paper.push.outputs,
        rules=tuple(RuleSpec({"theta": k}, {"VL": a, "VR": b}) for k, (a, b) in then.items()),
    )
    save_preset(dataclasses.replace(paper, push=push), "five", tmp_path)
    wb = bench.workbench
    assert wb.load(_operator(bench), "five")
    wait_until(
        lambda: len(wb._ui["push"].plots["theta"].series) == 7,  # noqa: SLF001
        "the theta plot rebuilt with five sets",
    )
    plot = wb._ui["push"].plots["theta"]  # noqa: SLF001
    assert [s["label"] for s in plot.series[1:-1]] == list(theta.sets)
    ui = wb._ui["push"]  # noqa: SLF001
    wait_until(lambda: ui.rules.content.count('class="wbr') == 5, "the five-rule table")
    _in_force(bench)
    assert bench.session._controller.push.spec == push  # noqa: SLF001
    # and the paper's rules do not apply to these sets
    where = _Where()
    assert not wb.change(_operator(bench), lambda t: t.with_paper_rules("push"), where=where)
    assert "antecedents are not the paper" in where.content


class _Where:
    content = ""


def test_a_visitor_cannot_change_the_tuning() -> None:
    c = make_console(host="127.0.0.2", passphrase="pass-1")
    try:
        wb = c.workbench
        before = wb.tuning
        sync_before = c.session._controller.sync  # noqa: SLF001
        visitor = 4242
        assert not c.panel.access.is_operator(visitor)
        assert not wb.change(visitor, lambda t: t.with_point("sync", "WL", "M", 1, 1.2))
        assert not wb.reset_to_paper(visitor)
        assert not wb.save(visitor, "sneaky")
        assert not wb.load(visitor, "anything")
        assert not wb.evaluate(visitor, 4)
        assert not wb.probe(visitor, "sync", {"WL": 1.0, "WR": 1.0}) and wb.probing == {}
        assert wb.tuning is before and not wb.evaluator.running
        c.session.flush(GUARD_S)  # whatever reached the session is applied
        assert c.session._controller.sync is sync_before  # noqa: SLF001
        refused = [what for cid, what in c.panel.refused if cid == visitor]
        assert (
            "SetFuzzy" in refused and "save a preset" in refused and "evaluate a tuning" in refused
        )
        assert "probe the fuzzy controllers" in refused
        assert not Path(c.config.console.presets_dir, "sneaky.toml").exists()
    finally:
        c.close()


# ------------------------------------------------------------------------ evaluation


@dataclasses.dataclass(frozen=True)
class _Result:
    seed: int
    success: bool
    time_s: float
    sync_gap_s: float | None


class _FakeBatch:
    """Stands in for trials.batch.run_batch: success depends on the tuning and the seed."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, int, int]] = []
        self.lock = threading.Lock()
        self.go = threading.Event()
        """Trials wait for this (so a test can look at a running evaluation)."""
        self.entered = threading.Event()
        """Set when a chunk has started (the evaluator's thread is inside the batch)."""

    def __call__(self, config: Any, trials: int, seed: int, workers: int, progress: Any,
                 time_limit_s: float | None) -> Any:  # fmt: skip
        self.entered.set()
        assert self.go.wait(GUARD_S), "the test never let the trials run"
        tag = config.fuzzy.defuzz
        with self.lock:
            self.calls.append((tag, seed, trials))
        results = []
        for s in range(seed, seed + trials):
            win = (s % 3 != 0) if tag == "centroid" else (s % 2 == 0)
            r = _Result(s, win, 10.0 + s, 1.0 + 0.5 * (s % 4) if s % 5 else None)
            results.append(r)
            progress(len(results), trials, r)

        class Out:
            pass

        out = Out()
        out.results = tuple(results)  # type: ignore[attr-defined]
        return out


def test_evaluator_pairs_the_seeds_caches_the_baseline_and_reports_progress() -> None:
    batch = _FakeBatch()
    ev = Evaluator(Config.default(), workers=2, chunk=4, batch=batch)
    current = FuzzyConfig(defuzz="centroid")
    baseline = FuzzyConfig()
    assert ev.start(
        current, baseline, trials=10, seed=3, current_label="now", baseline_label="paper"
    )
    assert ev.running and not ev.start(current, baseline, trials=10)  # one at a time
    batch.go.set()
    s = ev.wait(GUARD_S)
    assert not s.running and s.done == s.total == 20 and s.error is None
    c = s.comparison
    assert c is not None and c.first_seed == 3 and c.current.trials == c.baseline.trials == 10
    seeds = range(3, 13)
    assert c.current.successes == sum(1 for k in seeds if k % 3 != 0)
    assert c.baseline.successes == sum(1 for k in seeds if k % 2 == 0)
    assert c.only_current == sum(1 for k in seeds if k % 3 != 0 and k % 2 != 0)
    assert c.only_baseline == sum(1 for k in seeds if k % 3 == 0 and k % 2 == 0)
    wins = [10.0 + k for k in seeds if k % 3 != 0]
    assert c.current.median_time_s == pytest.approx(float(np.median(wins)))
    gaps = [1.0 + 0.5 * (k % 4) for k in seeds if k % 5]
    assert c.current.median_sync_gap_s == pytest.approx(float(np.median(gaps)))
    lo, hi = c.current.success_ci
    assert lo < c.current.success_rate < hi
    # chunks alternate between the two tunings, on the same seeds
    assert batch.calls[:4] == [("centroid", 3, 4), ("centre_average", 3, 4),
                               ("centroid", 7, 4), ("centre_average", 7, 4)]  # fmt: skip
    # a variation against the same baseline runs only the variation
    batch.calls.clear()
    other = FuzzyConfig(defuzz="centroid", centroid_resolution=51)
    assert ev.start(other, baseline, trials=10, seed=3)
    s = ev.wait(GUARD_S)
    assert {tag for tag, _, _ in batch.calls} == {"centroid"} and s.done == 20
    # evaluating the baseline itself is one run, counted for both
    batch.calls.clear()
    assert ev.start(baseline, baseline, trials=6, seed=100)
    s = ev.wait(GUARD_S)
    assert s.comparison is not None and s.comparison.same and s.total == 6
    assert s.comparison.current == s.comparison.baseline


def test_cancel_stops_after_the_chunk_under_way() -> None:
    batch = _FakeBatch()
    ev = Evaluator(Config.default(), workers=2, chunk=4, batch=batch)
    assert ev.start(FuzzyConfig(defuzz="centroid"), FuzzyConfig(), trials=20, seed=0)
    # cancel once the first chunk is under way (before that, nothing would finish)
    assert batch.entered.wait(GUARD_S), "the evaluation never started its first chunk"
    ev.cancel()
    batch.go.set()
    s = ev.wait(GUARD_S)
    assert not s.running and "cancelled" in s.message
    assert len(batch.calls) == 1 and s.done == 4  # the chunk under way finished
    assert s.comparison is None or s.comparison.current.trials <= 4


def test_comparison_needs_the_same_seeds() -> None:
    a = [_Result(0, True, 1.0, None)]
    b = [_Result(1, True, 1.0, None)]
    with pytest.raises(ValueError):
        Comparison.of(0, a, b)
