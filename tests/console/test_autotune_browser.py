"""The Fuzzy tab's Auto-tune folder in a real browser (headless Debian Chromium).

An operator's page on a loopback console runs a tiny search, validates it, applies and
saves its best candidate through the folder's controls; on a console beyond loopback a
visitor sees the folder but none of its controls, and a hand-made Start from it starts
nothing. Every wait is for a state published by the tuner (its status), the page
(``div.autotune``'s ``data-*`` attributes), the session or the file system
(conftest.py); a search's worker processes are looked at while it runs from inside the
pool (:class:`WatchedPool`), not at a moment chosen by time.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import (
    GUARD_S,
    forked_children,
    make_console,
    new_context,
    page_seen,
    sent_through,
    unlock,
    wait_shown_locator,
    wait_text,
    wait_until,
    worker_nice,
)

from console.app import Console
from console.autotune import AutoTuner
from trials.executor import TrialPool

pytestmark = pytest.mark.browser

PASSPHRASE = "tune-3"
BUDGET, K, M = 2, 2, 2
NICE = 10
SEND = """([uuid, value]) => window.__viserMutable.sendMessage(
    {type: 'GuiUpdateMessage', uuid: uuid, updates: {value: value}})"""
"""What a page sends when one of its widgets changes (a button: ``value`` True)."""


# ------------------------------------------------------------------------ helpers


class WatchedPool(TrialPool):
    """Two local workers at ``nice`` 10 that note, as each trial of a run finishes (so
    while the search that asked for it runs), the niceness of each of its worker
    processes (forked from this one)."""

    def __init__(self) -> None:
        super().__init__(2, nice=NICE)
        self.seen: list[dict[int, int]] = []

    def own_workers(self) -> set[int]:
        """This pool's worker processes (those of other pools left out)."""
        executor = self._pool  # noqa: SLF001
        mine = set(executor._processes or {}) if executor is not None else set()  # noqa: SLF001
        return mine & set(forked_children())

    def run(self, tasks: Any, progress: Any = None, cancel: Any = None) -> Any:
        def watched(done: int, n: int, r: Any) -> None:
            self.seen.append(
                {p: v for p in self.own_workers() if (v := worker_nice(p)) is not None}
            )
            if progress is not None:
                progress(done, n, r)

        return super().run(tasks, watched, cancel)


def _small_tuner(console: Console, runs_dir: Path) -> list[WatchedPool]:
    """Give the console's Auto-tune a tuner on a :class:`WatchedPool` with its studies in
    ``runs_dir`` (before any operator connects); the pools it makes."""
    pools: list[WatchedPool] = []

    def factory() -> WatchedPool:
        pools.append(WatchedPool())
        return pools[-1]

    wb = console.workbench
    wb.autotuner = wb.autotune.tuner = AutoTuner(factory, runs_dir=str(runs_dir))
    wb.evaluate_time_limit_s = 8.0
    return pools


def open_panel(console: Console, ctx: Any) -> tuple[Any, Any]:
    """A page on ``console`` and the server's handle of its client, once its panel is up."""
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


def _controls(console: Console, client: Any) -> Any:
    """The Auto-tune controls of an operator's page, once built."""
    view = console.workbench.autotune
    return wait_until(
        lambda: view._controls.get(client.client_id),  # noqa: SLF001
        "the page's Auto-tune controls",
        seen=lambda: sorted(view._controls),  # noqa: SLF001
    )


def _by_id(page: Any, handle: Any) -> Any:
    return page.locator(f"[id='{handle._impl.uuid}']")  # noqa: SLF001


def _text_input(page: Any, label: str) -> Any:
    # viser's text input is not tied to its <label>; find it through the label's row
    return (
        page.locator(f"label:text-is('{label}')").locator("xpath=ancestor::div[2]").locator("input")
    )


PLOT_TITLE = "search: score per candidate (baseline first)"


def _open_autotune(page: Any) -> None:
    """The Fuzzy tab, with the Auto-tune folder unfolded (it starts folded): its plot
    shown (the figures' ``div.autotune`` is empty, so never "visible", before a search)."""
    page.get_by_role("tab", name="Fuzzy").click()
    plot = page.locator(".u-title", has_text=PLOT_TITLE).first
    if not plot.is_visible():
        page.get_by_text("Auto-tune", exact=True).first.click()
    wait_shown_locator(page, plot, "the Auto-tune folder's plot")
    wait_shown_locator(page, page.locator("div.autotune").first, "div.autotune", "attached")


