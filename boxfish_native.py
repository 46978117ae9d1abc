"""The compiled build of the hot modules, used only while it matches their sources.

The control loop's modules (geometry, planner, controller, fuzzy engine, the
simulator's inner loop) are plain, typed Python and always run as such. ``make setup``
also compiles them with mypyc (``tools/build_native.py``) into ``build/native/``, about
1.4x faster; when ``core``, ``hw`` and ``hw.sim`` are imported, :func:`activate` puts that build
in front of the sources, but only if its stamp records exactly the bytes of the sources
on disk now. Edit a module and the next import runs the Python you wrote (with the
reason in :func:`state`) until ``make native`` rebuilds; a build never shadows code it
was not made from. ``BOXFISH_PURE=1`` runs pure Python regardless.

The compiled modules compute the same numbers: ``tests/test_boxfish_native.py`` runs
trials both ways and compares every tick. Nothing here is control logic: it only chooses
which copy of the same code Python imports. It sits beside the packages, not in
``core``, because it reads files and the environment; it imports only the stdlib.
"""

from __future__ import annotations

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

_state: str | None = None


def fingerprint() -> str:
    """A digest of this Python's ABI tag and the exact bytes of every module compiled."""
    h = hashlib.sha256()
    h.update(sys.implementation.cache_tag.encode())
    h.update(importlib.machinery.EXTENSION_SUFFIXES[0].encode())
    for rel in MODULES:
        h.update(rel.encode() + b"\0")
        h.update((ROOT / rel).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def stamp_problem(current: str | None = None) -> str | None:
    """None when the build's stamp records the sources' ``current`` fingerprint (by
    default computed now); otherwise why the build cannot be used."""
    try:
        stamp = json.loads(STAMP.read_text())
    except FileNotFoundError:
        return "no compiled build (run `make native`)"
    except (OSError, ValueError) as exc:
        return f"unreadable {STAMP} ({exc})"
    if current is None:
        current = fingerprint()
    if not isinstance(stamp, dict) or stamp.get("fingerprint") != current:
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
