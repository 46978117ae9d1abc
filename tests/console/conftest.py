"""Fixtures for the console tests: consoles on free ports, one headless Chromium per module,
and the waits every console test uses.

Every wait here ends as soon as the state it waits for is published: by the session
(:meth:`Session.wait_for`, :meth:`Session.flush`), by the console's server-side state, or
by the page (the scene's ``/shown`` label, a node, a text, a ``data-`` attribute).
:data:`GUARD_S` only bounds a hang; nothing here waits for time, and a failure says what
was expected and what was seen instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
import viser.transforms as tf

from console import scene as S
from console.app import Console
from console.session import Session
from core.config import Config

CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 800, "height": 600}
GUARD_S = 60.0
"""Hang guard of every wait in the console tests [s]. A guard, not a speed expectation:
each wait returns when its state is published, however busy the machine is; only a
console that never publishes it (broken, or hung) runs into this."""
GUARD_MS = GUARD_S * 1000.0
"""The same guard for Playwright's waits [ms]."""
SCENE_READY_JS = """() => {
  const m = window.__viserMutable;
  return !!(m && m.nodeRefFromName && m.nodeRefFromName['/fish/1']
            && m.nodeRefFromName['/tank/water'] && m.nodeRefFromName['/box']);
}"""
SHOWN_JS = f"""() => {{
  const t = window.__viserSceneTree?.getState()['{S.SHOWN}']?.message?.props?.text;
  return t ? JSON.parse(t) : null;
}}"""
"""What the page's ``/shown`` label says (:func:`console.scene.shown_text`), or null."""
NODE_POSITION_JS = """(n) => window.__viserMutable.nodeRefFromName[n]?.position.toArray() ?? null"""

T = TypeVar("T")


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def make_console(*, host: str = "127.0.0.1", passphrase: str = "", **kwargs: Any) -> Console:
    cfg = Config.default()
    cfg = cfg.replace(
        console=dataclasses.replace(
            cfg.console,
            host=host,
            port=free_port(host),
            passphrase=passphrase,
            runs_dir=tempfile.mkdtemp(prefix="boxfish-runs-"),  # not the checkout's runs/
        )
    )
    console = Console(cfg, **kwargs)
    snapshot(console.session, lambda s: s.decision is not None, "the first decision")
    return console


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"Debian chromium not found at {CHROMIUM} (make test installs it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        yield b
        b.close()


@pytest.fixture
def own_pages() -> Iterator[list[Any]]:
    """Browser contexts a test opens for itself, closed after it (any module's)."""
    opened: list[Any] = []
    yield opened
    for ctx in opened:
        ctx.close()


class HandClock:
    """A wall clock for a session or a replayer that only moves when the test moves it [s]."""

    def __init__(self) -> None:
        self._t = 1000.0
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> None:
        with self._lock:
            self._t += dt


@pytest.fixture
def clocked() -> Iterator[tuple[Session, HandClock]]:
    """A session on the default config, paced by a clock the test moves (a module may
    define its own, e.g. one that records)."""
    clock = HandClock()
    s = Session(Config.default(), clock=clock)
    s.start()
    snapshot(s, lambda snap: snap.decision is not None, "the first decision")
    yield s, clock
    s.close()


# ---------------------------------------------------------------------------- waits


def wait_until(
    pred: Callable[[], T],
    what: str,
    *,
    seen: Callable[[], object] | None = None,
    timeout: float = GUARD_S,
    every: float = 0.05,
) -> T:
    """Poll ``pred`` until it returns something truthy, and return that.

    Args:
        pred: the state waited for.
        what: that state, in words (for the failure message).
        seen: what to report instead when it never comes (default: ``pred``'s last value).
        timeout: the hang guard [s].
        every: polling period [s].
    """
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            shown = seen() if seen is not None else value
            raise AssertionError(f"waited {timeout:g} s (hang guard) for {what}; saw {shown!r}")
        time.sleep(every)


def snapshot(source: Any, pred: Callable[[Any], bool], what: str) -> Any:
    """The first state ``source`` (a session or a replayer) publishes that satisfies
    ``pred`` (``what``, in words), within the hang guard."""
    try:
        return source.wait_for(pred, timeout=GUARD_S)
    except TimeoutError as e:
        raise AssertionError(f"waited {GUARD_S:g} s (hang guard) for {what}; {e}") from None


def summary(snap: Any) -> str:
    """A snapshot in one line, for failure messages."""
    return (
        f"seq {snap.seq}, {snap.state.value}, t={snap.time_s:.2f} s, tick {snap.ticks}, "
        f"goal ({snap.goal[0]:.3f}, {snap.goal[1]:.3f}), {snap.message!r}"
    )


def page_seen(page: Any) -> str:
    """What a page shows, for failure messages: its ``/shown`` label and its text."""
    try:
        shown = page.evaluate(SHOWN_JS)
        text = " ".join(page.locator("body").inner_text(timeout=2000).split())
    except Exception as e:  # the page itself is what failed: say so
        return f"(page unreadable: {e})"
    return f"/shown {shown}; page text {text[:600]!r}"


