"""An excitation in the console's session (the Model folder's Excite): a run of its own,
recorded, ended by the plan, STOP or a reset; Start is refused once it is over.

A real session on the real simulator at full speed; every wait is for a snapshot the
session publishes.
"""

from __future__ import annotations

from pathlib import Path

from conftest import GUARD_S, snapshot

from console.commands import Excite, Reset, SetSpeed, Start
from console.recorder import RunsFolder
from console.session import Session
from console.snapshot import RunState, Speed
from core.config import Config, ConfigError
from trials.log import read_log
from trials.redecide import redecide


def test_an_excitation_runs_to_its_end_recorded_and_a_reset_ends_it(tmp_path: Path) -> None:
    s = Session(Config.default(), runs=RunsFolder(tmp_path / "runs", 10, 100.0))
    s.start()
    try:
        snapshot(s, lambda x: x.decision is not None, "the first decision")
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Excite(1, seed=4, hold_scale=0.1))
        snap = snapshot(
            s, lambda x: x.excitation is not None and x.excitation.over, "the plan done"
        )
        ex = snap.excitation
        assert ex.outcome == "done" and ex.progress.done
        assert ex.progress.steps_done == ex.progress.total == 84
        assert ex.progress.closest_wall_m >= 0.25  # the paper's fish 1 starts 0.3 m off
        assert snap.state is RunState.STOPPED and "excitation done" in snap.message
        assert all(c.speed == 0.0 for c in snap.commands)
        assert snap.scenario == "paper"  # the scenario a reset goes back to
        got = read_log(ex.log)  # whole once the end is published
        assert got.result is not None and got.header["world"] == "sim"
        assert got.scenario.name == "excite-fish1"
        assert {t.fish[0].behaviour for t in got.ticks} == {"excite: held stopped"}
        assert got.header["excite"]["hold_scale"] == 0.1
        assert redecide(got).mismatches == ()  # the replay decides it the same again
        s.submit(Start())
        assert "refused: the excitation is over" in s.flush(GUARD_S).message
        s.submit(Reset())
        snap = s.flush(GUARD_S)
        assert snap.excitation is None and snap.state is RunState.READY
        assert snap.decision is not None and snap.decision.box is not None  # the controller's
        # bad input is one line and changes nothing
        s.submit(Excite(5))
        snap = s.flush(GUARD_S)
        assert snap.message == f"refused: {ConfigError('excite.fish', 'no fish 5 (0-1)')}"
        assert snap.excitation is None and snap.state is RunState.READY
    finally:
        s.close()
