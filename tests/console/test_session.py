"""The console session: commands in, snapshots out, errors contained (no browser).

Nothing here measures time: the pace is tested on the session's arithmetic and on a
clock the test moves by hand, and every wait is for a snapshot the session publishes
(``conftest.snapshot``) or for the commands before it to be applied (:meth:`Session.flush`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import pytest
from conftest import GUARD_S, HandClock, snapshot, summary, wait_until

from console.commands import (
    Pause,
    Reset,
    SelectWorld,
    SetGoal,
    SetPose,
    SetSpeed,
    Start,
    Step,
    StopAll,
)
from console.session import Session, default_world_factory
from console.snapshot import RunState, Speed
from core.config import Config
from core.geometry import Pose
from core.scenarios import paper

CONFIG = Config.default()


@pytest.fixture
def session() -> Iterator[Session]:
    s = Session(CONFIG)
    s.start()
    snapshot(s, lambda snap: snap.decision is not None, "the first decision")
    yield s
    s.close()


def world_of(s: Session):
    """The session's world (tests only: the session thread owns it)."""
    return s._world  # noqa: SLF001


def test_ready_snapshot_has_a_preview_decision(session: Session) -> None:
    snap = session.latest
    assert snap.state is RunState.READY
    assert snap.time_s == 0.0
    assert snap.scenario == "paper"
    assert snap.goal == paper().goal
    assert snap.decision is not None and snap.decision.sides is not None
    assert len(snap.decision.fish) == 2
    # truth from the simulator: the paper's layout
    assert snap.truth is not None
    assert snap.box_pose is not None and snap.box_pose.x == pytest.approx(paper().box.x, abs=1e-6)


def test_the_pace_of_each_speed() -> None:
    """The arithmetic the loop paces the world with: at a finite speed a control period
    takes ``period / factor`` of wall time, shown in whole display steps of about one
    frame; as fast as possible and on the tank (whose own clock paces it) nothing waits."""
    period = 1.0 / CONFIG.control.rate_hz
    frame = 1.0 / CONFIG.console.render_hz
    s = Session(CONFIG)  # not started: nothing else touches its state
    for speed in Speed:
        s._speed = speed  # noqa: SLF001 (what SetSpeed sets on the session thread)
        n, step_s = s._pacing()  # noqa: SLF001 (computed, not measured: no clock runs)
        assert isinstance(n, int) and n >= 1, speed
        if math.isinf(speed.factor):
            assert (n, step_s) == (1, 0.0)
            continue
        assert n * step_s * speed.factor == pytest.approx(period, rel=1e-12), speed
        # a period that lasts more than a frame or so is split into steps of about one
        if n > 1:
            assert 0.5 * frame <= step_s <= 1.5 * frame, (speed, step_s)
        else:
            assert period / speed.factor < 1.5 * frame, (speed, n)
    tank = Session(CONFIG, world="hw")
    tank._world_kind = "hw"  # noqa: SLF001 (as when the tank opened)
    assert tank._pacing() == (1, 0.0)  # noqa: SLF001


def _caught_up(s: Session, what: str) -> float:
    """World time once the loop has caught up with its clock (which moves only when the
    test moves it). Each flush publishes what the loop has done so far, and every turn
    of the loop takes a step while the clock is ahead: two flushes in a row that see
    the same time mean the world is where the clock says."""

    def settled() -> float | None:
        a = s.flush(GUARD_S).time_s
        b = s.flush(GUARD_S).time_s
        return b if a == b else None

    got = wait_until(settled, what, seen=lambda: summary(s.latest))
    assert got is not None
    return got


def test_world_time_follows_the_clock_at_1x_and_2x_and_holds_while_paused(
    clocked: tuple[Session, HandClock],
) -> None:
    """The loop runs the world on the session's clock: with the clock held, the world
    waits; each time the clock moves, the world catches up with it at the chosen speed
    and goes no further (one display step ahead at most); paused, it does not move."""
    s, clock = clocked
    n = s._pacing()[0]  # noqa: SLF001
    step = 1.0 / CONFIG.control.rate_hz / n  # world time per display step [s]
    s.submit(Start())
    started = s.flush(GUARD_S)
    assert started.state is RunState.RUNNING
    assert started.time_s <= step + 1e-9  # the clock has not moved: one step at most
    for _ in range(3):  # and it stays there however often the loop comes round
        assert s.flush(GUARD_S).time_s == started.time_s
    elapsed = 0.0
    for k in range(1, 6):
        clock.advance(0.1)
        elapsed += 0.1
        t = _caught_up(s, f"the world to catch up after the clock moved {k} times")
        assert elapsed - step - 1e-9 <= t <= elapsed + step + 1e-9, (t, elapsed)
        assert s.flush(GUARD_S).time_s == t  # nothing more until the clock moves again
    assert s.latest.ticks >= 4 and len(s.latest.telemetry) >= 5  # one sample per tick
    # paused: the clock moves on, the world does not
    s.submit(Pause())
    held = s.flush(GUARD_S)
    assert held.state is RunState.PAUSED
    for _ in range(4):
        clock.advance(0.2)
        assert s.flush(GUARD_S).time_s == held.time_s
    # 2x: one clock step of 0.1 s is 0.2 s of the world
    s.submit(SetSpeed(Speed.X2))
    s.submit(Start())
    t0 = _caught_up(s, "the world at rest again at 2x")
    clock.advance(0.1)
    t = _caught_up(s, "the world to catch up at 2x")
    step2 = 1.0 / CONFIG.control.rate_hz / s._pacing()[0]  # noqa: SLF001
    assert t0 + 0.2 - step2 - 1e-9 <= t <= t0 + 0.2 + step2 + 1e-9, (t0, t)


