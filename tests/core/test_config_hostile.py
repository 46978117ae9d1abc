"""Configs, presets and scenarios that cannot hang or crash a run (issue 22, section 3).

Every number of the schema has a declared sane range (:data:`core.config.RANGES`), so
a value that passes the types cannot make a run's work unbounded (``sim.physics_hz =
1e308`` ran a 3 s trial for ever); every file the command line reads fails with one
:class:`ConfigError` naming the file and the key or line; and a property test over
mutated TOML checks that ConfigError is the only exception and that every accepted
configuration runs a short trial to its end.
"""

from __future__ import annotations

import dataclasses
import math
import random
import typing
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from console.cli import main
from core.config import (
    FUZZY_LIMIT,
    METHODS,
    RANGES,
    Config,
    ConfigError,
    FishConfig,
    SimConfig,
    config_to_dict,
    extensions,
    load_config,
    tune_range,
    with_key,
)
from core.presets import apply_preset, load_run_config
from core.scenarios import random_scenario, resolve, scenario_from_dict
from core.tomlfile import read_toml
from trials.episode import run_trial
from trials.space import load_space

ROOT = Path(__file__).resolve().parents[2]
SECTIONS = {f.name: f.type for f in dataclasses.fields(Config)}


def _sections() -> list[tuple[str, type]]:
    hints = typing.get_type_hints(Config)
    return [(f.name, hints[f.name]) for f in dataclasses.fields(Config)]


def _numeric(tp: Any) -> bool:
    """``tp`` holds numbers: int, float, an optional one, or arrays of them."""
    if tp in (int, float):
        return True
    args = typing.get_args(tp)
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return False
    return any(_numeric(a) for a in args if a is not Ellipsis and a is not type(None))


def numeric_keys() -> list[tuple[str, type, str]]:
    """(section, section class, key) of every numeric key of the schema."""
    out = []
    for name, cls in _sections():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if _numeric(hints[f.name]):
                out.append((name, cls, f.name))
    return out


# ------------------------------------------------------------------ the ranges


def test_every_numeric_key_of_the_schema_has_a_range() -> None:
    keys = numeric_keys()
    assert len(keys) > 90  # the walk finds the schema's numbers (and tuples of them)
    missing = [f"{s}.{k}" for s, cls, k in keys if k not in RANGES.get(cls, {})]
    assert not missing, f"declare a range in core.config.RANGES for {missing}"
    declared = {(cls, k) for _, cls, k in keys}
    stale = [f"{c.__name__}.{k}" for c, r in RANGES.items() for k in r if (c, k) not in declared]
    assert not stale
    for cls, table in RANGES.items():
        for k, (lo, hi) in table.items():
            assert math.isfinite(lo) and math.isfinite(hi) and lo < hi, (cls, k)


def _values(config: Config) -> list[tuple[str, Any, float, float]]:
    out = []
    for name, cls, k in numeric_keys():
        lo, hi = RANGES[cls][k]
        out.append((f"{name}.{k}", getattr(getattr(config, name), k), lo, hi))
    return out


def _flat(value: Any) -> list[float]:
    if isinstance(value, tuple | list):
        return [x for v in value for x in _flat(v)]
    return [] if value is None else [value]


def test_the_ranges_admit_every_configuration_the_project_ships() -> None:
    configs = {
        "default.toml": load_config(ROOT / "core" / "default.toml"),
        "Config.paper()": Config.paper(),
        **{f"METHODS[{m!r}]": make() for m, make in METHODS.items()},
    }
    for toml in sorted((ROOT / "docs" / "experiments").rglob("*.toml")):
        data = read_toml(toml)
        if "fuzzy" in data and "name" in data:  # a tuned preset
            configs[str(toml)] = apply_preset(Config(), str(toml))
        else:
            configs[str(toml)] = load_config(toml)
    presets = ROOT / "presets"
    for toml in sorted(presets.glob("*.toml")) if presets.is_dir() else []:
        configs[str(toml)] = apply_preset(Config(), str(toml))
    for where, config in configs.items():
        config.validate()
        for key, value, lo, hi in _values(config):
            assert all(lo <= v <= hi for v in _flat(value)), (where, key, value)


def test_the_tuners_ranges_lie_inside_the_sane_ranges() -> None:
    n = 0
    for ext in extensions():
        section, _, name = ext.key.partition(".")
        cls = type(getattr(Config(), section))
        r = tune_range(cls, name)
        if r is None:
            continue
        lo, hi = RANGES[cls][name]
        assert lo <= r[0] < r[1] <= hi, ext.key
        for v in (*r, ext.default, ext.paper):
            if isinstance(v, int | float):
                with_key(Config(), ext.key, v)
        n += 1
    assert n >= 10
    # every bound of every space, the fuzzy breakpoints too, gives a valid config
    for base in (Config.default(), Config.paper()):
        space = load_space("all", base)
        for p in space.params:
            if p.kind == "float":
                for v in (p.lo, p.hi):
                    space.apply(base, {**space.values(space.baseline_units()), p.name: v})


