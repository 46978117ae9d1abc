"""What a new user hit (issue 21, section 5), in a real browser: every page gets its
controls however the pages' connections interleave (1), the passphrase is typed into a
masked field (2), and the header stops its clock at the success (4).

Every wait is for a state the console or the page publishes (conftest); nothing here
waits for time.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import (
    GUARD_S,
    caught_up,
    make_console,
    new_context,
    page_seen,
    snapshot,
    summary,
    unlock,
    wait_js,
    wait_shown_locator,
    wait_text,
    wait_until,
)

from console.app import Console
from console.commands import Reset, SetSpeed, Start
from console.snapshot import RunState, Speed

pytestmark = pytest.mark.browser

PASSPHRASE = "tank-7"
ROUNDS = 2

MASKED_JS = """() => Array.from(document.querySelectorAll('input')).map((i) => {
    const label = i.closest('div[style*="flex-grow"]')?.previousElementSibling
        ?.querySelector('label')?.textContent ?? '';
    return [label, getComputedStyle(i).getPropertyValue('-webkit-text-security'), i.type];
})"""
"""Each input of the page: its row's label, how its characters are shown (``disc``:
masked; ``none``: as typed) and its type."""


@pytest.fixture(scope="module")
def lab() -> Iterator[Console]:
    """A console bound to 0.0.0.0, as in the lab: every page starts as a visitor."""
    c = make_console(host="0.0.0.0", passphrase=PASSPHRASE)
    yield c
    c.close()


@pytest.fixture
def contexts(browser: Any) -> Iterator[list[Any]]:
    """Browser contexts a test opens, closed after it."""
    opened: list[Any] = []
    yield opened
    for ctx in opened:
        ctx.close()


def blank_page(browser: Any, contexts: list[Any]) -> Any:
    ctx = new_context(browser)
    contexts.append(ctx)
    return ctx.new_page()


def go(page: Any, url: str) -> None:
    """Start loading ``url`` without waiting for it: pages told one after the other
    load and connect at the same moment."""
    page.evaluate("(url) => { window.location.href = url; }", url)


def wait_folders(page: Any, *names: str) -> None:
    for name in names:
        wait_text(page, name, f"the {name!r} folder", exact=True)


def client_typed(console: Console, page: Any, new: set[int], text: str) -> Any:
    """The server's client of ``page`` among the clients ``new``: the one whose
    passphrase field gets ``text`` when it is typed into this page."""
    page.get_by_text("Operator access", exact=True).first.click()  # open the folder
    row = page.locator("label:text-is('Passphrase')").locator("xpath=ancestor::div[2]")
    row.locator("input").fill(text)

    def typed() -> list[int]:
        views = [(cid, console.panel.view_of(cid)) for cid in new]
        return [c for c, v in views if v and v.access and v.access.passphrase.value == text]

    cid = wait_until(typed, f"a client's passphrase field to get {text!r}")[0]
    return console.server.get_clients()[cid]


def views_of(console: Console, before: set[int], n: int) -> list[int]:
    """The ids of ``n`` clients that connected since ``before`` once the console has
    registered a view for each: their connect callbacks are under way (each builds its
    folders next, in the Run tab)."""
    clients = sorted(set(console.server.get_clients()) - before)
    ready = [cid for cid in clients if console.panel.view_of(cid) is not None]
    return ready if len(ready) == n else []


def test_pages_opened_at_the_same_moment_each_get_their_folders(
    lab: Console, browser: Any, contexts: list[Any]
) -> None:
    """A visitor page opened at the same moment as an operator page on a console bound
    to 0.0.0.0 once had no Operator access and no View folder until reloaded (two
    connect callbacks in the Run tab at once, which viser refuses). Each round makes
    that moment certain: the Run tab is held while two pages connect, then let go with
    both callbacks waiting for it; then again while one page unlocks and a third
    connects. Every page gets its folders, the operator its controls, and the
    passphrase field is masked, only it."""
    for r in range(ROUNDS):
        one_round(lab, browser, contexts, r)


def one_round(lab: Console, browser: Any, contexts: list[Any], r: int) -> None:
    """Round ``r`` of the test above."""
    url = f"http://127.0.0.1:{lab.port}/"
    tab = lab.panel._tab_lock  # noqa: SLF001 (the Run tab's turn: held to line pages up)
    before = set(lab.server.get_clients())
    visitor, operator, late = (blank_page(browser, contexts) for _ in range(3))
    with tab:
        go(visitor, url)
        go(operator, url)
        new = wait_until(
            lambda: views_of(lab, before, 2),
            f"round {r}: both pages connected, waiting for the Run tab",
            seen=lambda: sorted(lab.server.get_clients()),
        )
    for page in (visitor, operator):
        wait_folders(page, "Operator access", "View (this browser only)")
        inputs = page.evaluate(MASKED_JS)  # what is typed shows as discs, only there
        masked = [i for i in inputs if i[1] == "disc"]
        assert [m[0] for m in masked] == ["Passphrase"], inputs
    client = client_typed(lab, operator, set(new), PASSPHRASE)
    before = set(lab.server.get_clients())
    with tab:
        operator.get_by_role("button", name="Unlock controls", exact=True).click()
        go(late, url)
        wait_until(
            lambda: lab.panel.access.is_operator(client.client_id) and views_of(lab, before, 1),
            f"round {r}: the unlock granted and a third page connected, both waiting",
            seen=lambda: page_seen(operator),
        )
    wait_folders(late, "Operator access", "View (this browser only)")
    wait_folders(operator, "Run control", "View (this browser only)")
    wait_shown_locator(
        operator,
        operator.get_by_text("Operator access", exact=True),
        "the operator's access folder gone",
        state="detached",
    )
    assert visitor.get_by_role("button", name="Start", exact=True).count() == 0
    wait_folders(visitor, "Operator access", "View (this browser only)")
    for page in (visitor, operator, late):
        page.context.close()
        contexts.remove(page.context)


def test_the_passphrase_is_masked_and_unlocks_as_typed(
    lab: Console, browser: Any, contexts: list[Any]
) -> None:
    """The field shows discs, yet the page's input holds what was typed and the server
    gets it: the right passphrase unlocks, as before."""
    before = set(lab.server.get_clients())
    page = blank_page(browser, contexts)
    page.goto(f"http://127.0.0.1:{lab.port}/")
    wait_folders(page, "Operator access")
    new = wait_until(lambda: set(lab.server.get_clients()) - before, "the page's client")
    client = client_typed(lab, page, set(new), "not-it")
    field = page.locator("label:text-is('Passphrase')").locator("xpath=ancestor::div[2]")
    field = field.locator("input")
    assert field.input_value() == "not-it"
    security = "(i) => getComputedStyle(i).getPropertyValue('-webkit-text-security')"
    assert field.evaluate(security) == "disc"
    unlock(page, lab, client, "not-it", granted=False)
    wait_text(page, "Wrong passphrase")
    unlock(page, lab, client, PASSPHRASE)
    assert lab.panel.access.is_operator(client.client_id)


AT_REST = "fish at rest|stopped coasting"
"""What the session adds to its message when the fish have stopped gliding."""
HEADER_JS = r"""() => {
  const t = document.body.innerText;
  const m = t.match(/SUCCESS\s+([0-9.]+) s/);
  return m && /fish at rest|stopped coasting/.test(t) ? m[1] : null;
}"""
"""The header's time once the status says the fish are at rest after a success."""


