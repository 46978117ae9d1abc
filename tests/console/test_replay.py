"""Replay of a recorded trial: reading and checking the log, the player, and the console
in headless Chromium (``boxfish console --replay``, and opening a log in a live console).

One short paper trial is recorded per module with ``trials.episode.run_trial(log_path=...)``;
the truncated and malformed logs are cut from it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import (
    SCENE_READY_JS,
    HandClock,
    make_console,
    new_client,
    new_context,
    snapshot,
    summary,
    wait_js,
    wait_shown_locator,
    wait_text,
    wait_until,
)

from console import scene as S
from console.app import Console
from console.cli import main
from console.commands import Reset
from console.replay import (
    Replayer,
    ReplayError,
    ReplayLeave,
    ReplayLog,
    ReplayPause,
    ReplayPlay,
    ReplaySeek,
    ReplaySpeed,
    ReplayStep,
    load_replay,
)
from console.snapshot import SITUATION_CODES, RunState, Speed
from core.config import Config
from core.scenarios import paper
from trials.episode import run_trial
from trials.log import read_log

TRIAL_S = 8.0
"""Simulated seconds recorded: 80 ticks at 10 Hz."""
BOX_JS = "() => window.__viserMutable.nodeRefFromName['/box'].position.toArray()"
LABEL_JS = "(n) => window.__viserSceneTree.getState()[n].message.props.text"


# ------------------------------------------------------------------------- logs


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "paper.jsonl"
    run_trial(Config.default(), paper(), seed=0, time_limit_s=TRIAL_S, log_path=path)
    return path


@pytest.fixture(scope="module")
def log(log_path: Path) -> ReplayLog:
    return load_replay(log_path)


@pytest.fixture(scope="module")
def raw(log_path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in log_path.read_text().splitlines()]


@pytest.fixture(scope="module")
def truncated_path(log_path: Path) -> Path:
    """The log of a run that crashed while writing a tick: no result line, the last
    tick cut in the middle."""
    lines = log_path.read_text().splitlines()
    assert json.loads(lines[-1])["type"] == "result"
    cut = lines[:-1]
    cut[-1] = cut[-1][: len(cut[-1]) // 2]
    path = log_path.with_name("crashed.jsonl")
    path.write_text("\n".join(cut))  # no newline after the half line, as a crash leaves it
    return path


@pytest.fixture(scope="module")
def bad_path(log_path: Path) -> Path:
    """Line 3 is not JSON."""
    lines = log_path.read_text().splitlines()
    lines[2] = lines[2][:1] + "@@" + lines[2][1:]
    path = log_path.with_name("bad.jsonl")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_replay_reads_logs_with_the_one_reader(log_path: Path, truncated_path: Path) -> None:
    for path in (log_path, truncated_path):
        lines = path.read_text().splitlines()
        whole = []
        for n, text in enumerate(lines, start=1):
            try:
                whole.append((n, json.loads(text)))
            except json.JSONDecodeError:
                assert n == len(lines)  # only the last line can be cut
        trial_log = read_log(path)
        assert whole[0][1] == trial_log.header
        assert [n for n, r in whole if r["type"] == "tick"] == [t.line for t in trial_log.ticks]
        results = [r for _, r in whole if r["type"] == "result"]
        assert (results[-1] if results else None) == trial_log.result
        replay = load_replay(path)
        assert replay.ticks == trial_log.ticks and replay.notes == trial_log.notes
    assert read_log(log_path).notes == ()
    cut = read_log(truncated_path).notes
    assert any(
        n.startswith(f"line {len(truncated_path.read_text().splitlines())} is incomplete")
        for n in cut
    )


def test_observations_are_rebuilt_and_the_recomputed_decisions_match(
    log: ReplayLog, raw: list[dict[str, Any]]
) -> None:
    ticks = [r for r in raw if r["type"] == "tick"]
    assert len(log.ticks) == len(ticks) == round(TRIAL_S * 10)
    assert log.matches and log.mismatches == ()
    assert log.notes == ()  # a finished run: nothing skipped, a result line
    assert log.result is not None and log.result["time_s"] == pytest.approx(TRIAL_S)
    for k, (tick, rec, d) in enumerate(zip(log.ticks, ticks, log.decisions, strict=True)):
        assert tick.line == k + 2  # the header is line 1
        obs = tick.observation
        assert obs.time_s == rec["obs"]["t"] and list(obs.goal) == rec["obs"]["goal"]
        assert obs.box is not None
        assert [obs.box.pose.x, obs.box.pose.y, obs.box.pose.heading] == rec["obs"]["box"][:3]
        for f, fr in zip(obs.fish, rec["obs"]["fish"], strict=True):
            assert f is not None and [f.pose.x, f.pose.y, f.pose.heading] == fr[:3]
        assert tick.truth is not None and tick.truth[0].xy == tuple(rec["truth"]["box"][:2])
        # the recomputed decision is the logged one, exactly
        assert d is not None
        for fd, lf in zip(d.fish, rec["decision"]["fish"], strict=True):
            assert fd.situation.value == lf["situation"] and fd.role.value == lf["role"]
            assert [fd.command.speed, fd.command.turn_rate] == lf["command"]
    # ... and carries what the log does not: the geometry the scene draws
    assert any(f.path is not None for d in log.decisions if d is not None for f in d.fish)
    assert all(d is not None and d.sides is not None for d in log.decisions)


def test_a_decision_that_differs_from_the_log_is_reported(log_path: Path, tmp_path: Path) -> None:
    lines = log_path.read_text().splitlines()
    rec = json.loads(lines[11])  # line 12: tick 11
    fish0 = rec["decision"]["fish"][0]
    real = fish0["situation"]
    fish0["situation"] = "NFAD" if real != "NFAD" else "FP"
    fish0["command"][0] += 0.01
    lines[11] = json.dumps(rec)
    path = tmp_path / "edited.jsonl"
    path.write_text("\n".join(lines) + "\n")
    log = load_replay(path)
    assert not log.matches
    # the controller re-decides from the observations, so only that tick differs
    assert {m.tick for m in log.mismatches} == {10}
    assert {(m.fish, m.what) for m in log.mismatches} == {(0, "situation"), (0, "command")}
    sit = next(m for m in log.mismatches if m.what == "situation")
    assert (sit.line, sit.logged, sit.recomputed) == (12, fish0["situation"], real)
    assert "1 of 80 ticks" in log.check_text and "line 12" in log.check_text


def test_a_truncated_log_replays_up_to_its_last_complete_line(
    log: ReplayLog, truncated_path: Path
) -> None:
    cut = load_replay(truncated_path)
    n = len(cut.ticks)
    assert n == len(log.ticks) - 1
    assert cut.ticks[-1].line == n + 1
    assert cut.result is None and cut.matches
    assert any(f"line {n + 2} is incomplete" in note for note in cut.notes)
    assert any("did not finish" in note for note in cut.notes)
    snap = cut.snapshot(n - 1, seq=1, state=RunState.PAUSED, speed=Speed.X1)
    assert snap.box_pose == log.ticks[n - 1].truth[0]  # type: ignore[index]


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_malformed_logs_are_refused_naming_the_file_and_line(
    log_path: Path, bad_path: Path, tmp_path: Path
) -> None:
    lines = log_path.read_text().splitlines()
    tick = json.loads(lines[3])
    del tick["obs"]
    no_obs = _write(tmp_path, "no_obs.jsonl", "\n".join([*lines[:3], json.dumps(tick), *lines[4:]]))
    tick = json.loads(lines[3])
    tick["decision"]["fish"][1]["situation"] = "SWIM"
    bad_sit = _write(tmp_path, "bad_sit.jsonl", "\n".join([*lines[:3], json.dumps(tick)]) + "\n")
    cases: list[tuple[Path, str]] = [
        (tmp_path / "missing.jsonl", "missing.jsonl: no such file"),
        (bad_path, "bad.jsonl:3: not JSON"),
        (no_obs, "no_obs.jsonl:4: malformed tick (no 'obs')"),
        (bad_sit, "bad_sit.jsonl:4: malformed tick ('SWIM' is not a valid Situation)"),
        (_write(tmp_path, "empty.jsonl", ""), "empty.jsonl: empty"),
        (_write(tmp_path, "plot.jsonl", '{"type": "tick"}\n{}\n'), "plot.jsonl:1: not a boxfish"),
        (_write(tmp_path, "header.jsonl", lines[0] + "\n"), "header.jsonl: no complete tick"),
        (tmp_path, f"{tmp_path.name}: a directory"),
    ]
    for path, message in cases:
        with pytest.raises(ReplayError) as e:
            load_replay(path)
        assert message in str(e.value), (path, str(e.value))
        assert str(e.value).startswith(str(path))


def test_the_command_line_prints_the_message_not_a_traceback(
    bad_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for path, message in ((bad_path, ":3: not JSON"), (tmp_path / "nope.jsonl", "no such file")):
        assert main(["console", "--replay", str(path)]) == 2
        err = capsys.readouterr().err
        assert f"boxfish console: cannot replay {path}" in err and message in err
        assert "Traceback" not in err


def test_snapshots_replay_the_telemetry_and_trails(log: ReplayLog) -> None:
    k = 45
    snap = log.snapshot(k, seq=7, state=RunState.PAUSED, speed=Speed.X2)
    tick = log.ticks[k]
    assert snap.time_s == tick.time_s and snap.ticks == k and snap.speed is Speed.X2
    assert snap.decision is log.decisions[k]
    assert snap.truth == tick.truth and snap.box_pose == tick.truth[0]  # type: ignore[index]
    assert snap.commands == tuple(f.command for f in tick.fish)
    tel = snap.telemetry
    assert len(tel) == k + 1 and tel.t[-1] == tick.time_s  # the minute up to the tick
    assert tel.cmd_speed[0][-1] == tick.fish[0].command.speed
    assert tel.situation[1][-1] == SITUATION_CODES[tick.fish[1].situation]
    assert tel.act_speed[0][-1] == tick.speeds[0]
    assert not tel.t.flags.writeable  # views of the log's table, nobody writes to them
    box = np.array([t.truth[0].xy for t in log.ticks[: k + 1]])  # type: ignore[index]
    np.testing.assert_array_equal(snap.trails.box, box)
    fish1 = np.array([t.truth[2].xy for t in log.ticks[: k + 1]])  # type: ignore[index]
    np.testing.assert_array_equal(snap.trails.fish[1], fish1)


def _barrier(player: Replayer) -> Any:
    """The state the player publishes after every command submitted so far (a speed
    it already has is one more command, published when applied)."""
    seq = player.latest.seq
    player.submit(ReplaySpeed(player.latest.speed))
    return snapshot(player, lambda s: s.seq > seq, "the player to apply the commands queued")


def test_the_player_plays_steps_seeks_and_stops_at_the_end(log: ReplayLog) -> None:
    clock = HandClock()  # the player's wall clock: it moves only when this test moves it
    player = Replayer(Config.default(), log=log, live=False, clock=clock)
    player.start()
    try:
        assert player.latest.index == 0 and not player.latest.playing
        player.submit(ReplaySpeed(Speed.X10))
        player.submit(ReplayPlay())
        st = snapshot(player, lambda s: s.playing, "playing")
        assert st.index == 0 and _barrier(player).index == 0  # the clock has not moved
        # 0.2 s of the clock at 10x: 2 s of the log, and no further
        clock.advance(0.2)
        st = snapshot(player, lambda s: s.time_s >= 2.0 - 1e-9, "2 s of the log played")
        assert st.time_s == pytest.approx(2.0)
        assert st.playing and st.snapshot is not None and st.snapshot.state is RunState.RUNNING
        assert _barrier(player).index == st.index
        clock.advance(1.0)  # 10 s more: past the end, which stops it
        st = snapshot(player, lambda s: not s.playing, "the end of the log")
        assert st.index == len(log.ticks) - 1
        assert st.snapshot is not None and st.snapshot.state is RunState.TIMEOUT  # its result
        player.submit(ReplaySeek(3.05))
        st = snapshot(player, lambda s: s.index == 30, "tick 30")
        assert st.time_s == pytest.approx(3.0)
        player.submit(ReplayStep(-1))
        snapshot(player, lambda s: s.index == 29, "tick 29")
        player.submit(ReplayStep(-100))
        snapshot(player, lambda s: s.index == 0, "tick 0")
        player.submit(ReplaySpeed(Speed.MAX))  # not a replay speed
        st = snapshot(player, lambda s: "refused" in s.note, "max refused")
        assert st.speed is Speed.X10
        player.submit(ReplayLeave())  # a replay-only console has no live run
        st = snapshot(player, lambda s: "no live run" in s.note, "no live run to go back to")
        assert st.showing
        player.submit(ReplayPause())
    finally:
        player.close()


# ------------------------------------------------------------------------ browser


def open_page(browser: Any, url: str, contexts: list[Any]) -> Callable[[], Any]:
    def opener() -> Any:
        ctx = new_context(browser)
        contexts.append(ctx)
        page = ctx.new_page()
        page.goto(url)
        wait_js(page, SCENE_READY_JS, "the fish, the water and the box in its scene")
        return page

    return opener


@pytest.fixture(scope="module")
def contexts() -> Iterator[list[Any]]:
    opened: list[Any] = []
    yield opened
    for ctx in opened:
        ctx.close()


@pytest.fixture(scope="module")
def replaying(log: ReplayLog) -> Iterator[Console]:
    """``boxfish console --replay``: a console that only replays."""
    c = make_console(replay=log)
    yield c
    c.close()


@pytest.fixture(scope="module")
def replay_page(replaying: Console, browser: Any, contexts: list[Any]) -> tuple[Any, Any]:
    page, client = new_client(replaying, open_page(browser, replaying.url, contexts))
    wait_shown_locator(page, page.get_by_role("button", name="Play", exact=True), "Play")
    return page, client


@pytest.fixture
def paused(replaying: Console) -> Console:
    replaying.replay.replayer.submit(ReplayPause())
    replaying.replay.replayer.submit(ReplaySpeed(Speed.X1))
    snapshot(
        replaying.replay.replayer,
        lambda s: not s.playing and s.speed is Speed.X1,
        "the replay paused at 1x",
    )
    return replaying


def click(page: Any, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def slider_input(page: Any, replaying: Console, client: Any) -> Any:
    """The number box beside the replay's time slider in this browser."""
    op = replaying.replay.operator(client.client_id)
    assert op is not None
    uuid = op.slider._impl.uuid  # noqa: SLF001
    return page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input:not([type=hidden])")