def test_max_speed_does_not_wait_for_the_clock(clocked: tuple[Session, HandClock]) -> None:
    s, _clock = clocked  # the clock never moves in this test
    s.submit(SetSpeed(Speed.MAX))
    s.submit(Start())
    # (the session publishes on its clock's pace too: flush asks for each snapshot)
    snap = wait_until(
        lambda: (got := s.flush(GUARD_S)).time_s >= 10.0 and got,
        "10 s of the world with the clock held",
        seen=lambda: summary(s.latest),
    )
    assert snap.speed is Speed.MAX and snap.state in (RunState.RUNNING, RunState.SUCCESS)


def test_step_advances_exactly_one_control_period(clocked: tuple[Session, HandClock]) -> None:
    s, clock = clocked
    period = 1.0 / CONFIG.control.rate_hz
    s.submit(Step())
    clock.advance(period)  # the period's display steps fall due
    snap = snapshot(s, lambda x: x.ticks == 1 and x.state is RunState.PAUSED, "one step done")
    assert snap.time_s == pytest.approx(period, abs=1e-6)
    for _ in range(3):  # the clock moves on: no further tick, no further time
        clock.advance(2 * period)
        held = _caught_up(s, "the loop round again")
        assert held == snap.time_s and s.latest.ticks == 1


def test_flush_returns_once_every_command_before_it_is_applied(session: Session) -> None:
    seq = session.latest.seq
    session.submit(SetGoal(1.0, 1.0))
    session.submit(SetSpeed(Speed.X5))
    snap = session.flush()
    assert snap.seq > seq and snap.goal == pytest.approx((1.0, 1.0)) and snap.speed is Speed.X5
    assert snap is session.latest or snap.seq < session.latest.seq
    # nothing queued: it still comes back, with a snapshot published for it
    again = session.flush()
    assert again.seq > snap.seq and again.goal == snap.goal
    # a session that is not running cannot get there
    idle = Session(CONFIG)
    with pytest.raises(TimeoutError, match="not applied"):
        idle.flush(timeout=0.2)


def test_goal_is_clamped_inside_the_tank_and_replanned_at_once(session: Session) -> None:
    before = session.latest.decision
    session.submit(SetGoal(-5.0, 99.0))
    m = CONFIG.console.goal_margin_m
    want = (m, CONFIG.tank.width_m - m)
    snap = snapshot(session, lambda s: s.goal == pytest.approx(want), "the goal clamped")
    # not running, yet the controller's (preview) decision already uses the new goal
    assert snap.decision is not None and snap.decision is not before
    assert snap.decision.goal == pytest.approx(want)
    assert world_of(session).goal == pytest.approx(want)


def test_bad_goal_is_refused_without_stopping_anything(session: Session) -> None:
    session.submit(SetGoal(math.nan, 1.0))
    snap = snapshot(session, lambda s: "refused" in s.message, "the goal refused")
    assert snap.state is RunState.READY and snap.error is None
    assert snap.goal == paper().goal


def test_pose_can_be_set_while_paused_but_not_while_running(session: Session) -> None:
    session.submit(SetPose("box", Pose(1.5, 1.2, 0.3)))
    snap = snapshot(session, lambda s: "box placed" in s.message, "the box placed")
    assert snap.truth is not None and snap.truth[0].x == pytest.approx(1.5, abs=1e-6)
    assert snap.decision is not None and snap.decision.box is not None
    assert snap.decision.box.x == pytest.approx(1.5, abs=0.02)  # re-planned from the camera
    session.submit(SetPose(1, Pose(0.5, 0.5, 1.0)))
    snap = snapshot(session, lambda s: "fish 1 placed" in s.message, "fish 1 placed")
    assert snap.fish_poses[1] is not None and snap.fish_poses[1].y == pytest.approx(0.5, abs=1e-6)
    # a shift-drag turns a fish where it is: the console says it turned, not placed
    session.submit(SetPose(1, Pose(0.5, 0.5, math.radians(-60.0))))
    snap = snapshot(session, lambda s: "fish 1 turned" in s.message, "fish 1 turned")
    assert snap.message.startswith("fish 1 turned to -60°"), snap.message
    session.submit(Start())
    snapshot(session, lambda s: s.running, "running")
    session.submit(SetPose("box", Pose(2.5, 1.5, 0.0)))
    snap = snapshot(session, lambda s: "refused" in s.message, "the pose refused")
    assert "pause" in snap.message
    assert snap.running