def is_timeout(e: BaseException) -> bool:
    """Whether ``e`` is Playwright's TimeoutError (its class is not exported alike in
    the sync and async APIs, so it is told by name)."""
    return type(e).__name__ == "TimeoutError"


@contextlib.contextmanager
def page_guard(page: Any, what: str) -> Iterator[None]:
    """Turn a Playwright wait's timeout (at the hang guard) into a failure that says
    what was expected and what the page shows."""
    try:
        yield
    except Exception as e:
        if not is_timeout(e):
            raise
        raise AssertionError(
            f"waited {GUARD_S:g} s (hang guard) for the page to show {what}; "
            f"it shows {page_seen(page)}"
        ) from None


def wait_js(page: Any, js: str, what: str, arg: Any = None) -> Any:
    """Wait until the page function ``js`` (given ``arg``) returns something truthy."""
    with page_guard(page, what):
        return page.wait_for_function(js, arg=arg, timeout=GUARD_MS, polling=50).json_value()


def wait_text(page: Any, text: str, what: str | None = None, *, exact: bool = False) -> None:
    """Wait until ``text`` is visible in the page."""
    wait_shown_locator(page, page.get_by_text(text, exact=exact).first, what or repr(text))


def wait_shown_locator(page: Any, locator: Any, what: str, state: str = "visible") -> None:
    """Wait until a Playwright locator is in ``state``."""
    with page_guard(page, f"{what} ({state})"):
        locator.wait_for(state=state, timeout=GUARD_MS)


def shown(page: Any) -> dict[str, Any] | None:
    """What the page's ``/shown`` label says: the snapshot its scene shows."""
    return page.evaluate(SHOWN_JS)


def wait_shown(page: Any, seq: int, what: str = "") -> dict[str, Any]:
    """Wait until the page's scene shows snapshot ``seq`` or a later one."""
    js = f"""(seq) => {{ const s = ({SHOWN_JS})(); return s && s.seq >= seq ? s : null; }}"""
    return wait_js(page, js, what or f"the scene of snapshot {seq} or later", seq)


def caught_up(console: Console, *pages: Any) -> Any:
    """Every command submitted so far applied, and each page's scene showing the
    snapshot published after them; that snapshot."""
    snap = console.session.flush(GUARD_S)
    for page in pages:
        wait_shown(page, snap.seq, f"the scene of snapshot {snap.seq} ({summary(snap)})")
    return snap


def node_position(page: Any, name: str) -> tuple[float, float, float] | None:
    got = page.evaluate(NODE_POSITION_JS, name)
    return None if got is None else (float(got[0]), float(got[1]), float(got[2]))


def sent_through(page: Any, field: Any) -> None:
    """Wait until the server has handled every message ``page`` sent so far.

    ``field`` is one of this page's own text inputs that nothing reads until a button
    is pressed (a visitor's passphrase field): a value for it is sent on the page's
    websocket, behind everything sent before, and the server sets it on its event loop
    in that order, so once the server's handle has it, everything before it has been
    looked at too.
    """
    token = f"sync-{time.monotonic_ns()}"
    page.evaluate(
        """([uuid, value]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})""",
        [field._impl.uuid, token],  # noqa: SLF001
    )
    wait_until(lambda: field.value == token, f"the server to get {token!r} from the page",
               seen=lambda: field.value)  # fmt: skip
    page.evaluate(
        """([uuid]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: ''}})""",
        [field._impl.uuid],  # noqa: SLF001
    )
    wait_until(lambda: field.value == "", "the server to clear the field again",
               seen=lambda: field.value)  # fmt: skip


# -------------------------------------------------------------------------- pages


def opener(browser: Any, url: str, pages: list[Any]) -> Callable[[], Any]:
    """A function that opens a page on ``url`` in a new context (kept in ``pages`` to be
    closed) and returns it once its scene has the fish, the water and the box."""

    def open_page() -> Any:
        ctx = new_context(browser)
        pages.append(ctx)
        page = ctx.new_page()
        page.goto(url)
        wait_js(page, SCENE_READY_JS, "the fish, the water and the box in its scene")
        return page

    return open_page


def new_context(browser: Any) -> Any:
    """A browser context at the tests' viewport whose actions (click, fill, ...) wait
    for their element within the hang guard, like every other wait here."""
    ctx = browser.new_context(viewport=VIEWPORT)
    ctx.set_default_timeout(GUARD_MS)
    return ctx


def new_client(console: Console, open_page: Callable[[], Any]) -> tuple[Any, Any]:
    """Open a page and return it with the server's handle of its client, once its
    camera is the console's top view and its scene shows the latest snapshot."""
    before = set(console.server.get_clients())
    page = open_page()
    cid = wait_until(
        lambda: set(console.server.get_clients()) - before,
        "the page's client on the server",
        seen=lambda: sorted(console.server.get_clients()),
    )
    client = console.server.get_clients()[next(iter(cid))]
    # the console fits the camera on connect; wait for the browser to echo it
    wait_until(
        lambda: abs(client.camera.look_at[0] - 1.6) < 1e-3 and client.camera.fov < 0.5,
        "the page's camera to be the top view (look-at x 1.6 m, fov < 0.5 rad)",
        seen=lambda: (tuple(client.camera.look_at), client.camera.fov),
    )
    return page, client