def box_in_page(page: Any) -> tuple[float, float]:
    x, y, _z = page.evaluate(BOX_JS)
    return (x, y)


@pytest.mark.browser
def test_the_replay_console_has_no_live_controls_and_reports_the_check(
    replay_page: tuple[Any, Any], paused: Console, log: ReplayLog
) -> None:
    page, _client = replay_page
    assert page.get_by_role("button", name="Start", exact=True).count() == 0
    assert page.get_by_role("button", name="Back to live", exact=True).count() == 0
    n = len(log.ticks)
    wait_text(page, f"recomputed decisions match the log at all {n} ticks")
    wait_text(page, "Logged result: no success at 8.0 s")


@pytest.mark.browser
def test_scrubbing_shows_the_logged_box_pose_at_that_time(
    replay_page: tuple[Any, Any], paused: Console, log: ReplayLog
) -> None:
    page, client = replay_page
    player = paused.replay.replayer
    for t, k in ((5.3, 53), (1.2, 12)):
        box = slider_input(page, paused, client)
        box.fill(str(t))
        box.press("Enter")
        st = snapshot(player, lambda s, k=k: s.index == k, f"the replay at tick {k} ({t} s)")
        assert st.time_s == pytest.approx(t)

        def typed(box=box) -> float | None:
            try:
                return float(box.input_value())
            except ValueError:
                return None

        # the next scrub is typed once the page's box shows the server's time (typing
        # into a field the server is rewriting would mix the two)
        wait_until(
            lambda t=t, typed=typed: typed() is not None and abs(typed() - t) < 1e-6,
            f"the page's time box showing {t} s",
            seen=typed,
        )
        logged = log.ticks[k].truth[0]  # type: ignore[index]
        wait_until(
            lambda logged=logged: math.dist(box_in_page(page), logged.xy) < 2e-3,
            f"the page's box where the log has it at tick {k}, {logged.xy}",
            seen=lambda: box_in_page(page),
        )
        # the fish's labels carry the recomputed decision, equal to the logged one
        for i, f in enumerate(log.ticks[k].fish):
            want = f"Fish {i} · {f.role.value} · {f.situation.value}"
            wait_until(
                lambda i=i, want=want: page.evaluate(LABEL_JS, S.LABELS[i]) == want,
                f"label {want!r}",
                seen=lambda i=i: page.evaluate(LABEL_JS, S.LABELS[i]),
            )
        wait_text(page, f"tick {k + 1}/{len(log.ticks)}")


