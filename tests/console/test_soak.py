"""``boxfish soak`` runs and reports its figures (a one-minute version: no figure is
judged here, the 30-minute soak's are quoted in docs/performance.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

KEYS = {
    "minutes",
    "resets",
    "sim_time_s",
    "rss_start_mb",
    "rss_end_mb",
    "rss_slope_mb_per_min",
    "threads_max",
    "tick_p99_ms",
    "errors",
}


def soak(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "console.cli", "soak", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def test_a_one_minute_soak_with_two_clients_reports_every_figure(tmp_path: Path) -> None:
    done = soak("--minutes", "1", "--clients", "2", "--json", cwd=tmp_path)
    # its runs are recorded, as in any console, but into a folder of its own it removes
    assert list(tmp_path.iterdir()) == [], list(tmp_path.iterdir())
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert KEYS <= set(result)
    assert result["errors"] == 0, result["error_details"]
    assert result["clients"] == 2
    assert result["resets"] >= 1 and result["sim_time_s"] > 0
    assert result["rss_end_mb"] > 0 and result["threads_max"] > 2
    assert result["tick_p99_ms"] > 0
    assert len(result["samples"]) >= 3


def test_bad_soak_arguments_are_one_line() -> None:
    for args, says in ((("--minutes", "0"), "minutes"), (("--clients", "99"), "clients")):
        done = soak(*args)
        assert done.returncode == 2
        assert says in done.stderr and len(done.stderr.strip().splitlines()) == 1
