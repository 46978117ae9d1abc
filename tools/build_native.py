"""Compile the hot modules (``boxfish_native.MODULES``) with mypyc into ``build/native/``.

Run by ``make native`` (and so by ``make setup``, ``make run`` and ``make test``)::

    .venv/bin/python tools/build_native.py [--force]

Does nothing if the build's stamp already matches the sources (the compiled modules and
every project module they import: ``boxfish_native.closure``). Otherwise it compiles
into a temporary directory next to the build, writes the stamp (the fingerprint of the
sources it compiled) and only then swaps the new build in, so an interrupted or failed
build leaves the previous one (or none) and never a half-written one. If a source
changes while the compiler runs, the new build is discarded. Exit status 0 when the
build is current, 1 when compiling failed (the program then runs as pure Python).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import boxfish_native as _native  # noqa: E402


@contextlib.contextmanager
def _output_to(log: Path) -> Iterator[None]:
    """Send this process's and its children's (the C compiler's) output to ``log``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log, "w") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def _compile(work: Path) -> Path:
    """Compile into ``work``; returns the directory holding the importable build."""
    from mypyc.build import mypycify  # the [native] extra: mypy + setuptools
    from setuptools import setup

    paths = [str(_native.ROOT / rel) for rel in _native.MODULES]
    lib = work / "lib"
    cwd = os.getcwd()
    # setuptools reads the configuration files of the directory it runs in: not ours
    os.chdir(work)
    try:
        ext_modules = mypycify(
            ["--python-version", f"{sys.version_info[0]}.{sys.version_info[1]}", *paths],
            group_name=_native.GROUP,
            target_dir=str(work / "c"),
            opt_level="3",
            multi_file=True,  # one C file per module, not one for the whole group
        )
        setup(
            name="boxfish-native",
            ext_modules=ext_modules,  # pyright: ignore[reportArgumentType]
            script_args=[
                "--quiet",
                "build_ext",
                "--build-lib",
                str(lib),
                "--build-temp",
                str(work / "obj"),
                "--parallel",
                str(os.cpu_count() or 1),
            ],
        )
    finally:
        os.chdir(cwd)
    return lib


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="compile the hot modules with mypyc")
    parser.add_argument("--force", action="store_true", help="rebuild even if current")
    args = parser.parse_args(argv)
    files = _native.closure()
    before = _native.fingerprint(files)
    if not args.force and _native.stamp_problem(before) is None:
        _native.STAMP.touch()  # newer than the sources: make stops asking
        print("build/native: up to date")
        return 0
    _native.BUILD.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=".native-", dir=_native.BUILD.parent) as tmp:
        work = Path(tmp)
        log = _native.BUILD.parent / "native.log"
        print(
            f"build/native: compiling {len(_native.MODULES)} modules with mypyc"
            f" (about a minute; compiler output in {log.relative_to(ROOT)}) ...",
            flush=True,
        )
        try:
            with _output_to(log):
                lib = _compile(work)
        except (Exception, SystemExit) as exc:  # setuptools reports errors as SystemExit
            tail = log.read_text(errors="replace").splitlines()[-25:]
            print("\n".join(tail), file=sys.stderr)
            print(f"build/native: compiling failed ({exc!r})", file=sys.stderr)
            return 1
        if _native.closure() != files or _native.fingerprint(files) != before:
            print("build/native: a source changed while compiling: discarded", file=sys.stderr)
            return 1
        stamp = {"fingerprint": before, "modules": list(_native.MODULES), "files": list(files)}
        (lib / "stamp.json").write_text(json.dumps(stamp, indent=1) + "\n")
        old = work / "old"
        if _native.BUILD.exists():
            os.replace(_native.BUILD, old)
        os.replace(lib, _native.BUILD)
        shutil.rmtree(old, ignore_errors=True)
    print(f"build/native: built in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
