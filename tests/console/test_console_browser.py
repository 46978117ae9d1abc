"""The console in a real browser: headless Debian Chromium driven by Playwright.

One browser per module; one loopback console shared by the operator tests (each
resets it) and one console on 127.0.0.2 (beyond loopback: passphrase) for visitors.
Every wait is for a state the console or the page publishes (conftest.py); how fast a
page appears is not measured here.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import (
    caught_up,
    drag,
    make_console,
    new_client,
    node_position,
    opener,
    sent_through,
    snapshot,
    summary,
    unlock,
    wait_js,
    wait_shown,
    wait_shown_locator,
    wait_text,
    wait_until,
    world_to_page,
)

from console import scene as S
from console.app import Console
from console.commands import Reset, SetSpeed, Start
from console.snapshot import RunState, Speed
from core.scenarios import paper

pytestmark = pytest.mark.browser

PASSPHRASE = "fish-42"


@pytest.fixture(scope="module")
def console() -> Iterator[Console]:
    c = make_console()
    yield c
    c.close()


@pytest.fixture
def fresh(console: Console) -> Console:
    """The shared console, reset to the paper scenario at 1x."""
    console.session.submit(SetSpeed(Speed.X1))
    console.session.submit(Reset("paper", 0))
    snapshot(
        console.session,
        lambda s: (
            s.state is RunState.READY
            and s.time_s == 0.0
            and s.decision is not None
            and s.goal == paper().goal
        ),
        "the paper scenario reset and ready at 1x",
    )
    return console


@pytest.fixture(scope="module")
def pages() -> Iterator[list[Any]]:
    """Browser contexts opened by this module's tests (closed at the end)."""
    opened: list[Any] = []
    yield opened
    for ctx in opened:
        ctx.close()


@pytest.fixture(scope="module")
def main_page(console: Console, browser: Any, pages: list[Any]) -> tuple[Any, Any]:
    """The operator page the loopback tests share, and the server's client of it."""
    return new_client(console, opener(browser, console.url, pages))


@pytest.fixture
def main(main_page: tuple[Any, Any], fresh: Console) -> tuple[Any, Any]:
    """The shared page, showing the freshly reset scenario."""
    caught_up(fresh, main_page[0])
    return main_page


