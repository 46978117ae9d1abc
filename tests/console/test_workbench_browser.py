"""The Fuzzy tab in a real browser (headless Debian Chromium through Playwright).

One browser for the module, one operator page on a loopback console shared by the
tests (each puts the paper defaults back), and a console beyond loopback for visitors.
Every wait is for a state the console or the page publishes (conftest.py): the rule
table names the snapshot it shows (``data-seq``), and a page has what the server sent
once its scene shows a later snapshot (``caught_up``).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import (
    GUARD_S,
    VIEWPORT,
    caught_up,
    forked_children,
    make_console,
    new_context,
    page_seen,
    sent_through,
    snapshot,
    summary,
    unlock,
    wait_js,
    wait_shown_locator,
    wait_text,
    wait_until,
    worker_nice,
)

from console.app import Console
from console.commands import Pause, Reset, SetSpeed, Start
from console.snapshot import RunState, Snapshot, Speed
from core.decision import FuzzyTrace

pytestmark = pytest.mark.browser

PASSPHRASE = "fuzzy-7"
POINTS = [(0.2, 0.4), (0.95, 0.9), (1.3, 2.2), (2.6, 0.1)]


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
    wait_shown_locator(page, page.get_by_role("tab", name="Fuzzy"), "the Fuzzy tab")
    cid = wait_until(
        lambda: set(console.server.get_clients()) - before,
        "the page's client on the server",
        seen=lambda: sorted(console.server.get_clients()),
    )
    return page, console.server.get_clients()[next(iter(cid))]


@pytest.fixture(scope="module")
def operator(console: Console, browser: Any) -> Iterator[tuple[Any, Any, Any]]:
    """The operator's page on the Fuzzy tab, its client and its workbench controls."""
    ctx = new_context(browser)
    page, client = open_panel(console, ctx)
    editor = wait_until(
        lambda: console.workbench.editor_of(client.client_id), "the operator's fuzzy editors"
    )
    wait_until(lambda: len(editor.rules) == 2, "both rule editors", seen=lambda: editor.rules)
    page.get_by_role("tab", name="Fuzzy").click()
    wait_text(page, "Tuning and presets")
    yield page, client, editor
    ctx.close()


@pytest.fixture
def fresh(console: Console, operator: tuple[Any, Any, Any]) -> tuple[Console, Any, Any, Any]:
    """The paper defaults in force, the paper scenario ready at 1x."""
    page, client, editor = operator
    assert console.workbench.reset_to_paper(client.client_id)
    console.session.submit(SetSpeed(Speed.X1))
    console.session.submit(Reset("paper", 0))
    snapshot(
        console.session,
        lambda s: s.state is RunState.READY and s.time_s == 0.0 and _sync(s) is not None,
        "the paper scenario reset, with a sync trace",
    )
    _taken(console)
    wait_until(
        lambda: editor.shown == console.workbench.tuning.revision,
        "the editors showing the tuning in force",
        seen=lambda: (editor.shown, console.workbench.tuning.revision),
    )
    return console, page, client, editor


# ------------------------------------------------------------------------ helpers


def _sync(snap: Snapshot) -> FuzzyTrace | None:
    d = snap.decision
    return next((t for t in d.fuzzy if t.controller == "sync"), None) if d else None


def _taken(console: Console) -> Any:
    """Wait until the session steps with the controllers the workbench sent last."""
    sent = console.workbench.controllers
    ctrl = console.session._controller  # noqa: SLF001 (what the loop steps)
    wait_until(
        lambda: (ctrl.sync, ctrl.push) == sent,
        "the session stepping with the controllers the workbench sent",
        seen=lambda: summary(console.session.latest),
    )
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


def _plot_marker(plot: Any) -> float | None:
    """Where the membership plot marks the current input (its last series) [shown units]."""
    x, line = np.array(plot.data[0]), np.array(plot.data[-1])
    marked = x[~np.isnan(line)]
    return float(marked[0]) if len(marked) == 2 and marked[0] == marked[1] else None


def _plot_shows_input(console: Console, plot: Any) -> None:
    """Wait until the server's WL plot marks the latest snapshot's WL (the page has it
    once its scene shows a snapshot drawn after that: ``caught_up``)."""

    def marks() -> bool:
        tr = _sync(console.session.latest)
        m = _plot_marker(plot)
        return tr is not None and m is not None and abs(m - tr.inputs["WL"]) < 1e-4

    wait_until(marks, "the WL plot marking the current WL", seen=lambda: _plot_marker(plot))


