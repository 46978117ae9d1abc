"""Configuration: defaults, the default file, round trips and errors that name the key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from core.config import Config, ConfigError, config_from_dict, load_config, save_config

DEFAULT_TOML = Path(__file__).resolve().parents[2] / "core" / "default.toml"


def test_default_file_equals_builtin_defaults() -> None:
    # if this fails after a schema change, regenerate the file:
    #   .venv/bin/python -c "from core.config import *; save_config(Config(), 'core/default.toml')"
    assert load_config(DEFAULT_TOML) == Config.default()


def test_defaults_validate_and_derived_values() -> None:
    c = Config.default().validate()
    assert c.comfortable_radius == pytest.approx(1.2 * c.fish.min_turn_radius_m)
    assert c.attack_region_radius == pytest.approx(c.box.length_m / 4)
    assert c.box.attack_offset == pytest.approx(c.box.width_m / 4)


def test_round_trip(tmp_path: Path) -> None:
    c = Config.default()
    c = dataclasses.replace(c, cca=dataclasses.replace(c.cca, k=0.35, C=2.5))
    p = tmp_path / "lab.toml"
    save_config(c, p)
    assert load_config(p) == c
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temporary behind


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    p = tmp_path / "lab.toml"
    p.write_text("[cca]\nk = 0.5\n[fish]\nmin_turn_radius_m = 0.3\n")
    c = load_config(p)
    assert c.cca.k == 0.5 and c.fish.min_turn_radius_m == 0.3
    assert c.cca.C == Config.default().cca.C
    assert c.comfortable_radius == pytest.approx(0.36)


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"cca": {"kk": 1.0}}, "cca.kk"),
        ({"nonsense": {}}, "nonsense"),
        ({"cca": {"k": -1.0}}, "cca.k"),
        ({"cca": {"k": "fast"}}, "cca.k"),
        ({"tank": {"length_m": 0}}, "tank.length_m"),
        ({"fish": {"speed_table_mm_s": [0.0, 1.0]}}, "fish.speed_table_mm_s"),
        ({"fuzzy": {"defuzz": "bisector"}}, "fuzzy.defuzz"),
        ({"sim": {"drop_probability": 1.5}}, "sim.drop_probability"),
        ({"cca": {"feasible_angle_deg": 200}}, "cca.feasible_angle_deg"),
        ({"fish": {"sharp_turn_factor": True}}, "fish.sharp_turn_factor"),
        ({"control": {"push_line_max_deg": 91.0}}, "control.push_line_max_deg"),
        ({"control": {"push_angle_max_deg": 90.0}}, "control.push_angle_max_deg"),
        ({"control": {"push_line_gain": -1.0}}, "control.push_line_gain"),
        ({"control": {"give_way_m": 0.06}}, "control.give_way_m"),  # removed
        # HSV ranges on OpenCV's scale: H 0-179, S/V 0-255, S/V low <= high
        ({"vision": {"box_hsv": [40, 80, 60, 300, 255, 255]}}, "vision.box_hsv"),
        ({"vision": {"box_front_hsv": [40, 200, 60, 85, 100, 255]}}, "vision.box_front_hsv"),
        (
            {"vision": {"fish_head_hsv": [[0, 120, 80, 10, 255, 255], [0, 0, 0, 9, 256, 0]]}},
            "vision.fish_head_hsv[1]",
        ),
    ],
)
def test_bad_values_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    assert e.value.key.startswith(key)
    assert key in str(e.value)


def test_an_hsv_hue_range_may_wrap_through_red() -> None:
    red = [[170, 120, 80, 10, 255, 255], [170, 120, 80, 10, 255, 255]]
    assert config_from_dict({"vision": {"fish_head_hsv": red}}).vision.fish_head_hsv[0][0] == 170


def test_bad_fuzzy_set_names_variable_and_set() -> None:
    data = {
        "fuzzy": {
            "sync": {
                "inputs": {
                    "WL": {
                        "universe": [0.0, 3.0],
                        "sets": {
                            "S": {"shape": "triangle", "points": [0.5, 0.2, 1.0]},
                            "M": {"shape": "triangle", "points": [0.3, 0.9, 1.8]},
                            "L": {"shape": "trapezoid", "points": [0.9, 1.8, 3.0, 3.0]},
                        },
                    },
                    "WR": {
                        "universe": [0.0, 3.0],
                        "sets": {
                            "S": {"shape": "trapezoid", "points": [0.0, 0.0, 0.3, 0.9]},
                            "M": {"shape": "triangle", "points": [0.3, 0.9, 1.8]},
                            "L": {"shape": "trapezoid", "points": [0.9, 1.8, 3.0, 3.0]},
                        },
                    },
                },
                "outputs": {
                    "VL": {
                        "universe": [0.0, 0.2],
                        "sets": {
                            "S": {"shape": "triangle", "points": [0.0, 0.03, 0.08]},
                            "M": {"shape": "triangle", "points": [0.03, 0.08, 0.13]},
                            "F": {"shape": "trapezoid", "points": [0.08, 0.13, 0.2, 0.2]},
                        },
                    },
                    "VR": {
                        "universe": [0.0, 0.2],
                        "sets": {
                            "S": {"shape": "triangle", "points": [0.0, 0.03, 0.08]},
                            "M": {"shape": "triangle", "points": [0.03, 0.08, 0.13]},
                            "F": {"shape": "trapezoid", "points": [0.08, 0.13, 0.2, 0.2]},
                        },
                    },
                },
                "rules": [],
            }
        }
    }
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    msg = str(e.value)
    assert "WL" in msg and "S" in msg


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[cca\nk = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_a_config_error_survives_a_worker_process() -> None:
    import pickle

    e = pickle.loads(pickle.dumps(ConfigError("cca.k", "must be a positive number")))
    assert (
        isinstance(e, ConfigError)
        and e.key == "cca.k"
        and str(e) == ("cca.k: must be a positive number")
    )


# ------------------------------------------------------------ one fish's own model


def test_a_fish_table_gives_that_fish_its_own_model_over_the_shared_one() -> None:
    import tomllib

    from core.config import config_from_dict, config_to_dict

    data = tomllib.loads(
        "[fish]\nspeed_tau_s = 0.7\n[fish.1]\nspeed_tau_s = 1.2\n"
        "speed_table_mm_s = [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150]\n"
    )
    cfg = config_from_dict(data)
    assert cfg.fish.speed_tau_s == cfg.fish_for(0).speed_tau_s == 0.7
    assert cfg.fish_for(1).speed_tau_s == 1.2
    assert cfg.fish_for(1).speed_table_mm_s[15] == 150.0
    assert cfg.fish_for(0).speed_table_mm_s == cfg.fish.speed_table_mm_s
    assert cfg.fish_for(1).turn_tau_s == cfg.fish.turn_tau_s  # what the table leaves alone
    # written out as the same [fish.1] table, and read back equal
    out = config_to_dict(cfg)["fish"]
    assert out["1"] == {
        "speed_table_mm_s": list(cfg.fish_for(1).speed_table_mm_s),
        "speed_tau_s": 1.2,
    }
    assert "per_fish" not in out and "0" not in out
    assert config_from_dict(config_to_dict(cfg)) == cfg
    # a file over a base with a table merges key by key
    over = config_from_dict(tomllib.loads("[fish.1]\nturn_tau_s = 0.5\n"), base=cfg)
    assert (over.fish_for(1).speed_tau_s, over.fish_for(1).turn_tau_s) == (1.2, 0.5)
    # the defaults have no table: every fish is the shared model
    plain = Config()
    assert plain.fish_for(1) is plain.fish


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[fish.2]\nspeed_tau_s = 1", "fish.2: there are two fish, 0 and 1"),
        ("[fish.1]\nlength_m = 0.4", "fish.1.length_m: cannot differ per fish"),
        ("[fish.1]\nspeed_tau_s = -1", "fish.1.speed_tau_s: must be a positive number"),
        ("[fish.0]\nspeed_tau_s = 1e9", "fish.0.speed_tau_s: must be in [0.01, 10]"),
        ("[fish.1]\nturn_table_rad_s = [1, 2]", "fish.1.turn_table_rad_s: needs 15 entries"),
        ("[fish]\nper_fish = 1", "fish.per_fish: unknown key"),
        ("[fish]\n1 = 3", "fish.1: must be a table"),
    ],
)
def test_a_bad_fish_table_is_one_line_naming_its_key(toml: str, message: str) -> None:
    import tomllib

    from core.config import config_from_dict

    with pytest.raises(ConfigError) as e:
        config_from_dict(tomllib.loads(toml))
    assert str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)
