"""Ctrl-C in a real ``boxfish tune`` process: the first one stops after the generation
in flight, the study keeps whole generations, and ``--resume`` finishes the search.

The child's stderr is read by a thread so every wait for a line is bounded; the test
waits for the lines the command publishes (the progress line after each generation,
the stopping message), never for a time.
"""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
GUARD_S = 120.0
"""Hang guard of each wait [s]; every wait returns as soon as its line is printed."""
ARGS = [
    "tune",
    "--space",
    "control",
    "--budget",
    "20",
    "--trials-per-candidate",
    "2",
    "--holdout",
    "2",
    "--time-limit",
    "20",
    "--workers",
    "1",
]


class _Lines:
    """A child's stderr lines, read by a thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        self.seen: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._thread = threading.Thread(target=self._read, args=(proc.stderr,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:  # noqa: ANN001
        for line in stream:
            self._queue.put(line)
        self._queue.put("")

    def until(self, what: str, text: str) -> str:
        deadline = time.monotonic() + GUARD_S
        while True:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"no {what} within {GUARD_S} s; seen {self.seen[-4:]}"
                ) from None
            assert line, f"boxfish tune ended before {what}; it printed {self.seen[-4:]}"
            self.seen.append(line)
            if text in line:
                return line

    def rest(self) -> str:
        self._thread.join(GUARD_S)
        out = []
        while not self._queue.empty():
            out.append(self._queue.get())
        return "".join(out)


def _tune(cwd: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "console.cli", *ARGS, *extra],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


def _count(study: Path, state: str) -> int:
    """Trials of the study in ``state`` (COMPLETE, RUNNING), read from its journal."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = optuna.load_study(
        study_name="boxfish-tune",
        storage=JournalStorage(JournalFileBackend(str(study / "study.journal"))),
    )
    return sum(1 for t in s.trials if t.state.name == state)


def _completed(study: Path) -> int:
    return _count(study, "COMPLETE")


def _wait_in_flight(study: Path, n: int) -> None:
    """Until generation 1's ``n`` candidates are asked and running (the journal says so)."""
    deadline = time.monotonic() + GUARD_S
    while _count(study, "RUNNING") != n or _completed(study) != 1:
        assert time.monotonic() < deadline, "generation 1 never got under way"
        time.sleep(0.05)


def test_ctrl_c_stops_after_the_generation_in_flight_and_resume_finishes(tmp_path: Path) -> None:
    study = tmp_path / "study"
    proc = _tune(tmp_path, "--study", str(study), "--name", "interrupted")
    lines = _Lines(proc)
    try:
        # the baseline is scored and generation 1's ten candidates are running
        lines.until("the header", "generations of 10")
        _wait_in_flight(study, 10)
        proc.send_signal(signal.SIGINT)
        lines.until("the stopping message", "stopping after the generation in flight")
        assert proc.wait(GUARD_S) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    tail = lines.rest()
    assert "stopped after 10 of 20 candidates" in tail, tail
    assert f"--study {study} --resume" in tail
    assert _completed(study) == 11  # the baseline and one whole generation
    assert not (tmp_path / "presets" / "interrupted.toml").exists()
    # --resume evaluates the second generation, validates, saves the preset
    again = _tune(tmp_path, "--study", str(study), "--name", "interrupted", "--resume")
    out, err = again.communicate(timeout=GUARD_S)
    assert again.returncode == 0, err[-800:]
    assert "held-out" in out and "preset" in out, out
    assert _completed(study) == 21
    assert (tmp_path / "presets" / "interrupted.toml").exists()
