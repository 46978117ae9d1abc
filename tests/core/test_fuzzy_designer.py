"""The fuzzy designer's extensions of the paper's controllers (core.fuzzy_spec, core.fuzzy):
Gaussian sets, rule weights, product AND, reshaping, adding and removing sets, editing
antecedents; each against scikit-fuzzy (core.fuzzy_reference) where it has the operation,
by hand where it does not, validated with errors naming the key, and through TOML
(config and presets)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import skfuzzy as fuzz

from core.config import Config, ConfigError, FuzzyConfig, load_config, save_config
from core.fuzzy import FuzzyController, push_controller, sync_controller
from core.fuzzy_reference import skfuzzy_reference
from core.fuzzy_spec import (
    ControllerSpec,
    RuleSpec,
    SetSpec,
    add_set,
    default_push_spec,
    default_sync_spec,
    peak,
    remove_set,
    replace_and,
    replace_antecedent,
    replace_weight,
    reshape_set,
    validate_spec,
)
from core.presets import apply_preset, save_preset

pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

SYNC = default_sync_spec()
PUSH = default_push_spec()
SYNC_GRID = [-0.3, 0.0, 0.35, 0.9, 1.4, 2.2, 3.0, 3.5]
PUSH_GRID = [*np.linspace(-3.4, 3.4, 19), -math.pi, math.pi]


def designed_sync() -> ControllerSpec:
    """Sync with a Gaussian input and output set, product AND and two rules weighed."""
    s = reshape_set(SYNC, "WL", "M", "gaussian", key="fuzzy.sync")
    s = reshape_set(s, "VL", "M", "gaussian", key="fuzzy.sync")
    s = replace_and(s, "product", key="fuzzy.sync")
    s = replace_weight(s, 0, 0.25, key="fuzzy.sync")
    return replace_weight(s, 4, 0.5, key="fuzzy.sync")


def designed_push() -> ControllerSpec:
    s = reshape_set(PUSH, "theta", "Z", "gaussian", key="fuzzy.push")
    s = replace_weight(s, 3, 0.6, key="fuzzy.push")
    return replace_and(s, "product", key="fuzzy.push")


# --------------------------------------------------------- against scikit-fuzzy


@pytest.mark.parametrize(
    ("spec", "grid"),
    [
        (designed_sync(), [{"WL": a, "WR": b} for a in SYNC_GRID for b in SYNC_GRID]),
        (designed_push(), [{"theta": t} for t in PUSH_GRID]),
    ],
    ids=["sync", "push"],
)
def test_centroid_with_gaussians_weights_and_product_matches_skfuzzy(spec, grid) -> None:
    c = FuzzyController("x", spec, "centroid", 201)
    ref = skfuzzy_reference(spec, 201)
    span = max(v.universe[1] - v.universe[0] for v in spec.outputs.values())
    worst = 0.0
    for point in grid:
        got, want = c.evaluate(**point), ref(**point)
        worst = max(worst, *(abs(got[o] - want[o]) for o in got))
    # skfuzzy fuzzifies a Gaussian input by interpolating on its grid: ~1e-5 here
    assert worst < 1e-3 * span, worst


def test_gaussian_membership_is_skfuzzy_gaussmf() -> None:
    c = FuzzyController("sync", designed_sync())
    for name, mean, sigma in (("WL", 0.9, 0.375), ("VL", 0.08, 0.025)):
        mf = c.variable(name).terms["M"]
        assert mf.shape == "gaussian" and mf.peak == mean
        x = np.linspace(*c.variable(name).universe, 301)
        want = fuzz.gaussmf(x, mean, sigma)
        assert np.allclose(mf.sample(x), want, atol=1e-12)
        assert np.allclose([mf(float(v)) for v in x], want, atol=1e-12)


def test_eq4_with_product_and_weights_by_hand() -> None:
    # eq. (4) is not skfuzzy's; by hand: mu_k = product of memberships x weight_k
    spec = designed_sync()
    c = FuzzyController("sync", spec)
    for wl, wr in ((0.6, 0.45), (1.1, 2.0), (0.05, 2.9), (2.0, 1.0)):
        ml, mr = c.variable("WL").memberships(wl), c.variable("WR").memberships(wr)
        firing = [ml[r.when["WL"]] * mr[r.when["WR"]] * r.weight for r in spec.rules]
        assert c.firing(WL=wl, WR=wr) == pytest.approx(firing, abs=1e-12)
        out = c.evaluate(WL=wl, WR=wr)
        for o in ("VL", "VR"):
            peaks = [peak(spec.outputs[o].sets[r.then[o]]) for r in spec.rules]
            want = sum(w * p for w, p in zip(firing, peaks, strict=True)) / sum(firing)
            assert out[o] == pytest.approx(want, abs=1e-12)
    # min AND with weights: min of memberships x weight
    m = FuzzyController("sync", replace_and(spec, "min"))
    ml, mr = m.variable("WL").memberships(0.6), m.variable("WR").memberships(0.45)
    want = [min(ml[r.when["WL"]], mr[r.when["WR"]]) * r.weight for r in spec.rules]
    assert m.firing(WL=0.6, WR=0.45) == pytest.approx(want, abs=1e-12)


def test_the_paper_spec_runs_the_fast_path_and_the_general_path_agrees() -> None:
    cfg = Config.default()
    for c, grid in (
        (sync_controller(cfg), [{"WL": a, "WR": b} for a in SYNC_GRID for b in SYNC_GRID]),
        (push_controller(cfg), [{"theta": t} for t in PUSH_GRID]),
    ):
        assert c._simple and c.and_method == "min"  # noqa: SLF001
        for point in grid:
            assert c._fire_general(point) == c.firing(**point)  # noqa: SLF001
    # a weight of 1 and AND = min written out explicitly is still the paper's controller
    explicit = dataclasses.replace(
        SYNC, rules=tuple(dataclasses.replace(r, weight=1.0) for r in SYNC.rules)
    )
    assert FuzzyController("sync", explicit)._simple  # noqa: SLF001
    assert not FuzzyController("sync", designed_sync())._simple  # noqa: SLF001


def test_a_zero_weight_switches_a_rule_off() -> None:
    c = FuzzyController("push", replace_weight(PUSH, 3, 0.0))  # Z -> M, M
    assert c.firing(theta=0.0)[3] == 0.0
    # Z alone fires at 0 rad: with it off no rule fires, the slowest output is given
    assert c.evaluate(theta=0.0) == {"VL": 0.0, "VR": 0.0}


# -------------------------------------------------------------------- validation


def _refused(spec: ControllerSpec) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        validate_spec(spec, "fuzzy.sync")
    assert "\n" not in str(e.value)
    return e.value


def _rule(spec: ControllerSpec, i: int, **changes: object) -> ControllerSpec:
    rules = list(spec.rules)
    rules[i] = dataclasses.replace(rules[i], **changes)  # type: ignore[arg-type]
    return dataclasses.replace(spec, rules=tuple(rules))


def _set(spec: ControllerSpec, var: str, label: str, s: SetSpec) -> ControllerSpec:
    v = spec.inputs[var]
    inputs = {**spec.inputs, var: dataclasses.replace(v, sets={**v.sets, label: s})}
    return dataclasses.replace(spec, inputs=inputs)


@pytest.mark.parametrize(
    ("spec", "key", "words"),
    [
        (_rule(SYNC, 2, weight=1.5), "fuzzy.sync.rules[2].weight", "in [0, 1]"),
        (_rule(SYNC, 2, weight=-0.1), "fuzzy.sync.rules[2].weight", "in [0, 1]"),
        (_rule(SYNC, 0, weight=math.nan), "fuzzy.sync.rules[0].weight", "in [0, 1]"),
        (_rule(SYNC, 0, weight=True), "fuzzy.sync.rules[0].weight", "in [0, 1]"),
        (dataclasses.replace(SYNC, and_method="max"), "fuzzy.sync.and_method", "'product'"),
        (_set(SYNC, "WL", "M", SetSpec("gaussian", (0.9, 0.0))),
         "fuzzy.sync.inputs.WL.sets.M.points", "sigma > 0"),
        (_set(SYNC, "WL", "M", SetSpec("gaussian", (3.5, 0.3))),
         "fuzzy.sync.inputs.WL.sets.M.points", "outside the universe"),
        (_set(SYNC, "WL", "M", SetSpec("gaussian", (0.9, 0.3, 0.1))),
         "fuzzy.sync.inputs.WL.sets.M.points", "needs 2 points"),
        (_set(SYNC, "WL", "M", SetSpec("bell", (0.9, 0.3))),  # type: ignore[arg-type]
         "fuzzy.sync.inputs.WL.sets.M.shape", "'gaussian'"),
        # a Gaussian far too narrow to bridge S (ends 0.9) and L (starts 0.9)
        (_set(SYNC, "WL", "M", SetSpec("gaussian", (0.5, 0.001))),
         "fuzzy.sync.inputs.WL.sets", "no set covers"),
    ],
)  # fmt: skip
def test_bad_extensions_are_refused_naming_the_key(spec, key, words) -> None:
    e = _refused(spec)
    assert e.key == key and words in str(e), str(e)


def test_a_wide_gaussian_covers_what_it_spans() -> None:
    # M as a Gaussian over the whole middle: no gap even though S and L never overlap it
    validate_spec(_set(SYNC, "WL", "M", SetSpec("gaussian", (0.9, 0.05))), "fuzzy.sync")


# ----------------------------------------------------------------------- edits


def test_reshaping_keeps_the_centre_and_the_support() -> None:
    tri = SYNC.inputs["WL"].sets["M"]  # (0.3, 0.9, 1.8)
    trap = reshape_set(SYNC, "WL", "M", "trapezoid").inputs["WL"].sets["M"]
    assert trap.shape == "trapezoid" and peak(trap) == pytest.approx(peak(tri))
    assert trap.points == pytest.approx((0.3, 0.6, 1.2, 1.8))
    g = reshape_set(SYNC, "WL", "M", "gaussian").inputs["WL"].sets["M"]
    assert g == SetSpec("gaussian", (0.9, 0.375))
    back = reshape_set(reshape_set(SYNC, "WL", "M", "gaussian"), "WL", "M", "triangle")
    assert back.inputs["WL"].sets["M"].points == pytest.approx((0.15, 0.9, 1.65))
    # a shoulder reaches the nearer edge with its flat top; one already is unchanged
    sh = reshape_set(PUSH, "theta", "NM", "shoulder").inputs["theta"].sets["NM"]
    assert sh == SetSpec("trapezoid", (-math.pi, -math.pi, -0.5, -0.2))
    assert reshape_set(SYNC, "WL", "L", "shoulder") == SYNC


def test_adding_an_input_set_grows_the_rule_table() -> None:
    spec, added = add_set(SYNC, "WL", "XL", SetSpec("triangle", (1.8, 2.6, 3.0)), key="k")
    assert list(spec.inputs["WL"].sets) == ["S", "M", "L", "XL"]
    # XL's centre (2.6) is nearest L's (2.4): L's three rules copied for XL, appended
    assert added == (9, 10, 11) and len(spec.rules) == 12
    for i, src in zip(added, (0, 1, 2), strict=True):
        assert spec.rules[i].when == {"WL": "XL", "WR": SYNC.rules[src].when["WR"]}
        assert spec.rules[i].then == SYNC.rules[src].then
    assert spec.rules[:9] == SYNC.rules
    # the default set fills the widest stretch between centres; push grows by one rule
    pspec, padded = add_set(PUSH, "theta", "X")
    assert len(padded) == 1 and len(pspec.rules) == 8
    x = pspec.inputs["theta"].sets["X"]
    assert x.shape == "triangle" and x.points[0] < x.points[1] < x.points[2]
    # an output's new set adds no rule
    out, none = add_set(SYNC, "VL", "VF", SetSpec("triangle", (0.15, 0.19, 0.2)))
    assert none == () and out.rules == SYNC.rules


K = "fuzzy.sync"


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (lambda: add_set(SYNC, "WL", "M", key=K), "fuzzy.sync.inputs.WL.sets.M", "already has"),
        (lambda: add_set(SYNC, "WL", "a b", key=K), "fuzzy.sync.inputs.WL.sets.a b", "letters"),
        (lambda: add_set(SYNC, "WL", "X", SetSpec("triangle", (0.5, 0.2, 1.0)), key=K),
         "fuzzy.sync.inputs.WL.sets.X.points", "a <= b <= c"),
        (lambda: remove_set(SYNC, "WL", "M", key=K), "fuzzy.sync.inputs.WL.sets",
         "no set covers"),
        (lambda: remove_set(SYNC, "WL", "Q", key=K), "fuzzy.sync.inputs.WL.sets.Q",
         "no set 'Q'"),
        (lambda: replace_antecedent(_rule(SYNC, 0, when={"WL": "L"}), 0, "WL", None, key=K),
         "fuzzy.sync.rules[0].when", "at least one antecedent"),
        (lambda: replace_antecedent(SYNC, 0, "WL", "X", key=K), "fuzzy.sync.rules[0].when.WL",
         "no set 'X'"),
        (lambda: replace_antecedent(SYNC, 9, "WL", "S", key=K), "fuzzy.sync.rules[9]",
         "no rule 9"),
        (lambda: replace_weight(SYNC, 0, 2.0, key=K), "fuzzy.sync.rules[0].weight", "in [0, 1]"),
        (lambda: reshape_set(SYNC, "WL", "M", "bell", key=K), "fuzzy.sync.inputs.WL.sets.M.shape",
         "shape must be one of"),
    ],
)  # fmt: skip
def test_refused_edits_name_the_key(edit, key, words) -> None:
    with pytest.raises(ConfigError) as e:
        edit()
    assert e.value.key == key and words in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_removing_sets_shrinks_or_reassigns_the_rules() -> None:
    # widen S and L to meet, then M of WL can go: its three rules go with it
    wide = _set(_set(SYNC, "WL", "S", SetSpec("trapezoid", (0.0, 0.0, 0.3, 1.8))), "WL", "L",
                SetSpec("trapezoid", (0.3, 1.8, 3.0, 3.0)))  # fmt: skip
    spec, changed = remove_set(wide, "WL", "M")
    assert list(spec.inputs["WL"].sets) == ["S", "L"] and changed == ()
    assert [r.when["WL"] for r in spec.rules] == ["L"] * 3 + ["S"] * 3
    # an output set's rules take the remaining set with the nearest centre (M -> S here)
    out, changed = remove_set(SYNC, "VL", "M")
    assert changed == (3, 8) and [out.rules[i].then["VL"] for i in changed] == ["S", "S"]
    assert all(out.rules[i] == SYNC.rules[i] for i in range(9) if i not in changed)
    with pytest.raises(ConfigError, match="last set"):
        lone = dataclasses.replace(
            PUSH,
            inputs={"theta": dataclasses.replace(PUSH.inputs["theta"],
                                                 sets={"A": SetSpec("triangle", (-4, 0, 4))})},
            rules=(RuleSpec({"theta": "A"}, {"VL": "M", "VR": "M"}),),
        )  # fmt: skip
        remove_set(lone, "theta", "A")


def test_editing_antecedents_and_weights() -> None:
    spec = replace_antecedent(SYNC, 4, "WR", None)  # rule 5: IF WL is M (any WR)
    assert spec.rules[4].when == {"WL": "M"}
    spec = replace_antecedent(spec, 4, "WR", "L")  # the clause back, in the inputs' order
    assert list(spec.rules[4].when.items()) == [("WL", "M"), ("WR", "L")]
    c = FuzzyController("sync", replace_antecedent(SYNC, 4, "WR", None))
    assert c.firing(WL=0.9, WR=2.9)[4] == 1.0  # M of WL alone
    w = replace_weight(SYNC, 4, 0.3)
    assert w.rules[4].weight == 0.3 and SYNC.rules[4].weight == 1.0
    assert FuzzyController("sync", w).firing(WL=0.9, WR=0.9)[4] == pytest.approx(0.3)


# ------------------------------------------------------------------------ TOML


def _designed_fuzzy() -> FuzzyConfig:
    sync, _ = add_set(designed_sync(), "WR", "XL", SetSpec("trapezoid", (2.0, 2.7, 3.0, 3.0)))
    return dataclasses.replace(FuzzyConfig(), sync=sync, push=designed_push(), defuzz="centroid")


def test_the_extensions_round_trip_through_the_config_and_presets(tmp_path: Path) -> None:
    fuzzy = _designed_fuzzy()
    cfg = Config.default().replace(fuzzy=fuzzy)
    save_config(cfg, tmp_path / "c.toml")
    text = (tmp_path / "c.toml").read_text()
    assert 'and_method = "product"' in text and 'shape = "gaussian"' in text
    assert load_config(tmp_path / "c.toml").fuzzy == fuzzy
    save_preset(fuzzy, "designed", tmp_path)
    loaded = apply_preset(Config.default(), "designed", tmp_path)
    assert loaded.fuzzy == fuzzy
    a, b = sync_controller(cfg), sync_controller(loaded)
    for wl, wr in ((0.2, 2.5), (1.0, 2.8), (2.9, 0.1)):
        assert a.evaluate(WL=wl, WR=wr) == b.evaluate(WL=wl, WR=wr)


def test_an_old_file_without_the_new_keys_is_the_paper(tmp_path: Path) -> None:
    # files written before weights and and_method existed read as weight 1, AND = min
    p = tmp_path / "old.toml"
    p.write_text(
        "[fuzzy.push]\n"
        "rules = [{when = {theta = 'Z'}, then = {VL = 'M', VR = 'M'}}]\n"
        "[fuzzy.push.inputs.theta]\nuniverse = [-3.2, 3.2]\n"
        "[fuzzy.push.inputs.theta.sets.Z]\nshape = 'trapezoid'\npoints = [-3.2, -3.2, 3.2, 3.2]\n"
    )
    push = load_config(p).fuzzy.push
    assert push.and_method == "min" and push.rules[0].weight == 1.0


@pytest.mark.parametrize(
    ("line", "key", "words"),
    [
        ("weight = 1.5", "fuzzy.push.rules[0].weight", "in [0, 1]"),
        ("weight = 'heavy'", "fuzzy.push.rules[0].weight", "must be a number"),
    ],
)
def test_a_bad_weight_in_a_file_names_it(tmp_path: Path, line: str, key: str, words: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(
        f"[[fuzzy.push.rules]]\nwhen = {{theta = 'Z'}}\nthen = {{VL = 'M', VR = 'M'}}\n{line}\n"
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == key and words in str(e.value) and "\n" not in str(e.value)
