"""Tuning presets: named TOML files holding a ``[fuzzy]`` table, and optionally
``[control]`` keys and a ``[provenance]`` record.

A preset is the tuning part of a configuration: the fuzzy controllers (defuzzification,
sets, rules), saved by the console's fuzzy workbench, and the control gains a
``boxfish tune`` search changed (only those keys; the rest of ``[control]`` stays as the
config has it). ``--preset NAME`` loads one over the configuration everywhere.
``[provenance]`` says where a tuned preset came from (space, budget, seeds, train and
held-out figures, p-value, commit); it is carried, never applied. Files are validated
with the one config schema before anything uses them and written atomically.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from core.config import Config, ConfigError, FuzzyConfig, _build, config_from_dict, config_to_dict
from core.tomlfile import in_file, read_toml, write_toml_atomic

__all__ = [
    "DEFAULT_PRESETS_DIR",
    "apply_preset",
    "check_name",
    "list_presets",
    "load_run_config",
    "load_preset",
    "load_provenance",
    "read_preset",
    "preset_path",
    "save_preset",
]

DEFAULT_PRESETS_DIR = "presets"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def check_name(name: str) -> str:
    """``name`` if it is a preset's name (never a path: what a browser may ask for).

    Raises:
        ConfigError: anything but letters, digits, - _ . (up to 64), or a .toml path.
    """
    if not _NAME.match(name) or name.endswith(".toml"):
        raise ConfigError("preset", f"bad preset name {name!r}: letters, digits, - _ . (up to 64)")
    return name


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
    return read_preset(name, presets_dir)[0]


_KNOWN = ("fuzzy", "control", "name", "note", "provenance")


def read_preset(
    name: str, presets_dir: str | os.PathLike[str]
) -> tuple[FuzzyConfig, dict[str, Any], dict[str, Any]]:
    """A preset's fuzzy tuning, its ``[control]`` keys and its provenance, validated.

    Raises:
        ConfigError: naming the key (and the file) on any problem.
    """
    p = preset_path(name, presets_dir)
    data = read_toml(p, "preset", key="preset")
    unknown = set(data) - set(_KNOWN)
    if unknown:
        raise ConfigError(
            sorted(unknown)[0], f"unknown key in preset {p} (known: {', '.join(_KNOWN)})"
        )
    if "fuzzy" not in data:
        raise ConfigError("fuzzy", f"preset {p} has no [fuzzy] table")
    control = data.get("control", {})
    provenance = data.get("provenance", {})
    for key, table in (("fuzzy", data["fuzzy"]), ("control", control), ("provenance", provenance)):
        if not isinstance(table, dict):
            raise ConfigError(key, f"preset {p}: {key} must be a table")
    try:
        fuzzy = _build(FuzzyConfig, data["fuzzy"], "fuzzy", FuzzyConfig())
        fuzzy.validate("fuzzy")
        # the control keys are checked against the schema (names and values) here
        config_from_dict({"control": control})
    except ConfigError as e:
        raise in_file(e, p, "preset") from None
    return fuzzy, control, provenance


def load_provenance(
    name: str, presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR
) -> dict[str, Any]:
    """A preset's ``[provenance]`` record ({} for a preset saved by hand)."""
    return read_preset(name, presets_dir)[2]


def apply_preset(
    config: Config, name: str, presets_dir: str | os.PathLike[str] | None = None
) -> Config:
    """``config`` with its fuzzy tuning replaced by preset ``name`` and the preset's
    ``[control]`` keys (if any) set."""
    folder = presets_dir if presets_dir is not None else config.console.presets_dir
    fuzzy, control, _ = read_preset(name, folder)
    config = dataclasses.replace(config, fuzzy=fuzzy)
    if control:
        try:
            config = config_from_dict({"control": control}, base=config)
        except ConfigError as e:
            raise in_file(e, preset_path(name, folder), "preset") from None
    return config.validate()


def save_preset(
    fuzzy: FuzzyConfig,
    name: str,
    presets_dir: str | os.PathLike[str] = DEFAULT_PRESETS_DIR,
    *,
    note: str = "",
    control: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    force: bool = True,
) -> Path:
    """Validate and write a preset atomically; returns its path.

    Args:
        fuzzy: the fuzzy tuning.
        name: the preset's name (or a .toml path).
        presets_dir: the folder of named presets.
        note: one line saying what it is.
        control: ``[control]`` keys to carry (validated with the schema).
        provenance: where it came from (plain TOML data; carried, not applied).
        force: replace an existing preset; False refuses one.

    Raises:
        ConfigError: a bad tuning or key, or (``force=False``) a preset of that name
            exists.
    """
    fuzzy.validate("fuzzy")
    p = preset_path(name, presets_dir)
    if not force and p.exists():
        raise ConfigError(
            "preset", f"preset {name!r} exists ({p}): pass --force or choose another name"
        )
    doc: dict = {"name": name}
    if note:
        doc["note"] = note
    doc["fuzzy"] = config_to_dict(fuzzy)
    if control:
        config_from_dict({"control": dict(control)})
        doc["control"] = dict(control)
    if provenance:
        doc["provenance"] = dict(provenance)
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