@pytest.mark.parametrize("key", [f"{s}.{k}" for s, _, k in numeric_keys()])
def test_a_value_out_of_its_range_is_refused_naming_the_key(key: str) -> None:
    section, _, name = key.partition(".")
    cls = type(getattr(Config(), section))
    lo, hi = RANGES[cls][name]
    default = getattr(getattr(Config(), section), name)
    is_int = isinstance(lo, int) and isinstance(hi, int)
    for bad in (hi + (1 if is_int else abs(hi) + 1.0), lo - (1 if is_int else abs(lo) + 1.0)):
        value: Any = bad
        if isinstance(default, tuple):  # an array: one bad entry names its index
            flat = default
            while flat and isinstance(flat[0], tuple):
                flat = flat[0]
            if not default:
                value = ((bad, bad, bad),) * 3 if name == "camera_matrix" else ()
                if name == "corners_px":
                    value = ((bad, bad),) * 4
                elif name == "dist_coeffs":
                    value = (bad,)
            else:
                value = _with_first(default, bad)
        with pytest.raises(ConfigError) as e:
            with_key(Config(), key, value)
        assert e.value.key.startswith(key), (key, value, str(e.value))


def _with_first(value: Any, bad: Any) -> Any:
    """``value`` (nested tuples) with its first number replaced by ``bad``."""
    if isinstance(value, tuple):
        return (_with_first(value[0], bad), *value[1:])
    return bad


def test_the_message_says_the_range_and_the_value() -> None:
    with pytest.raises(
        ConfigError, match=r"^sim\.physics_hz: must be in \[50, 2000\], got 1e\+308$"
    ):
        with_key(Config(), "sim.physics_hz", 1e308)
    with pytest.raises(ConfigError, match=r"^fish\.speed_table_mm_s\[3\]: must be in \[0, 2000\]"):
        with_key(
            Config(),
            "fish.speed_table_mm_s",
            (0.0, 9.0, 31.6, 1e9, *FishConfig().speed_table_mm_s[4:]),
        )
    with pytest.raises(ConfigError, match=r"^sim\.camera_hz: must be at most sim\.physics_hz"):
        with_key(with_key(Config(), "sim.physics_hz", 50.0), "sim.camera_hz", 100.0)
    assert SimConfig().camera_hz <= SimConfig().physics_hz