def _fill_number(page: Any, handle: Any, value: int, what: str) -> None:
    _by_id(page, handle).fill(str(value))
    wait_until(lambda: handle.value == value, f"{what} {value} on the server",
               seen=lambda: handle.value)  # fmt: skip


def _autotune_div(page: Any, what: str, **data: str) -> None:
    """Wait until the page's ``div.autotune`` has these ``data-*`` values."""
    sel = "div.autotune" + "".join(f'[data-{k}="{v}"]' for k, v in data.items())
    wait_shown_locator(page, page.locator(sel).first, f"{what} ({sel})", "attached")


# -------------------------------------------------------------------------- the operator


@pytest.fixture(scope="module")
def console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    c = make_console()
    c.workbench.presets_dir = str(tmp_path_factory.mktemp("presets"))
    yield c
    c.close()


def test_an_operator_searches_validates_applies_and_saves(
    console: Console, browser: Any, tmp_path: Path
) -> None:
    wb = console.workbench
    pools = _small_tuner(console, tmp_path / "runs")
    tuner = wb.autotuner
    ctx = new_context(browser)
    try:
        page, client = open_panel(console, ctx)
        c = _controls(console, client)
        _open_autotune(page)
        wait_shown_locator(page, page.get_by_role("button", name="Start search"), "Start search")
        assert c.space.value == "fuzzy"
        _fill_number(page, c.budget, BUDGET, "the budget")
        _fill_number(page, c.per_candidate, K, "K")
        paper = wb.tuning
        page.get_by_role("button", name="Start search").click()
        _autotune_div(page, "the search done", running="0", candidates=str(BUDGET))
        status = tuner.status
        assert status.error is None and status.space == "fuzzy" and status.budget == BUDGET
        assert status.best is not None and status.best_fuzzy is not None
        assert len(status.scores) == BUDGET + 1 and status.done == status.total == K * 3
        # the plot has the baseline and both candidates
        plot = wb.autotune.plot
        wait_until(lambda: len(plot.data[0]) == BUDGET + 1, "the plot's three points",
                   seen=lambda: plot.data)  # fmt: skip
        assert list(plot.data[0]) == [0.0, 1.0, 2.0]
        assert list(plot.data[1]) == [v for _, v in status.scores]
        assert list(plot.data[3]) == [status.scores[0][1]] * 3  # the baseline's line
        assert plot.data[2][-1] == status.best.score  # best so far
        wait_text(page, f"best, #{status.best.number} (training)")
        # the trials ran in worker processes at a lower priority than the console
        (pool,) = pools
        assert pool.seen and all(pool.seen), pool.seen
        base = os.getpriority(os.PRIO_PROCESS, 0)
        want = min(19, base + NICE)
        assert {v for seen in pool.seen for v in seen.values()} == {want}, (want, pool.seen)
        session_thread = console.session._thread  # noqa: SLF001
        assert session_thread is not None and session_thread.native_id is not None
        assert os.getpriority(os.PRIO_PROCESS, session_thread.native_id) == base
        # the best candidate's sets over the baseline's
        wait_until(lambda: wb.autotune.sets.visible, "the sets image shown",
                   seen=lambda: status.sets_png is not None)  # fmt: skip

        # validated on M held-out layouts
        _fill_number(page, c.holdout, M, "M")
        page.get_by_role("button", name="Validate on held-out layouts").click()
        _autotune_div(page, "the validation done", running="0", validated="1")
        validated = tuner.status
        assert validated.error is None and validated.holdout is not None
        assert validated.holdout_of == status.best.number
        assert validated.holdout.best.trials == M
        wait_text(page, f"held-out, {M} layouts")

        # applied: its sets are the tuning in force
        assert wb.tuning.fuzzy == paper.fuzzy
        page.get_by_role("button", name="Apply best candidate").click()
        wait_until(
            lambda: wb.tuning.fuzzy == validated.best_fuzzy,
            "the best candidate's sets in force",
            seen=lambda: wb.tuning.revision,
        )
        sync, push = wb.controllers
        assert sync.spec == validated.best_fuzzy.sync and push.spec == validated.best_fuzzy.push
        wait_text(page, f"Candidate #{status.best.number} in force.")

        # saved as a preset, with the held-out verdict
        name = "tuned-browser"
        _text_input(page, "Preset name").fill(name)
        wait_until(lambda: c.name.value == name, "the typed name on the server",
                   seen=lambda: c.name.value)  # fmt: skip
        page.get_by_role("button", name="Save as preset").click()
        path = Path(wb.presets_dir) / f"{name}.toml"
        wait_until(path.is_file, f"the preset file {path}", seen=lambda: page_seen(page))
        wait_text(page, f"Saved preset “{name}”")
        prov = tomllib.loads(path.read_text())["provenance"]
        assert prov["space"] == "fuzzy" and prov["verdict"] == validated.holdout.verdict()
        assert wb.tuning.preset is None  # saving a tuned preset does not load it
    finally:
        ctx.close()
        tuner.close()


