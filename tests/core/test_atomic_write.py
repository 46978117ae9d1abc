"""The one atomic writer (core.tomlfile.write_text_atomic): a new file's mode follows the
process umask like any other new file (mkstemp's 0600 once made presets unreadable to the
lab's other accounts), a replaced file keeps its mode, and nothing temporary is left."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from core.config import Config
from core.presets import load_preset, save_preset
from core.tomlfile import atomic_file, read_toml, write_text_atomic, write_toml_atomic


@pytest.fixture
def umask() -> Iterator[None]:
    """Restore the process umask after a test that sets its own."""
    before = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(before)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_a_new_file_gets_the_mode_the_umask_gives(
    umask: None, tmp_path: Path, mask: int, expected: int
) -> None:
    os.umask(mask)
    doc = tmp_path / "doc.toml"
    write_toml_atomic({"a": 1}, doc)
    text = tmp_path / "out" / "ablation.json"
    write_text_atomic('{"a": 1}\n', text)
    assert (mode(doc), mode(text)) == (expected, expected)
    assert read_toml(doc) == {"a": 1} and text.read_text(encoding="utf-8") == '{"a": 1}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["doc.toml", "out"]
    assert [p.name for p in text.parent.iterdir()] == ["ablation.json"]


def test_a_saved_preset_is_readable_by_the_labs_other_accounts(umask: None, tmp_path: Path) -> None:
    os.umask(0o022)
    path = save_preset(Config.default().fuzzy, "shared", tmp_path, note="for everyone")
    assert mode(path) == 0o644, oct(mode(path))
    assert load_preset("shared", tmp_path) == Config.default().fuzzy


def test_a_replaced_file_keeps_its_mode(umask: None, tmp_path: Path) -> None:
    """A config file made private (it may hold the operator passphrase) stays private when
    the console writes the calibration into it; one made group-writable stays so."""
    for kept in (0o600, 0o664):
        path = tmp_path / f"config-{kept:o}.toml"
        write_toml_atomic({"a": 1}, path)
        path.chmod(kept)
        write_toml_atomic({"a": 2}, path)
        assert mode(path) == kept and read_toml(path) == {"a": 2}


def test_a_failed_write_leaves_neither_a_temporary_nor_a_changed_file(
    umask: None, tmp_path: Path
) -> None:
    path = tmp_path / "doc.json"
    write_text_atomic("old\n", path)
    with pytest.raises(UnicodeEncodeError):
        write_text_atomic("\ud800", path)  # a lone surrogate is not UTF-8
    assert path.read_text(encoding="utf-8") == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["doc.json"]


def test_a_writer_of_its_own_fills_the_file_by_name(umask: None, tmp_path: Path) -> None:
    """atomic_file: what a writer puts into the temporary appears at once at the path,
    with the umask's mode; a block that raises leaves the old file and no temporary."""
    os.umask(0o002)
    path = tmp_path / "log.mcap"
    with atomic_file(path) as tmp:
        assert tmp.parent == tmp_path and not path.exists()
        tmp.write_bytes(b"\x89MCAP0\r\n")
    assert path.read_bytes() == b"\x89MCAP0\r\n" and mode(path) == 0o664
    with pytest.raises(KeyboardInterrupt), atomic_file(path) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert path.read_bytes() == b"\x89MCAP0\r\n"
    assert [p.name for p in tmp_path.iterdir()] == ["log.mcap"]


def test_a_folder_in_the_way_is_an_oserror_and_leaves_no_temporary(
    umask: None, tmp_path: Path
) -> None:
    (tmp_path / "out.json").mkdir()
    with pytest.raises(IsADirectoryError):
        write_text_atomic("{}\n", tmp_path / "out.json")
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]