@pytest.mark.browser
def test_play_advances_time_and_pause_holds_it(
    replay_page: tuple[Any, Any], paused: Console
) -> None:
    page, _client = replay_page
    player = paused.replay.replayer
    player.submit(ReplaySeek(0.0))
    snapshot(player, lambda s: s.index == 0, "tick 0")
    log0 = player.latest.snapshot
    assert log0 is not None and log0.box_pose is not None
    wait_until(
        lambda: math.dist(box_in_page(page), log0.box_pose.xy) < 2e-3,  # type: ignore[union-attr]
        "the page's box at tick 0",
        seen=lambda: box_in_page(page),
    )
    box0 = box_in_page(page)
    click(page, "Play")
    st = snapshot(player, lambda s: s.playing and s.time_s >= 1.0, "1 s of the replay played")
    wait_text(page, "RUNNING")
    wait_until(
        lambda: math.dist(box_in_page(page), box0) > 1e-3,
        "the page's box moving",
        seen=lambda: box_in_page(page),
    )
    click(page, "Pause replay")
    st = snapshot(player, lambda s: not s.playing, "the replay paused")
    assert _barrier(player).index == st.index  # a later command applied, no tick further
    wait_text(page, "PAUSED")
    # one tick forward and back, from the page
    click(page, "Forward one tick")
    snapshot(player, lambda s: s.index == st.index + 1, f"tick {st.index + 1}")
    click(page, "Back one tick")
    click(page, "Back one tick")
    snapshot(player, lambda s: s.index == st.index - 1, f"tick {st.index - 1}")
    # the speed from the page's own dropdown
    op = paused.replay.operator(_client.client_id)
    assert op is not None
    page.locator(f"[id='{op.speed._impl.uuid}']").click()  # noqa: SLF001
    page.get_by_role("option", name="10x").click()
    snapshot(player, lambda s: s.speed is Speed.X10, "10x, picked in the page")


