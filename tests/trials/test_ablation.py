"""The ablation of the paper's extensions: paired comparisons, the variants, and
docs/deviations.md generated from the schema and the recorded ablation (stale = fail)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core.config import REMOVED_KEYS, Config, ConfigError, config_to_dict, extensions
from trials.ablation import (
    DEFAULTS,
    PAPER,
    ablation_record,
    ablation_variants,
    compare,
    deviations_markdown,
    records,
    run_ablation,
)
from trials.results import TrialResult

DOCS = Path(__file__).resolve().parents[2] / "docs"


def result(seed: int, success: bool, time_s: float) -> TrialResult:
    return TrialResult(
        scenario=f"random-{seed}", seed=seed, success=success, time_s=time_s,
        final_distance_m=0.1, final_heading_error_deg=0.0, sync_gap_s=None, box_path_m=1.0,
        efficiency=1.0, situation_counts={}, role_changes=0, wall_contacts=0,
    )  # fmt: skip


def test_compare_counts_the_discordant_pairs_and_the_faster_side() -> None:
    d = [result(0, True, 50.0), result(1, True, 60.0), result(2, False, 180.0),
         result(3, True, 40.0)]  # fmt: skip
    v = [result(0, True, 70.0), result(1, False, 180.0), result(2, False, 180.0),
         result(3, True, 30.0)]  # fmt: skip
    row = compare(d, v)
    assert (row["successes"], row["only_defaults"], row["only_variant"]) == (2, 1, 0)
    assert (row["both_succeeded"], row["defaults_faster"], row["variant_faster"]) == (2, 1, 1)
    assert row["median_time_change_s"] == pytest.approx(5.0)  # +20 and -10
    assert row["p_success"] == 1.0 and row["median_time_s"] == 50.0
    with pytest.raises(ValueError, match="same seeds"):
        compare(d, v[::-1])


def test_the_variants_are_the_defaults_the_paper_and_one_per_key() -> None:
    base = Config.default()
    vs = ablation_variants(base)
    assert [v.name for v in vs[:2]] == [DEFAULTS, PAPER]
    assert vs[0].config == base and vs[1].config == Config.paper()
    keyed = [e for e in extensions(base) if e.has_paper_value]
    assert [v.key for v in vs[2:]] == [e.key for e in keyed]
    for v, e in zip(vs[2:], keyed):
        section, name = e.key.split(".")
        assert getattr(getattr(v.config, section), name) == e.paper
        # everything else is the defaults
        assert v.config == base.replace(**{section: getattr(v.config, section)})
    with pytest.raises(ConfigError, match="control.lookahead_m"):
        ablation_variants(base, ["control.lookahead_m"])  # no paper value to ablate


def test_a_small_ablation_runs_and_reports() -> None:
    out = run_ablation(
        Config.default(), seed=20000, trials=2, keys=["control.contact_gain"],
        workers=1, time_limit_s=4.0,
    )  # fmt: skip
    assert out["seeds"] == [20000, 20001] and out["time_limit_s"] == 4.0
    assert list(out["variants"]) == [DEFAULTS, PAPER, "control.contact_gain"]
    assert all(len(rows) == 2 for rows in out["per_trial"].values())
    json.dumps(out)  # JSON-ready
    md = deviations_markdown(out, record="experiments/x.json")
    assert ablation_record(md) == "experiments/x.json"
    assert "`control.contact_gain` = 0" in md


def test_the_document_lists_every_extension() -> None:
    md = deviations_markdown(None)
    for e in extensions():
        assert f"| `{e.key}` |" in md
    assert ablation_record(md) is None


def test_docs_deviations_is_generated_from_the_schema_and_its_record() -> None:
    doc = DOCS / "deviations.md"
    text = doc.read_text(encoding="utf-8")
    named = records(text)
    assert "ablation" in named, "docs/deviations.md names no ablation record"
    ablation = json.loads((DOCS / named["ablation"]).read_text(encoding="utf-8"))
    pruning = json.loads((DOCS / named["pruning"]).read_text(encoding="utf-8"))
    made = deviations_markdown(
        ablation, record=named["ablation"], pruning=pruning, pruning_record=named["pruning"]
    )
    assert text == made, "docs/deviations.md is stale: run `make deviations`"
    # every key the pruning removed is gone from the schema, every key it kept is there
    schema = {e.key for e in extensions()}
    for group in pruning["removed"]:
        assert not schema & set(pruning["groups"][group]), group
        # and a file or an old log that still sets one is told it was removed
        assert set(pruning["groups"][group]) <= REMOVED_KEYS, group
    gone = {r["key"] for r in ablation["variants"].values() if r.get("key")} - schema
    assert gone <= REMOVED_KEYS, gone - REMOVED_KEYS
    for group in pruning["kept"]:
        assert set(pruning["groups"][group]) <= schema, group


def test_the_removed_keys_are_exactly_those_the_records_removed() -> None:
    every = {f"{name}.{k}" for name, section in config_to_dict(Config.default()).items()
             if isinstance(section, dict) for k in section}  # fmt: skip
    assert not REMOVED_KEYS & every  # a removed key is not read from a log or a file
    assert REMOVED_KEYS == {
        # the pruning (docs/experiments/2026-12-17-pruning.md), with the keys they tuned
        "cca.formation_m", "cca.role_margin_m", "cca.reach_penalty",
        "cca.box_turn_curvature_per_m", "control.curve_speed_factor", "control.give_way_m",
        "control.run_in_m", "control.run_in_blocked_m", "control.run_in_width_m",
        "control.arrive_gain", "control.arrive_speed_m_s",
        # at the paper's or an identity value (the baseline's commit)
        "cca.fish_horizon_m", "control.hold_gain", "control.push_speed_scale",
        # judged within chance (docs/experiments/2026-12-22-face-and-hold.md)
        "cca.box_turn_radius_m",
    }  # fmt: skip


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--pruning", "{tmp}/list.json"], "list.json: not a JSON object"),
        (["--record", "{tmp}/empty.json"], "empty.json: not an ablation record (no seeds"),
        (["--pruning", "{tmp}/empty.json"], "empty.json: not a pruning record (no groups"),
        (["--record", "{tmp}/nope.json"], "cannot read {tmp}/nope.json"),
        (["--record", "{tmp}/broken.json"], "broken.json and docs/experiments/"),
        (["--record", "{tmp}/nodefaults.json"], "nodefaults.json: not an ablation record (no var"),
    ],
)
def test_make_deviations_refuses_a_bad_record_in_one_line(tmp_path, args, says) -> None:
    import subprocess
    import sys

    (tmp_path / "list.json").write_text("[]")
    (tmp_path / "empty.json").write_text("{}")
    head = {"seeds": [0, 1], "trials": 2, "time_limit_s": 1.0}
    (tmp_path / "broken.json").write_text(json.dumps({**head, "variants": {"defaults": {}}}))
    (tmp_path / "nodefaults.json").write_text(json.dumps({**head, "variants": {"x": {}}}))
    doc = DOCS / "deviations.md"
    before = doc.read_bytes()
    try:
        proc = subprocess.run(
            [sys.executable, str(DOCS.parent / "tools" / "deviations.py")]
            + [a.format(tmp=tmp_path) for a in args],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        written = doc.read_bytes()
        doc.write_bytes(before)  # a failing case must not leave the checkout changed
    assert written == before  # nothing written
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and says.format(tmp=tmp_path) in proc.stderr
    assert "Traceback" not in proc.stderr
