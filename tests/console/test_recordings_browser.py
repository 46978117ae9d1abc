"""The Replay folder lists the console's recordings and plays them: a recorded run
(with an operator's goal change) appears in the list with its date, scenario, world,
outcome and duration; opening it replays it and re-checks every decision; the jump list
holds the operator's actions and the situation changes, and picking one seeks there;
the actions are marked on the time slider.

Headless Chromium against a real console on the simulator; waits on published state.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from conftest import (
    GUARD_S,
    SCENE_READY_JS,
    make_console,
    new_client,
    new_context,
    snapshot,
    wait_js,
    wait_shown_locator,
    wait_until,
)

from console.app import Console
from console.commands import Origin, Reset, SetGoal, SetSpeed, Start
from console.snapshot import RunState, Speed

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


def test_a_recorded_run_is_listed_opened_and_jumped_through(console: Console, browser: Any) -> None:
    s = console.session
    who = Origin(None, "operator 127.0.0.1")
    s.submit(Reset("paper", 0))
    s.submit(SetSpeed(Speed.MAX))
    s.submit(Start(), who)
    snapshot(s, lambda x: x.ticks >= 30, "thirty ticks")
    s.submit(SetGoal(3.0, 0.6), who)
    snapshot(s, lambda x: x.state in (RunState.SUCCESS, RunState.TIMEOUT), "the run's end")
    wait_until(
        lambda: (r := s.flush(GUARD_S).recording) is not None and r.closed,
        "the recording written out",
        seen=lambda: s.latest.recording,
    )
    recorded = s.latest.recording.path
    ctx = new_context(browser)

    def open_page() -> Any:
        page = ctx.new_page()
        page.set_viewport_size({"width": 1400, "height": 860})
        page.goto(console.url)
        wait_js(page, SCENE_READY_JS, "the scene")
        return page

    page, client = new_client(console, open_page)
    op = wait_until(lambda: console.replay.operator(client.client_id), "the replay widgets")
    want = "· paper · sim · "
    label = wait_until(
        lambda: next((o for o in op.recordings.options if want in o), None),
        "the recording in the Replay folder's list",
        seen=lambda: op.recordings.options,
    )
    assert label.endswith(" s") and op.listed[0].path == recorded
    page.get_by_role("tab", name="Run").click()
    wait_shown_locator(
        page, page.get_by_role("button", name="Open recording", exact=True), "Open recording"
    )
    page.get_by_text("Recording", exact=True).first.scroll_into_view_if_needed()
    page.get_by_role("button", name="Open recording", exact=True).click()
    st = snapshot(console.replay.replayer, lambda x: x.showing, "the recording replayed")
    assert st.log is not None and st.log.path == recorded and st.log.matches
    assert st.log.world == "sim"
    [goal] = [a for a in st.log.actions if a.what == "goal"]
    assert goal.who == "operator 127.0.0.1"
    # the timeline: the action marked on the slider, everything in the jump list
    wait_until(lambda: op.events == st.log.events, "the jump list of this replay")
    assert op.slider._marks is not None and len(op.slider._marks) == 1  # noqa: SLF001
    assert op.slider._marks[0].value == pytest.approx(goal.time_s)  # noqa: SLF001
    texts = list(op.jump.options)
    assert any("operator 127.0.0.1: goal" in t for t in texts)
    changes = [e for e in op.events if e.kind == "situation"]
    assert changes, "a paper run changes situation on its way to SYN"
    target = changes[len(changes) // 2]
    page.evaluate(
        """([uuid, v]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: v}})""",
        [op.jump._impl.uuid, target.text],  # noqa: SLF001
    )
    snapshot(
        console.replay.replayer,
        lambda x: abs(x.time_s - target.time_s) < 1e-9,
        f"the replay at {target.time_s} s ({target.text})",
    )
    wait_js(
        page,
        "() => document.body.innerText.includes('Replay of')",
        "the header naming the replay",
    )
    ctx.close()
