"""The compiled build of the hot modules, used only while it matches their sources.

The control loop's modules (geometry, planner, controller, fuzzy engine, the
simulator's inner loop) are plain, typed Python and always run as such. ``make setup``
also compiles them with mypyc (``tools/build_native.py``) into ``build/native/``, about
1.4x faster; when ``core``, ``hw`` and ``hw.sim`` are imported, :func:`activate` puts that build
in front of the sources, but only if its stamp records exactly the bytes of the sources
on disk now: the compiled modules *and every project module they were compiled
against* (:func:`closure`: the configuration schema, the world protocol, ..., whose
types and constants mypyc builds in). Edit any of them and the next import runs the
Python you wrote (with the reason in :func:`state`) until ``make native`` rebuilds; a
build never shadows code it was not made from. ``BOXFISH_PURE=1`` runs pure Python
regardless. An installed wheel has no build beside it and runs pure Python.

The compiled modules compute the same numbers: ``tests/test_boxfish_native.py`` runs
trials both ways and compares every tick. Nothing here is control logic: it only chooses
which copy of the same code Python imports. It sits beside the packages, not in
``core``, because it reads files and the environment; it imports only the stdlib.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import MutableSequence
from pathlib import Path

__all__ = [
    "BUILD",
    "GROUP",
    "MODULES",
    "ROOT",
    "STAMP",
    "activate",
    "closure",
    "fingerprint",
    "stamp_problem",
    "state",
]

ROOT = Path(__file__).resolve().parent
"""The checkout: the directory holding ``core/`` and ``hw/``."""
BUILD = ROOT / "build" / "native"
STAMP = BUILD / "stamp.json"
GROUP = "boxfish_native"
"""mypyc's shared library for the modules below is ``boxfish_native__mypyc``."""
MODULES = (
    "core/geometry.py",
    "core/paths.py",
    "core/regions.py",
    "core/situations.py",
    "core/decision.py",
    "core/roles.py",
    "core/behaviours.py",
    "core/fuzzy.py",
    "core/controller.py",
    "hw/gears.py",
    "hw/sim/world.py",
)
"""The compiled modules, as paths relative to :data:`ROOT`."""

_PACKAGES = ("core", "hw", "trials", "console")
"""Top-level packages of the project: imports of anything else are not followed."""
_BUILDERS = ("boxfish_native.py", "tools/build_native.py")
"""How the build is made and loaded: a change to either also makes it stale."""

_state: str | None = None


def _module_file(dotted: str) -> str | None:
    """The source of a project module (``core.config`` -> ``core/config.py``), or None."""
    if dotted.split(".")[0] not in _PACKAGES:
        return None
    base = dotted.replace(".", "/")
    for rel in (f"{base}.py", f"{base}/__init__.py"):
        if (ROOT / rel).is_file():
            return rel
    return None


def _imports(rel: str) -> set[str]:
    """The project modules a source file imports (statically: every ``import`` and
    ``from ... import`` in it, wherever it stands, with the packages on the way)."""
    tree = ast.parse((ROOT / rel).read_bytes(), filename=rel)
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)  # from pkg import mod
    out: set[str] = set()
    for name in names:
        parts = name.split(".")
        for k in range(1, len(parts) + 1):  # the packages a module import runs
            f = _module_file(".".join(parts[:k]))
            if f is not None:
                out.add(f)
    return out


def closure() -> tuple[str, ...]:
    """Every file the compiled build depends on, sorted: the compiled modules, the
    project modules they import (transitively: mypyc compiles against their types and
    builds their ``Final`` constants in), and :data:`_BUILDERS`."""
    seen: set[str] = set(_BUILDERS)
    todo: list[str] = list(MODULES)
    while todo:
        rel = todo.pop()
        if rel in seen and rel not in _BUILDERS:
            continue
        seen.add(rel)
        todo.extend(sorted(_imports(rel) - seen))
    return tuple(sorted(seen))


def fingerprint(files: tuple[str, ...] | None = None) -> str:
    """A digest of this Python's ABI tag and the exact bytes of ``files`` (default:
    :func:`closure`)."""
    h = hashlib.sha256()
    h.update(sys.implementation.cache_tag.encode())
    h.update(importlib.machinery.EXTENSION_SUFFIXES[0].encode())
    for rel in files if files is not None else closure():
        h.update(rel.encode() + b"\0")
        try:
            h.update((ROOT / rel).read_bytes())
        except FileNotFoundError:
            h.update(b"(missing)")
        h.update(b"\0")
    return h.hexdigest()


def stamp_problem(current: str | None = None) -> str | None:
    """None when the build's stamp records the fingerprint its files have now
    (``current``: that fingerprint, when the caller has it); otherwise why the build
    cannot be used.

    The stamp lists the files of the :func:`closure` at build time, so loading hashes
    them without parsing anything: a change that adds a file to the closure changes a
    file already in it (the one with the new import), so the fingerprint still
    differs."""
    try:
        stamp = json.loads(STAMP.read_text())
    except FileNotFoundError:
        return "no compiled build (run `make native`)"
    except (OSError, ValueError) as exc:
        return f"unreadable {STAMP} ({exc})"
    files = stamp.get("files") if isinstance(stamp, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return "the compiled build's stamp lists no files (run `make native`)"
    if current is None:
        current = fingerprint(tuple(files))
    if stamp.get("fingerprint") != current:
        return "the sources changed since the compiled build (run `make native`)"
    return None


def _load() -> str:
    """Decide once per process; returns the state string (see :func:`state`)."""
    if os.environ.get("BOXFISH_PURE", "") not in ("", "0"):
        return "pure: BOXFISH_PURE is set"
    problem = stamp_problem()
    if problem is not None:
        return f"pure: {problem}"
    name = f"{GROUP}__mypyc"
    lib = BUILD / f"{name}{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    spec = importlib.util.spec_from_file_location(name, lib)
    if not lib.exists() or spec is None or spec.loader is None:
        return f"pure: the compiled build has no {lib.name} (run `make native`)"
    try:
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except ImportError as exc:
        return f"pure: the compiled build does not load ({exc})"
    # the per-module shims import the shared library by this name
    sys.modules[name] = module
    return "compiled"


def activate(package_path: MutableSequence[str], package_dir: str) -> None:
    """Put the compiled build of package ``package_dir`` (``"core"``, ``"hw/sim"``) in
    front of its sources on the package's ``__path__``, if the build is current."""
    if state() == "compiled":
        package_path.insert(0, str(BUILD / package_dir))


def state() -> str:
    """``"compiled"``, or ``"pure: <why>"``: which copy of the hot modules this process
    runs (decided once, at the first call: the first import of ``core`` or ``hw``)."""
    global _state
    if _state is None:
        _state = _load()
    return _state
