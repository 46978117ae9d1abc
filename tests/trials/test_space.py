"""The tuning space (:mod:`trials.space`): the named spaces, every candidate valid and
order-preserving (a property test), and the space file's refusals. No simulation."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config, ConfigError, extensions, tune_range
from core.fuzzy_spec import ControllerSpec
from trials.space import MOVE, SPACES, Space, load_space

CONFIGS = {"defaults": Config(), "paper": Config.paper()}


def tunable_keys(config: Config) -> list[str]:
    out = []
    for e in extensions(config):
        section, _, name = e.key.partition(".")
        if tune_range(type(getattr(config, section)), name) is not None:
            out.append(e.key)
    return out


def interior_points(spec: ControllerSpec) -> list[tuple[str, str, str, int, float]]:
    """(role, variable, set, point index, value) of every set point strictly inside
    its variable's universe, but the centre 0 of the input symmetric about it (theta:
    it stays there, so the mirror image stays one)."""
    out = []
    for role in ("inputs", "outputs"):
        for var, v in getattr(spec, role).items():
            lo, hi = v.universe
            centre = role == "inputs" and lo == -hi
            for label, s in v.sets.items():
                for i, p in enumerate(s.points):
                    if lo < p < hi and not (centre and p == 0.0):
                        out.append((role, var, label, i, p))
    return out


# ------------------------------------------------------------------ the named spaces


@pytest.mark.parametrize("which", SPACES)
@pytest.mark.parametrize("base", sorted(CONFIGS))
def test_the_named_spaces_load_and_their_baseline_is_the_config(which: str, base: str) -> None:
    config = CONFIGS[base]
    space = load_space(which, config)
    assert space.name == which and space.params
    assert len({p.name for p in space.params}) == len(space.params)
    units = space.baseline_units()
    # 0 where the baseline is inside its range; -1 / +1 where it sits on a bound
    for p in space.params:
        want = -1.0 if p.base == p.lo else 1.0 if p.base == p.hi else 0.0
        assert units[p.name] == want, (p.name, units[p.name], p.lo, p.base, p.hi)
    values = space.values(units)
    for p in space.params:
        assert p.lo < p.hi, p.name
        assert values[p.name] == p.base, (
            f"{p.name}: u = {units[p.name]} gives {values[p.name]!r}, the baseline has {p.base!r} "
            f"(bounds [{p.lo!r}, {p.hi!r}])"
        )
    assert space.apply(config, values) == config


@pytest.mark.parametrize("base", sorted(CONFIGS))
def test_the_fuzzy_space_holds_every_interior_breakpoint_once(base: str) -> None:
    config = CONFIGS[base]
    space = load_space("fuzzy", config)
    names = {p.name for p in space.params}
    for name in (
        "fuzzy.push.theta.PS.b",
        "fuzzy.push.theta.Z.c",
        "fuzzy.sync.WL.S.c",
        "fuzzy.sync.WL.M.c",
        "fuzzy.sync.VL.S.b",
        "fuzzy.push.VL.M.b",
    ):
        assert name in names
    # no right-hand twin or mirror image gets a parameter of its own
    assert not any(
        n.startswith(("fuzzy.sync.WR.", "fuzzy.sync.VR.", "fuzzy.push.VR.")) for n in names
    )
    assert not any(".theta.N" in n for n in names)
    for ctl in ("sync", "push"):
        spec = getattr(config.fuzzy, ctl)
        held: dict[tuple[str, str, str, int], list[str]] = {}
        for p in space.params:
            for c, role, var, label, i, sign in p.moves:
                if c == ctl:
                    held.setdefault((role, var, label, i), []).append(p.name)
                    pts = getattr(spec, role)[var].sets[label].points
                    assert pts[i] == sign * p.base, (p.name, var, label, i)
        for role, var, label, i, value in interior_points(spec):
            who = held.get((role, var, label, i), [])
            assert len(who) == 1, f"{ctl}.{role}.{var}.{label}[{i}] = {value} is moved by {who}"
        # nothing on a universe's edge moves (a shoulder stays a shoulder)
        assert len(held) == len(interior_points(spec))
    # each breakpoint moves at most MOVE of the way to each neighbour
    theta = next(p for p in space.params if p.name == "fuzzy.push.theta.PS.b")
    assert theta.base == pytest.approx(0.2)
    assert theta.lo == pytest.approx(0.2 - MOVE * (0.2 - 0.15))
    assert theta.hi == pytest.approx(0.2 + MOVE * (0.45 - 0.2))
    assert len(theta.moves) == 4  # PS.b, NS.b (mirror), PM.a, NM.c (mirror)


@pytest.mark.parametrize("base", sorted(CONFIGS))
def test_the_control_space_is_the_keys_with_a_tune_range(base: str) -> None:
    config = CONFIGS[base]
    space = load_space("control", config)
    assert [p.name for p in space.params] == tunable_keys(config)
    for p in space.params:
        section, _, name = p.name.partition(".")
        lo, hi = tune_range(type(getattr(config, section)), name)
        assert (p.kind, p.moves) == ("float", ())
        assert p.base == getattr(getattr(config, section), name)
        # the schema's tune range, and the baseline with it where that is outside it
        assert p.lo <= lo < hi <= p.hi
        if lo <= p.base <= hi:
            assert (p.lo, p.hi) == (lo, hi)
    every = load_space("all", config)
    assert [p.name for p in every.params] == [
        *(p.name for p in load_space("fuzzy", config).params),
        *(p.name for p in space.params),
    ]


def test_an_unknown_space_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown space 'gains'") as e:
        load_space("gains", Config())
    assert e.value.key == "space"


# ------------------------------------------------------------------ every candidate


ALL = load_space("all", Config())


def check_candidate(space: Space, config: Config, got: Config) -> None:
    got.validate()  # again: apply validated it
    for ctl in ("sync", "push"):
        before, after = getattr(config.fuzzy, ctl), getattr(got.fuzzy, ctl)
        for role in ("inputs", "outputs"):
            for var, v in getattr(after, role).items():
                for label, s in v.sets.items():
                    pts = list(s.points)
                    assert pts == sorted(pts), f"{ctl}.{var}.{label} out of order: {pts}"
                # the order of all the variable's breakpoints is the baseline's: the same
                # baseline value goes to the same value, a larger one to a larger one
                old = getattr(before, role)[var]
                pairs = {
                    (p0, p1)
                    for label, s in old.sets.items()
                    for p0, p1 in zip(s.points, v.sets[label].points, strict=True)
                }
                mapping: dict[float, float] = {}
                for p0, p1 in pairs:
                    assert mapping.setdefault(p0, p1) == p1, f"{ctl}.{var}: {p0} split"
                ordered = [mapping[k] for k in sorted(mapping)]
                assert all(a < b for a, b in zip(ordered, ordered[1:])), (
                    f"{ctl}.{var}: breakpoints changed order: {ordered}"
                )
                assert v.universe == old.universe
    sync, push = got.fuzzy.sync, got.fuzzy.push
    assert sync.inputs["WL"] == sync.inputs["WR"]
    assert sync.outputs["VL"] == sync.outputs["VR"]
    assert push.outputs["VL"] == push.outputs["VR"]
    theta = push.inputs["theta"]
    shapes = {(s.shape, tuple(s.points)) for s in theta.sets.values()}
    for shape, pts in shapes:
        assert (shape, tuple(-p for p in reversed(pts))) in shapes, f"theta {pts} has no mirror"
    assert theta.sets["Z"].points[1] == 0.0
    for p in space.params:
        if not p.moves:
            section, _, name = p.name.partition(".")
            assert p.lo <= getattr(getattr(got, section), name) <= p.hi


UNIT = st.one_of(st.sampled_from([-1.0, 0.0, 1.0]), st.floats(-1.0, 1.0))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(UNIT, min_size=len(ALL.params), max_size=len(ALL.params)))
def test_every_candidate_of_the_all_space_is_valid_and_keeps_the_order(units: list[float]) -> None:
    config = Config()
    values = ALL.values({p.name: u for p, u in zip(ALL.params, units, strict=True)})
    check_candidate(ALL, config, ALL.apply(config, values))


@pytest.mark.parametrize("corner", [-1.0, 1.0])
@pytest.mark.parametrize("base", sorted(CONFIGS))
def test_the_corners_of_the_all_space_are_valid(corner: float, base: str) -> None:
    config = CONFIGS[base]
    space = load_space("all", config)
    values = space.values({p.name: corner for p in space.params})
    check_candidate(space, config, space.apply(config, values))
    # alternating corners: every neighbour moves toward the other
    values = space.values({p.name: corner * (-1) ** k for k, p in enumerate(space.params)})
    check_candidate(space, config, space.apply(config, values))


def test_unit_coordinates_are_linear_on_each_side_and_clipped() -> None:
    p = next(p for p in ALL.params if p.name == "control.heading_gain")
    assert (p.value(-1.0), p.value(0.0), p.value(1.0)) == (0.5, 1.5, 4.0)
    assert p.value(-0.5) == pytest.approx(1.0) and p.value(0.5) == pytest.approx(2.75)
    assert (p.value(-3.0), p.value(7.0)) == (0.5, 4.0)
    for u in (-1.0, -0.3, 0.0, 0.6, 1.0):
        assert p.unit(p.value(u)) == pytest.approx(u)


# ------------------------------------------------------------------ the space file


def space_file(tmp_path: Path, text: str, name: str = "space.toml") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8", "surrogateescape"))  # \udcXX: a raw byte
    return path


def test_a_space_file_narrows_the_bounds_and_takes_a_boolean_choice(tmp_path: Path) -> None:
    text = (
        "[tune]\n"
        '"control.heading_gain" = [1.0, 3.0]\n'
        '"fuzzy.push.theta.PS.b" = [0.18, 0.28]\n'
        '"control.make_room" = [false, true]\n'
    )
    path = space_file(tmp_path, text)
    config = Config()
    space = load_space(path, config)
    assert space.name == str(path) and space.has_choices
    by = {p.name: p for p in space.params}
    assert list(by) == ["control.heading_gain", "fuzzy.push.theta.PS.b", "control.make_room"]
    assert (by["control.heading_gain"].lo, by["control.heading_gain"].hi) == (1.0, 3.0)
    theta = by["fuzzy.push.theta.PS.b"]
    assert (theta.lo, theta.hi, theta.base) == (0.18, 0.28, 0.2)
    assert theta.moves == next(p for p in ALL.params if p.name == theta.name).moves
    choice = by["control.make_room"]
    assert choice.kind == "choice" and choice.lo == (False, True) == choice.hi
    assert choice.base is config.control.make_room
    assert choice.describe()["choice"] is True
    units = space.baseline_units()
    assert units["control.make_room"] is config.control.make_room
    assert space.apply(config, space.values(units)) == config
    flipped = space.apply(config, {**space.values(units), "control.make_room": not choice.base})
    assert flipped.control.make_room is (not choice.base)
    # the recorded description tells two spaces apart, naming what differs
    assert space.difference(space.describe()) is None
    other = load_space(space_file(tmp_path, '[tune]\n"control.heading_gain" = [1.0, 2.0]\n',
                                  "other.toml"), config)  # fmt: skip
    diff = other.difference(space.describe())
    assert diff is not None and "(3 parameters)" in diff and "it tunes control.make_room" in diff
    narrower = load_space(space_file(tmp_path, text.replace("3.0]", "2.5]"), "narrower.toml"),
                          config)  # fmt: skip
    assert narrower.difference(space.describe()) == (
        "control.heading_gain: its upper bound is 3.0, here 2.5"
    )


BAD_FILES = {
    "unknown key": ('[tune]\n"control.no_such_gain" = [1.0, 2.0]\n', "control.no_such_gain",
                    "not a tunable key"),
    "not tunable": ('[tune]\n"control.rate_hz" = [5.0, 20.0]\n', "control.rate_hz",
                    "not a tunable key"),
    "past the tune range": ('[tune]\n"control.heading_gain" = [0.2, 3.0]\n',
                            "control.heading_gain", "the schema's tune range"),
    "past a neighbour": ('[tune]\n"fuzzy.push.theta.PS.b" = [0.1, 0.3]\n',
                         "fuzzy.push.theta.PS.b", "may not pass the neighbouring"),
    "lo = hi": ('[tune]\n"control.heading_gain" = [2.0, 2.0]\n', "control.heading_gain",
                "lo < hi"),
    "lo > hi": ('[tune]\n"control.heading_gain" = [3.0, 1.0]\n', "control.heading_gain",
                "lo < hi"),
    "a string": ('[tune]\n"control.heading_gain" = ["1", "2"]\n', "control.heading_gain",
                 "two finite numbers"),
    "one number": ('[tune]\n"control.heading_gain" = 2.0\n', "control.heading_gain",
                   "two finite numbers"),
    "three numbers": ('[tune]\n"control.heading_gain" = [1.0, 2.0, 3.0]\n',
                      "control.heading_gain", "two finite numbers"),
    "a boolean bound": ('[tune]\n"control.heading_gain" = [false, true]\n',
                        "control.heading_gain", "two finite numbers"),
    "infinite": ('[tune]\n"control.heading_gain" = [1.0, inf]\n', "control.heading_gain",
                 "two finite numbers"),
    "a boolean key with numbers": ('[tune]\n"control.make_room" = [0, 1]\n',
                                   "control.make_room", "[false, true]"),
    "a boolean key with one choice": ('[tune]\n"control.make_room" = [true]\n',
                                      "control.make_room", "[false, true]"),
    "a boolean key twice true": ('[tune]\n"control.make_room" = [true, true]\n',
                                 "control.make_room", "[false, true]"),
    "no [tune] table": ('[search]\n"control.heading_gain" = [1.0, 2.0]\n', "search",
                        "known: tune"),
    "an empty file": ("", "tune", "no [tune] table"),
    "an empty [tune] table": ("[tune]\n", "tune", "no [tune] table"),
    "[tune] not a table": ('tune = "control.heading_gain"\n', "tune", "no [tune] table"),
    "invalid TOML": ('[tune]\n"control.heading_gain" = [1.0, \n', "space", "not valid TOML"),
    # issue 22: an integer too large for a float overflowed; bytes that are not UTF-8
    "a huge integer": ('[tune]\n"control.heading_gain" = [1, ' + "9" * 400 + "]\n",
                       "control.heading_gain", "two finite numbers"),
    "not UTF-8": ('[tune]\n# \udce9\udcff\n', "space", "is not UTF-8 text (at line 2, column 3)"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_a_bad_space_file_is_refused_naming_the_key_and_the_file(case: str, tmp_path: Path) -> None:
    text, key, why = BAD_FILES[case]
    path = space_file(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_space(path, Config())
    assert e.value.key == key, str(e.value)
    assert why in e.value.message, str(e.value)
    assert str(path) in e.value.message, str(e.value)
    assert "\n" not in str(e.value)


def test_a_missing_space_file_is_refused_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ConfigError, match="not found") as e:
        load_space(path, Config())
    assert e.value.key == "space" and str(path) in str(e.value)


def test_the_description_is_json_ready_and_names_choices() -> None:
    import json

    d = ALL.describe()
    assert json.loads(json.dumps(d)) == d
    assert set(d["params"]) == {p.name for p in ALL.params}
    assert len(ALL.fingerprint()) == 64


def test_a_choice_space_matches_its_own_json_record(tmp_path: Path) -> None:
    """What a study records (JSON) compares equal to the space: a resume is not refused."""
    import json

    path = tmp_path / "space.toml"
    path.write_text(
        '[tune]\n"control.make_room" = [false, true]\n"control.heading_gain" = [1, 2]\n'
    )
    space = load_space(path, Config())
    assert space.difference(json.loads(json.dumps(space.describe()))) is None


def test_a_boolean_outside_control_is_not_a_choice(tmp_path: Path) -> None:
    """A preset carries [fuzzy] and [control]: a tuned cca switch would be lost."""
    path = tmp_path / "space.toml"
    path.write_text('[tune]\n"cca.via_paths" = [false, true]\n')
    with pytest.raises(ConfigError) as e:
        load_space(path, Config())
    assert e.value.key == "cca.via_paths" and str(path) in str(e.value)


def test_a_gain_on_its_bound_is_searched_evenly_and_u_gives_back_the_baseline() -> None:
    """With the paper's method four gains are 0, the bound of their range: u spans the
    range linearly (no flat half), and the baseline's units still give the config."""
    config = Config.paper()
    space = load_space("control", config)
    on_bound = [p for p in space.params if p.base == p.lo]
    assert on_bound, "the paper's method has gains at 0"
    for p in on_bound:
        assert p.value(-1.0) == p.lo and p.value(1.0) == p.hi
        assert p.value(0.0) == pytest.approx((p.lo + p.hi) / 2)
        assert p.unit(p.base) == -1.0
    assert space.apply(config, space.values(space.baseline_units())) == config


def test_a_gaussian_set_is_left_out_of_the_fuzzy_space() -> None:
    """A Gaussian's (mean, sigma) are not breakpoints: the space neither names them nor
    moves them, and a candidate keeps the set exactly."""
    import dataclasses

    from core.fuzzy_spec import reshape_set

    base = Config.default()
    sync = reshape_set(base.fuzzy.sync, "VL", "M", "gaussian")
    config = base.replace(fuzzy=dataclasses.replace(base.fuzzy, sync=sync))
    space = load_space("fuzzy", config)
    assert not any(p.name.startswith("fuzzy.sync.VL.M.") for p in space.params)
    units = {p.name: 0.9 for p in space.params if p.kind == "float"}
    moved = space.apply(config, space.values(units))
    assert moved.fuzzy.sync.outputs["VL"].sets["M"] == sync.outputs["VL"].sets["M"]
