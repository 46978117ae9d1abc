"""A scene a visitor can read (issue 21, section 4; 5.9), in a real browser.

Headless Debian Chromium driven by Playwright against real consoles: one on loopback
(every browser an operator) and one on 127.0.0.2 with a passphrase (every browser a
visitor until it unlocks). The legend, the visitor's layers, the locked top view, the
exports and the keyboard shortcuts are checked in the page and on the server; every wait
is for a state the console or the page publishes (conftest.py).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import (
    caught_up,
    make_console,
    new_client,
    opener,
    sent_through,
    snapshot,
    summary,
    unlock,
    wait_shown_locator,
    wait_text,
    wait_until,
    world_to_page,
)

from console import scene as S
from console.app import Console
from console.commands import Pause, Reset, SetSpeed, Start
from console.export import CSV_COLUMNS, export_name
from console.snapshot import RunState, Speed
from core.scenarios import paper
from trials.palette import css_hex, legend_entries

pytestmark = pytest.mark.browser

PASSPHRASE = "fish-21"
VISIBLE_JS = "(n) => window.__viserSceneTree.getState()[n]?.effectiveVisibility"
SWATCHES_JS = """() => Array.from(document.querySelectorAll('.bf-legend .bf-swatch'))
    .filter((e) => e.offsetParent !== null).map((e) => e.dataset.colour)"""


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def loopback() -> Iterator[Console]:
    """A console on loopback: every browser is an operator."""
    c = make_console()
    yield c
    c.close()


@pytest.fixture(scope="module")
def shared() -> Iterator[Console]:
    """A console beyond loopback (127.0.0.2): browsers are visitors until they unlock."""
    c = make_console(host="127.0.0.2", passphrase=PASSPHRASE)
    yield c
    c.close()


def fresh(console: Console) -> Console:
    """``console`` reset to the paper scenario at 1x, ready."""
    console.session.submit(SetSpeed(Speed.X1))
    console.session.submit(Reset("paper", 0))
    snapshot(
        console.session,
        lambda s: s.state is RunState.READY and s.time_s == 0.0 and s.goal == paper().goal,
        "the paper scenario reset and ready at 1x",
    )
    return console


def checkbox(page: Any, name: str) -> Any:
    return page.get_by_role("checkbox", name=name, exact=True)


def tilt_deg(client: Any) -> float:
    """How far the camera looks away from straight down [deg]."""
    d = np.asarray(client.camera.position) - np.asarray(client.camera.look_at)
    return math.degrees(math.atan2(math.hypot(d[0], d[1]), d[2]))


def distance(client: Any) -> float:
    """How far the camera is from the point it looks at [m]."""
    return float(np.linalg.norm(np.asarray(client.camera.position) - client.camera.look_at))


def orbit(page: Any, client: Any) -> None:
    """Press on the empty water and drag across it: viser's orbit controls turn the
    camera (no node there takes the drag)."""
    start = world_to_page(page, client, 2.9, 1.9)
    end = world_to_page(page, client, 2.3, 1.5)
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=12)
    page.mouse.up()


def passphrase_field(console: Console, client: Any) -> Any:
    view = console.panel.view_of(client.client_id)
    assert view is not None and view.access is not None, "not a visitor's page"
    return view.access.passphrase


# ------------------------------------------------------------------------------- tests


def test_a_visitor_sees_the_legend_and_the_geometry_by_default(
    shared: Console, browser: Any, own_pages: list[Any]
) -> None:
    page, client = new_client(shared, opener(browser, shared.url, own_pages))
    wait_text(page, "Operator access")  # a visitor
    legend = page.locator(".bf-legend")
    wait_shown_locator(page, legend, "the legend")
    for e in legend_entries():
        wait_shown_locator(page, legend.get_by_text(e.label, exact=True).first, e.label)
    # a swatch for every colour of every entry, in the palette's colours
    shown = page.evaluate(SWATCHES_JS)
    assert shown == [css_hex(rgb) for e in legend_entries() for rgb in e.colours]
    # the geometry is on: the checkboxes say so, and the scene shows the nodes
    for name in ("Circles", "Regions", "Paths", "Trails", "Labels", "Legend", "Lock top view"):
        assert checkbox(page, name).is_checked(), name
    assert shared.scene.hidden_nodes(client.client_id) == frozenset()
    caught_up(shared, page)
    for node in (
        S.side_node(S.Role.LEFT, "forbidden") + "/0",
        S.side_node(S.Role.RIGHT, "region"),
        S.comfortable_node(0),
        S.path_node(1),
    ):
        assert page.evaluate(VISIBLE_JS, node) is True, node
    # the toggle hides the legend in this browser, and shows it again
    checkbox(page, "Legend").uncheck()
    wait_shown_locator(page, legend, "the legend hidden", state="hidden")
    checkbox(page, "Legend").check()
    wait_shown_locator(page, legend, "the legend shown again")


def test_unlocking_keeps_what_the_browser_chose(
    shared: Console, browser: Any, own_pages: list[Any]
) -> None:
    page, client = new_client(shared, opener(browser, shared.url, own_pages))
    cid = client.client_id
    checkbox(page, "Trails").uncheck()
    checkbox(page, "Legend").uncheck()
    wait_until(
        lambda: set(S.LAYERS["trails"]) <= shared.scene.hidden_nodes(cid),
        "the trails hidden for this browser",
        seen=lambda: shared.scene.hidden_nodes(cid),
    )
    wait_shown_locator(page, page.locator(".bf-legend"), "the legend hidden", state="hidden")
    unlock(page, shared, client, PASSPHRASE)
    # an operator now, with the choices this browser made as a visitor
    assert shared.scene.hidden_nodes(cid) == frozenset(S.LAYERS["trails"])
    view = shared.panel.view_of(cid)
    assert view is not None
    assert view.layers == {k: k != "trails" for k in S.LAYERS}
    assert not checkbox(page, "Trails").is_checked()
    assert checkbox(page, "Circles").is_checked() and checkbox(page, "Regions").is_checked()
    assert not checkbox(page, "Legend").is_checked()
    assert page.locator(".bf-legend").is_hidden()
    # and the operator's keys came with the controls
    page.evaluate("() => document.activeElement?.blur()")
    page.keyboard.press("p")
    snapshot(shared.session, lambda s: s.state is RunState.RUNNING, "RUNNING after P")
    page.keyboard.press("Escape")
    snapshot(shared.session, lambda s: s.state is RunState.STOPPED, "STOPPED after Esc")


def test_the_locked_top_view_stays_overhead_after_a_drag(
    shared: Console, browser: Any, own_pages: list[Any]
) -> None:
    page, client = new_client(shared, opener(browser, shared.url, own_pages))
    cid = client.client_id
    field = passphrase_field(shared, client)
    assert shared.scene.top_view_locked(cid) and checkbox(page, "Lock top view").is_checked()
    assert tilt_deg(client) < 0.1
    # unlocked, the same drag tilts the tank into perspective (the drag is not vacuous)
    checkbox(page, "Lock top view").uncheck()
    wait_until(lambda: not shared.scene.top_view_locked(cid), "the lock off on the server")
    orbit(page, client)
    wait_until(lambda: tilt_deg(client) > 3.0, "the camera tilted by the drag",
               seen=lambda: tilt_deg(client))  # fmt: skip
    # locking levels it at once
    checkbox(page, "Lock top view").check()
    wait_until(lambda: tilt_deg(client) < 0.3, "the camera levelled by the lock",
               seen=lambda: tilt_deg(client))  # fmt: skip
    # locked, a drag is undone: the server levels the camera it tilted ...
    levelled = shared.scene.levelled(cid)
    orbit(page, client)
    wait_until(lambda: shared.scene.levelled(cid) > levelled, "the lock to level a tilt",
               seen=lambda: (shared.scene.levelled(cid), tilt_deg(client)))  # fmt: skip
    # ... and once the server has handled everything the page sent, it stays overhead,
    # with +y up the screen and the tank's centre still in view
    sent_through(page, field)
    wait_until(lambda: tilt_deg(client) < 0.3, "the camera overhead after the drag",
               seen=lambda: tilt_deg(client))  # fmt: skip
    assert np.allclose(client.camera.up_direction, (0.0, 1.0, 0.0), atol=1e-3)
    look = np.asarray(client.camera.look_at)
    assert 0.0 < look[0] < 3.2 and 0.0 < look[1] < 2.2, look
    # the Top view button still refits it exactly
    page.get_by_role("button", name="Top view", exact=True).click()
    wait_until(lambda: abs(client.camera.look_at[0] - 1.6) < 1e-3, "the refitted top view",
               seen=lambda: tuple(client.camera.look_at))  # fmt: skip
    # zooming is not undone: the camera comes closer, straight down
    fitted = distance(client)
    levelled = shared.scene.levelled(cid)
    page.mouse.move(*world_to_page(page, client, 1.6, 1.1))
    page.mouse.wheel(0, -400)
    wait_until(lambda: distance(client) < 0.9 * fitted, "the camera zoomed in",
               seen=lambda: (distance(client), fitted))  # fmt: skip
    sent_through(page, field)
    assert tilt_deg(client) < 0.3 and shared.scene.levelled(cid) == levelled


def test_exports_download_the_top_view_and_the_plots(
    loopback: Console, browser: Any, own_pages: list[Any]
) -> None:
    console = fresh(loopback)
    page, _client = new_client(console, opener(browser, console.url, own_pages))
    console.session.submit(SetSpeed(Speed.MAX))
    console.session.submit(Start())
    snapshot(console.session, lambda s: len(s.telemetry) >= 40, "40 ticks of telemetry")
    console.session.submit(Pause())
    snap = snapshot(console.session, lambda s: s.state is RunState.PAUSED, "PAUSED")
    snap = console.session.flush()
    assert snap.state is RunState.PAUSED, summary(snap)

    def download(button: str) -> tuple[str, bytes]:
        with page.expect_download() as info:
            page.get_by_role("button", name=button, exact=True).click()
        d = info.value
        path = d.path()
        with open(path, "rb") as f:
            return d.suggested_filename, f.read()

    name, data = download("Top view PNG")
    assert name == export_name(snap, "top", "png")
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    name, data = download("Plots PNG")
    assert name == export_name(snap, "plots", "png")
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    name, data = download("Plots CSV")
    assert name == export_name(snap, "plots", "csv")
    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) - 1 == len(snap.telemetry)
    t = [float(r[0]) for r in rows[1:]]
    assert t == sorted(t) and t[-1] == pytest.approx(float(snap.telemetry.t[-1]), abs=1e-3)
    assert {r[7] for r in rows[1:]} <= {"SYN", "NSYN", "NFAD", "FP", "NFP", ""}


def test_keys_pause_resume_step_and_stop(
    loopback: Console, shared: Console, browser: Any, own_pages: list[Any]
) -> None:
    console = fresh(loopback)
    page, _client = new_client(console, opener(browser, console.url, own_pages))
    wait_shown_locator(page, page.get_by_role("button", name="STOP ALL FISH"), "STOP")
    # STOP stays the first button of the panel
    first = page.locator(".mantine-Button-root:visible").first.inner_text()
    assert "STOP ALL FISH" in first, first

    def press(key: str) -> None:
        page.evaluate("() => document.activeElement?.blur()")  # no field has the focus
        page.keyboard.press(key)

    press("p")
    snapshot(console.session, lambda s: s.state is RunState.RUNNING, "RUNNING after P")
    press("p")
    paused = snapshot(console.session, lambda s: s.state is RunState.PAUSED, "PAUSED after P")
    paused = console.session.flush()
    press("n")
    stepped = snapshot(
        console.session,
        lambda s: s.ticks > paused.ticks and s.state is RunState.PAUSED,
        "one step after N",
    )
    assert stepped.ticks == paused.ticks + 1, summary(stepped)
    press("p")
    snapshot(console.session, lambda s: s.state is RunState.RUNNING, "RUNNING after P again")
    press("Escape")
    snap = snapshot(console.session, lambda s: s.state is RunState.STOPPED, "STOPPED after Esc")
    assert all(c.speed == 0.0 for c in snap.commands)

    # a visitor's keys do nothing: its browser has no commands to trigger
    vpage, vclient = new_client(shared, opener(browser, shared.url, own_pages))
    before = shared.session.flush()
    vpage.evaluate("() => document.activeElement?.blur()")
    vpage.keyboard.press("p")
    vpage.keyboard.press("n")
    sent_through(vpage, passphrase_field(shared, vclient))
    after = shared.session.flush()
    assert after.state is before.state and after.ticks == before.ticks, summary(after)
