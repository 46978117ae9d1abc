"""Tests of core.fuzzy and its specs (core.fuzzy_spec): the paper's rules, eq. (4) by
hand, skfuzzy (core.fuzzy_reference) as the centroid oracle, invariants (hypothesis),
the validator's error messages and the spec editors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import skfuzzy as fuzz
from hypothesis import given, settings
from hypothesis import strategies as st

from core.config import Config, ConfigError
from core.decision import FuzzyTrace
from core.fuzzy import (
    FuzzyController,
    MembershipFunction,
    push_controller,
    surface,
    sync_controller,
)
from core.fuzzy_reference import skfuzzy_reference
from core.fuzzy_spec import (
    ControllerSpec,
    RuleSpec,
    SetSpec,
    VariableSpec,
    replace_consequent,
    replace_set,
    replace_universe,
    validate_spec,
)

# skfuzzy 0.5.0 calls np.maximum with a positional ``out`` (deprecated in numpy 2.4)
pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

PI = math.pi
SPEED_RANGE = 0.20  # width of the default VL/VR universe [m/s]

# Peaks of the default sets, worked out from core/fuzzy_spec.py by hand.
COST_PEAK = {"S": 0.15, "M": 0.9, "L": 2.4}  # S = mid of flat top [0, 0.3], L of [1.8, 3]
SPEED_PEAK = {"S": 0.03, "M": 0.08, "F": 0.165}  # F = mid of flat top [0.13, 0.2]
PUSH_SPEED_PEAK = {"S": 0.01, "M": 0.08, "F": 0.1375}  # F = mid of flat top [0.115, 0.16]
THETA_PEAK = {
    "NB": (-PI - 0.9) / 2,
    "NM": -0.5,
    "NS": -0.2,
    "Z": 0.0,
    "PS": 0.2,
    "PM": 0.5,
    "PB": (0.9 + PI) / 2,
}

# The rules as printed in Section III-D (independent of the table in core/config.py).
PAPER_SYNC = [
    ("L", "L", "F", "F"),
    ("L", "M", "F", "M"),
    ("L", "S", "F", "S"),
    ("M", "L", "M", "F"),
    ("M", "M", "F", "F"),
    ("M", "S", "F", "S"),
    ("S", "L", "S", "F"),
    ("S", "M", "S", "F"),
    ("S", "S", "M", "M"),
]
PAPER_PUSH = [
    ("PB", "F", "S"),
    ("PM", "M", "S"),
    ("PS", "M", "S"),
    ("Z", "M", "M"),
    ("NS", "S", "M"),
    ("NM", "S", "M"),
    ("NB", "S", "F"),
]


def _cfg(defuzz: str = "centre_average") -> Config:
    cfg = Config.default()
    return dataclasses.replace(cfg, fuzzy=dataclasses.replace(cfg.fuzzy, defuzz=defuzz))


@pytest.fixture(scope="module")
def sync_ca() -> FuzzyController:
    return sync_controller(_cfg())


@pytest.fixture(scope="module")
def push_ca() -> FuzzyController:
    return push_controller(_cfg())


@pytest.fixture(scope="module")
def sync_c() -> FuzzyController:
    return sync_controller(_cfg("centroid"))


@pytest.fixture(scope="module")
def push_c() -> FuzzyController:
    return push_controller(_cfg("centroid"))


def _with_set(spec: ControllerSpec, role: str, var: str, label: str, new: SetSpec):
    """Spec with one set replaced, built by hand (no validation), for validator tests."""
    table = dict(getattr(spec, role))
    sets = dict(table[var].sets)
    sets[label] = new
    table[var] = VariableSpec(table[var].universe, sets)
    return dataclasses.replace(spec, **{role: table})


# ------------------------------------------------------------------ the paper


def test_default_peaks_are_the_hand_values(sync_ca, push_ca):
    for v in ("WL", "WR"):
        for label, peak in COST_PEAK.items():
            assert sync_ca.variable(v).terms[label].peak == pytest.approx(peak, abs=1e-12)
    for c, peaks in ((sync_ca, SPEED_PEAK), (push_ca, PUSH_SPEED_PEAK)):
        for v in ("VL", "VR"):
            for label, peak in peaks.items():
                assert c.variable(v).terms[label].peak == pytest.approx(peak, abs=1e-12)
    for label, peak in THETA_PEAK.items():
        mf = push_ca.variable("theta").terms[label]
        assert mf.peak == pytest.approx(peak, abs=1e-12)
        assert mf.centre == mf.peak


def test_config_rules_are_the_papers(sync_ca, push_ca):
    got = [(r.when["WL"], r.when["WR"], r.then["VL"], r.then["VR"]) for r in sync_ca.rules]
    assert got == PAPER_SYNC
    got_push = [(r.when["theta"], r.then["VL"], r.then["VR"]) for r in push_ca.rules]
    assert got_push == PAPER_PUSH


@pytest.mark.parametrize("k", range(9))
def test_sync_rule_at_antecedent_peaks_gives_its_output_peaks(sync_ca, k):
    wl, wr, vl, vr = PAPER_SYNC[k]
    trace = sync_ca.evaluate_trace(WL=COST_PEAK[wl], WR=COST_PEAK[wr])
    # With the default sets no neighbour reaches into another set's peak, so exactly
    # this rule fires, fully, and eq. (4) returns its consequents' peaks.
    assert trace.firing == tuple(1.0 if i == k else 0.0 for i in range(9))
    assert trace.outputs["VL"] == pytest.approx(SPEED_PEAK[vl], abs=1e-12)
    assert trace.outputs["VR"] == pytest.approx(SPEED_PEAK[vr], abs=1e-12)


@pytest.mark.parametrize("k", range(7))
def test_push_rule_at_antecedent_peak_gives_its_output_peaks(push_ca, k):
    t, vl, vr = PAPER_PUSH[k]
    trace = push_ca.evaluate_trace(theta=THETA_PEAK[t])
    assert trace.firing == tuple(1.0 if i == k else 0.0 for i in range(7))
    assert trace.outputs == pytest.approx(
        {"VL": PUSH_SPEED_PEAK[vl], "VR": PUSH_SPEED_PEAK[vr]}, abs=1e-12
    )


def test_eq4_by_hand_sync(sync_ca):
    # WL = 0.6 m: S = (0.9-0.6)/(0.9-0.3) = 0.5, M = (0.6-0.3)/(0.9-0.3) = 0.5, L = 0
    # WR = 0.45 m: S = (0.9-0.45)/0.6 = 0.75, M = (0.45-0.3)/0.6 = 0.25, L = 0
    # rule strengths (min): 5 MM = 0.25, 6 MS = 0.5, 8 SM = 0.25, 9 SS = 0.5, others 0
    trace = sync_ca.evaluate_trace(WL=0.6, WR=0.45)
    assert trace.firing == pytest.approx([0, 0, 0, 0, 0.25, 0.5, 0, 0.25, 0.5], abs=1e-12)
    # VL: 5 -> F, 6 -> F, 8 -> S, 9 -> M
    vl = (0.25 * 0.165 + 0.5 * 0.165 + 0.25 * 0.03 + 0.5 * 0.08) / 1.5  # = 0.1141667
    # VR: 5 -> F, 6 -> S, 8 -> F, 9 -> M
    vr = (0.25 * 0.165 + 0.5 * 0.03 + 0.25 * 0.165 + 0.5 * 0.08) / 1.5  # = 0.0916667
    assert trace.outputs["VL"] == pytest.approx(0.11416666666666667, abs=1e-12)
    assert trace.outputs["VL"] == pytest.approx(vl, abs=1e-12)
    assert trace.outputs["VR"] == pytest.approx(0.09166666666666667, abs=1e-12)
    assert trace.outputs["VR"] == pytest.approx(vr, abs=1e-12)
    assert sync_ca.evaluate(WL=0.6, WR=0.45) == trace.outputs


def test_eq4_by_hand_push(push_ca):
    # theta = 0.1 rad: Z = (0.15-0.1)/0.15 = 1/3, PS = 0.1/0.2 = 0.5, others 0
    # PS -> (M, S), Z -> (M, M) with the push speeds S = 0.01, M = 0.08:
    # VL = 0.08, VR = (0.5*0.01 + (1/3)*0.08) / (5/6) = 0.038
    trace = push_ca.evaluate_trace(theta=0.1)
    assert trace.firing == pytest.approx([0, 0, 0.5, 1 / 3, 0, 0, 0], abs=1e-12)
    assert trace.outputs == pytest.approx({"VL": 0.08, "VR": 0.038}, abs=1e-12)


def test_trace_is_a_fuzzy_trace(sync_ca, push_c):
    t = sync_ca.evaluate_trace(WL=5.0, WR=0.2)
    assert isinstance(t, FuzzyTrace)
    assert t.controller == "sync"
    assert t.inputs == {"WL": 5.0, "WR": 0.2}  # as given, before saturation
    assert len(t.firing) == 9
    assert push_c.evaluate_trace(theta=0.0).controller == "push"


def test_positive_theta_turns_the_box_back(push_ca):
    # theta > 0: box points left of the goal, so the left fish pushes harder (VL > VR)
    for theta in (0.1, 0.4, 1.0, 3.0):
        out = push_ca.evaluate(theta=theta)
        assert out["VL"] > out["VR"]
        mirrored = push_ca.evaluate(theta=-theta)
        assert mirrored["VL"] == pytest.approx(out["VR"], abs=1e-12)
        assert mirrored["VR"] == pytest.approx(out["VL"], abs=1e-12)


# ------------------------------------------------------------ centroid vs skfuzzy


SYNC_GRID = [-0.3, 0.0, 0.6, 1.2, 1.9, 3.0, 4.0]  # includes points outside [0, 3]
PUSH_GRID = [*np.linspace(-3.5, 3.5, 23), -PI, PI]  # includes points outside [-pi, pi]


def test_centroid_matches_skfuzzy_control_sync(sync_c):
    ref = skfuzzy_reference(sync_c.spec, resolution=sync_c.centroid_resolution)
    worst = 0.0
    for wl in SYNC_GRID:
        for wr in SYNC_GRID:
            got = sync_c.evaluate(WL=wl, WR=wr)
            want = ref(WL=wl, WR=wr)
            worst = max(worst, *(abs(got[o] - want[o]) for o in ("VL", "VR")))
    assert worst < 1e-3 * SPEED_RANGE


def test_centroid_matches_skfuzzy_control_push(push_c):
    ref = skfuzzy_reference(push_c.spec, resolution=push_c.centroid_resolution)
    for theta in PUSH_GRID:
        got = push_c.evaluate(theta=theta)
        want = ref(theta=theta)
        assert got == pytest.approx(want, abs=1e-3 * SPEED_RANGE), theta


def test_centroid_is_skfuzzy_defuzz_on_the_same_grid(sync_c):
    # Rebuild the Mamdani aggregate from the trace and defuzzify it with skfuzzy.
    x = np.linspace(0.0, 0.2, sync_c.centroid_resolution)
    for wl, wr in [(0.6, 0.45), (1.3, 2.0), (0.05, 2.9), (2.0, 1.0)]:
        trace = sync_c.evaluate_trace(WL=wl, WR=wr)
        for o in ("VL", "VR"):
            terms = sync_c.variable(o).terms
            agg = np.zeros_like(x)
            for w, rule in zip(trace.firing, sync_c.rules, strict=True):
                agg = np.maximum(agg, np.minimum(w, terms[rule.then[o]].sample(x)))
            assert trace.outputs[o] == pytest.approx(fuzz.defuzz(x, agg, "centroid"), abs=1e-12)


def test_membership_functions_match_skfuzzy_mf(sync_ca, push_ca):
    for c in (sync_ca, push_ca):
        for name in (*c.inputs, *c.outputs):
            var = c.variable(name)
            x = np.linspace(var.universe[0], var.universe[1], 301)
            for label, mf in var.terms.items():
                s = c.spec.inputs.get(name) or c.spec.outputs[name]
                pts = list(s.sets[label].points)
                want = fuzz.trimf(x, pts) if len(pts) == 3 else fuzz.trapmf(x, pts)
                got = np.array([mf(float(v)) for v in x])
                assert np.allclose(got, want, atol=1e-12), (name, label)
                assert np.allclose(mf.sample(x), want, atol=1e-12), (name, label)


def test_centroid_differs_from_eq4(sync_ca, sync_c):
    # the two defuzzifications are different methods: same at single-rule points only
    assert sync_c.evaluate(WL=0.9, WR=0.9) != pytest.approx(sync_ca.evaluate(WL=0.9, WR=0.9))
    assert sync_c.evaluate(WL=0.6, WR=0.45)["VL"] != pytest.approx(0.11416666666666667)


# ------------------------------------------------------------------ invariants

any_float = st.floats(allow_nan=False, allow_infinity=True)
cost_in = st.one_of(st.sampled_from([0.0, 3.0, -1e9, 1e9, 0.3, 0.9, 1.8]), any_float)
theta_in = st.one_of(st.sampled_from([-PI, PI, 0.0, -0.15, 0.15, 0.9, -0.9]), any_float)


@settings(max_examples=150, deadline=None)
@given(wl=cost_in, wr=cost_in)
def test_sync_outputs_in_universe_and_firing_in_unit_interval(sync_ca, sync_c, wl, wr):
    for c in (sync_ca, sync_c):
        t = c.evaluate_trace(WL=wl, WR=wr)
        assert all(0.0 <= w <= 1.0 for w in t.firing)
        assert max(t.firing) > 0.0  # the default sets cover the universe: some rule fires
        for o in ("VL", "VR"):
            assert 0.0 <= t.outputs[o] <= 0.20
        # inputs saturate: beyond the universe is the same as at its edge
        clamped = c.evaluate(WL=min(max(wl, 0.0), 3.0), WR=min(max(wr, 0.0), 3.0))
        assert t.outputs == clamped


@settings(max_examples=150, deadline=None)
@given(theta=theta_in)
def test_push_outputs_in_universe_and_firing_in_unit_interval(push_ca, push_c, theta):
    for c in (push_ca, push_c):
        t = c.evaluate_trace(theta=theta)
        assert all(0.0 <= w <= 1.0 for w in t.firing)
        assert max(t.firing) > 0.0
        for o in ("VL", "VR"):
            assert 0.0 <= t.outputs[o] <= 0.20
        assert t.outputs == c.evaluate(theta=min(max(theta, -PI), PI))


@settings(max_examples=150, deadline=None)
@given(wl=cost_in, wr=cost_in)
def test_sync_is_symmetric_and_the_farther_fish_is_not_slower(sync_ca, sync_c, wl, wr):
    # the paper's rule table is symmetric under swapping the fish (rules 2/4, 3/7, 6/8)
    for c in (sync_ca, sync_c):
        out, swapped = c.evaluate(WL=wl, WR=wr), c.evaluate(WL=wr, WR=wl)
        assert out["VL"] == pytest.approx(swapped["VR"], abs=1e-12)
        assert out["VR"] == pytest.approx(swapped["VL"], abs=1e-12)
        if min(max(wl, 0.0), 3.0) > min(max(wr, 0.0), 3.0):  # left has farther to go
            assert out["VL"] >= out["VR"] - 1e-12


@st.composite
def set_specs(draw):
    shape = draw(st.sampled_from(["triangle", "trapezoid"]))
    n = 3 if shape == "triangle" else 4
    pts = sorted(draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n)))
    return shape, tuple(pts)


@given(spec=set_specs(), x=st.floats(allow_nan=False, allow_infinity=True))
def test_membership_in_unit_interval(spec, x):
    shape, pts = spec
    mf = MembershipFunction("A", shape, pts)
    assert 0.0 <= mf(x) <= 1.0
    assert mf(pts[1]) == 1.0  # b is on the top
    bounded = MembershipFunction("A", shape, pts, universe=(pts[0], pts[-1]))
    assert 0.0 <= bounded(x) <= 1.0
    assert pts[0] <= mf.peak <= pts[-1]


def test_edges_of_universes(sync_ca, sync_c, push_ca):
    # at the universe edges only the shoulder sets fire, so eq. (4) gives their rule
    assert sync_ca.evaluate(WL=0.0, WR=0.0) == pytest.approx({"VL": 0.08, "VR": 0.08})  # SS
    assert sync_ca.evaluate(WL=3.0, WR=3.0) == pytest.approx({"VL": 0.165, "VR": 0.165})  # LL
    assert sync_ca.evaluate(WL=3.0, WR=0.0) == pytest.approx({"VL": 0.165, "VR": 0.03})  # LS
    assert push_ca.evaluate(theta=PI) == pytest.approx({"VL": 0.1375, "VR": 0.01})  # PB
    assert push_ca.evaluate(theta=-PI) == pytest.approx({"VL": 0.01, "VR": 0.1375})  # NB
    assert push_ca.evaluate(theta=1e6) == push_ca.evaluate(theta=PI)
    assert push_ca.evaluate(theta=-math.inf) == push_ca.evaluate(theta=-PI)
    assert sync_c.evaluate(WL=-5.0, WR=1e9) == sync_c.evaluate(WL=0.0, WR=3.0)
    # shoulders hold membership 1 beyond the edge (inputs saturate)
    assert sync_ca.variable("WL").terms["S"](-1.0) == 1.0
    assert sync_ca.variable("WL").terms["L"](10.0) == 1.0
    assert push_ca.variable("theta").terms["NB"](-4.0) == 1.0
    assert push_ca.variable("theta").memberships(PI) == {
        "NB": 0.0,
        "NM": 0.0,
        "NS": 0.0,
        "Z": 0.0,
        "PS": 0.0,
        "PM": 0.0,
        "PB": 1.0,
    }


def test_input_errors(sync_ca, push_ca):
    with pytest.raises(TypeError, match="'WX'"):
        sync_ca.evaluate(WL=1.0, WX=0.5)
    with pytest.raises(TypeError, match="missing.*'WR'"):
        sync_ca.evaluate(WL=1.0)
    with pytest.raises(TypeError, match="'phi'"):
        push_ca.evaluate(phi=0.1)
    with pytest.raises(ValueError, match="'WR'.*NaN"):
        sync_ca.evaluate(WL=1.0, WR=math.nan)
    with pytest.raises(ValueError):
        push_ca.evaluate_trace(theta=float("nan"))
    with pytest.raises(ValueError):
        sync_ca.variable("WL").memberships(math.nan)


def test_no_rule_fires_gives_lowest_output():
    spec = Config.default().fuzzy.sync
    only_ll = dataclasses.replace(spec, rules=spec.rules[:1])  # IF WL is L and WR is L
    for defuzz in ("centre_average", "centroid"):
        c = FuzzyController("sync", only_ll, defuzz)  # type: ignore[arg-type]
        assert c.evaluate(WL=0.0, WR=0.0) == {"VL": 0.0, "VR": 0.0}
        assert c.evaluate(WL=3.0, WR=3.0)["VL"] > 0.1


def test_mixed_rule_arity_matches_skfuzzy():
    # rules with one and two antecedents (the generic firing path) against skfuzzy
    base = Config.default().fuzzy.sync
    rules = (
        RuleSpec({"WL": "S"}, {"VL": "S", "VR": "M"}),
        RuleSpec({"WL": "M", "WR": "L"}, {"VL": "M", "VR": "F"}),
        RuleSpec({"WR": "S"}, {"VL": "F", "VR": "S"}),
        RuleSpec({"WL": "L"}, {"VL": "F", "VR": "F"}),
    )
    spec = dataclasses.replace(base, rules=rules)
    c = FuzzyController("mixed", spec, "centroid", 101)
    ca = FuzzyController("mixed", spec)
    ref = skfuzzy_reference(spec, resolution=101)
    for wl, wr in [(0.2, 2.5), (0.6, 0.45), (1.2, 2.0), (2.5, 0.1)]:
        assert c.evaluate(WL=wl, WR=wr) == pytest.approx(ref(WL=wl, WR=wr), abs=2e-4)
        t = ca.evaluate_trace(WL=wl, WR=wr)
        ml, mr = ca.variable("WL").memberships(wl), ca.variable("WR").memberships(wr)
        assert t.firing == pytest.approx(
            [ml["S"], min(ml["M"], mr["L"]), mr["S"], ml["L"]], abs=1e-12
        )


# ------------------------------------------------------------------ validation


def test_default_config_validates():
    cfg = Config.default()
    assert cfg.validate() is cfg  # runs FuzzyConfig.validate -> validate_spec
    validate_spec(cfg.fuzzy.sync, "fuzzy.sync")
    validate_spec(cfg.fuzzy.push, "fuzzy.push")


def test_config_validate_reports_fuzzy_errors():
    cfg = Config.default()
    bad = _with_set(cfg.fuzzy.sync, "inputs", "WL", "M", SetSpec("triangle", (0.9, 0.3, 1.8)))
    with pytest.raises(ConfigError) as e:
        cfg.replace(fuzzy=dataclasses.replace(cfg.fuzzy, sync=bad))
    assert e.value.key == "fuzzy.sync.inputs.WL.sets.M.points"


def _err(spec: ControllerSpec) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        validate_spec(spec, "fuzzy.x")
    return e.value


SYNC = Config.default().fuzzy.sync
PUSH = Config.default().fuzzy.push


def test_unordered_points():
    e = _err(_with_set(SYNC, "inputs", "WL", "M", SetSpec("triangle", (0.9, 0.3, 1.8))))
    assert "'WL'" in str(e) and "'M'" in str(e) and "a <= b <= c" in str(e)
    assert e.key == "fuzzy.x.inputs.WL.sets.M.points"
    e = _err(_with_set(SYNC, "outputs", "VR", "F", SetSpec("trapezoid", (0.08, 0.2, 0.13, 0.2))))
    assert "'VR'" in str(e) and "'F'" in str(e)


def test_points_outside_universe():
    e = _err(_with_set(SYNC, "inputs", "WR", "L", SetSpec("trapezoid", (0.9, 1.8, 3.0, 3.5))))
    assert "'WR'" in str(e) and "'L'" in str(e) and "outside" in str(e)
    e = _err(_with_set(PUSH, "outputs", "VL", "S", SetSpec("triangle", (-0.01, 0.03, 0.08))))
    assert "'VL'" in str(e) and "'S'" in str(e)


def test_wrong_point_count():
    e = _err(_with_set(SYNC, "inputs", "WL", "S", SetSpec("triangle", (0.0, 0.0, 0.3, 0.9))))
    assert "'WL'" in str(e) and "'S'" in str(e) and "3 points" in str(e)
    e = _err(_with_set(PUSH, "inputs", "theta", "PB", SetSpec("trapezoid", (0.5, 0.9, PI))))
    assert "'theta'" in str(e) and "'PB'" in str(e) and "4 points" in str(e)


def test_gap_in_coverage():
    narrow_s = _with_set(SYNC, "inputs", "WL", "S", SetSpec("trapezoid", (0.0, 0.0, 0.3, 0.5)))
    e = _err(_with_set(narrow_s, "inputs", "WL", "M", SetSpec("triangle", (0.6, 0.9, 1.8))))
    assert "'WL'" in str(e) and "'S'" in str(e) and "'M'" in str(e) and "no set covers" in str(e)
    # touching at one point where both are 0 is a gap too
    touch_s = _with_set(SYNC, "inputs", "WR", "S", SetSpec("trapezoid", (0.0, 0.0, 0.3, 0.6)))
    e = _err(_with_set(touch_s, "inputs", "WR", "M", SetSpec("triangle", (0.6, 0.9, 1.8))))
    assert "'WR'" in str(e) and "'S'" in str(e) and "'M'" in str(e) and "0.6" in str(e)
    # a gap at the universe edge
    e = _err(
        _with_set(PUSH, "inputs", "theta", "NB", SetSpec("trapezoid", (-3.0, -3.0, -0.9, -0.5)))
    )
    assert "'theta'" in str(e) and "'NB'" in str(e)
    # but overlapping sets that merely touch at a point of membership > 0 are fine
    ok = _with_set(SYNC, "inputs", "WL", "S", SetSpec("trapezoid", (0.0, 0.0, 0.3, 0.3)))
    validate_spec(_with_set(ok, "inputs", "WL", "M", SetSpec("triangle", (0.3, 0.3, 1.8))), "k")


def test_unknown_label_or_variable_in_rule():
    rules = list(SYNC.rules)
    rules[2] = RuleSpec({"WL": "XL", "WR": "S"}, dict(rules[2].then))
    e = _err(dataclasses.replace(SYNC, rules=tuple(rules)))
    assert "'WL'" in str(e) and "'XL'" in str(e) and e.key == "fuzzy.x.rules[2].when.WL"
    rules[2] = RuleSpec({"WQ": "S"}, dict(rules[2].then))
    e = _err(dataclasses.replace(SYNC, rules=tuple(rules)))
    assert "'WQ'" in str(e)
    rules[2] = RuleSpec({"WL": "S"}, {"VL": "F", "VR": "FF"})
    e = _err(dataclasses.replace(SYNC, rules=tuple(rules)))
    assert "'VR'" in str(e) and "'FF'" in str(e)


def test_rule_must_give_every_output():
    rules = list(PUSH.rules)
    rules[0] = RuleSpec({"theta": "PB"}, {"VL": "F"})
    e = _err(dataclasses.replace(PUSH, rules=tuple(rules)))
    assert "'VR'" in str(e) and e.key == "fuzzy.x.rules[0].then"


def test_bad_universe_and_empty_sets():
    inputs = dict(SYNC.inputs)
    inputs["WL"] = VariableSpec((3.0, 3.0), dict(inputs["WL"].sets))
    e = _err(dataclasses.replace(SYNC, inputs=inputs))
    assert "'WL'" in str(e) and "lo < hi" in str(e)
    inputs["WL"] = VariableSpec((0.0, 3.0), {})
    e = _err(dataclasses.replace(SYNC, inputs=inputs))
    assert "'WL'" in str(e) and "at least one set" in str(e)
    with pytest.raises(ConfigError):
        validate_spec(dataclasses.replace(SYNC, rules=()), "k")


def test_bad_defuzz_and_resolution():
    with pytest.raises(ConfigError, match="defuzz"):
        FuzzyController("sync", SYNC, "mean_of_max")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="centroid_resolution"):
        FuzzyController("sync", SYNC, "centroid", 1)


# ------------------------------------------------------------ workbench helpers


def test_replace_set_gives_a_new_spec_and_leaves_the_old_controller(sync_ca):
    points = [(0.2, 2.0), (0.6, 0.45), (1.5, 1.5), (2.8, 0.1)]
    before = [sync_ca.evaluate(WL=wl, WR=wr) for wl, wr in points]
    spec = sync_ca.spec
    new_f = SetSpec("trapezoid", (0.08, 0.15, 0.20, 0.20))
    new = replace_set(spec, "VL", "F", new_f)
    assert new is not spec
    assert new.outputs["VL"].sets["F"] == new_f
    assert spec.outputs["VL"].sets["F"] == SetSpec("trapezoid", (0.08, 0.13, 0.20, 0.20))
    assert spec == Config.default().fuzzy.sync
    c2 = sync_ca.with_spec(new)
    assert c2.variable("VL").terms["F"].peak == pytest.approx(0.175)
    assert [sync_ca.evaluate(WL=wl, WR=wr) for wl, wr in points] == before
    assert c2.evaluate(WL=2.4, WR=2.4)["VL"] == pytest.approx(0.175)  # LL -> F, new peak
    assert c2.evaluate(WL=2.4, WR=2.4)["VR"] == pytest.approx(0.165)


def test_replace_set_errors_name_variable_and_set():
    with pytest.raises(ConfigError) as e:
        replace_set(SYNC, "WL", "M", SetSpec("triangle", (0.3, 2.0, 1.8)), key="fuzzy.sync")
    assert "'WL'" in str(e.value) and "'M'" in str(e.value)
    assert e.value.key == "fuzzy.sync.inputs.WL.sets.M.points"
    with pytest.raises(ConfigError, match="'XX'"):
        replace_set(SYNC, "WL", "XX", SetSpec("triangle", (0.3, 0.9, 1.8)))
    with pytest.raises(ConfigError, match="'W'"):
        replace_set(SYNC, "W", "S", SetSpec("triangle", (0.3, 0.9, 1.8)))


def test_replace_universe():
    # an output universe may grow past its sets (outputs are never fuzzified)
    wide = replace_universe(SYNC, "VL", (0.0, 0.3))
    assert wide.outputs["VL"].universe == (0.0, 0.3)
    assert SYNC.outputs["VL"].universe == (0.0, 0.2)
    c = FuzzyController("sync", wide, "centroid")
    assert c.variable("VL").universe == (0.0, 0.3)
    assert 0.0 <= c.evaluate(WL=3.0, WR=3.0)["VL"] <= 0.2
    # an input universe may not: L's shoulder ends at 3 m, leaving (3, 4] uncovered
    with pytest.raises(ConfigError) as e:
        replace_universe(SYNC, "WR", (0.0, 4.0))
    assert "'WR'" in str(e.value) and "after set 'L'" in str(e.value)


def test_replace_universe_rejects_sets_outside():
    with pytest.raises(ConfigError) as e:
        replace_universe(SYNC, "WL", (0.0, 2.0))
    assert "'WL'" in str(e.value) and "'L'" in str(e.value)
    with pytest.raises(ConfigError, match="lo < hi"):
        replace_universe(PUSH, "theta", (PI, -PI))


def test_replace_consequent():
    new = replace_consequent(SYNC, 8, "VL", "S", key="fuzzy.sync")  # rule 9: SS -> (S, M)
    assert new.rules[8].then == {"VL": "S", "VR": "M"}
    assert SYNC.rules[8].then == {"VL": "M", "VR": "M"}
    c = FuzzyController("sync", new)
    assert c.evaluate(WL=0.15, WR=0.15) == pytest.approx({"VL": 0.03, "VR": 0.08})
    with pytest.raises(ConfigError) as e:
        replace_consequent(SYNC, 8, "VL", "XF", key="fuzzy.sync")
    assert "'VL'" in str(e.value) and "'XF'" in str(e.value)
    assert e.value.key == "fuzzy.sync.rules[8].then.VL"
    with pytest.raises(ConfigError, match="rules\\[9\\]"):
        replace_consequent(SYNC, 9, "VL", "S")
    with pytest.raises(ConfigError, match="'V'"):
        replace_consequent(SYNC, 0, "V", "S")


def test_surface_equals_evaluate(sync_ca, push_c):
    wl = [0.0, 0.5, 1.3, 3.2]
    wr = [0.1, 0.9, 2.5]
    surf = surface(sync_ca, {"WR": wr, "WL": wl})
    assert set(surf) == {"VL", "VR"}
    assert surf["VL"].shape == (4, 3)
    for i, a in enumerate(wl):
        for j, b in enumerate(wr):
            out = sync_ca.evaluate(WL=a, WR=b)
            assert surf["VL"][i, j] == out["VL"] and surf["VR"][i, j] == out["VR"]
    thetas = np.linspace(-4.0, 4.0, 17)
    ps = surface(push_c, {"theta": thetas})
    assert ps["VR"].shape == (17,)
    assert [push_c.evaluate(theta=t)["VR"] for t in thetas] == list(ps["VR"])
    with pytest.raises(TypeError):
        surface(sync_ca, {"WL": wl})


def test_construction_and_accessors():
    # (how long a build takes is `boxfish bench`'s to measure, not a test's)
    cfg = Config.default()
    c = sync_controller(cfg)
    assert c.inputs == ("WL", "WR") and c.outputs == ("VL", "VR")
    assert c.defuzz == "centre_average" and c.spec == cfg.fuzzy.sync
    assert len(c.rules) == 9 and c.rules[4].then == {"VL": "F", "VR": "F"}
    with pytest.raises(KeyError, match="'theta'"):
        c.variable("theta")


def test_replace_universe_can_carry_the_shoulders_along():
    # widening an input is refused as above, unless the edge breakpoints follow
    wide = replace_universe(SYNC, "WR", (0.0, 4.0), follow_edges=True)
    assert wide.inputs["WR"].universe == (0.0, 4.0)
    assert wide.inputs["WR"].sets["L"].points == (0.9, 1.8, 4.0, 4.0)
    assert wide.inputs["WR"].sets["S"].points == SYNC.inputs["WR"].sets["S"].points
    assert wide.inputs["WR"].sets["M"] == SYNC.inputs["WR"].sets["M"]
    assert SYNC.inputs["WR"].universe == (0.0, 3.0)  # the old spec is untouched