@pytest.mark.parametrize("value", ["1e308", "1e-300", "1e6", "inf", "nan", "9" * 400, "-200.0"])
def test_physics_hz_that_would_hang_a_trial_is_refused_in_one_line(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's reproduction: ``boxfish trial --config hz.toml --time-limit 3`` with
    physics_hz = 1e308 ran until killed."""
    path = tmp_path / "hz.toml"
    path.write_text(f"[sim]\nphysics_hz = {value}\n")
    with pytest.raises(ConfigError, match=r"^sim\.physics_hz: must be") as e:
        load_config(path)
    assert str(path) in str(e.value)
    assert main(["trial", "--config", str(path), "--time-limit", "3", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sim.physics_hz" in err[0] and str(path) in err[0], err


def test_fuzzy_breakpoints_beyond_the_limit_are_refused() -> None:
    spec = Config().fuzzy.sync
    wl = spec.inputs["WL"]
    huge = dataclasses.replace(wl, universe=(0.0, 1e300))
    fuzzy = dataclasses.replace(
        Config().fuzzy, sync=dataclasses.replace(spec, inputs={**spec.inputs, "WL": huge})
    )
    with pytest.raises(ConfigError, match=r"fuzzy\.sync\.inputs\.WL\.universe\[1\]: must be in"):
        fuzzy.validate("fuzzy")
    assert FUZZY_LIMIT >= 10.0


# ------------------------------------------------------------- files, one line each


def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    not_utf8 = tmp_path / "bad.toml"
    not_utf8.write_bytes(b"[tank]\n# \xe9\xff\n")
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    return {
        "not UTF-8": (
            not_utf8,
            "not valid TOML: byte 0xe9 is not UTF-8 text (at line 2, column 3)",
        ),
        "a directory": (folder, "cannot read"),
        "missing": (tmp_path / "missing.toml", "not found"),
        "nested too deep": (deep, "nested too deep"),
    }


@pytest.mark.parametrize("option", ["--config", "--preset", "--scenario"])
def test_every_toml_file_the_trial_reads_fails_in_one_line_naming_it(
    option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for what, (path, message) in _bad_files(tmp_path).items():
        assert main(["trial", option, str(path), "--time-limit", "1", "--json"]) == 2, what
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and message in err[0], (what, err)
        assert "Traceback" not in err[0]


def test_huge_integers_are_refused_not_overflowed(tmp_path: Path) -> None:
    big = "9" * 400
    cases = {
        "[sim]\nphysics_hz = {}\n": "sim.physics_hz",
        "[fuzzy]\ncentroid_resolution = {}\n": "fuzzy.centroid_resolution",
        "[fish]\nspeed_table_mm_s = [{}]\n": "fish.speed_table_mm_s[0]",
        "[fuzzy.sync.inputs.WL]\nuniverse = [0, {}]\n": "fuzzy.sync.inputs.WL.universe[1]",
        "[radio]\nbaudrate = {}\n": "radio.baudrate",
    }
    for text, key in cases.items():
        path = tmp_path / "big.toml"
        path.write_text(text.format(big))
        with pytest.raises(ConfigError) as e:
            load_config(path)
        assert e.value.key == key, str(e.value)


def test_a_preset_whose_fuzzy_is_not_a_table_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text("fuzzy = 3\n")
    with pytest.raises(ConfigError, match="fuzzy must be a table"):
        load_run_config(None, str(path))


def test_scenario_numbers_are_numbers() -> None:
    box = {"x": 2.0, "y": 1.0, "heading_deg": 90}
    fish = [{"x": 2.8, "y": 0.5, "heading_deg": 135}, {"x": 1.2, "y": 0.3, "heading_deg": 0}]
    cases: list[tuple[dict[str, Any], str]] = [
        ({"goal": [True, "x"], "box": box, "fish": fish}, "scenario.goal[0]"),
        ({"goal": [0.4, None], "box": box, "fish": fish}, "scenario.goal[1]"),
        ({"goal": [0.4, 1.8], "box": {**box, "x": "2"}, "fish": fish}, "scenario.box.x"),
        (
            {"goal": [0.4, 1.8], "box": {**box, "heading_deg": math.nan}, "fish": fish},
            "scenario.box.heading_deg",
        ),  # fmt: skip
        (
            {"goal": [0.4, 1.8], "box": {**box, "heading_deg": 1e300}, "fish": fish},
            "scenario.box.heading_deg",
        ),  # fmt: skip
        ({"goal": [0.4, 1.8], "box": box, "fish": fish, "name": 3}, "scenario.name"),
    ]
    for data, key in cases:
        with pytest.raises(ConfigError) as e:
            scenario_from_dict(data, Config())
        assert e.value.key == key, str(e.value)


def test_a_tank_too_small_for_the_layout_is_a_config_error() -> None:
    small = with_key(with_key(Config(), "tank.length_m", 0.6), "tank.width_m", 0.6)
    with pytest.raises(ConfigError, match="paper's layout"):
        resolve("paper", small)
    with pytest.raises(ConfigError, match="too small for a random layout"):
        resolve("random", small)
    with pytest.raises(ConfigError, match="too small"):
        random_scenario(__import__("numpy").random.default_rng(0), small)


# --------------------------------------------------------- the property over TOML

_BASE = config_to_dict(Config())
_NUMERIC = [(s, k) for s, _, k in numeric_keys()]
_HOSTILE = st.one_of(
    st.sampled_from([1e308, 1e-300, -1e308, 0, -1, 1e6, 10**30, 10**400, True, "3", [], {}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.text(max_size=3),
)


@st.composite
def mutated_toml(draw: st.DrawFn) -> bytes:
    """The defaults (a few sections of them) mutated in one to four ways."""
    data: dict[str, Any] = {}
    for name in draw(st.sets(st.sampled_from(list(_BASE)), max_size=4)):
        data[name] = _deep(_BASE[name])  # never the base itself: examples must not share it
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    # two examples in three only move numbers within their ranges (to their ends,
    # mostly): the configurations a trial must survive; the third is hostile as well
    kinds = (
        ["in range", "hostile", "hostile", "hostile", "unknown key", "missing section",
         "not a table", "breakpoints", "universe"]
        if draw(st.integers(0, 2)) == 0
        else ["in range"]
    )  # fmt: skip
    for _ in range(draw(st.integers(1, 5))):
        kind = draw(st.sampled_from(kinds))
        section, key = draw(st.sampled_from(_NUMERIC))
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            continue
        if kind == "in range":
            cls = type(getattr(Config(), section))
            lo, hi = RANGES[cls][key]
            v: Any = (
                draw(st.integers(int(lo), int(hi)))
                if isinstance(lo, int) and isinstance(hi, int)
                else draw(st.sampled_from([lo, hi, lo + (hi - lo) * rng.random()]))
            )
            default = _BASE[section].get(key)
            if isinstance(default, list):
                v = _with_first_list(default, v) if default else default
            table[key] = v
        elif kind == "hostile":
            default = _BASE[section].get(key)
            number = default if isinstance(default, int | float) else 1.0
            scale = float(number or 1.0) * 10.0 ** draw(st.integers(-300, 300))
            table[key] = draw(st.one_of(st.just(scale), _HOSTILE))  # huge, tiny, not a number
        elif kind == "unknown key":
            table[draw(st.sampled_from(["nope", "time_limit_s", "hold_gain"]))] = 1.0
        elif kind == "missing section":
            data.pop(section, None)
        elif kind == "not a table":
            data[section] = draw(st.sampled_from([1, "x", [1, 2], True]))
        else:
            fz = data.setdefault("fuzzy", {})
            if not isinstance(fz, dict):
                continue
            ctl = draw(st.sampled_from(["sync", "push"]))
            spec = fz.setdefault(ctl, _deep(_BASE["fuzzy"][ctl]))
            role = draw(st.sampled_from(["inputs", "outputs"]))
            var = draw(st.sampled_from(sorted(spec[role])))
            if kind == "breakpoints":
                sets = spec[role][var]["sets"]
                label = draw(st.sampled_from(sorted(sets)))
                pts = list(sets[label]["points"])
                rng.shuffle(pts)  # unordered breakpoints
                if draw(st.booleans()):
                    pts[rng.randrange(len(pts))] = draw(_HOSTILE)
                sets[label]["points"] = pts
            else:
                u = list(spec[role][var]["universe"])
                u[rng.randrange(2)] = draw(st.sampled_from([1e300, -1e300, 0.0, 1.0, 999.0]))
                spec[role][var]["universe"] = u
    text = tomli_w.dumps(data).encode()
    if draw(st.integers(0, 9)) == 0:  # bytes: a few anywhere, UTF-8 or not
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=4)) + text[at:]
    return text


def _deep(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _deep(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep(v) for v in value]
    return value


def _with_first_list(value: list[Any], v: Any) -> list[Any]:
    if value and isinstance(value[0], list):
        return [_with_first_list(value[0], v), *value[1:]]
    return [v, *value[1:]]


LIMIT_S = 1.0


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(text=mutated_toml())
def test_mutated_toml_is_a_config_error_or_a_trial_that_ends(
    text: bytes, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """ConfigError is the only exception; an accepted configuration runs a short trial
    to its time limit (or ends earlier with the goal reached). The work is bounded by
    the ranges: at most ``physics_hz``'s upper bound of physics steps per simulated
    second, so the trial cannot hang (no wall-clock figure is asserted)."""
    path = tmp_path_factory.mktemp("mutant") / "config.toml"
    path.write_bytes(text)
    try:
        config = load_run_config(str(path))
        try:
            scenario = resolve("paper", config)
        except ConfigError:  # a tank or box the paper's layout does not fit
            scenario = resolve("random", config, seed=0)
    except ConfigError:
        event("refused")
        return
    event("accepted")
    # what bounds the work: every number within its range (physics_hz at most 2000
    # steps per simulated second, the control rate at most 50 ticks, ...)
    for key, value, lo, hi in _values(config):
        assert all(lo <= v <= hi for v in _flat(value)), (key, value)
    r = run_trial(config, scenario, seed=0, time_limit_s=LIMIT_S, record_trace=False)
    period = 1.0 / config.control.rate_hz
    assert r.time_s <= LIMIT_S + period + 1e-9
    assert r.success or r.time_s >= LIMIT_S - 1e-9, r.to_json()


def test_the_costliest_configuration_in_range_runs_its_trial_to_the_limit() -> None:
    """Every rate at its top, the centroid at its finest: the most work a simulated
    second can cost (2000 physics steps, 50 control ticks), and it still ends."""
    config = Config()
    for key, value in (
        ("sim.physics_hz", 2000.0),
        ("sim.camera_hz", 200.0),
        ("control.rate_hz", 50.0),
        ("fuzzy.defuzz", "centroid"),
        ("fuzzy.centroid_resolution", 2001),
    ):
        config = with_key(config, key, value)
    r = run_trial(config, resolve("paper", config), time_limit_s=LIMIT_S, record_trace=False)
    assert not r.success and r.time_s == pytest.approx(LIMIT_S)
