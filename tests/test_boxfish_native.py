"""The compiled build of the hot modules (boxfish_native.py, tools/build_native.py).

Four promises: ``make test`` runs the compiled build, a build never shadows sources it
was not compiled from (nor compiled against), compiled code computes exactly what the
Python computes (trial logs compared tick for tick, every float to the last bit), and
an installed wheel runs pure Python, as documented.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import boxfish_native as _native

REQUIRED = os.environ.get("BOXFISH_REQUIRE_NATIVE") == "1"
"""Set by ``make test``: the build must be current and in use."""


def _module_name(rel: str) -> str:
    return rel.removesuffix(".py").replace("/", ".")


def test_make_test_runs_the_compiled_build():
    if not REQUIRED:
        pytest.skip(f"BOXFISH_REQUIRE_NATIVE is not set; this process runs {_native.state()}")
    assert _native.state() == "compiled"
    for rel in _native.MODULES:
        where = Path(importlib.import_module(_module_name(rel)).__file__ or "")
        assert where.is_relative_to(_native.BUILD), f"{rel} was imported from {where}"
        assert where.suffix == ".so", where


@pytest.fixture
def fake_root(tmp_path, monkeypatch):
    """A copy of every file the build depends on, with ``_native`` pointed at it."""
    for rel in _native.closure():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(_native.ROOT / rel, tmp_path / rel)
    build = tmp_path / "build" / "native"
    build.mkdir(parents=True)
    monkeypatch.setattr(_native, "ROOT", tmp_path)
    monkeypatch.setattr(_native, "BUILD", build)
    monkeypatch.setattr(_native, "STAMP", build / "stamp.json")
    monkeypatch.delenv("BOXFISH_PURE", raising=False)
    return tmp_path


def test_the_fingerprint_is_of_the_exact_bytes_of_the_sources(fake_root):
    real = _native.fingerprint()
    assert len(real) == 64
    path = fake_root / "core" / "geometry.py"
    path.write_bytes(path.read_bytes() + b" ")
    assert _native.fingerprint() != real
    path.write_bytes(path.read_bytes()[:-1])
    assert _native.fingerprint() == real


def test_a_build_is_used_only_while_its_stamp_matches_the_sources(fake_root, monkeypatch):
    assert _native._load() == "pure: no compiled build (run `make native`)"
    _native.STAMP.write_text("{not json")
    assert _native._load().startswith(f"pure: unreadable {_native.STAMP}")
    _native.STAMP.write_text(json.dumps({"fingerprint": _native.fingerprint()}))
    assert _native._load() == (
        "pure: the compiled build's stamp lists no files (run `make native`)"
    )
    files = list(_native.closure())
    _native.STAMP.write_text(json.dumps({"fingerprint": _native.fingerprint(), "files": files}))
    # a current stamp, but the build's shared library is missing
    assert _native._load() == (
        f"pure: the compiled build has no {_native.GROUP}__mypyc"
        f"{importlib.machinery.EXTENSION_SUFFIXES[0]} (run `make native`)"
    )
    path = fake_root / "core" / "paths.py"
    path.write_bytes(path.read_bytes() + b"\n# an edit\n")
    assert _native._load() == (
        "pure: the sources changed since the compiled build (run `make native`)"
    )
    monkeypatch.setenv("BOXFISH_PURE", "1")
    assert _native._load() == "pure: BOXFISH_PURE is set"


def test_the_build_depends_on_the_modules_it_was_compiled_against(fake_root):
    files = _native.closure()
    # compiled modules, and what they import: the schema, the world protocol, the
    # packages they live in, the chipmunk bindings of the simulator, the builders
    for rel in (*_native.MODULES, "core/config.py", "core/world.py", "core/__init__.py",
                "hw/sim/__init__.py", "hw/sim/_chipmunk.py", "tools/build_native.py"):  # fmt: skip
        assert rel in files, rel
    # nothing the build does not import (the console, the trials, the tank's devices)
    assert not [f for f in files if f.startswith(("console/", "trials/", "hw/vision/"))]
    _native.STAMP.write_text(
        json.dumps({"fingerprint": _native.fingerprint(files), "files": list(files)})
    )
    real = _native.fingerprint(files)
    config = fake_root / "core" / "config.py"
    config.write_bytes(config.read_bytes() + b"\n# an edit\n")  # not compiled itself
    assert _native.fingerprint(files) != real
    assert _native.stamp_problem() == (
        "the sources changed since the compiled build (run `make native`)"
    )


@pytest.mark.slow
def test_an_installed_wheel_runs_pure_python_as_documented(tmp_path):
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "-q", "-w", str(wheels), str(_native.ROOT)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("boxfish-*.whl")
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
         str(wheel)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("BOXFISH_PURE", "PYTHONPATH")}
    env["PYTHONPATH"] = str(target)
    code = (
        "import sys, boxfish_native as n, core\n"
        "print(n.ROOT)\nprint(n.state())\n"
        "from console.cli import main\n"
        "sys.exit(main(['trial', '--scenario', 'paper', '--time-limit', '3', '--json']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode in (0, 1), out.stderr  # 1: three seconds do not reach the goal
    root, state, *rest = out.stdout.splitlines()
    assert Path(root) == target.resolve() or Path(root) == target, root
    assert state == "pure: no compiled build (run `make native`)"
    assert json.loads("\n".join(rest))["time_s"] == 3.0


def _trial_log(tmp_path: Path, tag: str, pure: bool, scenario: str, seed: int) -> list[str]:
    """Run ``boxfish trial`` in a fresh process: its log lines without the wall-clock
    figure, as canonical JSON (floats in full, ``-0.0`` and ``NaN`` kept apart)."""
    log = tmp_path / f"{tag}.jsonl"
    env = dict(os.environ)
    env.pop("BOXFISH_PURE", None)
    if pure:
        env["BOXFISH_PURE"] = "1"
    code = (
        "import sys\n"
        "import boxfish_native as _native\n"
        "from console.cli import main\n"
        "print(_native.state())\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["trial", "--scenario", scenario, "--seed", str(seed), "--log", str(log)]
    out = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        cwd=_native.ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode in (0, 1), out.stderr  # 1: the trial failed
    state = out.stdout.splitlines()[0]
    assert state == ("pure: BOXFISH_PURE is set" if pure else "compiled"), state
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    for line in lines:
        line.pop("realtime_factor", None)
    return [json.dumps(line, sort_keys=True) for line in lines]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "seed"),
    [
        ("paper", 0),
        ("random", 5),
        # a failure that runs to the time limit, most of it planning via paths
        ("random", 17),
    ],
)
def test_compiled_and_pure_python_log_the_same_trial_tick_for_tick(tmp_path, scenario, seed):
    if _native.state() != "compiled":
        if REQUIRED:
            pytest.fail(f"make test requires the compiled build: {_native.state()}")
        pytest.skip(f"no compiled build to compare: {_native.state()}")
    pure = _trial_log(tmp_path, "pure", True, scenario, seed)
    compiled = _trial_log(tmp_path, "compiled", False, scenario, seed)
    assert len(pure) == len(compiled)
    assert json.loads(pure[-1])["type"] == "result"
    for n, (a, b) in enumerate(zip(pure, compiled)):
        assert a == b, f"line {n} of the log differs"