def _next_tick_trace(console: Console, after: int) -> FuzzyTrace:
    """The sync trace of the first published tick at least two ticks after ``after``
    (the tick under way when a command was queued still used the old controller)."""
    snap = snapshot(
        console.session,
        lambda s: s.ticks >= after + 2 and _sync(s) is not None,
        f"tick {after + 2} with a sync trace",
    )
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
    wait_until(
        lambda: ve.points[1].value == pytest.approx(0.9),
        "M's breakpoints in the editor",
        seen=lambda: ve.points[1].value,
    )
    wait_shown_locator(page, _by_id(page, ve.points[1]), "M's breakpoint inputs")
    old = wb.controllers[0]
    m_before = np.array(plot.data[2])
    # the page's plot as it stands: the sets in force, the current input marked
    _plot_shows_input(console, plot)
    caught_up(console, page)
    pixels_before = _plot_pixels(page, "WL · cost")

    # paused (ready): the edit re-plans at once
    box = _by_id(page, ve.points[1])
    box.fill("1.25")

    def m_points() -> Any:
        return wb.tuning.spec("sync").inputs["WL"].sets["M"].points

    wait_until(lambda: m_points() == (0.3, 1.25, 1.8), "M at (0.3, 1.25, 1.8)", seen=m_points)
    new = wb.controllers[0]
    assert new is not old and new.spec.inputs["WL"].sets["M"].points == (0.3, 1.25, 1.8)
    _taken(console)
    # the plot: the M curve moved on the server and on the page
    wait_until(
        lambda: not np.array_equal(np.array(plot.data[2]), m_before),
        "the M curve redrawn on the server",
    )
    x = np.array(plot.data[0])
    assert np.interp(1.25, x, np.array(plot.data[2])) == pytest.approx(1.0)
    _plot_shows_input(console, plot)
    caught_up(console, page)  # the page has the new plot
    moved = np.abs(_plot_pixels(page, "WL · cost") - pixels_before).sum()
    assert moved > 2000, f"the page's WL plot changed by {moved} (sum of RGB differences)"
    assert "Refused" not in ve.message.content

    # running: the next tick uses the new sets
    console.session.submit(Start())
    snapshot(console.session, lambda s: s.running and s.ticks >= 2, "two ticks of the run")
    box.fill("1.05")
    wait_until(lambda: m_points() == (0.3, 1.05, 1.8), "M at (0.3, 1.05, 1.8)", seen=m_points)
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
        snap = snapshot(
            console.session,
            lambda s, n=seen: s.ticks > n and _sync(s) is not None,
            f"a tick after {seen} with a sync trace",
        )
        trace = _sync(snap)
        assert trace is not None
    assert told, "no tick in 60 where the old and the new sets differ"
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
    wait_until(
        lambda: ve.points[2].value == pytest.approx(1.8),
        "M's breakpoints in the editor",
        seen=lambda: ve.points[2].value,
    )

    def message() -> Any:
        return ve.message.content

    # b beyond c: unordered
    _by_id(page, ve.points[1]).fill("2.5")
    wait_until(lambda: "Refused" in message(), "the edit refused", seen=message)
    assert "a &lt;= b &lt;= c" in ve.message.content or "a <= b <= c" in ve.message.content
    wait_text(page, "last valid sets stay in force")
    wait_text(page, "fuzzy.sync.inputs.WL.sets.M.points")
    # a slider dragged into a gap (S ending before M starts), sent as the page sends it
    send = """([uuid, value]) => window.__viserMutable.sendMessage(
        {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
    s_slider = ve.sliders["S"]
    page.evaluate(send, [s_slider._impl.uuid, [0.0, 0.0, 0.1, 0.2]])  # noqa: SLF001
    wait_until(lambda: "no set covers" in message(), "the gap refused", seen=message)
    # nothing changed: the tuning, what was sent, what the loop steps with
    assert wb.tuning is before and wb.controllers == sent
    ticks = console.session.latest.ticks
    trace = _next_tick_trace(console, ticks)
    assert ctrl.sync is sent[0] and trace.outputs == sent[0].evaluate(**trace.inputs)
    # and the slider is put back to the sets in force
    wait_until(
        lambda: tuple(s_slider.value) == (0.0, 0.0, 0.3, 0.9),
        "the S slider put back to the sets in force",
        seen=lambda: s_slider.value,
    )
    # a valid value then clears the message
    _by_id(page, ve.points[1]).fill("1.0")
    wait_until(lambda: message() == "", "the message cleared", seen=message)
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

    def tuning() -> Any:
        return (wb.tuning.preset, wb.tuning.dirty, wb.tuning.fuzzy.defuzz)

    _pick(page, editor.rules["sync"].rules[4], "VL M · VR M")
    wait_until(
        lambda: wb.tuning.spec("sync").rules[4].then == {"VL": "M", "VR": "M"},
        "rule 5 gentler",
        seen=lambda: wb.tuning.spec("sync").rules[4].then,
    )
    _pick(page, editor.defuzz, "centroid · Mamdani")
    wait_until(lambda: wb.tuning.fuzzy.defuzz == "centroid", "centroid in force", seen=tuning)
    tuned = _outputs(_taken(console).sync)
    wait_shown_locator(page, page.locator("[data-dirty='1']").first, "unsaved changes")

    name = _text_input(page, "Save as")
    name.fill("wb-browser")
    wait_until(
        lambda: editor.name.value == "wb-browser",
        "the typed name on the server",
        seen=lambda: editor.name.value,
    )
    page.get_by_role("button", name="Save preset").click()
    wait_until(
        lambda: wb.tuning.preset == "wb-browser" and not wb.tuning.dirty,
        "the preset saved and in force",
        seen=tuning,
    )
    assert (Path(wb.presets_dir) / "wb-browser.toml").is_file()
    wait_shown_locator(page, page.locator("[data-preset='wb-browser']").first, "the preset")
    wait_shown_locator(page, page.locator("[data-dirty='0']").first, "no unsaved changes")

    page.get_by_role("button", name="Reset to paper defaults").click()
    wait_until(
        lambda: wb.tuning.preset is None and wb.tuning.fuzzy.defuzz == "centre_average",
        "the paper defaults in force",
        seen=tuning,
    )
    assert _outputs(_taken(console).sync) != tuned

    wait_until(
        lambda: "wb-browser" in editor.presets.options,
        "the preset listed",
        seen=lambda: editor.presets.options,
    )
    _pick(page, editor.presets, "wb-browser")
    page.get_by_role("button", name="Load preset").click()
    wait_until(lambda: wb.tuning.preset == "wb-browser", "the preset loaded", seen=tuning)
    assert _outputs(_taken(console).sync) == tuned
    wait_shown_locator(page, page.locator("[data-preset='wb-browser']").first, "the preset")
    wait_text(page, "Loaded preset")
    # the widgets follow the preset in force
    wait_until(
        lambda: editor.rules["sync"].rules[4].value == "VL M · VR M",
        "rule 5's dropdown following the preset",
        seen=lambda: editor.rules["sync"].rules[4].value,
    )
    wait_until(
        lambda: editor.defuzz.value == "centroid · Mamdani",
        "the defuzzification dropdown following the preset",
        seen=lambda: editor.defuzz.value,
    )


RULES_JS = """(after) => {
  const t = document.querySelector("table.wbt[data-controller='sync']");
  if (!t || !(Number(t.dataset.seq) > after)) return null;
  return {seq: Number(t.dataset.seq), rows: Array.from(t.querySelectorAll("tr.wbr")).map(
    r => [r.dataset.firing, r.querySelector('.wbb div').style.width])};
}"""
"""The sync rule table the page shows, once it names a snapshot after ``after``."""


def test_the_rule_viewer_follows_the_running_trial(fresh: tuple[Console, Any, Any, Any]) -> None:
    console, page, _client, _editor = fresh
    firing: dict[int, tuple[str, ...]] = {}
    """Every published snapshot's sync firing strengths, as the table writes them."""
    inputs: list[float] = []
    session = console.session
    publish = session._publish  # noqa: SLF001

    def record() -> None:
        # every published snapshot, on the session thread, by its seq
        publish()
        snap = session.latest
        tr = _sync(snap)
        if tr is not None:
            firing[snap.seq] = tuple(f"{w:.4f}" for w in tr.firing)
            inputs.append(tr.inputs["WL"])

    session._publish = record  # type: ignore[method-assign]  # noqa: SLF001
    readings: dict[int, tuple[str, ...]] = {}
    try:
        console.session.submit(SetSpeed(Speed.X2))
        console.session.submit(Start())
        last = snapshot(session, lambda s: s.running, "the run started").seq - 1
        # each table the page shows from then on, until three different readings (the
        # viewer refreshes at 4 Hz; 40 tables that do not move would be a viewer that
        # does not follow the trial)
        for _ in range(40):
            got = wait_js(page, RULES_JS, f"the sync rule table of a snapshot after {last}", last)
            seq, rows = int(got["seq"]), got["rows"]
            assert len(rows) == 9, rows
            for w, width in rows:  # each bar is as long as its firing strength
                assert float(width.rstrip("%")) == pytest.approx(100 * float(w), abs=0.06)
            # and the reading is what the controller computed for that snapshot
            assert seq in firing, f"the page shows snapshot {seq}, published without a trace"
            reading = tuple(w for w, _ in rows)
            assert reading == firing[seq], (seq, reading, firing[seq])
            readings[seq] = reading
            last = seq
            if len(set(readings.values())) >= 3:
                break
    finally:
        del session._publish  # noqa: SLF001 (the class's method again)
        console.session.submit(Pause())
    distinct = set(readings.values())
    print(f"rule viewer: {len(distinct)} distinct readings in {len(readings)} tables")
    assert len(distinct) >= 3, f"the viewer showed {len(distinct)} readings in 40 tables"
    # the current input is marked on the membership plot
    plot = console.workbench._ui["sync"].plots["WL"]  # noqa: SLF001
    marked = _plot_marker(plot)
    assert marked is not None and min(abs(marked - w) for w in inputs) < 1e-4


