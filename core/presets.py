"""Fuzzy-tuning presets: named TOML files holding a ``[fuzzy]`` table.

A preset is the fuzzy part of a configuration (defuzzification, sets, rules), saved
by the console's fuzzy workbench and loaded by ``--preset NAME``. Files are validated
with the one config schema before anything uses them and written atomically.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

from core.config import Config, ConfigError, FuzzyConfig, _build, config_to_dict
from core.tomlfile import in_file, read_toml, write_toml_atomic

__all__ = [
    "DEFAULT_PRESETS_DIR",
    "apply_preset",
    "list_presets",
    "load_run_config",
    "load_preset",
    "preset_path",
    "save_preset",
]

DEFAULT_PRESETS_DIR = "presets"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def preset_path(name: str, presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR) -> Path:
    """The file of preset ``name`` (or ``name`` itself when it is a path to a .toml)."""
    if name.endswith(".toml") or os.sep in name:
        return Path(name)
    if not _NAME.match(name):
        raise ConfigError("preset", f"bad preset name {name!r}: letters, digits, - _ . only")
    return Path(presets_dir) / f"{name}.toml"


def load_preset(
    name: str, presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR
) -> FuzzyConfig:
    """Read and validate a preset; raises ConfigError naming the key on any problem."""
    p = preset_path(name, presets_dir)
    data = read_toml(p, "preset", key="preset")
    unknown = set(data) - {"fuzzy", "name", "note"}
    if unknown:
        raise ConfigError(
            sorted(unknown)[0], f"unknown key in preset {p} (known: fuzzy, name, note)"
        )
    if "fuzzy" not in data:
        raise ConfigError("fuzzy", f"preset {p} has no [fuzzy] table")
    try:
        fuzzy = _build(FuzzyConfig, data["fuzzy"], "fuzzy", FuzzyConfig())
        fuzzy.validate("fuzzy")
    except ConfigError as e:
        raise in_file(e, p, "preset") from None
    return fuzzy


def apply_preset(
    config: Config, name: str, presets_dir: str | os.PathLike[str] | None = None
) -> Config:
    """``config`` with its fuzzy tuning replaced by preset ``name``."""
    folder = presets_dir if presets_dir is not None else config.console.presets_dir
    return dataclasses.replace(config, fuzzy=load_preset(name, folder)).validate()


def save_preset(
    fuzzy: FuzzyConfig,
    name: str,
    presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR,
    *,
    note: str = "",
) -> Path:
    """Validate and write a preset atomically; returns its path."""
    fuzzy.validate("fuzzy")
    p = preset_path(name, presets_dir)
    doc: dict = {"name": name}
    if note:
        doc["note"] = note
    doc["fuzzy"] = config_to_dict(fuzzy)
    write_toml_atomic(doc, p)
    return p


def list_presets(presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR) -> list[str]:
    """Names of the presets in a folder, sorted."""
    d = Path(presets_dir)
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.toml") if not p.name.startswith("."))


def load_run_config(
    config_path: str | os.PathLike[str] | None,
    preset: str | None = None,
    method: str = "defaults",
) -> Config:
    """The configuration a command runs with: the method's base (``defaults`` or
    ``paper``: :func:`core.config.method_config`), the config file over it, then the
    preset's fuzzy tuning (a name in ``console.presets_dir`` or a .toml path)."""
    from core.config import load_config, method_config

    config = load_config(config_path, method_config(method))
    return apply_preset(config, preset) if preset else config
