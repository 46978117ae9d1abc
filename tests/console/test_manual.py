"""Manual override in the session: take a fish over, steer it by gears, the dead-man,
STOP, release; the controller keeps the other fish; recordings mark the hand-steered
fish and replay them; the same on the hardware-in-the-loop world's pty radio.

Real sessions on the real simulator (and the HIL world: real pty, real emulator). The
dead-man counts on the session's clock, which these tests move by hand; every wait is
for a snapshot the session publishes.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import GUARD_S, HandClock, snapshot, summary, wait_until

from console.commands import (
    Heartbeat,
    ManualDrive,
    OperatorGone,
    Origin,
    Release,
    SetSpeed,
    Start,
    StopAll,
    TakeOver,
)
from console.recorder import RunsFolder
from console.session import Session
from console.snapshot import RunState, Speed
from core.config import Config
from core.world import STOP, MotionCommand
from hw.gears import Gears, steady_values, to_gears
from trials.log import read_log
from trials.redecide import redecide

CONFIG = Config.default()
ALICE = Origin(1, "operator 127.0.0.1")
BOB = Origin(2, "operator 127.0.0.2")


@pytest.fixture
def clocked(tmp_path: Path) -> Iterator[tuple[Session, HandClock]]:
    clock = HandClock()
    s = Session(CONFIG, clock=clock, runs=RunsFolder(tmp_path / "runs", 10, 100.0))
    s.start()
    snapshot(s, lambda snap: snap.decision is not None, "the first decision")
    yield s, clock
    s.close()


def _ticks_on(s: Session, n: int) -> object:
    """``n`` more control ticks (the world runs at full speed: the hand clock is held)."""
    start = s.flush(GUARD_S).ticks
    return wait_until(
        lambda: (got := s.flush(GUARD_S)).ticks >= start + n and got,
        f"{n} more ticks",
        seen=lambda: summary(s.latest),
    )


def test_a_fish_taken_over_swims_as_its_gears_say_and_the_other_stays_controlled(
    clocked: tuple[Session, HandClock],
) -> None:
    s, _ = clocked
    s.submit(SetSpeed(Speed.MAX))
    s.submit(TakeOver(0), ALICE)
    snap = s.flush(GUARD_S)
    m = snap.manual_of(0)
    assert m is not None and m.owner == 1 and (m.speed_gear, m.direction_gear) == (0, 7)
    assert "steered by hand" in snap.message
    s.submit(ManualDrive(0, 10, 3), ALICE)
    s.submit(Start(), ALICE)
    snap = _ticks_on(s, 5)
    want = MotionCommand(*steady_values(Gears(10, 3), CONFIG.fish))
    assert snap.commands[0] == want  # the operator's gears, through the one mapping
    assert to_gears(snap.commands[0], CONFIG.fish) == Gears(10, 3)  # and back to the radio
    assert snap.decision.fish[0].behaviour.startswith("manual:")
    assert not snap.decision.fish[1].behaviour.startswith("manual")  # the controller's
    assert snap.commands[1] != STOP
    # the other fish plans around the hand-steered one: it is an obstacle of its plan
    assert snap.decision.fish[1].path is not None or snap.decision.fish[1].situation.value in (
        "SYN",
        "NSYN",
        "NFAD",
    )
    # released: the controller picks fish 0 up from where it is
    s.submit(Release(0), ALICE)
    snap = _ticks_on(s, 2)
    assert snap.manual == () and not snap.decision.fish[0].behaviour.startswith("manual")
    assert "handed back" in snap.message or snap.state is RunState.RUNNING


def test_the_dead_man_stops_the_fish_when_the_operator_goes_quiet(
    clocked: tuple[Session, HandClock],
) -> None:
    s, clock = clocked
    s.submit(SetSpeed(Speed.MAX))
    s.submit(TakeOver(1), ALICE)
    s.submit(ManualDrive(1, 8, 7), ALICE)
    s.submit(Start())
    snap = _ticks_on(s, 3)
    assert snap.commands[1].speed > 0.1
    # heartbeats keep it going past the timeout...
    for _ in range(3):
        clock.advance(0.6)
        s.submit(Heartbeat(), ALICE)
        snap = _ticks_on(s, 2)
        assert snap.manual_of(1).stopped == "" and snap.commands[1].speed > 0.1
    # ...another browser's do not; silence beyond manual_timeout_s stops it
    clock.advance(0.6)
    s.submit(Heartbeat(), BOB)
    clock.advance(0.6)
    snap = _ticks_on(s, 2)
    assert snap.commands[1] == STOP
    assert "no input or heartbeat from the operator for 1 s" in snap.manual_of(1).stopped
    assert "fish 1 stopped" in snap.message
    # input again: it swims again
    s.submit(ManualDrive(1, 6, 9), ALICE)
    snap = _ticks_on(s, 2)
    assert snap.manual_of(1).stopped == "" and snap.commands[1].speed > 0.05


def test_a_gone_browser_stops_its_fish_and_stop_all_ends_manual_control(
    clocked: tuple[Session, HandClock],
) -> None:
    s, _ = clocked
    s.submit(SetSpeed(Speed.MAX))
    s.submit(TakeOver(0), ALICE)
    s.submit(ManualDrive(0, 9, 7), ALICE)
    s.submit(Start())
    _ticks_on(s, 2)
    s.submit(OperatorGone(), ALICE)
    snap = _ticks_on(s, 2)
    m = snap.manual_of(0)
    assert m.owner is None and "disconnected" in m.stopped and snap.commands[0] == STOP
    # another operator may pick it up; only its owner may drive it
    s.submit(ManualDrive(0, 9, 7), BOB)
    snap = s.flush(GUARD_S)
    assert "steered from another browser" in snap.message
    s.submit(TakeOver(0), BOB)
    s.submit(ManualDrive(0, 9, 7), BOB)
    snap = _ticks_on(s, 2)
    assert snap.manual_of(0).owner == 2 and snap.commands[0].speed > 0.1
    s.submit(StopAll("STOP pressed"), BOB)
    snap = s.flush(GUARD_S)
    assert snap.manual == () and snap.state is RunState.STOPPED
    assert all(c == STOP for c in snap.commands)


@pytest.mark.parametrize(
    ("cmd", "says"),
    [
        (ManualDrive(0, 16, 7), "manual.speed_gear: must be 0-15, got 16"),
        (ManualDrive(0, 3, -1), "manual.direction_gear: must be 0-14, got -1"),
        (TakeOver(5), "manual.fish: no fish 5 (0-1)"),
        (ManualDrive(1, 3, 7), "take fish 1 over first"),
    ],
)
def test_bad_manual_input_is_one_line_and_changes_nothing(
    clocked: tuple[Session, HandClock], cmd: object, says: str
) -> None:
    s, _ = clocked
    s.submit(TakeOver(0), ALICE)
    before = s.flush(GUARD_S)
    s.submit(cmd, ALICE)  # type: ignore[arg-type]
    snap = s.flush(GUARD_S)
    assert says in snap.message and snap.message.startswith("refused:")
    assert snap.manual == before.manual and snap.state is before.state


def test_a_recording_marks_the_hand_steered_fish_and_replays_its_commands(
    clocked: tuple[Session, HandClock],
) -> None:
    s, _ = clocked
    s.submit(SetSpeed(Speed.MAX))
    s.submit(Start(), ALICE)
    _ticks_on(s, 5)
    s.submit(TakeOver(0), ALICE)
    s.submit(ManualDrive(0, 7, 5), ALICE)
    _ticks_on(s, 10)
    s.submit(Release(0), ALICE)
    _ticks_on(s, 5)
    s.submit(StopAll("done"), ALICE)
    snap = s.flush(GUARD_S)
    path = snap.recording.path
    s.submit(SetSpeed(Speed.X1))  # any command: the reset closes the recording
    from console.commands import Reset

    s.submit(Reset())
    s.flush(GUARD_S)
    log = read_log(path)
    manual_ticks = [t for t in log.ticks if t.fish[0].manual]
    assert len(manual_ticks) >= 9 and not any(t.fish[1].manual for t in log.ticks)
    want = MotionCommand(*steady_values(Gears(7, 5), CONFIG.fish))
    assert all(t.fish[0].command == want or t.fish[0].command == STOP for t in manual_ticks)
    assert [a.what for a in log.actions][:3] == ["take over", "manual", "release"]
    assert log.actions[1].detail["speed_gear"] == 7 and log.actions[0].who == ALICE.name
    # the replay re-decides every tick: the controller's fish as decided, the manual
    # fish with the command the operator gave it
    assert redecide(log).matches, redecide(log).mismatches[:3]


def test_manual_gears_go_out_on_the_hil_worlds_pty_radio(tmp_path: Path) -> None:
    """The hardware-in-the-loop world: the gears reach the fish emulator as radio frames
    over a real pty, through the tank's radio code; STOP sends stop frames."""
    from hw.hil import HilWorld

    clock = HandClock()
    s = Session(
        CONFIG,
        clock=clock,
        world_factory=lambda kind, config, seed: HilWorld(config, seed=seed),
    )
    s.start()
    try:
        snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        s.submit(SetSpeed(Speed.MAX))
        s.submit(TakeOver(1), ALICE)
        s.submit(ManualDrive(1, 11, 12), ALICE)
        s.submit(Start())
        # a camera world is watched while idle at the control rate, on the session's
        # clock: move it past the next due time once (well inside the dead-man)
        clock.advance(0.2)
        s.submit(Heartbeat(), ALICE)
        _ticks_on(s, 4)
        world = s._world  # noqa: SLF001 (the emulator's view of what the radio sent)
        wait_until(
            lambda: world.emulator.gears[1] == Gears(11, 12),
            "the emulator to receive gears 11/12 for fish 1",
            seen=lambda: world.emulator.gears,
        )
        s.submit(StopAll("STOP pressed"))
        s.flush(GUARD_S)
        wait_until(
            lambda: all(g.speed_gear == 0 for g in world.emulator.gears),
            "stop frames at the emulator",
            seen=lambda: world.emulator.gears,
        )
        assert math.isfinite(s.latest.time_s)
    finally:
        s.close()
