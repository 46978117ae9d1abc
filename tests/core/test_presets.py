"""Presets: round trip, atomic writes, and malformed files refused with the key named."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from core.config import Config, ConfigError
from core.fuzzy import sync_controller
from core.fuzzy_spec import SetSpec, replace_set
from core.presets import apply_preset, list_presets, load_preset, save_preset


def test_round_trip_restores_the_same_outputs(tmp_path: Path) -> None:
    cfg = Config.default()
    spec = replace_set(cfg.fuzzy.sync, "WL", "M", SetSpec("triangle", (0.4, 1.2, 1.9)))
    tuned = dataclasses.replace(cfg.fuzzy, sync=spec, defuzz="centroid")
    save_preset(tuned, "wide-medium", tmp_path)
    assert list_presets(tmp_path) == ["wide-medium"]
    loaded = apply_preset(cfg, "wide-medium", tmp_path)
    assert loaded.fuzzy == tuned
    a = sync_controller(dataclasses.replace(cfg, fuzzy=tuned))
    b = sync_controller(loaded)
    for wl, wr in ((0.2, 2.5), (1.0, 1.1), (2.9, 0.1)):
        assert a.evaluate(WL=wl, WR=wr) == b.evaluate(WL=wl, WR=wr)
    assert not list(tmp_path.glob(".*.tmp"))


def test_malformed_and_out_of_range_presets_name_the_key(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text('[fuzzy]\ndefuzz = "mean-of-max"\n')
    with pytest.raises(ConfigError, match="fuzzy.defuzz"):
        load_preset("bad", tmp_path)
    (tmp_path / "junk.toml").write_text("[fuzzy\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_preset("junk", tmp_path)
    (tmp_path / "extra.toml").write_text("[fuzzy]\n[tank]\nlength_m = 3\n")
    with pytest.raises(ConfigError, match="tank"):
        load_preset("extra", tmp_path)
    cfg = Config.default()
    spec = cfg.fuzzy.sync
    bad_sets = dict(spec.inputs["WR"].sets)
    bad_sets["L"] = SetSpec("trapezoid", (0.9, 1.8, 3.5, 3.5))  # beyond the universe
    bad = dataclasses.replace(
        spec, inputs={**spec.inputs, "WR": dataclasses.replace(spec.inputs["WR"], sets=bad_sets)}
    )
    with pytest.raises(ConfigError) as e:
        save_preset(dataclasses.replace(cfg.fuzzy, sync=bad), "nope", tmp_path)
    assert "WR" in str(e.value) and "L" in str(e.value)
    assert not (tmp_path / "nope.toml").exists()
    with pytest.raises(ConfigError, match="not found"):
        load_preset("missing", tmp_path)
    with pytest.raises(ConfigError, match="bad preset name"):
        load_preset("no spaces allowed", tmp_path)