def test_stop_stops_every_fish_and_they_glide_to_rest(session: Session) -> None:
    session.submit(SetSpeed(Speed.X5))
    session.submit(Start())
    snapshot(
        session,
        lambda s: s.time_s > 3.0 and max(c.speed for c in s.commands) > 0.02,
        "3 s of the run with a fish told to swim",
    )
    session.submit(StopAll("test STOP"))
    snap = snapshot(session, lambda s: s.state is RunState.STOPPED, "STOPPED")
    assert all(c.speed == 0.0 and c.turn_rate == 0.0 for c in snap.commands)
    world = world_of(session)
    assert world.stop_reason == "test STOP"
    assert all(g.speed_gear == 0 for g in world.gears)
    # the simulated fish glide on, then come to rest; the controller is not consulted
    rest = snapshot(session, lambda s: "at rest" in s.message, "the fish at rest")
    assert all(abs(v) < 0.01 for v in rest.actual_speed)
    assert rest.state is RunState.STOPPED


def test_reset_to_a_seeded_random_scenario(session: Session) -> None:
    session.submit(SetSpeed(Speed.MAX))
    session.submit(Start())
    snapshot(session, lambda s: s.time_s > 2.0, "2 s of the run")
    session.submit(Reset("random", 7))
    snap = snapshot(session, lambda s: s.scenario == "random" and s.seed == 7, "random 7")
    assert snap.state is RunState.READY and snap.time_s == 0.0 and len(snap.telemetry) == 0
    first = snap.truth
    session.submit(Reset("random", 8))
    other = snapshot(session, lambda s: s.seed == 8, "random 8").truth
    session.submit(Reset("random", 7))
    again = snapshot(session, lambda s: s.seed == 7, "random 7 again").truth
    assert first == again and first != other


def test_unavailable_hardware_world_is_reported_not_fatal() -> None:
    def factory(kind, config, seed):
        if kind == "hw":
            raise RuntimeError("no camera on this machine")
        return default_world_factory(kind, config, seed)

    s = Session(CONFIG, world="hw", world_factory=factory)
    s.start()
    try:
        snap = snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        assert snap.world_kind == "sim"
        assert snap.error is not None and "hardware world unavailable" in snap.error
        s.submit(Start())
        snapshot(s, lambda snap: snap.time_s > 0.3, "0.3 s of the run")
        s.submit(SelectWorld("hw"))
        snap = snapshot(s, lambda snap: "no camera" in (snap.error or ""), "the camera error")
        assert snap.world_kind == "sim" and snap.state is RunState.RUNNING
    finally:
        s.close()


class _Exploding:
    """A controller that fails on its third step."""

    def __init__(self, config: Config) -> None:
        from core.controller import Controller

        self.inner = Controller(config)
        self.calls = 0

    def step(self, obs):
        self.calls += 1
        if self.calls == 3:
            raise ZeroDivisionError("controller bug")
        return self.inner.step(obs)

    def preview(self, obs):
        return self.inner.preview(obs)

    def reset(self) -> None:
        self.inner.reset()
        self.calls = 0


def test_a_controller_error_stops_the_fish_and_is_reported() -> None:
    s = Session(CONFIG, controller_factory=_Exploding)
    s.start()
    try:
        snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        snap = snapshot(s, lambda snap: snap.state is RunState.ERROR, "ERROR")
        assert snap.error is not None and "controller bug" in snap.error
        assert world_of(s).stop_reason.startswith("console error")
        assert all(c.speed == 0.0 for c in snap.commands)
        # the session survives: Start is refused, Reset recovers
        s.submit(Start())
        snapshot(s, lambda snap: "reset after an error" in snap.message, "Start refused")
        s.submit(Reset())
        snap = snapshot(s, lambda snap: snap.state is RunState.READY, "READY after the reset")
        assert snap.error is None
    finally:
        s.close()