def decode(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def screenshot(page: Any) -> np.ndarray:
    return decode(page.screenshot())


def pixel_near(img: np.ndarray, xy: tuple[float, float], radius: int = 3) -> np.ndarray:
    """The ``(2r+1)^2`` pixels around page point ``xy`` as an ``(N, 3)`` array."""
    x, y = round(xy[0]), round(xy[1])
    patch = img[max(0, y - radius) : y + radius + 1, max(0, x - radius) : x + radius + 1]
    return patch.reshape(-1, 3)


def is_water(p: np.ndarray) -> bool:
    r, g, b = (int(v) for v in p)
    return b > 170 and b > r + 25 and g > r + 10


def is_yellow(p: np.ndarray) -> bool:
    r, g, b = (int(v) for v in p)
    return r > 180 and g > 160 and b < 130 and abs(r - g) < 60


def is_orange(p: np.ndarray) -> bool:
    r, g, b = (int(v) for v in p)
    return r > 180 and 70 < g < 170 and b < 100 and r - g > 60


def body_point(pose: Any, back: float = 0.09) -> tuple[float, float]:
    """A point on a fish's body ``back`` metres behind its head [m]."""
    return (pose.x - back * math.cos(pose.heading), pose.y - back * math.sin(pose.heading))


def click_button(page: Any, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


# ------------------------------------------------------------------------------ tests


def test_page_renders_the_tank_and_both_fish(main: tuple[Any, Any], fresh: Console) -> None:
    page, client = main
    # the scene shows this snapshot: every pose and visibility in it is applied (the
    # run is at rest, so nothing newer is drawn)
    snap = caught_up(fresh, page)
    img = screenshot(page)
    # not blank: the canvas has many colours
    canvas = page.locator("canvas[data-engine]").bounding_box()
    assert canvas is not None
    region = img[
        int(canvas["y"]) : int(canvas["y"] + canvas["height"]),
        int(canvas["x"]) : int(canvas["x"] + canvas["width"]),
    ]
    assert len(np.unique(region.reshape(-1, 3), axis=0)) > 50
    # the fish are where the snapshot says, in their colours
    f0, f1 = snap.fish_poses
    assert f0 is not None and f1 is not None
    yellow = pixel_near(img, world_to_page(page, client, *body_point(f0), 0.04), 4)
    orange = pixel_near(img, world_to_page(page, client, *body_point(f1), 0.04), 4)
    assert any(is_yellow(p) for p in yellow), yellow
    assert any(is_orange(p) for p in orange), orange
    # and the two are told apart by hue (green/red ratio of their body pixels)
    gy = np.mean([p[1] / p[0] for p in yellow if is_yellow(p)])
    go = np.mean([p[1] / p[0] for p in orange if is_orange(p)])
    assert gy > 0.75 > 0.65 > go, (gy, go)
    # water inside the tank, plain background outside it
    outside = pixel_near(img, world_to_page(page, client, -0.08, 1.1), 2)
    assert not any(is_water(p) for p in outside)
    assert all(p.min() > 200 for p in outside)
    # the box (slate) covers its middle, beside the white arrow of the pushing heading
    box = snap.box_pose
    assert box is not None
    push = snap.decision.box.heading if snap.decision and snap.decision.box else box.heading
    px, py = box.x - 0.08 * math.sin(push), box.y + 0.08 * math.cos(push)
    centre = pixel_near(img, world_to_page(page, client, px, py, 0.03), 1)
    assert all(abs(int(p[0]) - 91) < 30 and int(p[2]) > int(p[0]) for p in centre), centre
    # the labels (drawn in WebGL) carry role and situation
    d = snap.decision
    assert d is not None
    for f in d.fish:
        text = page.evaluate(
            "(n) => window.__viserSceneTree.getState()[n].message.props.text", S.LABELS[f.index]
        )
        assert text == f"Fish {f.index} · {f.role.value} · {f.situation.value}"


def test_start_makes_time_advance_and_the_box_move(fresh: Console, main: tuple[Any, Any]) -> None:
    page, client = main
    box0 = fresh.session.latest.box_pose
    assert box0 is not None
    view = fresh.panel.view_of(client.client_id)
    assert view is not None and view.controls is not None
    # speed from the page's own dropdown, then Start
    page.locator(f"[id='{view.controls.speed._impl.uuid}']").click()  # noqa: SLF001
    page.get_by_role("option", name="max").click()
    snapshot(fresh.session, lambda s: s.speed is Speed.MAX, "speed max, picked in the page")
    click_button(page, "Start")
    snap = snapshot(
        fresh.session,
        lambda s: (
            s.time_s > 20.0
            and s.box_pose is not None
            and math.hypot(s.box_pose.x - box0.x, s.box_pose.y - box0.y) > 0.05
        ),
        "20 s of the run and the box 5 cm from where it was",
    )
    assert snap.state in (RunState.RUNNING, RunState.SUCCESS)
    # and the browser shows it: once its scene shows that snapshot (or a later one of
    # the same push), its /box node has moved too
    wait_shown(page, snap.seq)
    box = node_position(page, S.BOX)
    assert box is not None and math.dist(box[:2], box0.xy) > 0.04, (box, box0)
    wait_shown_locator(page, page.get_by_text(re.compile("RUNNING|SUCCESS")).first,
                       "the run's state (RUNNING or SUCCESS)")  # fmt: skip


def test_dragging_the_goal_moves_the_controllers_goal(
    fresh: Console, main: tuple[Any, Any]
) -> None:
    page, client = main
    target = (1.2, 1.5)
    g0 = fresh.session.latest.goal  # where the page shows it (the fixture caught up)
    ended = fresh.panel.drags_ended(client.client_id)
    drag(
        page,
        world_to_page(page, client, g0[0], g0[1], 0.006),
        world_to_page(page, client, *target, 0.006),
    )
    # the server has handled the gesture's end, so every goal it moved is queued (and
    # nothing of it can land after the next test's reset); then they are applied
    wait_until(
        lambda: fresh.panel.drags_ended(client.client_id) > ended,
        "the server to handle the end of the page's drag",
        seen=lambda: summary(fresh.session.latest),
    )
    snap = fresh.session.flush()
    assert math.dist(snap.goal, target) < 0.06, summary(snap)
    # the controller plans for the new goal at once (a preview while not running) ...
    assert snap.decision is not None
    assert math.hypot(snap.decision.goal[0] - target[0], snap.decision.goal[1] - target[1]) < 0.06
    # ... and uses it on its next tick
    fresh.session.submit(Start())
    ticked = snapshot(fresh.session, lambda s: s.ticks >= 1, "the first tick after Start")
    assert ticked.decision is not None and ticked.decision.goal == pytest.approx(snap.goal)
    assert ticked.observation is not None and ticked.observation.goal == pytest.approx(snap.goal)


def test_goal_typed_in_the_panel_is_clamped_on_the_server(
    fresh: Console, main: tuple[Any, Any]
) -> None:
    page, client = main
    view = fresh.panel.view_of(client.client_id)
    assert view is not None and view.controls is not None
    # the page's vector input for the goal: type an x far outside the tank
    x_input = page.locator(f"[id='{view.controls.goal._impl.uuid}']")  # noqa: SLF001 (the x field)
    # the page sends both fields, so y stays what the page shows: wait until it shows the
    # session's goal (late drag events of an earlier test can move it after the reset)
    y_input = x_input.locator("xpath=following::input[1]")

    def fields() -> tuple[float, float]:
        return (float(x_input.input_value()), float(y_input.input_value()))

    def shows_goal() -> tuple[float, float] | None:
        g = fresh.session.latest.goal
        return g if fields() == pytest.approx(g, abs=1e-3) else None

    goal = wait_until(
        shows_goal,
        "the goal fields to show the session's goal",
        seen=lambda: (fields(), fresh.session.latest.goal),
    )
    x_input.fill("9")
    x_input.press("Enter")
    m = fresh.config.console.goal_margin_m
    snap = snapshot(
        fresh.session,
        lambda s: s.goal[0] == pytest.approx(fresh.config.tank.length_m - m),
        "the goal's x clamped to the tank",
    )
    assert snap.goal[1] == pytest.approx(goal[1], abs=1e-3)
    wait_text(page, "clamped", "the clamp notice")  # refused-as-given, in that browser


def test_stop_stops_every_fish(fresh: Console, main: tuple[Any, Any]) -> None:
    page, _client = main
    click_button(page, "Start")
    snapshot(
        fresh.session, lambda s: max(c.speed for c in s.commands) > 0.02, "a fish told to swim"
    )
    click_button(page, "STOP ALL FISH")
    snap = snapshot(fresh.session, lambda s: s.state is RunState.STOPPED, "STOPPED")
    assert all(c.speed == 0.0 and c.turn_rate == 0.0 for c in snap.commands)
    world = fresh.session._world  # noqa: SLF001 (the simulator, to check what it was told)
    assert world is not None
    assert world.stop_reason == "STOP pressed"
    assert all(g.speed_gear == 0 for g in world.gears)
    rest = snapshot(fresh.session, lambda s: "at rest" in s.message, "the fish at rest")
    assert all(abs(v) < 0.01 for v in rest.actual_speed)
    wait_text(page, "STOPPED")


@pytest.fixture
def others(console: Console, browser: Any) -> Iterator[list[tuple[Any, Any]]]:
    """Two more operator browsers on the loopback console, closed after the test (an
    open page keeps rendering and slows the pages later tests open)."""
    mine: list[Any] = []
    open_page = opener(browser, console.url, mine)
    yield [new_client(console, open_page) for _ in range(2)]
    for ctx in mine:
        ctx.close()


def test_every_browser_sees_the_same_run(
    fresh: Console, main: tuple[Any, Any], others: list[tuple[Any, Any]]
) -> None:
    # (the run's pace is tested on the session: tests/console/test_session.py)
    page1 = main[0]
    (page2, _), (page3, _) = others
    click_button(page1, "Start")
    snapshot(fresh.session, lambda s: s.running and s.time_s > 0.3, "0.3 s of the run")
    click_button(page2, "Pause")  # any operator steers the same run
    snapshot(fresh.session, lambda s: s.state is RunState.PAUSED, "PAUSED")
    paused = caught_up(fresh, page1, page2, page3)
    box = paused.box_pose
    assert box is not None
    for page in (page1, page2, page3):
        shown_box = node_position(page, S.BOX)
        assert shown_box is not None and math.dist(shown_box[:2], box.xy) < 2e-3, shown_box
        wait_text(page, "PAUSED")
        wait_text(page, f"{paused.time_s:.1f} s", f"the paused time {paused.time_s:.1f} s")


def test_layers_are_toggled_per_browser(
    fresh: Console, main: tuple[Any, Any], others: list[tuple[Any, Any]]
) -> None:
    page1, client1 = main
    page2 = others[0][0]
    js = "(n) => window.__viserSceneTree.getState()[n]?.effectiveVisibility"
    node = S.side_node(S.Role.LEFT, "forbidden") + "/0"
    assert page1.evaluate(js, node) is not False and page2.evaluate(js, node) is not False
    page1.get_by_role("checkbox", name="Circles").uncheck()
    wait_until(
        lambda: S.LAYERS["circles"][0] in fresh.scene.hidden_nodes(client1.client_id),
        "the circles hidden for the first browser",
        seen=lambda: fresh.scene.hidden_nodes(client1.client_id),
    )
    wait_js(page1, f"() => ({js})({node!r}) === false", f"{node} hidden")
    # the other browser has everything the server sent before, and keeps its layers
    caught_up(fresh, page2)
    assert page2.evaluate(js, node) is not False
    page1.get_by_role("checkbox", name="Circles").check()
    wait_js(page1, f"() => ({js})({node!r}) !== false", f"{node} shown again")


# ---------------------------------------------------------------- beyond loopback


@pytest.fixture(scope="module")
def shared() -> Iterator[Console]:
    """A console listening beyond loopback (127.0.0.2): steering needs the passphrase."""
    c = make_console(host="127.0.0.2", passphrase=PASSPHRASE)
    yield c
    c.close()


def test_visitor_sees_no_controls_and_cannot_steer_by_sending_messages(
    shared: Console, browser: Any, own_pages: list[Any]
) -> None:
    assert shared.url.startswith("http://127.0.0.2:")
    open_page = opener(browser, shared.url, own_pages)
    visitor, vclient = new_client(shared, open_page)
    operator, oclient = new_client(shared, open_page)
    for page in (visitor, operator):
        wait_text(page, "Operator access")
        assert page.get_by_role("button", name="Start", exact=True).count() == 0
        assert page.get_by_role("button", name="STOP ALL FISH").count() == 0
        wait_text(page, "READY")  # but they see the run
    # a wrong passphrase is refused in that browser; the right one unlocks the controls
    unlock(operator, shared, oclient, "guess", granted=False)
    wait_text(operator, "Wrong passphrase")
    assert not shared.panel.access.is_operator(oclient.client_id)
    unlock(operator, shared, oclient, PASSPHRASE)
    assert not shared.panel.access.is_operator(vclient.client_id)
    assert visitor.get_by_role("button", name="Start", exact=True).count() == 0

    # The visitor replays the operator's Start click on its own websocket.
    view = shared.panel.view_of(oclient.client_id)
    assert view is not None and view.controls is not None
    start_uuid = view.controls.start._impl.uuid  # noqa: SLF001
    send = """(uuid) => window.__viserMutable.sendMessage(
        {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: true}})"""
    visitor.evaluate(send, start_uuid)
    # a visitor dragging the goal reaches the server check and is refused
    g0 = shared.session.latest.goal
    caught_up(shared, visitor)  # the page shows the goal where the drag starts
    ended = shared.panel.drags_ended(vclient.client_id)
    drag(
        visitor,
        world_to_page(visitor, vclient, g0[0], g0[1], 0.006),
        world_to_page(visitor, vclient, 1.5, 1.0, 0.006),
        steps=10,
    )
    wait_text(visitor, "view-only", "the view-only notice")
    wait_until(
        lambda: shared.panel.drags_ended(vclient.client_id) > ended,
        "the server to handle the end of the visitor's drag",
    )
    assert any(cid == vclient.client_id for cid, _ in shared.panel.refused)
    # nor can any client open a public share tunnel
    visitor.evaluate("() => window.__viserMutable.sendMessage({type: 'ShareUrlRequest'})")
    wait_until(
        lambda: shared.server.refused_share_requests >= 1,
        "the share request refused",
        seen=lambda: shared.server.refused_share_requests,
    )
    assert shared.server._share_tunnel is None  # noqa: SLF001
    # everything the visitor sent has been handled, and whatever it queued applied:
    # nothing started, nothing moved
    view = shared.panel.view_of(vclient.client_id)
    assert view is not None and view.access is not None
    sent_through(visitor, view.access.passphrase)
    snap = shared.session.flush()
    assert snap.state is RunState.READY and snap.time_s == 0.0, summary(snap)
    assert snap.goal == g0, summary(snap)

    # The same message from the operator's browser does start the run (the check above
    # is not vacuous: the message is well-formed).
    operator.evaluate(send, start_uuid)
    snapshot(shared.session, lambda s: s.running and s.time_s > 0.2, "the run started")


def test_dragging_the_box_while_paused_places_it_in_the_simulator(
    fresh: Console, main: tuple[Any, Any]
) -> None:
    page, client = main
    box0 = fresh.session.latest.box_pose  # where the page shows it (the fixture caught up)
    assert box0 is not None
    target = (box0.x + 0.4, box0.y - 0.2)
    ended = fresh.panel.drags_ended(client.client_id)
    drag(
        page,
        world_to_page(page, client, box0.x, box0.y, 0.03),
        world_to_page(page, client, *target, 0.03),
        steps=6,
    )
    wait_until(
        lambda: fresh.panel.drags_ended(client.client_id) > ended,
        "the server to handle the end of the page's drag",
        seen=lambda: summary(fresh.session.latest),
    )
    snap = fresh.session.flush()  # every pose the gesture sent, applied
    assert snap.box_pose is not None, summary(snap)
    assert math.hypot(snap.box_pose.x - target[0], snap.box_pose.y - target[1]) < 0.05, summary(
        snap
    )
    assert snap.truth is not None  # the simulator's box itself moved, heading kept
    assert snap.truth[0].heading == pytest.approx(box0.heading, abs=1e-6)
    # and the controller re-planned around the box where it now is
    assert snap.decision is not None and snap.decision.box is not None
    assert math.hypot(snap.decision.box.x - target[0], snap.decision.box.y - target[1]) < 0.06
