"""The Manual folder in a real browser: take a fish over, steer it by the sliders and by
keys, the dead-man's pings keep it going while the tab lives, closing the tab stops
it, and a visitor never gets the folder.

Headless Chromium against a real console on the simulator at 1x; every wait is for a
state the console publishes (the session's snapshots, the Manual controls' counters)
or for the page's DOM.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from conftest import (
    SCENE_READY_JS,
    make_console,
    new_client,
    new_context,
    snapshot,
    summary,
    wait_js,
    wait_shown_locator,
    wait_until,
)

from console import scene as S
from console.app import Console
from console.commands import Reset, SetSpeed, Start
from console.snapshot import RunState, Speed

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


def _open(console: Console, browser: Any, size: dict[str, int] | None = None) -> tuple[Any, Any]:
    ctx = new_context(browser) if size is None else browser.new_context(viewport=size)

    def open_page() -> Any:
        page = ctx.new_page()
        page.goto(console.url)
        wait_js(page, SCENE_READY_JS, "the fish, the water and the box in its scene")
        return page

    page, client = new_client(console, open_page)
    return page, client


def _manual_folder(page: Any) -> None:
    page.get_by_role("tab", name="Run").click()
    take = page.get_by_role("button", name="Take over", exact=True)
    if not take.is_visible():
        page.get_by_text("Manual", exact=True).first.click()  # it starts collapsed
    wait_shown_locator(page, take, "the Manual folder's Take over button")


def test_an_operator_steers_a_fish_by_hand_and_the_tab_closing_stops_it(
    console: Console, browser: Any
) -> None:
    s = console.session
    s.submit(Reset("paper", 0))
    s.submit(SetSpeed(Speed.X1))
    snapshot(s, lambda x: x.state is RunState.READY and x.time_s == 0.0, "the paper reset")
    page, client = _open(console, browser, {"width": 1400, "height": 860})
    cid = client.client_id
    _manual_folder(page)
    page.get_by_role("button", name="Take over", exact=True).click()
    snap = snapshot(s, lambda x: x.manual_of(0) is not None, "fish 0 taken over")
    assert snap.manual_of(0).owner == cid
    wait_js(
        page,
        "() => document.body.innerText.includes('You steer fish 0')",
        "the folder saying 'You steer fish 0'",
    )
    # a hand-steered fish follows no plan: its planned path is not drawn
    wait_js(
        page,
        f"() => window.__viserMutable.nodeRefFromName['{S.path_node(0)}']?.visible === false",
        "fish 0's planned path hidden",
    )
    # the slider, as an operator moves it: the page sends its new value
    w = console.manual.widgets(cid)
    assert w is not None
    page.evaluate(
        """([uuid]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: 9}})""",
        [w.speed._impl.uuid],  # noqa: SLF001
    )
    snapshot(s, lambda x: x.manual_of(0).speed_gear == 9, "speed gear 9 from the slider")
    # keys (viser's command-palette hotkeys): L turns right one gear, I one faster
    page.locator("canvas[data-engine]").click(position={"x": 200, "y": 200})
    page.keyboard.press("l")
    snapshot(s, lambda x: x.manual_of(0).direction_gear == 8, "direction gear 8 from L")
    page.keyboard.press("i")
    snapshot(s, lambda x: x.manual_of(0).speed_gear == 10, "speed gear 10 from I")
    s.submit(Start())
    snapshot(s, lambda x: x.time_s > 0.5, "the run going")
    # the label and the status say MANUAL
    wait_js(
        page,
        "() => document.body.innerText.includes('MANUAL')",
        "MANUAL in the status table",
    )
    # the tab lives: the console's pings are answered and keep the fish going well past
    # the 1 s dead-man, though no input comes (counted, not timed)
    start = console.manual.pings_answered
    wait_until(
        lambda: console.manual.pings_answered >= start + 12,
        "twelve pings answered by the page",
        seen=lambda: (console.manual.pings_answered, summary(s.latest)),
    )
    snap = s.latest
    assert snap.manual_of(0).stopped == "", snap.manual_of(0)
    assert snap.commands[0].speed > 0.1
    # the operator's browser goes: the fish is stopped and the console says why
    page.context.close()
    snap = snapshot(
        s,
        lambda x: x.manual_of(0) is not None and "disconnected" in x.manual_of(0).stopped,
        "fish 0 stopped because its operator's browser disconnected",
    )
    assert snap.manual_of(0).owner is None
    snap = snapshot(s, lambda x: x.commands[0].speed == 0.0, "stop commands to fish 0")
    assert "disconnected" in snap.message


def test_a_visitor_gets_no_manual_folder_and_its_commands_are_refused(browser: Any) -> None:
    c = make_console(host="127.0.0.2", passphrase="fish-42")  # beyond loopback: visitors
    try:
        page, client = _open(c, browser)
        page.get_by_role("tab", name="Run").click()
        wait_shown_locator(page, page.get_by_text("Operator access").first, "the access folder")
        assert page.get_by_role("button", name="Take over", exact=True).count() == 0
        assert c.manual.widgets(client.client_id) is None
        # a crafted command through the gate is refused server-side
        from console.commands import TakeOver

        assert not c.panel.submit(client.client_id, TakeOver(0), client=client)
        assert c.session.flush(60).manual == ()
        page.context.close()
    finally:
        c.close()