def test_the_paper_scenario_runs_to_success_as_fast_as_possible() -> None:
    s = Session(CONFIG)
    s.start()
    try:
        snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        snap = snapshot(
            s,
            lambda snap: snap.state in (RunState.SUCCESS, RunState.TIMEOUT, RunState.ERROR),
            "the end of the episode",
        )
        assert snap.state is RunState.SUCCESS, snap.message
        assert snap.success_time_s is not None and snap.success_time_s < CONFIG.episode.time_limit_s
        box = snap.box_pose
        assert box is not None
        assert math.hypot(box.x - snap.goal[0], box.y - snap.goal[1]) < 0.25
        # telemetry: one minute at most, situations recorded
        tel = snap.telemetry
        assert 0 < len(tel) <= 60 * CONFIG.control.rate_hz + 1
        assert tel.t[-1] - tel.t[0] <= 60.0 + 1e-6
        assert set(tel.situation[0]) & {0.0}  # they pushed (SYN) at some point
    finally:
        s.close()


@pytest.mark.parametrize(
    ("scenario", "seed", "speed", "limit_s"),
    [
        ("paper", 0, Speed.MAX, None),  # one advance per control period
        ("random", 5, Speed.X10, None),  # three advances per period (render_hz 300)
        ("random", 17, Speed.X10, 20.0),  # the time limit, judged the same way
    ],
)
def test_the_console_and_trial_judge_an_episode_alike(
    scenario: str, seed: int, speed: Speed, limit_s: float | None
) -> None:
    from core.scenarios import resolve
    from trials.episode import run_trial

    cfg = dataclasses.replace(CONFIG, console=dataclasses.replace(CONFIG.console, render_hz=300.0))
    if limit_s is not None:
        cfg = dataclasses.replace(
            cfg, episode=dataclasses.replace(cfg.episode, time_limit_s=limit_s)
        )
    expected = run_trial(cfg, resolve(scenario, cfg, seed), seed=seed)
    s = Session(cfg, scenario=scenario, seed=seed)
    s.start()
    try:
        snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        s.submit(SetSpeed(speed))
        s.submit(Start())
        snap = snapshot(
            s,
            lambda snap: snap.state in (RunState.SUCCESS, RunState.TIMEOUT, RunState.ERROR),
            "the end of the episode",
        )
    finally:
        s.close()
    assert snap.result is not None, snap.message
    # every metric (the real-time factor and the trace are not compared)
    assert snap.result == expected
    assert snap.state is (RunState.SUCCESS if expected.success else RunState.TIMEOUT)
    if expected.success:
        assert snap.success_time_s == expected.time_s


def test_snapshots_are_frozen() -> None:
    s = Session(CONFIG)
    snap = s.latest
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.time_s = 3.0  # type: ignore[misc]


def test_fuzzy_tuning_is_replaced_between_ticks(session: Session) -> None:
    from console.commands import SetFuzzy
    from core.fuzzy_spec import SetSpec, replace_set

    controller = session._controller  # noqa: SLF001 (owned by the session thread)
    assert controller is not None
    sync = controller.sync  # type: ignore[attr-defined]
    before = session.latest.decision
    assert before is not None
    # make every approach FAST: the S and M speed sets collapse onto F's range
    spec = sync.spec
    for label in ("S", "M"):
        spec = replace_set(spec, "VL", label, SetSpec("triangle", (0.13, 0.16, 0.2)))
        spec = replace_set(spec, "VR", label, SetSpec("triangle", (0.13, 0.16, 0.2)))
    session.submit(SetFuzzy(sync=sync.with_spec(spec)))
    snap = snapshot(session, lambda s: "fuzzy tuning replaced" in s.message, "the tuning replaced")
    assert controller.sync is not sync  # type: ignore[attr-defined]
    tr = next(t for t in snap.decision.fuzzy if t.controller == "sync")  # type: ignore[union-attr]
    assert min(tr.outputs.values()) > 0.13  # the preview already uses the new sets


def test_the_console_says_when_the_guard_stops_the_fish_and_when_it_lets_them_go() -> None:
    """A camera blackout on the simulator: the episode's guard stops the fish, and the
    session's message says why, then that fresh observations came back."""
    from hw.faults import FaultyWorld, parse_fault

    blackout = parse_fault("camera-blackout:1:2")

    def factory(kind, config, seed):
        world = default_world_factory(kind, config, seed)
        return FaultyWorld(world, [blackout], watchdog_s=config.radio.watchdog_s, own=True)

    s = Session(CONFIG, world_factory=factory)
    s.start()
    try:
        snapshot(s, lambda snap: snap.decision is not None, "the first decision")
        s.submit(Start())  # at 1x: each message stays up for a second or two of wall time
        stopped = snapshot(
            s, lambda snap: snap.message.startswith("fish stopped:"), "the guard's stop"
        )
        assert 1.0 <= stopped.time_s <= 1.0 + CONFIG.radio.watchdog_s
        back = snapshot(
            s, lambda snap: snap.message == "running: fresh observations again", "fresh data"
        )
        assert back.time_s >= 3.0
    finally:
        s.close()
