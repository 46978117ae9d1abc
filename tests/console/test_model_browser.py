"""The Model folder in a real browser: an operator excites a fish, sees the plan's
progress, STOP (the folder's, and STOP ALL FISH) stops it; a visitor has no Model folder.

Headless Chromium against a real console on the simulator; every wait is for a state
the console publishes (the session's snapshots) or for the page's DOM.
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
    wait_js,
    wait_shown_locator,
)

from console.app import Console
from console.commands import Excite, Reset, SetSpeed
from console.snapshot import RunState, Speed
from trials.log import read_log

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


def _open(console: Console, browser: Any) -> tuple[Any, Any]:
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})

    def open_page() -> Any:
        page = ctx.new_page()
        page.goto(console.url)
        wait_js(page, SCENE_READY_JS, "the fish, the water and the box in its scene")
        return page

    return new_client(console, open_page)


def _model_folder(page: Any) -> None:
    page.get_by_role("tab", name="Run").click()
    excite = page.get_by_role("button", name="Excite", exact=True)
    if not excite.is_visible():
        page.get_by_text("Model", exact=True).first.click()  # it starts collapsed
    wait_shown_locator(page, excite, "the Model folder's Excite button")


def _text(page: Any, text: str, what: str) -> None:
    wait_js(page, "(t) => document.body.innerText.includes(t)", what, text)


def test_an_operator_excites_a_fish_sees_progress_and_stop_stops_it(
    console: Console, browser: Any
) -> None:
    s = console.session
    s.submit(Reset("paper", 0))
    s.submit(SetSpeed(Speed.X10))
    snapshot(s, lambda x: x.state is RunState.READY and x.time_s == 0.0, "the paper reset")
    page, client = _open(console, browser)
    _model_folder(page)
    w = console.panel.model.widgets(client.client_id)
    assert w is not None and w.fit.disabled  # nothing to fit yet
    page.get_by_role("button", name="Excite", exact=True).click()
    snap = snapshot(
        s,
        lambda x: x.excitation is not None and x.excitation.progress.steps_done >= 2,
        "two steps of the excitation done",
    )
    assert snap.state is RunState.RUNNING and snap.excitation.progress.fish == 0
    assert snap.decision.fish[0].behaviour.startswith("excite: ")
    assert snap.decision.fish[1].behaviour == "excite: held stopped"
    assert snap.recording is not None and "excite-fish0" in snap.recording.path
    # the page shows the progress the session publishes
    _text(page, "Excitation of fish 0", "the folder's progress line")
    _text(page, "/84 (", "the step count in the folder")
    wait_js(
        page,
        "() => /Fish 0 · EXCITE/.test(JSON.stringify(window.__viserSceneTree.getState()))",
        "fish 0's label saying EXCITE",
    )
    # the folder's STOP ends it: the fish are told to stop, the run is recorded whole
    page.get_by_role("button", name="STOP", exact=True).click()
    snap = snapshot(
        s,
        lambda x: x.excitation is not None and x.excitation.over,
        "the excitation ended by STOP",
    )
    assert snap.excitation.outcome == "stopped" and snap.state is RunState.STOPPED
    assert all(c.speed == 0.0 for c in snap.commands)
    _text(page, "stopped", "the folder saying it stopped")
    log = snap.excitation.log
    assert log is not None
    got = read_log(log)  # whole once the end is published
    assert got.result is not None and got.scenario.name == "excite-fish0"
    # STOP ALL FISH ends an excitation too (fish 1 this time)
    s.submit(Excite(1, hold_scale=0.5), console.panel.origin(client.client_id))
    snapshot(
        s,
        lambda x: (
            x.excitation is not None
            and x.excitation.progress.fish == 1
            and x.excitation.progress.steps_done >= 1
        ),
        "the excitation of fish 1 under way",
    )
    page.get_by_role("button", name="STOP ALL FISH", exact=True).click()
    snap = snapshot(
        s,
        lambda x: x.excitation is not None and x.excitation.over,
        "the excitation of fish 1 ended by STOP ALL FISH",
    )
    assert snap.excitation.outcome == "stopped"
    assert all(c.speed == 0.0 for c in snap.commands)
    page.context.close()


def test_a_visitor_has_no_model_folder_and_excite_is_refused(browser: Any) -> None:
    c = make_console(host="127.0.0.2", passphrase="fish-42")  # beyond loopback: visitors
    try:
        ctx = new_context(browser)

        def open_page() -> Any:
            page = ctx.new_page()
            page.goto(c.url)
            wait_js(page, SCENE_READY_JS, "the scene")
            return page

        page, client = new_client(c, open_page)
        page.get_by_role("tab", name="Run").click()
        wait_shown_locator(page, page.get_by_text("Operator access").first, "the access folder")
        assert page.get_by_role("button", name="Excite", exact=True).count() == 0
        assert c.panel.model.widgets(client.client_id) is None
        assert not c.panel.submit(client.client_id, Excite(0), client=client)
        assert c.session.flush(60).excitation is None
        page.context.close()
    finally:
        c.close()


def test_fit_after_an_excitation_overlays_recorded_and_simulated_paths(
    console: Console, browser: Any
) -> None:
    from console.model_view import OVERLAY

    s = console.session
    s.submit(Reset("paper", 0))
    s.submit(SetSpeed(Speed.MAX))
    snapshot(s, lambda x: x.state is RunState.READY and x.time_s == 0.0, "the paper reset")
    page, client = _open(console, browser)
    _model_folder(page)
    w = console.panel.model.widgets(client.client_id)
    assert w is not None
    s.submit(Excite(0, seed=1, hold_scale=0.4), console.panel.origin(client.client_id))
    snapshot(
        s,
        lambda x: x.excitation is not None and x.excitation.outcome == "done",
        "the excitation done",
    )
    fit = page.get_by_role("button", name="Fit", exact=True)
    wait_js(page, "(b) => b && !b.disabled", "the Fit button enabled", fit.element_handle())
    done = console.panel.model.fits_done
    fit.click()
    wait_js(
        page,
        f"""() => {{ const r = window.__viserMutable.nodeRefFromName;
                  return !!(r['{OVERLAY}/recorded'] && r['{OVERLAY}/fitted']
                            && r['{OVERLAY}/start']); }}""",
        "the recorded, fitted and starting paths on the top view",
    )
    assert console.panel.model.fits_done == done + 1
    assert w.fit_text.startswith("**Fit of fish 0**"), w.fit_text
    _text(page, "Open-loop replay", "the validation's errors in the folder")
    page.context.close()
