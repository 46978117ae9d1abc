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
