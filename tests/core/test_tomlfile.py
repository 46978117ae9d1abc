"""TOML files: every reader turns a missing or malformed file into a ConfigError that
names the file, and a bad value into one that names the key and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.config import Config, ConfigError, load_config
from core.presets import load_preset
from core.scenarios import load_scenario
from core.tomlfile import in_file, read_toml, write_toml_atomic
from hw.vision.calibration import save_calibration

SCENARIO = """
goal = [0.4, 1.8]
box = { x = 2.0, y = 1.0, heading_deg = 90 }
fish = [ { x = 2.8, y = 0.5, heading_deg = 135 }, { x = 1.2, y = 0.3, heading_deg = 0 } ]
"""


def test_read_and_write_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "doc.toml"
    data = {"a": 1, "t": {"x": [1.5, 2.5], "s": "text"}}
    write_toml_atomic(data, path)
    assert read_toml(path) == data
    assert [p.name for p in path.parent.iterdir()] == ["doc.toml"]  # no temporary left


def test_a_failed_write_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "doc.toml"
    write_toml_atomic({"a": 1}, path)
    with pytest.raises(TypeError):
        write_toml_atomic({"a": object()}, path)
    assert read_toml(path) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["doc.toml"]


def test_read_errors_name_the_file_and_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        read_toml(tmp_path / "nope.toml", "preset", key="preset")
    assert (
        e.value.key == "preset"
        and str(e.value) == f"preset: preset not found: {tmp_path}/nope.toml"
    )
    bad = tmp_path / "bad.toml"
    bad.write_text("[cca\nk = 1")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML: .*line 1") as e:
        read_toml(bad)
    assert e.value.key == ""
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ConfigError, match=r"latin\.toml: not valid TOML"):
        read_toml(latin)
    with pytest.raises(ConfigError, match=r"cannot read .*"):
        read_toml(tmp_path)  # a folder


def test_in_file_keeps_the_key_and_names_the_file(tmp_path: Path) -> None:
    e = in_file(ConfigError("cca.k", "must be a positive number"), tmp_path / "x.toml", "preset")
    assert e.key == "cca.k"
    assert str(e) == f"cca.k: must be a positive number (in preset {tmp_path}/x.toml)"


@pytest.mark.parametrize(
    ("read", "missing", "key"),
    [
        (load_config, "config file not found", ""),
        (lambda p: load_preset(str(p)), "preset not found", "preset"),
        (lambda p: load_scenario(p, Config.default()), "file not found", "scenario"),
    ],
)
def test_every_reader_reports_missing_and_malformed_files(
    tmp_path: Path, read, missing: str, key: str
) -> None:
    with pytest.raises(ConfigError, match=missing) as e:
        read(tmp_path / "nope.toml")
    assert e.value.key == key
    bad = tmp_path / "bad.toml"
    bad.write_text("[cca\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML") as e:
        read(bad)
    assert e.value.key == key


def test_a_bad_value_names_the_key_and_the_file(tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[cca]\nk = -1\n")
    with pytest.raises(ConfigError, match=rf"cca.k: .* \(in {cfg}\)"):
        load_config(cfg)
    preset = tmp_path / "p.toml"
    preset.write_text('[fuzzy]\ndefuzz = "mean-of-max"\n')
    with pytest.raises(ConfigError, match=rf"fuzzy.defuzz: .* \(in preset {preset}\)"):
        load_preset(str(preset))
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.replace("[0.4, 1.8]", "[0.4, 9.0]"))
    with pytest.raises(ConfigError, match=rf"scenario.goal: outside the tank \(in {scenario}\)"):
        load_scenario(scenario, Config.default())
    scenario.write_text(SCENARIO)
    assert load_scenario(scenario, Config.default()).name == "s"


def test_calibration_keeps_a_malformed_file_untouched(tmp_path: Path) -> None:
    path = tmp_path / "cfg.toml"
    path.write_text("[camera\n")
    corners = [(10.0, 10.0), (630.0, 10.0), (630.0, 470.0), (10.0, 470.0)]
    with pytest.raises(ConfigError, match="cfg.toml: not valid TOML"):
        save_calibration(path, corners)
    assert path.read_text() == "[camera\n"
    fresh = tmp_path / "new.toml"
    config = save_calibration(fresh, corners)
    assert config.camera.corners_px == tuple(corners)
    assert read_toml(fresh)["camera"]["corners_px"] == [list(c) for c in corners]
