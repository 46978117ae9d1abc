"""The top-level ``boxfish`` options: ``--log-level`` configures logging once, in main()."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pytest

from console import cli


def test_log_level_defaults_to_warning_and_takes_four_levels() -> None:
    parser = cli.build_parser()
    assert parser.parse_args(["plan"]).log_level == "warning"
    for name in ("debug", "info", "warning", "error"):
        assert parser.parse_args(["--log-level", name, "plan"]).log_level == name
    with pytest.raises(SystemExit):
        parser.parse_args(["--log-level", "loud", "plan"])


@pytest.mark.parametrize(("name", "level"), [("debug", logging.DEBUG), ("error", logging.ERROR)])
def test_main_configures_logging_at_the_chosen_level(
    name: str, level: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(logging, "basicConfig", lambda **kw: calls.append(kw))
    png = tmp_path / "plan.png"
    assert cli.main(["--log-level", name, "plan", "--png", str(png)]) == 0
    assert len(calls) == 1 and calls[0]["level"] == level


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "1e9", "abc"])
def test_a_time_limit_that_would_hang_or_end_a_run_is_one_line(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    for command in ("trial", "batch"):
        with pytest.raises(SystemExit) as e:
            cli.main([command, "--time-limit", value])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert "--time-limit" in err[-1] and "Traceback" not in "\n".join(err)


@pytest.mark.parametrize(
    ("content", "says"),
    [
        (b"\xff\xfe", "not UTF-8"),
        (b"{not json", "not JSON"),
        (b'{"a": 1}', "no 'address'"),
        (b"[1, 2]", "no 'address'"),
    ],
)
def test_a_scheduler_file_that_is_not_one_is_one_line(
    content: bytes, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "scheduler.json"
    f.write_bytes(content)
    code = cli.main(["batch", "--trials", "2", "--scheduler-file", str(f)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert str(f) in err and says in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    ("journal", "says"),
    [
        (b"\xff\xfe\x00garbage\n", "cannot open"),
        (None, "cannot open"),
        (b"{not a journal\n", "no study to resume in"),  # Optuna skips what is not JSON
    ],
)
def test_a_study_whose_journal_cannot_be_read_is_one_line(
    journal: bytes | None, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    study = tmp_path / "study"
    study.mkdir()
    if journal is None:
        (study / "study.journal").mkdir()  # a folder where the journal should be
    else:
        (study / "study.journal").write_bytes(journal)
    code = cli.main(["tune", "--study", str(study), "--resume", "--budget", "1"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert f"{says} {study}" in err and len(err.splitlines()) == 1
