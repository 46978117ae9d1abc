"""Re-deciding a recorded trial: a controller that raises is a boundary, not a crash."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from core.config import Config
from core.controller import Controller
from core.decision import Decision
from core.scenarios import paper
from core.world import Observation
from trials.episode import run_trial
from trials.redecide import redecide

TRIAL_S = 2.0
"""Simulated seconds recorded: 20 ticks at 10 Hz."""
BAD_TICKS = {3, 4, 7}


class _Flaky:
    """The paper's controller, except that it raises on the ticks in ``BAD_TICKS``."""

    def __init__(self, config: Config) -> None:
        self._inner = Controller(config)
        self._tick = 0

    def step(self, obs: Observation) -> Decision:
        k, self._tick = self._tick, self._tick + 1
        if k in BAD_TICKS:
            raise ZeroDivisionError(f"bug at tick {k}")
        return self._inner.step(obs)

    def preview(self, obs: Observation) -> Decision:
        return self._inner.preview(obs)

    def reset(self) -> None:
        self._inner.reset()
        self._tick = 0


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("redecide") / "paper.jsonl"
    run_trial(Config.default(), paper(), seed=0, time_limit_s=TRIAL_S, log_path=path)
    return path


def test_a_faithful_controller_matches_the_log(log_path: Path) -> None:
    result = redecide(log_path)
    assert result.mismatches == ()
    assert all(d is not None for d in result.decisions)


def test_a_raising_controller_is_reported_and_logged_and_the_rest_re_decided(
    log_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.DEBUG, logger="trials.redecide"):
        result = redecide(log_path, controller_factory=_Flaky)
    errors = [m for m in result.mismatches if m.what == "error"]
    assert {m.tick for m in errors} == BAD_TICKS
    assert all(m.recomputed == f"bug at tick {m.tick}" for m in errors)
    # the ticks after a failure are still re-decided
    assert all(result.decisions[k] is not None for k in range(8, len(result.decisions)))
    records = [r for r in caplog.records if r.name == "trials.redecide"]
    assert [r.levelno for r in records] == [logging.WARNING, logging.DEBUG, logging.DEBUG]
    assert all(r.exc_info is not None and r.exc_info[0] is ZeroDivisionError for r in records)
    assert str(log_path) in records[0].getMessage() and "tick 3" in records[0].getMessage()