def test_evaluate_scores_the_tuning_against_the_saved_preset(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, client, editor = fresh
    wb = console.workbench
    assert wb.change(client.client_id, lambda t: t.with_point("push", "VL", "S", 1, 0.03))
    console.session.submit(Start())
    snapshot(console.session, lambda s: s.running and s.ticks > 2, "three ticks of the run")
    _by_id(page, editor.trials).fill("4")
    wait_until(lambda: editor.trials.value == 4, "4 trials", seen=lambda: editor.trials.value)
    page.get_by_role("button", name="Evaluate").click()
    # the live trial keeps its pace because the trials run in worker processes at a
    # lower priority than the console: check that, not a pace
    ev = wb.evaluator

    def workersworker_nice() -> dict[int, int]:
        """The niceness of each worker process running now (one that ends is left out)."""
        return {pid: n for pid in forked_children() if (n := worker_nice(pid)) is not None}

    nice = wait_until(
        lambda: ev.running and workersworker_nice(),
        "the evaluation's worker processes",
        seen=lambda: (ev.status, forked_children()),
    )
    base = os.getpriority(os.PRIO_PROCESS, 0)
    want = min(19, base + ev.nice)
    assert ev.nice > 0 and set(nice.values()) == {want}, (want, nice)
    session_thread = console.session._thread  # noqa: SLF001
    assert session_thread is not None and session_thread.native_id is not None
    assert os.getpriority(os.PRIO_PROCESS, session_thread.native_id) == base
    status = ev.wait(GUARD_S)
    console.session.submit(Pause())
    assert status.error is None and not status.running and status.done == status.total == 8
    c = status.comparison
    assert c is not None and c.first_seed == 0 and c.current.trials == c.baseline.trials == 4
    assert c.current_label.startswith("this tuning") and c.baseline_label == "paper defaults"
    wait_shown_locator(page, page.locator("table.wbe tr[data-row='success']").first, "scores")
    wait_text(page, "paired on seeds 0–3")
    # the baseline's figures are those of the same seeds run directly
    from trials.batch import run_batch

    direct = run_batch(console.config, 4, seed=0, workers=1, time_limit_s=8.0)
    assert c.baseline.success_rate == direct.success_rate
    assert c.baseline.median_time_s == direct.median_time_s


def test_a_visitor_sees_the_tab_read_only_and_cannot_change_it(browser: Any) -> None:
    shared = make_console(host="127.0.0.2", passphrase=PASSPHRASE)
    ctx = new_context(browser)
    try:
        visitor, vclient = open_panel(shared, ctx)
        operator, oclient = open_panel(shared, ctx)
        for page in (visitor, operator):
            page.get_by_role("tab", name="Fuzzy").click()
            wait_text(page, "View-only")
            wait_shown_locator(
                page, page.locator("table.wbt[data-controller='sync']").first, "the rule table"
            )
            assert page.get_by_text("Tuning and presets").count() == 0
            assert page.get_by_text("Edit WL", exact=True).count() == 0
            assert page.get_by_role("button", name="Evaluate").count() == 0
            for tool in ("Probe by hand", "Wide workbench", "Shape", "Add set", "Baseline"):
                assert page.get_by_text(tool, exact=True).count() == 0, tool
        # the operator unlocks the controls: the workbench's editors appear too
        unlock(operator, shared, oclient, PASSPHRASE)
        editor = wait_until(
            lambda: shared.workbench.editor_of(oclient.client_id),
            "the operator's fuzzy editors",
            seen=lambda: page_seen(operator),
        )
        operator.get_by_role("tab", name="Fuzzy").click()
        wait_text(operator, "Tuning and presets")
        assert operator.get_by_text("View-only").count() == 0
        # the visitor replays the operator's widgets on its own websocket
        wait_until(
            lambda: ("sync", "WL") in editor.variables and len(editor.rules) == 2,
            "the operator's WL and rule editors",
        )
        before = shared.workbench.tuning
        send = """([uuid, value]) => window.__viserMutable.sendMessage(
            {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
        ve = editor.variables[("sync", "WL")]
        visitor.evaluate(send, [ve.points[1]._impl.uuid, 1.2])  # noqa: SLF001
        visitor.evaluate(send, [ve.sliders["M"]._impl.uuid, [0.3, 1.3, 1.8]])  # noqa: SLF001
        visitor.evaluate(send, [editor.evaluate._impl.uuid, True])  # noqa: SLF001
        # the server has handled all three, and whatever reached the session is applied
        view = shared.panel.view_of(vclient.client_id)
        assert view is not None and view.access is not None
        sent_through(visitor, view.access.passphrase)
        shared.session.flush()
        assert shared.workbench.tuning is before and not shared.workbench.evaluator.running
        # the same message from the operator's page does change it (not a vacuous check)
        operator.evaluate(send, [ve.sliders["M"]._impl.uuid, [0.3, 1.3, 1.8]])  # noqa: SLF001

        def m_points() -> Any:
            return shared.workbench.tuning.spec("sync").inputs["WL"].sets["M"].points

        wait_until(lambda: m_points() == (0.3, 1.3, 1.8), "the operator's edit", seen=m_points)
    finally:
        ctx.close()
        shared.close()


def test_the_surfaces_are_drawn(fresh: tuple[Console, Any, Any, Any]) -> None:
    """The heat map image arrives and the theta curves show both outputs."""
    console, page, _client, _editor = fresh
    wb = console.workbench
    # the server has drawn both surfaces of the tuning in force, and the page has them
    wait_until(
        lambda: all(
            wb._surface_shown.get(n, (None,))[0] == wb.tuning.revision  # noqa: SLF001
            for n in ("sync", "push")
        ),
        "both surfaces of the tuning in force drawn on the server",
        seen=lambda: wb._surface_shown,  # noqa: SLF001
    )
    caught_up(console, page)
    img = page.locator("img[src^='blob:'], img[src^='data:']").last
    wait_shown_locator(page, img, "the heat map")
    wait_js(page, "(e) => e.complete && e.naturalWidth > 300 && e.naturalWidth",
            "the heat map decoded, over 300 px wide", img.element_handle())  # fmt: skip
    page.get_by_text("Pushing: theta → VL, VR").first.click()
    title = "VL, VR [mm/s] against theta"
    wait_shown_locator(page, page.locator(".u-title", has_text=title).first, "the theta curves")

    def coloured(rgb: tuple[int, int, int]) -> int:
        px = _plot_pixels(page, title).reshape(-1, 3)
        return int((np.abs(px - np.array(rgb)).sum(axis=1) < 60).sum())

    from console.scene import PALETTE

    # uPlot draws a plot that has just unfolded on its own frame: the drawing itself is
    # what is waited for (the data arrived above)
    wait_until(
        lambda: coloured(PALETTE.left) > 150 and coloured(PALETTE.right) > 150,
        "VL and VR drawn in their colours (over 150 px each)",
        seen=lambda: (coloured(PALETTE.left), coloured(PALETTE.right)),
    )
    page.get_by_text("Pushing: theta → VL, VR").first.click()  # fold it again


# ------------------------------------------- the designer's tools (issue 21, 5.7, 5.8, 6)

SEND = """([uuid, value]) => window.__viserMutable.sendMessage(
    {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
"""A widget's new value, sent as the page sends it when the operator moves it."""

TABLE_JS = """([name, probe]) => {
  const t = document.querySelector(`table.wbt[data-controller='${name}']`);
  if (!t || (t.dataset.probe === '1') !== probe) return null;
  return {rows: Array.from(t.querySelectorAll('tr.wbr')).map(r => r.dataset.firing),
          fresh: Array.from(t.querySelectorAll('tr.wbr[data-new="1"]')).map(
            r => Number(r.dataset.rule)),
          io: t.parentElement.querySelector('.wbio').textContent};
}"""
"""A controller's rule table as the page shows it, once it is (or is not) a probe's."""


def _table(page: Any, name: str, *, probe: bool, want: Any = None) -> Any:
    """The page's rule table of ``name``, probe or live, once it equals ``want``'s
    (a predicate on the table) if given."""
    what = f"the {name} rule table ({'probe' if probe else 'live'})"
    if want is None:
        return wait_js(page, TABLE_JS, what, [name, probe])
    return wait_until(
        lambda: (got := page.evaluate(TABLE_JS, [name, probe])) is not None and want(got) and got,
        what,
        seen=lambda: page.evaluate(TABLE_JS, [name, probe]),
    )


def _unfold(page: Any, label: str, inside: Any) -> None:
    """Open folder ``label`` unless the widget ``inside`` it is shown already."""
    if not _by_id(page, inside).is_visible():
        _open_folder(page, label)
    wait_shown_locator(page, _by_id(page, inside), f"the {label} folder open")


def _firing_text(ctrl: Any, **inputs: float) -> list[str]:
    return [f"{w:.4f}" for w in ctrl.firing(**inputs)]


def test_probing_drives_the_viewer_by_hand_and_gives_the_live_input_back(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, _client, editor = fresh
    wb, session = console.workbench, console.session
    pe = editor.probes["sync"]
    _unfold(page, "Probe by hand", pe.sliders["WL"])
    before = session.latest
    live = _table(page, "sync", probe=False)
    # the operator sets WL = 1.2 m, WR = 0.4 m by hand (the run is ready, not running)
    page.evaluate(SEND, [pe.sliders["WL"]._impl.uuid, 1.2])  # noqa: SLF001
    page.evaluate(SEND, [pe.sliders["WR"]._impl.uuid, 0.4])  # noqa: SLF001
    sync = wb.controllers[0]
    want = _firing_text(sync, WL=1.2, WR=0.4)
    got = _table(page, "sync", probe=True, want=lambda t: t["rows"] == want)
    assert got["rows"] != live["rows"]
    out = sync.evaluate(WL=1.2, WR=0.4)
    assert f"VL {1000 * out['VL']:.0f} mm/s" in got["io"] and "WL 1.20 m" in got["io"]
    assert wb.probing == {"sync": {"WL": 1.2, "WR": 0.4}}
    # nothing was stepped or sent: the run is where it was, the session's controller too
    session.flush()
    after = session.latest
    assert after.state is RunState.READY and after.time_s == before.time_s == 0.0
    assert (session._controller.sync, session._controller.push) == wb.controllers  # noqa: SLF001
    # the WL plot marks the probe's WL
    plot = wb._ui["sync"].plots["WL"]  # noqa: SLF001
    wait_until(lambda: _plot_marker(plot) == pytest.approx(1.2), "WL marked at 1.2 m",
               seen=lambda: _plot_marker(plot))  # fmt: skip
    # an edit while probing: the viewer shows the new sets at the same inputs
    assert wb.change(_client.client_id, lambda t: t.with_point("sync", "WL", "M", 2, 2.1))
    want2 = _firing_text(wb.controllers[0], WL=1.2, WR=0.4)
    assert want2 != want
    _table(page, "sync", probe=True, want=lambda t: t["rows"] == want2)
    # Live input: the trial's inputs are back
    page.get_by_role("button", name="Live input").first.click()
    wait_until(lambda: wb.probing == {}, "the probe released", seen=lambda: wb.probing)
    _table(page, "sync", probe=False)
    # running: the sliders are disabled and a probe sent anyway is refused on the server
    session.submit(Start())
    snapshot(session, lambda s: s.running and s.ticks >= 2, "two ticks of the run")
    wait_until(lambda: pe.sliders["WL"].disabled, "the probe sliders disabled while running")
    page.evaluate(SEND, [pe.sliders["WL"]._impl.uuid, 2.0])  # noqa: SLF001
    wait_text(page, "a run is under way: pause it to probe")
    assert wb.probing == {}
    _table(page, "sync", probe=False)
    # paused again: probing works, and starting the run gives the live input back
    session.submit(Pause())
    snapshot(session, lambda s: not s.running, "the run paused")
    wait_until(lambda: not pe.sliders["WL"].disabled, "the probe sliders enabled again")
    page.evaluate(SEND, [pe.sliders["WL"]._impl.uuid, 2.0])  # noqa: SLF001
    wait_until(lambda: "sync" in wb.probing, "probing again", seen=lambda: wb.probing)
    session.submit(Start())
    wait_until(lambda: wb.probing == {}, "the run's start releasing the probe")
    _table(page, "sync", probe=False)
    session.submit(Pause())


def test_shapes_sets_antecedents_weights_and_and_in_the_browser(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, client, editor = fresh
    wb = console.workbench

    def sync_spec() -> Any:
        return wb.tuning.spec("sync")

    # a set's shape: M of WL becomes a Gaussian over the same centre
    ve = editor.variables[("sync", "WL")]
    _unfold(page, "Edit WL", ve.pick)
    _pick(page, ve.pick, "M")
    wait_until(lambda: ve.shape.value == "triangle", "M shown as a triangle")
    _pick(page, ve.shape, "gaussian")
    wait_until(
        lambda: sync_spec().inputs["WL"].sets["M"].shape == "gaussian",
        "M a Gaussian",
        seen=lambda: sync_spec().inputs["WL"].sets["M"],
    )
    assert sync_spec().inputs["WL"].sets["M"].points == (0.9, 0.375)
    assert _taken(console).sync.variable("WL").terms["M"].shape == "gaussian"
    # the editors were rebuilt around it, still open on M: mean and sigma to type
    ve = wait_until(
        lambda: (e := editor.variables.get(("sync", "WL"))) is not ve and e,
        "the WL editor rebuilt",
    )
    wait_until(lambda: ve.pick.value == "M" and ve.shape.value == "gaussian", "M picked again")
    wait_shown_locator(page, page.locator("label:text-is('σ [m]')").first, "the sigma field")
    _by_id(page, ve.points[1]).fill("0.42")
    wait_until(lambda: sync_spec().inputs["WL"].sets["M"].points == (0.9, 0.42), "sigma 0.42",
               seen=lambda: sync_spec().inputs["WL"].sets["M"])  # fmt: skip
    # its slider spans mean +- sigma: dragged to (0.6, 1.4), the Gaussian is (1.0, 0.4)
    wait_until(lambda: tuple(ve.sliders["M"].value) == pytest.approx((0.48, 1.32)),
               "M's slider at mean +- sigma", seen=lambda: ve.sliders["M"].value)  # fmt: skip
    page.evaluate(SEND, [ve.sliders["M"]._impl.uuid, [0.6, 1.4]])  # noqa: SLF001
    wait_until(lambda: sync_spec().inputs["WL"].sets["M"].points == pytest.approx((1.0, 0.4)),
               "M at (1.0, 0.4)", seen=lambda: sync_spec().inputs["WL"].sets["M"])  # fmt: skip

    # a set added: the rule table grows, the new rules are marked until edited
    _text_input(page, "New set").first.fill("XL")
    wait_until(lambda: ve.new_label.value == "XL", "the name on the server")
    page.get_by_role("button", name="Add set").first.click()
    wait_until(lambda: "XL" in sync_spec().inputs["WL"].sets, "XL added",
               seen=lambda: list(sync_spec().inputs["WL"].sets))  # fmt: skip
    assert len(sync_spec().rules) == 12 and wb.fresh_rules("sync") == (9, 10, 11)
    assert _taken(console).sync.rules == wb.controllers[0].rules
    _table(page, "sync", probe=False, want=lambda t: t["fresh"] == [9, 10, 11])
    editor_rules = wait_until(
        lambda: len(r.rules) == 12 and r if (r := editor.rules.get("sync")) else None,
        "the rule editor rebuilt with 12 rules",
    )
    wait_until(lambda: editor_rules.rules[9].label.endswith("● new"), "R10 marked new")
    _unfold(page, "Edit rules", editor_rules.rules[9])
    _pick(page, editor_rules.rules[9], "VL S · VR S")
    wait_until(lambda: wb.fresh_rules("sync") == (10, 11), "R10 no longer new",
               seen=lambda: wb.fresh_rules("sync"))  # fmt: skip
    _table(page, "sync", probe=False, want=lambda t: t["fresh"] == [10, 11])

    # a picked rule's antecedent and weight, and the AND operator
    re_ = editor_rules
    _pick(page, re_.pick, "R5")
    wait_until(lambda: re_.when["WR"].value == "M", "R5's WR antecedent shown")
    _pick(page, re_.when["WR"], "any")
    wait_until(lambda: sync_spec().rules[4].when == {"WL": "M"}, "R5 asks about WL only",
               seen=lambda: sync_spec().rules[4].when)  # fmt: skip
    re_ = wait_until(
        lambda: (r := editor.rules.get("sync")) is not editor_rules and r, "rules rebuilt"
    )
    wait_until(lambda: re_.pick.value == "R5", "R5 still picked", seen=lambda: re_.pick.value)
    _by_id(page, re_.weight).fill("0.5")
    wait_until(lambda: sync_spec().rules[4].weight == 0.5, "R5 weighs 0.5",
               seen=lambda: sync_spec().rules[4].weight)  # fmt: skip
    _pick(page, re_.and_method, "product")
    wait_until(lambda: sync_spec().and_method == "product", "AND = product")
    ctrl = _taken(console).sync
    assert ctrl.and_method == "product" and ctrl.rules[4].weight == 0.5
    t = ctrl.firing(WL=0.9, WR=2.0)
    ml, mr = ctrl.variable("WL").memberships(0.9), ctrl.variable("WR").memberships(2.0)
    assert t[4] == pytest.approx(0.5 * ml["M"]) and t[0] == pytest.approx(ml["L"] * mr["L"])

    # the set removed again: its rules go with it
    ve = editor.variables[("sync", "WL")]
    _pick(page, ve.pick, "XL")
    page.get_by_role("button", name="Remove picked set").first.click()
    wait_until(lambda: "XL" not in sync_spec().inputs["WL"].sets, "XL removed")
    assert len(sync_spec().rules) == 9 and wb.fresh_rules("sync") == ()

    # all of it in a preset: saved, the paper's put back, loaded again
    designed = wb.tuning.fuzzy
    assert wb.save(client.client_id, "designer")
    assert wb.reset_to_paper(client.client_id)
    assert wb.load(client.client_id, "designer")
    assert wb.tuning.fuzzy == designed
    assert _taken(console).sync.evaluate(WL=0.9, WR=2.0) == ctrl.evaluate(WL=0.9, WR=2.0)


def test_a_refused_number_shows_the_value_in_force_again(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, _client, editor = fresh
    ve = editor.variables[("sync", "WR")]
    _unfold(page, "Edit WR", ve.pick)
    _pick(page, ve.pick, "M")
    wait_until(lambda: ve.points[1].value == pytest.approx(0.9), "M's b in the editor")
    box = _by_id(page, ve.points[1])
    box.fill("2.5")  # beyond c: refused
    wait_until(lambda: "Refused" in ve.message.content, "the edit refused",
               seen=lambda: ve.message.content)  # fmt: skip
    assert "2.5" in ve.message.content  # the message names what was refused
    # the field shows the value in force again, on the server and on the page
    wait_until(lambda: ve.points[1].value == pytest.approx(0.9), "b put back on the server",
               seen=lambda: ve.points[1].value)  # fmt: skip
    wait_js(page, "(id) => document.getElementById(id)?.value === '0.9'",
            "b put back on the page", ve.points[1]._impl.uuid)  # fmt: skip  # noqa: SLF001
    assert console.workbench.tuning.spec("sync").inputs["WR"].sets["M"].points == (0.3, 0.9, 1.8)


def test_the_wide_workbench_gives_the_plots_room(fresh: tuple[Console, Any, Any, Any]) -> None:
    _console, page, _client, editor = fresh
    page.set_viewport_size({"width": 1400, "height": 860})
    plot = page.locator(".uplot", has=page.locator(".u-title", has_text="WL · cost")).first

    def width() -> float:
        box = plot.bounding_box()  # None while the plot is not laid out
        return 0.0 if box is None else float(box["width"])

    try:
        wait_shown_locator(page, plot, "the WL plot")
        narrow = wait_until(width, "the WL plot laid out")
        page.get_by_text("Wide workbench", exact=True).first.click()
        wait_until(lambda: editor.wide.value, "wide on the server")
        wide = wait_until(
            lambda: (w := width()) > 2.2 * narrow and w,
            "the WL plot over 2.2x as wide",
            seen=lambda: (narrow, width()),
        )
        # a 3 m universe over the plot's width: over 2 px per centimetre
        assert wide / 300.0 > 2.0
        page.get_by_text("Wide workbench", exact=True).first.click()
        wait_until(lambda: 0 < width() < 1.1 * narrow, "narrow again",
                   seen=lambda: (narrow, width()))  # fmt: skip
    finally:
        page.set_viewport_size(VIEWPORT)


def test_evaluate_against_a_baseline_the_operator_picks(
    fresh: tuple[Console, Any, Any, Any],
) -> None:
    console, page, client, editor = fresh
    wb = console.workbench
    op = client.client_id
    # a tuning saved as a preset: Evaluate against "the last saved" would be itself
    assert wb.change(op, lambda t: t.with_point("push", "VL", "S", 1, 0.03))
    assert wb.save(op, "eval-base")
    assert not wb.tuning.dirty
    wait_until(lambda: "eval-base" in editor.baseline.options, "the preset as a baseline",
               seen=lambda: editor.baseline.options)  # fmt: skip
    _by_id(page, editor.trials).fill("1")
    wait_until(lambda: editor.trials.value == 1, "1 trial", seen=lambda: editor.trials.value)
    # the paper defaults as the baseline (the default choice)
    assert editor.baseline.value == "paper defaults"
    page.get_by_role("button", name="Evaluate").click()
    status = wb.evaluator.wait(GUARD_S)
    c = status.comparison
    assert status.error is None and c is not None and not c.same
    assert c.baseline_label == "paper defaults" and c.current_label == "preset “eval-base”"
    wait_text(page, "won only by this tuning")
    # the preset itself as the baseline: the tuning in force is the baseline
    _pick(page, editor.baseline, "eval-base")
    wait_until(lambda: editor.baseline.value == "eval-base", "the preset picked")
    page.get_by_role("button", name="Evaluate").click()
    wait_until(lambda: wb.evaluator.status.comparison is not c, "a new evaluation")
    status = wb.evaluator.wait(GUARD_S)
    c2 = status.comparison
    assert c2 is not None and c2.same and c2.baseline_label == "preset “eval-base”"
    wait_text(page, "the tuning in force is the baseline")
    _pick(page, editor.baseline, "paper defaults")