def test_the_header_shows_the_success_time_after_the_fish_come_to_rest(
    browser: Any, contexts: list[Any]
) -> None:
    """`SUCCESS 39.4 s` while the goal was reached at 37.2 s: the fish glide on after a
    success and the world's clock with them; the header stays at the success."""
    console = make_console()
    try:
        page = blank_page(browser, contexts)
        page.goto(console.url)
        wait_text(page, "READY")
        console.session.submit(SetSpeed(Speed.MAX))
        console.session.submit(Reset("paper", 0))
        console.session.submit(Start())
        done = snapshot(
            console.session,
            lambda s: (
                s.state in (RunState.TIMEOUT, RunState.ERROR)
                or (s.state is RunState.SUCCESS and re.search(AT_REST, s.message) is not None)
            ),
            "the paper scenario's success and the fish at rest",
        )
        assert done.state is RunState.SUCCESS and done.success_time_s is not None, summary(done)
        # the world's clock ran on while the fish glided (else this test proves nothing)
        assert done.time_s >= done.success_time_s + 0.1, summary(done)
        caught_up(console, page)
        shown = wait_js(page, HEADER_JS, "the header after the success, fish at rest")
        assert shown == f"{done.success_time_s:.1f}", (shown, summary(done), page_seen(page))
        status = page.evaluate("() => document.body.innerText")
        assert re.search(rf"yes, at {re.escape(shown)} s", status), status
        assert console.session.flush(GUARD_S).time_s == done.time_s  # at rest: no more
    finally:
        console.close()
