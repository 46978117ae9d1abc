"""The Fuzzy tab in a real browser (headless Debian Chromium through Playwright).

One browser for the module, one operator page on a loopback console shared by the
tests (each puts the paper defaults back), and a console beyond loopback for visitors.
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import VIEWPORT, make_console, wait_until

from console.app import Console
from console.commands import Pause, Reset, SetSpeed, Start
from console.snapshot import RunState, Snapshot, Speed
from core.decision import FuzzyTrace

pytestmark = pytest.mark.browser

PASSPHRASE = "fuzzy-7"
POINTS = [(0.2, 0.4), (0.95, 0.9), (1.3, 2.2), (2.6, 0.1)]
PAGE_MS = 15000
"""How long the page may take to show something (an upper bound, not a timing test): on
a slow spell, headless Chromium rendering on the CPU stalls for seconds at a time."""


@pytest.fixture(scope="module")
def console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    c = make_console()
    c.workbench.presets_dir = str(tmp_path_factory.mktemp("presets"))
    c.workbench.evaluate_time_limit_s = 8.0
    yield c
    c.close()


def open_panel(console: Console, ctx: Any) -> tuple[Any, Any]:
    """A page on ``console`` and the server's handle of its client, once its panel is
    up (none of these tests needs the 3-D scene, which takes longer in software GL)."""
    before = set(console.server.get_clients())
    page = ctx.new_page()
    page.goto(console.url)
    page.get_by_role("tab", name="Fuzzy").wait_for(timeout=15000)
    cid = wait_until(lambda: set(console.server.get_clients()) - before, timeout=15.0)
    return page, console.server.get_clients()[next(iter(cid))]


@pytest.fixture(scope="module")
def operator(console: Console, browser: Any) -> Iterator[tuple[Any, Any, Any]]:
    """The operator's page on the Fuzzy tab, its client and its workbench controls."""
    ctx = browser.new_context(viewport=VIEWPORT)
    page, client = open_panel(console, ctx)
    editor = wait_until(lambda: console.workbench.editor_of(client.client_id), timeout=10.0)
    wait_until(lambda: len(editor.rules) == 2, timeout=10.0)
    page.get_by_role("tab", name="Fuzzy").click()
    page.get_by_text("Tuning and presets").first.wait_for(timeout=PAGE_MS)
    yield page, client, editor
    ctx.close()


@pytest.fixture
def fresh(console: Console, operator: tuple[Any, Any, Any]) -> tuple[Console, Any, Any, Any]:
    """The paper defaults in force, the paper scenario ready at 1x."""
    page, client, editor = operator
    assert console.workbench.reset_to_paper(client.client_id)
    console.session.submit(SetSpeed(Speed.X1))
    console.session.submit(Reset("paper", 0))
    console.session.wait_for(
        lambda s: s.state is RunState.READY and s.time_s == 0.0 and _sync(s) is not None,
        timeout=5.0,
    )
    _taken(console)
    wait_until(lambda: editor.shown == console.workbench.tuning.revision)
    return console, page, client, editor


# ------------------------------------------------------------------------ helpers


def _sync(snap: Snapshot) -> FuzzyTrace | None:
    d = snap.decision
    return next((t for t in d.fuzzy if t.controller == "sync"), None) if d else None


def _taken(console: Console) -> Any:
    """Wait until the session steps with the controllers the workbench sent last."""
    sent = console.workbench.controllers
    ctrl = console.session._controller  # noqa: SLF001 (what the loop steps)
    wait_until(lambda: (ctrl.sync, ctrl.push) == sent, timeout=5.0)
    return ctrl


def _outputs(sync: Any) -> list[dict[str, float]]:
    return [sync.evaluate(WL=a, WR=b) for a, b in POINTS]


def _by_id(page: Any, handle: Any) -> Any:
    return page.locator(f"[id='{handle._impl.uuid}']")  # noqa: SLF001


def _open_folder(page: Any, label: str) -> None:
    page.get_by_text(label, exact=True).first.click()


def _pick(page: Any, dropdown: Any, option: str) -> None:
    _by_id(page, dropdown).click()
    page.get_by_role("option", name=option, exact=True).click()


def _text_input(page: Any, label: str) -> Any:
    # viser's text input is not tied to its <label>; find it through the label's row
    return (
        page.locator(f"label:text-is('{label}')").locator("xpath=ancestor::div[2]").locator("input")
    )