def unlock(
    page: Any, console: Console, client: Any, passphrase: str, *, granted: bool = True
) -> None:
    """Enter ``passphrase`` in a visitor's page (Run tab) and press Unlock; when it is
    the right one, wait until the console has made the page's client an operator and
    the page shows the run controls."""
    view = console.panel.view_of(client.client_id)
    assert view is not None and view.access is not None, "not a visitor's page"
    handle = view.access.passphrase
    page.get_by_role("tab", name="Run").click()
    # viser's text input is not tied to its <label>; find it through the label's row
    row = page.locator("label:text-is('Passphrase')").locator("xpath=ancestor::div[2]")
    field = row.locator("input")
    if not field.is_visible():
        page.get_by_text("Operator access").first.click()  # the folder starts collapsed
    field.fill(passphrase)
    # the button reads the server's copy of the field: it must have what was typed
    wait_until(lambda: handle.value == passphrase, "the typed passphrase on the server",
               seen=lambda: handle.value)  # fmt: skip
    page.get_by_role("button", name="Unlock controls", exact=True).click()
    if not granted:
        return
    wait_until(
        lambda: console.panel.access.is_operator(client.client_id),
        "the console to make the page's client an operator",
        seen=lambda: page_seen(page),
    )
    wait_shown_locator(page, page.get_by_role("button", name="Start", exact=True), "Start")
    # close the "Controls unlocked" notification: it covers controls at the top right,
    # and while the mouse is over it (a click on what lies beneath moves it there) it
    # does not close by itself
    # (sent right after the controls; if it has come and gone already, nothing to do)
    note = page.locator(".mantine-Notification-root", has_text="Controls unlocked")
    try:
        note.wait_for(state="visible", timeout=GUARD_MS)
    except Exception as e:
        if not is_timeout(e):
            raise
        return
    # clicked from the page's script: a mouse click raced the auto-close on a loaded
    # machine (the button was detached under it and the click waited for it for good)
    page.evaluate(
        """() => document.querySelectorAll('.mantine-Notification-root').forEach((n) => {
            if (n.innerText.includes('Controls unlocked')) n.querySelector('button')?.click();
        })"""
    )
    wait_shown_locator(page, note, "the notification closed", state="detached")


def forked_children() -> list[int]:
    """Processes forked from this one (same command line): a pool's worker processes."""
    me = os.getpid()
    cmdline = Path(f"/proc/{me}/cmdline").read_bytes()
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid == me and (d / "cmdline").read_bytes() == cmdline:
                out.append(int(d.name))
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile
    return out


def worker_nice(pid: int) -> int | None:
    try:
        return os.getpriority(os.PRIO_PROCESS, pid)
    except OSError:
        return None  # ended meanwhile


def close_notifications(page: Any) -> list[str]:
    """Close every notification the page shows and wait until they are gone; returns
    their texts. A click on a control beneath one moves the mouse over it, which pauses
    its auto-close, and it then covers the control for good: call this before clicking
    controls at the top right. The buttons are clicked from the page's own script, so
    the mouse does not move there."""
    texts = page.evaluate(
        """() => Array.from(document.querySelectorAll('.mantine-Notification-root'))
            .map((n) => { const t = n.innerText; n.querySelector('button')?.click(); return t; })"""
    )
    wait_js(
        page,
        "() => document.querySelectorAll('.mantine-Notification-root').length === 0",
        "the notifications closed",
    )
    return list(texts)


def world_to_page(
    page: Any, client: Any, x: float, y: float, z: float = 0.0
) -> tuple[float, float]:
    """Page pixel of the tank point ``(x, y, z)`` [m], from the client's camera."""
    box = page.locator("canvas[data-engine]").bounding_box()
    assert box is not None
    cam = client.camera
    rot = tf.SO3(np.asarray(cam.wxyz))
    pc = rot.inverse().apply(np.array([x, y, z]) - np.asarray(cam.position))
    f = 0.5 * box["height"] / np.tan(0.5 * cam.fov)
    u = 0.5 * box["width"] + f * pc[0] / pc[2]
    v = 0.5 * box["height"] + f * pc[1] / pc[2]
    return (box["x"] + float(u), box["y"] + float(v))


def drag(page: Any, start: tuple[float, float], end: tuple[float, float], steps: int = 8) -> None:
    """Drag a scene node from page point ``start`` to ``end`` with the mouse.

    The page must already show the node where ``start`` is (:func:`caught_up`). The
    mouse moves on only once the page has taken the press as a drag of a node (its
    pointer controller's camera lock), so a press it missed fails here, by name.
    """
    page.mouse.move(*start)
    page.mouse.down()
    mid = ((start[0] + end[0]) / 2, (start[1] + end[1]) / 2)
    page.mouse.move(*mid, steps=steps)
    wait_js(page, "() => window.__viserPointer?.cameraLockReasons().includes('node-drag')",
            "a node being dragged (camera lock 'node-drag')")  # fmt: skip
    page.mouse.move(*end, steps=steps)
    page.mouse.up()