# -------------------------------------------------------------------------- a visitor


def test_a_visitor_sees_the_folder_but_cannot_start_or_cancel_a_search(
    browser: Any, tmp_path: Path
) -> None:
    shared = make_console(host="127.0.0.2", passphrase=PASSPHRASE)
    shared.workbench.presets_dir = str(tmp_path / "presets")
    _small_tuner(shared, tmp_path / "runs")
    tuner = shared.workbench.autotuner
    ctx = new_context(browser)
    try:
        visitor, vclient = open_panel(shared, ctx)
        operator, oclient = open_panel(shared, ctx)
        _open_autotune(visitor)
        # the shared part (the plot and the figures, opened above), none of the controls
        for button in ("Start search", "Cancel search", "Apply best candidate"):
            assert visitor.get_by_role("button", name=button).count() == 0, button
        assert shared.workbench.autotune._controls.get(vclient.client_id) is None  # noqa: SLF001

        unlock(operator, shared, oclient, PASSPHRASE)
        c = _controls(shared, oclient)
        _open_autotune(operator)
        wait_shown_locator(
            operator, operator.get_by_role("button", name="Start search"), "Start search"
        )
        # a budget far beyond what runs before the cancel below, so it is mid-search
        _fill_number(operator, c.budget, 200, "the budget")
        _fill_number(operator, c.per_candidate, K, "K")

        # the visitor replays the operator's Start on its own websocket
        before = tuner.status
        gate = shared.panel.gate
        refused = len(gate.refused)
        visitor.evaluate(SEND, [c.start._impl.uuid, True])  # noqa: SLF001
        view = shared.panel.view_of(vclient.client_id)
        assert view is not None and view.access is not None
        sent_through(visitor, view.access.passphrase)
        assert not tuner.running and tuner.status is before
        # (viser may drop a message for another browser's widget before any callback;
        # what reaches the view is refused by the gate, the visitor's own id included)
        assert not shared.workbench.autotune.start(vclient.client_id, "fuzzy", BUDGET, K)
        assert gate.refused[refused:] and gate.refused[-1] == (
            vclient.client_id,
            "start auto-tuning",
        )
        assert not tuner.running and tuner.status is before

        # the same message from the operator's page does start it (not a vacuous check)
        operator.evaluate(SEND, [c.start._impl.uuid, True])  # noqa: SLF001
        wait_until(lambda: tuner.status.serial > before.serial, "the operator's search",
                   seen=lambda: tuner.status)  # fmt: skip
        started = tuner.status
        assert started.space == "fuzzy" and started.budget == 200 and started.error is None

        # the visitor's hand-made Cancel is refused too
        visitor.evaluate(SEND, [c.cancel._impl.uuid, True])  # noqa: SLF001
        sent_through(visitor, view.access.passphrase)
        assert not tuner._cancel.is_set()  # noqa: SLF001 (nobody asked it to stop)

        # the operator cancels it from the page
        cancel = operator.get_by_role("button", name="Cancel search")
        wait_shown_locator(operator, cancel, "Cancel search")
        cancel.click()
        status = tuner.wait(GUARD_S)
        assert not status.running and "cancelled" in status.message, status
        _autotune_div(operator, "the search stopped", running="0")
        wait_shown_locator(
            operator, operator.get_by_role("button", name="Start search"), "Start search again"
        )
    finally:
        ctx.close()
        shared.close()
