"""TOML files: read one into plain data, write one atomically, name the file in errors.

Every TOML file boxfish reads or writes (the config file, fuzzy presets, scenario
files, the calibration the console saves into the config file) goes through here, so a
missing or malformed file is the same :class:`~core.errors.ConfigError` everywhere and
a crash while writing never leaves half a file (:func:`atomic_file`, the one atomic
writer, writes the command line's JSON files too). What the data means is the
caller's business (the schema in :mod:`core.config`, :mod:`core.presets`,
:mod:`core.scenarios`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from core.errors import ConfigError

__all__ = [
    "atomic_file",
    "in_file",
    "new_temporary",
    "read_toml",
    "write_text_atomic",
    "write_toml_atomic",
]

MAX_TOML_BYTES = 16_000_000
"""Larger files are refused unread (the default config is 10 kB; a preset, 5 kB)."""


def read_toml(path: str | os.PathLike[str], what: str = "file", *, key: str = "") -> dict[str, Any]:
    """The TOML document at ``path`` as plain data.

    Args:
        path: the file.
        what: what the file is, for the not-found message (``"config file"``,
            ``"preset"``).
        key: the :attr:`ConfigError.key` of the errors (``"preset"``, ``"scenario"``;
            empty for a whole config file).

    Raises:
        ConfigError: ``{what} not found: {path}``, ``{path}: not valid TOML: ...`` (the
            parser's message, with line and column; TOML is UTF-8, so bytes that are not
            count as invalid too, at their line and column) or ``cannot read {path}: ...``
            (a folder, no permission, larger than :data:`MAX_TOML_BYTES`).
    """
    p = Path(path)
    try:
        if p.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(p))
        with p.open("rb") as fh:
            # at most one byte more than allowed: a device such as /dev/zero never ends
            data = fh.read(MAX_TOML_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(key, f"{what} not found: {p}") from None
    except OSError as e:
        raise ConfigError(key, f"cannot read {p}: {e.strerror or e}") from None
    if len(data) > MAX_TOML_BYTES:
        raise ConfigError(
            key,
            f"cannot read {p}: larger than a {what} can be ({MAX_TOML_BYTES / 1e6:.0f} MB)",
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        # TOML is UTF-8: say where the first byte that is not is, as the parser would
        line = data.count(b"\n", 0, e.start) + 1
        column = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise ConfigError(
            key,
            f"{p}: not valid TOML: byte 0x{data[e.start]:02x} is not UTF-8 text "
            f"(at line {line}, column {column})",
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(key, f"{p}: not valid TOML: {e}") from None
    except RecursionError:  # arrays nested deeper than the parser goes
        raise ConfigError(key, f"{p}: not valid TOML: nested too deep") from None


def in_file(error: ConfigError, path: str | os.PathLike[str], what: str = "") -> ConfigError:
    """``error`` (a bad key or value read from ``path``) with the file named after it:
    ``{message} (in {what} {path})``, same key. Raise it ``from None``."""
    p = Path(path)
    where = f"{what} {p}" if what else str(p)
    return ConfigError(error.key, f"{error.message} (in {where})")


def write_toml_atomic(data: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Write a TOML document atomically (:func:`write_text_atomic`)."""
    import tomli_w

    write_text_atomic(tomli_w.dumps(dict(data)), path)


def write_text_atomic(text: str, path: str | os.PathLike[str]) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp, tmp.open("w", encoding="utf-8") as fh:
        fh.write(text)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[Path]:
    """``with atomic_file(path) as tmp:`` write the file ``tmp``; when the block ends it
    is fsynced and renamed over ``path``, so a crash leaves the old file or the new one,
    and when the block raises (anything, KeyboardInterrupt included) it is removed.
    The one atomic writer of boxfish: TOML files, the command line's JSON files, and
    any file a writer of its own fills by name.

    The file's mode is that of any new file of the process (``0666`` less the umask,
    so the other accounts of a lab can read presets and results when the umask lets
    them), or, when it replaces a file, that file's mode (a config file made private
    stays private). A temporary file from ``tempfile.mkstemp`` would be ``0600``, and
    that mode would survive the rename.

    Raises:
        OSError: the folder cannot be made or written to, or ``path`` cannot be
            replaced (a folder of that name).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        keep: int | None = stat.S_IMODE(p.stat().st_mode)
    except FileNotFoundError:
        keep = None
    fd, tmp = new_temporary(p)
    try:
        try:
            if keep is not None:
                os.fchmod(fd, keep)
        finally:
            os.close(fd)
        yield tmp
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        # clean up on any failure, KeyboardInterrupt included, then re-raise it
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def new_temporary(target: Path) -> tuple[int, Path]:
    """A new, empty ``.{name}.{random}.tmp`` next to ``target``, open for writing.

    Created with mode ``0666``, which the kernel reduces by the umask: reading the
    umask would mean setting it, and other threads may be creating files meanwhile.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC
    for _ in range(100):
        tmp = target.with_name(f".{target.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary file name", str(target.parent))