@pytest.mark.browser
def test_visitors_watch_the_replay_without_its_controls(
    log: ReplayLog, browser: Any, contexts: list[Any]
) -> None:
    c = make_console(host="127.0.0.2", passphrase="fish-42", replay=log)
    try:
        page, _client = new_client(c, open_page(browser, c.url, contexts))
        wait_text(page, "recomputed decisions match")
        wait_text(page, "Operator access")
        assert page.get_by_role("button", name="Play", exact=True).count() == 0
        assert page.get_by_role("button", name="Open replay", exact=True).count() == 0
    finally:
        c.close()


@pytest.fixture(scope="module")
def live() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


@pytest.mark.browser
def test_a_live_console_opens_a_crashed_log_and_goes_back_to_live(
    live: Console,
    truncated_path: Path,
    bad_path: Path,
    log: ReplayLog,
    browser: Any,
    contexts: list[Any],
) -> None:
    live.session.submit(Reset("paper", 0))
    snapshot(live.session, lambda s: s.state is RunState.READY and s.decision is not None, "READY")
    page, client = new_client(live, open_page(browser, live.url, contexts))
    # the client's replay controls are built on its connect callback, which a loaded
    # machine may not have run yet when the page is up (a CI clone: None)
    op = wait_until(lambda: live.replay.operator(client.client_id), "the page's replay controls")
    assert op is not None

    def path() -> Any:
        return op.path.value

    # viser's text input is not tied to its <label>; find it through the label's row
    field = page.locator("label:text-is('Log file')").locator("xpath=ancestor::div[2]")
    field = field.locator("input")
    # a malformed file: the message names the file and the line, in that browser
    field.fill(str(bad_path))
    wait_until(lambda: path() == str(bad_path), "the typed path on the server", seen=path)
    click(page, "Open replay")
    wait_text(page, f"cannot replay {bad_path}:3: not JSON")
    assert not live.replay.replayer.latest.showing
    assert page.get_by_role("button", name="Play", exact=True).is_hidden()
    # the crashed run's log replays up to its last complete line
    field.fill(str(truncated_path))
    wait_until(lambda: path() == str(truncated_path), "the typed path on the server", seen=path)
    click(page, "Open replay")
    st = snapshot(live.replay.replayer, lambda s: s.showing, "the crashed log shown")
    assert st.log is not None and len(st.log.ticks) == len(log.ticks) - 1
    wait_text(page, "is incomplete (the run stopped while writing it)")
    wait_text(page, "paper (replay)")
    slider = page.get_by_role("slider")  # its range follows the log opened
    top = f"{st.log.ticks[-1].time_s:g}"
    wait_until(
        lambda: slider.get_attribute("aria-valuemax") == top,
        f"the time slider's range up to {top} s",
        seen=lambda: slider.get_attribute("aria-valuemax"),
    )
    live.replay.replayer.submit(ReplaySeek(99.0))  # past the end: its last tick
    last = snapshot(
        live.replay.replayer, lambda s: s.index == len(log.ticks) - 2, "the log's last tick"
    )
    logged = last.log.ticks[-1].truth[0]  # type: ignore[union-attr, index]
    wait_until(
        lambda: math.dist(box_in_page(page), logged.xy) < 2e-3,
        f"the page's box at the last logged pose {logged.xy}",
        seen=lambda: box_in_page(page),
    )
    # while the replay shows, the live run's commands are held
    click(page, "Start")
    wait_text(page, "A replay is showing", "the notice that the Start is held")
    held = live.session.flush()  # (had the Start been let through, it would be applied)
    assert held.state is RunState.READY, summary(held)
    # back to live: the live scene and controls again
    click(page, "Back to live")
    snapshot(live.replay.replayer, lambda s: not s.showing, "the live run shown again")
    box0 = live.session.latest.box_pose
    assert box0 is not None
    wait_until(
        lambda: math.dist(box_in_page(page), box0.xy) < 2e-3,
        f"the page's box at the live box {box0.xy}",
        seen=lambda: box_in_page(page),
    )
    wait_text(page, "paper (seed 0)")
    assert page.get_by_role("button", name="Play", exact=True).is_hidden()
    click(page, "Start")
    snapshot(live.session, lambda s: s.running, "the live run started")
    live.session.submit(Reset("paper", 0))
