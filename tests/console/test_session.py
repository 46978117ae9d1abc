"""The console session: commands in, snapshots out, errors contained (no browser)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator

import pytest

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
    s.wait_for(lambda snap: snap.decision is not None, timeout=20.0)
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


def test_start_advances_time_at_real_speed_and_pause_holds_it(session: Session) -> None:
    session.submit(Start())
    t0 = time.monotonic()
    snap = session.wait_for(lambda s: s.time_s >= 1.0, timeout=5.0)
    wall = time.monotonic() - t0
    assert snap.state is RunState.RUNNING
    assert 0.6 < snap.time_s / wall < 1.6  # 1x is paced on the wall clock
    session.submit(Pause())
    held = session.wait_for(lambda s: s.state is RunState.PAUSED, timeout=2.0).time_s
    time.sleep(0.3)
    assert session.latest.time_s == pytest.approx(held, abs=1e-9)
    assert len(session.latest.telemetry) >= 9  # one sample per control tick


def test_max_speed_is_much_faster_than_real_time(session: Session) -> None:
    session.submit(SetSpeed(Speed.MAX))
    session.submit(Start())
    t0 = time.monotonic()
    snap = session.wait_for(lambda s: s.time_s >= 10.0, timeout=20.0)
    assert snap.time_s / (time.monotonic() - t0) > 5.0
    assert snap.speed is Speed.MAX


def test_step_advances_exactly_one_control_period(session: Session) -> None:
    session.submit(Step())
    snap = session.wait_for(lambda s: s.ticks == 1 and s.state is RunState.PAUSED, timeout=5.0)
    assert snap.time_s == pytest.approx(1.0 / CONFIG.control.rate_hz, abs=1e-6)
    time.sleep(0.2)
    assert session.latest.ticks == 1


def test_goal_is_clamped_inside_the_tank_and_replanned_at_once(session: Session) -> None:
    before = session.latest.decision
    session.submit(SetGoal(-5.0, 99.0))
    m = CONFIG.console.goal_margin_m
    want = (m, CONFIG.tank.width_m - m)
    snap = session.wait_for(lambda s: s.goal == pytest.approx(want), timeout=3.0)
    # not running, yet the controller's (preview) decision already uses the new goal
    assert snap.decision is not None and snap.decision is not before
    assert snap.decision.goal == pytest.approx(want)
    assert world_of(session).goal == pytest.approx(want)


def test_bad_goal_is_refused_without_stopping_anything(session: Session) -> None:
    session.submit(SetGoal(math.nan, 1.0))
    snap = session.wait_for(lambda s: "refused" in s.message, timeout=3.0)
    assert snap.state is RunState.READY and snap.error is None
    assert snap.goal == paper().goal


def test_pose_can_be_set_while_paused_but_not_while_running(session: Session) -> None:
    session.submit(SetPose("box", Pose(1.5, 1.2, 0.3)))
    snap = session.wait_for(lambda s: "box placed" in s.message, timeout=3.0)
    assert snap.truth is not None and snap.truth[0].x == pytest.approx(1.5, abs=1e-6)
    assert snap.decision is not None and snap.decision.box is not None
    assert snap.decision.box.x == pytest.approx(1.5, abs=0.02)  # re-planned from the camera
    session.submit(SetPose(1, Pose(0.5, 0.5, 1.0)))
    snap = session.wait_for(lambda s: "fish 1 placed" in s.message, timeout=3.0)
    assert snap.fish_poses[1] is not None and snap.fish_poses[1].y == pytest.approx(0.5, abs=1e-6)
    session.submit(Start())
    session.wait_for(lambda s: s.running, timeout=3.0)
    session.submit(SetPose("box", Pose(2.5, 1.5, 0.0)))
    snap = session.wait_for(lambda s: "refused" in s.message, timeout=3.0)
    assert "pause" in snap.message
    assert snap.running


def test_stop_stops_every_fish_and_they_glide_to_rest(session: Session) -> None:
    session.submit(SetSpeed(Speed.X5))
    session.submit(Start())
    session.wait_for(
        lambda s: s.time_s > 3.0 and max(c.speed for c in s.commands) > 0.02, timeout=10.0
    )
    session.submit(StopAll("test STOP"))
    snap = session.wait_for(lambda s: s.state is RunState.STOPPED, timeout=2.0)
    assert all(c.speed == 0.0 and c.turn_rate == 0.0 for c in snap.commands)
    world = world_of(session)
    assert world.stop_reason == "test STOP"
    assert all(g.speed_gear == 0 for g in world.gears)
    # the simulated fish glide on, then come to rest; the controller is not consulted
    rest = session.wait_for(lambda s: "at rest" in s.message, timeout=10.0)
    assert all(abs(v) < 0.01 for v in rest.actual_speed)
    assert rest.state is RunState.STOPPED


def test_reset_to_a_seeded_random_scenario(session: Session) -> None:
    session.submit(SetSpeed(Speed.MAX))
    session.submit(Start())
    session.wait_for(lambda s: s.time_s > 2.0, timeout=10.0)
    session.submit(Reset("random", 7))
    snap = session.wait_for(lambda s: s.scenario == "random" and s.seed == 7, timeout=5.0)
    assert snap.state is RunState.READY and snap.time_s == 0.0 and len(snap.telemetry) == 0
    first = snap.truth
    session.submit(Reset("random", 8))
    other = session.wait_for(lambda s: s.seed == 8, timeout=5.0).truth
    session.submit(Reset("random", 7))
    again = session.wait_for(lambda s: s.seed == 7, timeout=5.0).truth
    assert first == again and first != other


def test_unavailable_hardware_world_is_reported_not_fatal() -> None:
    def factory(kind, config, seed):
        if kind == "hw":
            raise RuntimeError("no camera on this machine")
        return default_world_factory(kind, config, seed)

    s = Session(CONFIG, world="hw", world_factory=factory)
    s.start()
    try:
        snap = s.wait_for(lambda snap: snap.decision is not None, timeout=20.0)
        assert snap.world_kind == "sim"
        assert snap.error is not None and "hardware world unavailable" in snap.error
        s.submit(Start())
        s.wait_for(lambda snap: snap.time_s > 0.3, timeout=5.0)
        s.submit(SelectWorld("hw"))
        snap = s.wait_for(lambda snap: "no camera" in (snap.error or ""), timeout=5.0)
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
        s.wait_for(lambda snap: snap.decision is not None, timeout=20.0)
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        snap = s.wait_for(lambda snap: snap.state is RunState.ERROR, timeout=5.0)
        assert snap.error is not None and "controller bug" in snap.error
        assert world_of(s).stop_reason.startswith("console error")
        assert all(c.speed == 0.0 for c in snap.commands)
        # the session survives: Start is refused, Reset recovers
        s.submit(Start())
        s.wait_for(lambda snap: "reset after an error" in snap.message, timeout=3.0)
        s.submit(Reset())
        snap = s.wait_for(lambda snap: snap.state is RunState.READY, timeout=5.0)
        assert snap.error is None
    finally:
        s.close()


def test_the_paper_scenario_runs_to_success_as_fast_as_possible() -> None:
    s = Session(CONFIG)
    s.start()
    try:
        s.wait_for(lambda snap: snap.decision is not None, timeout=20.0)
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        snap = s.wait_for(
            lambda snap: snap.state in (RunState.SUCCESS, RunState.TIMEOUT, RunState.ERROR),
            timeout=60.0,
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
        s.wait_for(lambda snap: snap.decision is not None, timeout=20.0)
        s.submit(SetSpeed(speed))
        s.submit(Start())
        snap = s.wait_for(
            lambda snap: snap.state in (RunState.SUCCESS, RunState.TIMEOUT, RunState.ERROR),
            timeout=120.0,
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
    snap = session.wait_for(lambda s: "fuzzy tuning replaced" in s.message, timeout=3.0)
    assert controller.sync is not sync  # type: ignore[attr-defined]
    tr = next(t for t in snap.decision.fuzzy if t.controller == "sync")  # type: ignore[union-attr]
    assert min(tr.outputs.values()) > 0.13  # the preview already uses the new sets
