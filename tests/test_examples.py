"""The numbered examples run and write what they promise; docs/method.md names only
code and configuration keys that exist."""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from core.config import Config

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
METHOD = ROOT / "docs" / "method.md"

PROMISED = {
    "01_one_decision.py": ("01_decision.png",),
    "02_one_trial.py": ("02_trial.json", "02_trial.png"),
    "03_custom_world.py": ("03_custom_world.png",),
    "04_batch_statistics.py": ("04_batch.json",),
}
"""The files each example writes into the directory it is given."""

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_every_example_is_listed() -> None:
    found = sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py"))
    assert found == sorted(PROMISED)


def _run(script: str, out: Path) -> subprocess.CompletedProcess[str]:
    # the checkout under test first on the path, whatever the installed copy points at
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(
        [sys.executable, str(EXAMPLES / script), str(out)],
        cwd=out,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,  # a hang, not a slow machine: the examples take seconds
    )


CONTENT = {
    "02_trial.json": lambda d: d["scenario"] == "paper" and {"success", "time_s"} <= set(d),
    "04_batch.json": lambda d: set(d["batches"]) == {"defaults", "paper"} and "p" in d["mcnemar"],
}
"""What a JSON file an example writes must hold (beyond being a JSON object)."""


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(PROMISED))
def test_example_runs(script: str, tmp_path: Path) -> None:
    proc = _run(script, tmp_path)
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout}\n{proc.stderr}"
    for name in PROMISED[script]:
        path = tmp_path / name
        assert path.is_file(), f"{script} did not write {name}:\n{proc.stdout}"
        data = path.read_bytes()
        if name.endswith(".png"):
            assert len(data) > 1000 and data.startswith(PNG_MAGIC), name
        else:
            content = json.loads(data)
            assert isinstance(content, dict), name
            assert CONTENT.get(name, lambda d: True)(content), f"{name}: {content}"
        assert str(path) in proc.stdout, f"{script} does not say where it wrote {name}"
    # nothing else is written into the directory it was given
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(PROMISED[script])


# ------------------------------------------------------------------- docs/method.md

PACKAGES = ("core", "hw", "trials", "console")
CODE_REF = re.compile(r"`((?:" + "|".join(PACKAGES) + r")(?:\.\w+)+)`")
SECTIONS = tuple(f.name for f in dataclasses.fields(Config) if f.name not in PACKAGES)
KEY_REF = re.compile(r"`((?:" + "|".join(SECTIONS) + r")\.\w+)`")


def resolve(dotted: str) -> Any:
    """The object a dotted name refers to: the longest importable module prefix, then
    attributes. Raises ImportError or AttributeError naming what is missing."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        try:
            obj: Any = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name is not None and not name.startswith(e.name):
                raise  # the module exists but fails to import one of its own
            continue
        for attr in parts[n:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(f"no module for {dotted!r}")


def test_resolve_can_fail() -> None:
    assert resolve("core.paths.plan_path").__name__ == "plan_path"
    assert resolve("core.controller.Controller.step").__name__ == "step"
    with pytest.raises(AttributeError):
        resolve("core.paths.no_such_function")
    with pytest.raises((ImportError, AttributeError)):
        resolve("core.no_such_module.f")


def _refs(pattern: re.Pattern[str]) -> list[str]:
    return sorted(set(pattern.findall(METHOD.read_text(encoding="utf-8"))))


def test_method_names_existing_code() -> None:
    refs = _refs(CODE_REF)
    assert len(refs) > 50, "the code references are no longer found"
    missing = []
    for ref in refs:
        try:
            resolve(ref)
        except (ImportError, AttributeError) as e:
            missing.append(f"{ref}: {e}")
    assert not missing, "docs/method.md names code that does not exist:\n" + "\n".join(missing)


def test_method_names_existing_config_keys() -> None:
    config = Config.default()
    refs = _refs(KEY_REF)
    assert len(refs) > 40, "the configuration keys are no longer found"
    missing = [
        ref for ref in refs if not hasattr(getattr(config, ref.split(".")[0]), ref.split(".")[1])
    ]
    assert not missing, f"docs/method.md names unknown configuration keys: {missing}"