def _plot_pixels(page: Any, title: str) -> np.ndarray:
    from PIL import Image

    plot = page.locator(".uplot", has=page.locator(".u-title", has_text=title)).first
    plot.scroll_into_view_if_needed()
    return np.asarray(Image.open(io.BytesIO(plot.screenshot())).convert("RGB")).astype(int)


def _next_tick_trace(console: Console, after: int) -> FuzzyTrace:
    """The sync trace of the first published tick at least two ticks after ``after``
    (the tick under way when a command was queued still used the old controller)."""
    snap = console.session.wait_for(lambda s: s.ticks >= after + 2 and _sync(s) is not None, 5.0)
    trace = _sync(snap)
    assert trace is not None
    return trace


# -------------------------------------------------------------------------- tests


def test_moving_a_breakpoint_changes_the_plot_and_the_next_tick(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, _client, editor = fresh
    wb = console.workbench
    ve = editor.variables[("sync", "WL")]
    plot = wb._ui["sync"].plots["WL"]  # noqa: SLF001 (the shared uPlot handle)
    _open_folder(page, "Edit WL")
    _pick(page, ve.pick, "M")
    wait_until(lambda: ve.points[1].value == pytest.approx(0.9))
    _by_id(page, ve.points[1]).wait_for(state="visible", timeout=PAGE_MS)
    old = wb.controllers[0]
    m_before = np.array(plot.data[2])
    wait_until(lambda: _sync(console.session.latest) is not None)
    time.sleep(0.6)  # the marker settles at the current input
    pixels_before = _plot_pixels(page, "WL · cost")

    # paused (ready): the edit re-plans at once
    box = _by_id(page, ve.points[1])
    box.fill("1.25")
    wait_until(lambda: wb.tuning.spec("sync").inputs["WL"].sets["M"].points == (0.3, 1.25, 1.8))
    new = wb.controllers[0]
    assert new is not old and new.spec.inputs["WL"].sets["M"].points == (0.3, 1.25, 1.8)
    _taken(console)
    snap = console.session.wait_for(lambda s: _sync(s) is not None and s.seq > 0)
    # the plot: the M curve moved on the server and on the page
    wait_until(lambda: not np.array_equal(np.array(plot.data[2]), m_before), timeout=3.0)
    x = np.array(plot.data[0])
    assert np.interp(1.25, x, np.array(plot.data[2])) == pytest.approx(1.0)
    wait_until(
        lambda: np.abs(_plot_pixels(page, "WL · cost") - pixels_before).sum() > 2000, timeout=5.0
    )
    assert "Refused" not in ve.message.content

    # running: the next tick uses the new sets, and the loop keeps its pace
    console.session.submit(Start())
    console.session.wait_for(lambda s: s.running and s.ticks >= 2, timeout=5.0)
    # the pace before the edit, on this machine now (a loaded CI clone ran at 0.6x)
    b0, bt0 = time.monotonic(), console.session.latest.time_s
    time.sleep(1.0)
    base = (console.session.latest.time_s - bt0) / (time.monotonic() - b0)
    w0, t0 = time.monotonic(), console.session.latest.time_s
    box.fill("1.05")
    wait_until(lambda: wb.tuning.spec("sync").inputs["WL"].sets["M"].points == (0.3, 1.05, 1.8))
    newer = wb.controllers[0]
    assert newer.spec.inputs["WL"].sets["M"].points == (0.3, 1.05, 1.8)
    trace = _next_tick_trace(console, console.session.latest.ticks)
    assert trace.outputs == newer.evaluate(**trace.inputs)
    # every tick from then on answers as the new sets do; at least one where the old
    # sets answer otherwise (M's peak moved, but where another set is the smaller
    # membership of a rule, min() hides it: WL 1.32, WR 0.66 gives the same speeds)
    told = False
    for _ in range(60):
        assert trace.outputs == newer.evaluate(**trace.inputs)
        if new.evaluate(**trace.inputs) != trace.outputs:
            told = True
            break
        seen = console.session.latest.ticks
        snap = console.session.wait_for(lambda s, n=seen: s.ticks > n and _sync(s) is not None)
        trace = _sync(snap)
        assert trace is not None
    assert told, "no tick in 60 where the old and the new sets differ"
    time.sleep(1.0)
    snap = console.session.latest
    speed = (snap.time_s - t0) / (time.monotonic() - w0)
    print(f"simulated seconds per wall second: {base:.2f} before, {speed:.2f} while retuning")
    assert speed <= 1.2 and speed >= 0.5 * base  # retuning does not stall the loop
    console.session.submit(Pause())


def test_an_invalid_edit_is_refused_and_the_controller_is_unchanged(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, _client, editor = fresh
    wb = console.workbench
    ve = editor.variables[("sync", "WL")]
    before, sent = wb.tuning, wb.controllers
    ctrl = _taken(console)
    console.session.submit(Start())
    if not _by_id(page, ve.pick).is_visible():
        _open_folder(page, "Edit WL")
    _pick(page, ve.pick, "M")
    wait_until(lambda: ve.points[2].value == pytest.approx(1.8))
    # b beyond c: unordered
    _by_id(page, ve.points[1]).fill("2.5")
    wait_until(lambda: "Refused" in ve.message.content, timeout=5.0)
    assert "a &lt;= b &lt;= c" in ve.message.content or "a <= b <= c" in ve.message.content
    page.get_by_text("last valid sets stay in force").first.wait_for(timeout=PAGE_MS)
    page.get_by_text("fuzzy.sync.inputs.WL.sets.M.points").first.wait_for(timeout=PAGE_MS)
    # a slider dragged into a gap (S ending before M starts), sent as the page sends it
    send = """([uuid, value]) => window.__viserMutable.sendMessage(
        {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
    s_slider = ve.sliders["S"]
    page.evaluate(send, [s_slider._impl.uuid, [0.0, 0.0, 0.1, 0.2]])  # noqa: SLF001
    wait_until(lambda: "no set covers" in ve.message.content, timeout=5.0)
    # nothing changed: the tuning, what was sent, what the loop steps with
    assert wb.tuning is before and wb.controllers == sent
    ticks = console.session.latest.ticks
    trace = _next_tick_trace(console, ticks)
    assert ctrl.sync is sent[0] and trace.outputs == sent[0].evaluate(**trace.inputs)
    # and the slider is put back to the sets in force
    wait_until(lambda: tuple(s_slider.value) == (0.0, 0.0, 0.3, 0.9), timeout=5.0)
    # a valid value then clears the message
    _by_id(page, ve.points[1]).fill("1.0")
    wait_until(lambda: ve.message.content == "", timeout=5.0)
    console.session.submit(Pause())


def test_saving_then_loading_a_preset_restores_the_outputs(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, client, editor = fresh
    wb = console.workbench
    op = client.client_id
    # a tuning worth saving: M of WR wider, rule 5 gentler, centroid defuzzification
    assert wb.change(op, lambda t: t.with_point("sync", "WR", "M", 2, 2.1))
    _open_folder(page, "Edit rules")
    _pick(page, editor.rules["sync"].rules[4], "VL M · VR M")
    wait_until(lambda: wb.tuning.spec("sync").rules[4].then == {"VL": "M", "VR": "M"})
    _pick(page, editor.defuzz, "centroid · Mamdani")
    wait_until(lambda: wb.tuning.fuzzy.defuzz == "centroid")
    tuned = _outputs(_taken(console).sync)
    page.locator("[data-dirty='1']").first.wait_for(timeout=PAGE_MS)  # unsaved changes

    name = _text_input(page, "Save as")
    name.fill("wb-browser")
    wait_until(lambda: editor.name.value == "wb-browser")
    page.get_by_role("button", name="Save preset").click()
    wait_until(lambda: wb.tuning.preset == "wb-browser" and not wb.tuning.dirty)
    assert (Path(wb.presets_dir) / "wb-browser.toml").is_file()
    page.locator("[data-preset='wb-browser']").first.wait_for(timeout=PAGE_MS)
    page.locator("[data-dirty='0']").first.wait_for(timeout=PAGE_MS)

    page.get_by_role("button", name="Reset to paper defaults").click()
    wait_until(lambda: wb.tuning.preset is None and wb.tuning.fuzzy.defuzz == "centre_average")
    assert _outputs(_taken(console).sync) != tuned

    wait_until(lambda: "wb-browser" in editor.presets.options, timeout=5.0)
    _pick(page, editor.presets, "wb-browser")
    page.get_by_role("button", name="Load preset").click()
    wait_until(lambda: wb.tuning.preset == "wb-browser", timeout=5.0)
    assert _outputs(_taken(console).sync) == tuned
    page.locator("[data-preset='wb-browser']").first.wait_for(timeout=PAGE_MS)
    page.get_by_text("Loaded preset").first.wait_for(timeout=PAGE_MS)
    # the widgets follow the preset in force
    wait_until(lambda: editor.rules["sync"].rules[4].value == "VL M · VR M")
    wait_until(lambda: editor.defuzz.value == "centroid · Mamdani")


def test_the_rule_viewer_follows_the_running_trial(fresh: tuple[Console, Any, Any, Any]) -> None:
    console, page, _client, _editor = fresh
    seen: set[tuple[str, ...]] = set()
    inputs: list[float] = []
    session = console.session
    publish = session._publish  # noqa: SLF001

    def record() -> None:
        # every published snapshot, on the session thread (a recorder thread woken by
        # the publishes missed one that the page then showed, on a loaded CI clone)
        publish()
        tr = _sync(session.latest)
        if tr is not None:
            seen.add(tuple(f"{w:.4f}" for w in tr.firing))
            inputs.append(tr.inputs["WL"])

    session._publish = record  # type: ignore[method-assign]  # noqa: SLF001
    console.session.submit(SetSpeed(Speed.X2))
    console.session.submit(Start())
    rows = "table.wbt[data-controller='sync'] tr.wbr"
    read = f"""() => Array.from(document.querySelectorAll("{rows}")).map(r => [
        r.dataset.firing, r.querySelector('.wbb div').style.width])"""
    shown: list[tuple[str, ...]] = []
    try:
        deadline = time.monotonic() + 20.0  # it stops at 4 distinct readings
        while time.monotonic() < deadline and len(set(shown)) < 4:
            got = page.evaluate(read)
            assert len(got) == 9
            for firing, width in got:  # each bar is as long as its firing strength
                assert float(width.rstrip("%")) == pytest.approx(100 * float(firing), abs=0.06)
            shown.append(tuple(f for f, _ in got))
            time.sleep(0.4)
    finally:
        del session._publish  # noqa: SLF001 (the class's method again)
        console.session.submit(Pause())
    distinct = set(shown)
    print(f"rule viewer: {len(distinct)} distinct readings out of {len(shown)}")
    assert len(distinct) >= 3  # it moves with the trial
    for reading in distinct:  # and every reading is what the controller computed then
        assert reading in seen, reading
    # the current input is marked on the membership plot
    plot = console.workbench._ui["sync"].plots["WL"]  # noqa: SLF001
    x, line = np.array(plot.data[0]), np.array(plot.data[-1])
    marked = x[~np.isnan(line)]
    assert len(marked) == 2 and marked[0] == marked[1]
    assert min(abs(marked[0] - w) for w in inputs) < 1e-4


def test_evaluate_scores_the_tuning_against_the_saved_preset(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, client, editor = fresh
    wb = console.workbench
    assert wb.change(client.client_id, lambda t: t.with_point("push", "VL", "S", 1, 0.03))
    console.session.submit(Start())
    console.session.wait_for(lambda s: s.running and s.ticks > 2)
    _by_id(page, editor.trials).fill("4")
    wait_until(lambda: editor.trials.value == 4)
    w0, t0 = time.monotonic(), console.session.latest.time_s
    page.get_by_role("button", name="Evaluate").click()
    wait_until(lambda: wb.evaluator.running or wb.evaluator.status.done > 0, timeout=5.0)
    status = wb.evaluator.wait(60.0)
    wall = time.monotonic() - w0
    speed = (console.session.latest.time_s - t0) / wall
    console.session.submit(Pause())
    print(f"evaluation of 2 x 4 trials: {wall:.1f} s; live trial at {speed:.2f}x meanwhile")
    assert status.error is None and not status.running and status.done == status.total == 8
    c = status.comparison
    assert c is not None and c.first_seed == 0 and c.current.trials == c.baseline.trials == 4
    assert c.current_label.startswith("this tuning") and c.baseline_label == "paper defaults"
    assert speed == pytest.approx(1.0, abs=0.25)  # the live view kept its pace
    page.locator("table.wbe tr[data-row='success']").first.wait_for(timeout=PAGE_MS)
    page.get_by_text("paired on seeds 0–3").first.wait_for(timeout=PAGE_MS)
    # the baseline's figures are those of the same seeds run directly
    from trials.batch import run_batch

    direct = run_batch(console.config, 4, seed=0, workers=1, time_limit_s=8.0)
    assert c.baseline.success_rate == direct.success_rate
    assert c.baseline.median_time_s == direct.median_time_s


def test_a_visitor_sees_the_tab_read_only_and_cannot_change_it(browser: Any) -> None:
    shared = make_console(host="127.0.0.2", passphrase=PASSPHRASE)
    ctx = browser.new_context(viewport=VIEWPORT)
    try:
        visitor, vclient = open_panel(shared, ctx)
        operator, oclient = open_panel(shared, ctx)
        for page in (visitor, operator):
            page.get_by_role("tab", name="Fuzzy").click()
            page.get_by_text("View-only").first.wait_for(timeout=PAGE_MS)
            page.locator("table.wbt[data-controller='sync']").first.wait_for(timeout=PAGE_MS)
            assert page.get_by_text("Tuning and presets").count() == 0
            assert page.get_by_text("Edit WL", exact=True).count() == 0
            assert page.get_by_role("button", name="Evaluate").count() == 0
        # the operator unlocks the controls: the workbench's editors appear too
        operator.get_by_role("tab", name="Run").click()
        operator.get_by_text("Operator access").first.click()
        field = operator.locator("label:text-is('Passphrase')").locator("xpath=ancestor::div[2]")
        field.locator("input").fill(PASSPHRASE)
        operator.get_by_role("button", name="Unlock controls", exact=True).click()
        editor = wait_until(lambda: shared.workbench.editor_of(oclient.client_id), timeout=5.0)
        operator.get_by_role("tab", name="Fuzzy").click()
        operator.get_by_text("Tuning and presets").first.wait_for(timeout=PAGE_MS)
        assert operator.get_by_text("View-only").count() == 0
        # the visitor replays the operator's widgets on its own websocket
        wait_until(lambda: ("sync", "WL") in editor.variables and len(editor.rules) == 2)
        before = shared.workbench.tuning
        send = """([uuid, value]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
        ve = editor.variables[("sync", "WL")]
        visitor.evaluate(send, [ve.points[1]._impl.uuid, 1.2])  # noqa: SLF001
        visitor.evaluate(send, [ve.sliders["M"]._impl.uuid, [0.3, 1.3, 1.8]])  # noqa: SLF001
        visitor.evaluate(send, [editor.evaluate._impl.uuid, True])  # noqa: SLF001
        time.sleep(1.0)
        assert shared.workbench.tuning is before and not shared.workbench.evaluator.running
        # the same message from the operator's page does change it (not a vacuous check)
        operator.evaluate(send, [ve.sliders["M"]._impl.uuid, [0.3, 1.3, 1.8]])  # noqa: SLF001
        wait_until(
            lambda: (
                shared.workbench.tuning.spec("sync").inputs["WL"].sets["M"].points
                == (0.3, 1.3, 1.8)
            )
        )
        del vclient
    finally:
        ctx.close()
        shared.close()


def test_the_surfaces_are_drawn(fresh: tuple[Console, Any, Any, Any]) -> None:
    """The heat map image arrives and the theta curves show both outputs."""
    _console, page, _client, _editor = fresh
    img = page.locator("img[src^='blob:'], img[src^='data:']").last
    img.wait_for(timeout=PAGE_MS)
    wait_until(lambda: page.evaluate("(e) => e.naturalWidth", img.element_handle()) > 300)
    page.get_by_text("Pushing: theta → VL, VR").first.click()
    title = "VL, VR [mm/s] against theta"
    page.locator(".u-title", has_text=title).first.wait_for(timeout=PAGE_MS)

    def coloured(rgb: tuple[int, int, int]) -> int:
        px = _plot_pixels(page, title).reshape(-1, 3)
        return int((np.abs(px - np.array(rgb)).sum(axis=1) < 60).sum())

    from console.scene import PALETTE

    wait_until(lambda: coloured(PALETTE.left) > 150 and coloured(PALETTE.right) > 150, timeout=5.0)
    page.get_by_text("Pushing: theta → VL, VR").first.click()  # fold it again
