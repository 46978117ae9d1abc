"""The Fuzzy tab's Auto-tune folder (viser): what :class:`console.autotune.AutoTuner`
does, shown and driven.

Every browser sees the folder: a live uPlot of the search (each candidate's score,
the best so far, the baseline), the figures, and the best candidate's sets drawn over
the baseline's. Operators also get its controls: the space, the budget and K,
**Start** / **Cancel**, **Validate on held-out layouts**, **Apply** (the candidate in
force, like an edit: its sets through the workbench, its gains as one
:class:`~console.commands.SetControl`) and **Save as preset**. Every action passes the
workbench's operator gate on the server, so a visitor's hand-made message changes
nothing.
"""

from __future__ import annotations

import html
import io
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
import viser.uplot as uplot

from console.autotune import AutoTuner, TuneStatus
from core.config import ConfigError
from trials.space import SPACES

if TYPE_CHECKING:
    from console.workbench import Workbench

__all__ = ["AutoTuneView"]


@dataclass
class _Controls:
    space: Any
    budget: viser.GuiNumberHandle[int]
    per_candidate: viser.GuiNumberHandle[int]
    start: viser.GuiButtonHandle
    cancel: viser.GuiButtonHandle
    holdout: viser.GuiNumberHandle[int]
    validate: viser.GuiButtonHandle
    apply: viser.GuiButtonHandle
    name: viser.GuiTextHandle
    save: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle


def _plot_data(s: TuneStatus) -> tuple[np.ndarray, ...]:
    """x = candidate index (0 = the baseline), score, best so far, the baseline's."""
    n = len(s.scores)
    x = np.arange(n, dtype=float)
    y = np.array([v for _i, v in s.scores], dtype=float)
    if n == 0:
        return (x, y, y, y)
    others = y.copy()
    others[0] = -np.inf
    best = np.maximum.accumulate(others)
    best[0] = y[0]
    return (x, y, best, np.full(n, y[0]))


def status_html(s: TuneStatus) -> str:
    """The figures of the search (``div.autotune[data-serial]``: the state tests wait on)."""
    rows = []
    if s.baseline is not None:
        b = s.baseline
        rows.append(("baseline (training)", f"{b.successes}/{b.trials}", f"{b.score:.3f}"))
    if s.best is not None:
        c = s.best
        rows.append(
            (f"best, #{c.number} (training)", f"{c.successes}/{c.trials}", f"{c.score:.3f}")
        )
    h = s.holdout
    body = "".join(
        f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td><td>{html.escape(c)}</td></tr>"
        for a, b, c in rows
    )
    table = f"<table><tr><th></th><th>success</th><th>score</th></tr>{body}</table>" if rows else ""
    held = ""
    if h is not None:
        lo, hi = h.best.ci
        blo, bhi = h.baseline.ci
        held = (
            f"<p>held-out, {h.best.trials} layouts: best {100 * h.best.rate:.1f} % "
            f"({100 * lo:.0f}–{100 * hi:.0f}), baseline {100 * h.baseline.rate:.1f} % "
            f"({100 * blo:.0f}–{100 * bhi:.0f}), p = {h.p_value:.3g}: "
            f"<b>{'beats the baseline' if h.better else 'does not beat the baseline'}</b></p>"
        )
    msg = html.escape(s.error or s.message)
    colour = "#b91c1c" if s.error else "#374151"
    return (
        f'<div class="autotune" data-serial="{s.serial}" data-running="{int(s.running)}" '
        f'data-candidates="{max(0, len(s.scores) - 1)}" '
        f'data-validated="{int(s.holdout is not None)}" style="font-size:0.8em">'
        f'<p style="color:{colour}">{msg}</p>{table}{held}</div>'
    )


class AutoTuneView:
    """The Auto-tune folder of one console (module docstring)."""

    def __init__(self, workbench: Workbench, tuner: AutoTuner, order: float = 4.0) -> None:
        self.wb = workbench
        self.tuner = tuner
        self._controls: dict[int, _Controls] = {}
        self._serial = -1
        self._png_shown: bytes | None = None
        self._lock = threading.Lock()
        gui = workbench.server.gui
        with workbench.panel.fuzzy_tab:
            self.folder = gui.add_folder("Auto-tune", order=order, expand_by_default=False)
        with self.folder:
            self.plot = gui.add_uplot(
                data=_plot_data(TuneStatus()),
                series=(
                    uplot.Series(label="candidate"),
                    uplot.Series(
                        label="score", stroke="#457b9d", width=0, points={"show": True, "size": 5}
                    ),
                    uplot.Series(label="best so far", stroke="#e76f51", width=2),
                    uplot.Series(label="baseline", stroke="#2a9d8f", width=1.5, dash=(5, 4)),
                ),
                title="search: score per candidate (baseline first)",
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
                legend=uplot.Legend(show=True, live=False),
                height=160,
                aspect=2.0,
                order=4.9,
            )
            self.progress = gui.add_progress_bar(0.0, visible=False, order=4.91)
            self.figures = gui.add_html(status_html(TuneStatus()), order=4.92)
            self.sets = gui.add_image(
                np.zeros((2, 2, 3), dtype=np.uint8), visible=False, order=4.95
            )

    # --- operators ---------------------------------------------------------------------
    def build(self, client: viser.ClientHandle) -> None:
        """The controls of one operator's browser (inside the shared folder)."""
        gui = client.gui
        with self.folder:
            space = gui.add_dropdown(
                "Space",
                SPACES,
                initial_value="fuzzy",
                hint="fuzzy: every breakpoint of both controllers' sets; control: the tunable "
                "gains; all: both",
                order=4.1,
            )
            budget = gui.add_number("Budget (candidates)", 24, min=1, max=2000, step=1, order=4.2)
            per = gui.add_number("Layouts per candidate K", 20, min=1, max=1000, step=1, order=4.3)
            start = gui.add_button("Start search", icon=viser.Icon.PLAYER_PLAY, order=4.4)
            cancel = gui.add_button("Cancel search", icon=viser.Icon.X, order=4.45, visible=False)
            holdout = gui.add_number("Held-out layouts M", 100, min=1, max=5000, step=1, order=4.5)
            validate = gui.add_button(
                "Validate on held-out layouts",
                icon=viser.Icon.CHECKS,
                order=4.55,
                hint="the best candidate and the baseline on M layouts no candidate was "
                "scored on, paired",
            )
            apply = gui.add_button(
                "Apply best candidate",
                icon=viser.Icon.CHECK,
                order=4.6,
                hint="put it in force, like an edit",
            )
            name = gui.add_text("Preset name", "", hint="letters, digits, - _ .", order=4.65)
            save = gui.add_button("Save as preset", icon=viser.Icon.DEVICE_FLOPPY, order=4.7)
            message = gui.add_markdown("", order=4.75)
        c = _Controls(
            space, budget, per, start, cancel, holdout, validate, apply, name, save, message
        )
        with self._lock:
            self._controls[client.client_id] = c

        @start.on_click
        def _(event: viser.GuiEvent) -> None:
            try:
                b, k = int(c.budget.value), int(c.per_candidate.value)
            except (TypeError, ValueError):
                self.wb._say(c.message, "Budget and K must be whole numbers.", error=True)
                return
            self.start(event.client_id, str(c.space.value), b, k, where=c.message)

        @cancel.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.wb._gate(event.client_id, "cancel auto-tuning"):
                self.tuner.cancel()

        @validate.on_click
        def _(event: viser.GuiEvent) -> None:
            try:
                m = int(c.holdout.value)
            except (TypeError, ValueError):
                self.wb._say(c.message, "M must be a whole number.", error=True)
                return
            self.validate(event.client_id, m, where=c.message)

        @apply.on_click
        def _(event: viser.GuiEvent) -> None:
            self.apply(event.client_id, where=c.message)

        @save.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save(event.client_id, str(c.name.value).strip(), where=c.message)

    def drop(self, client_id: int) -> None:
        with self._lock:
            self._controls.pop(client_id, None)

    # --- the actions (any thread; each gated) ------------------------------------------
    def start(
        self,
        client_id: int | None,
        space: str,
        budget: int,
        per_candidate: int,
        *,
        where: Any = None,
    ) -> bool:
        if not self.wb._gate(client_id, "start auto-tuning"):
            return False
        if space not in SPACES:
            self.wb._say(where, f"Unknown space {space!r}.", error=True)
            return False
        config = self.wb.config_in_force()
        try:
            started = self.tuner.start(
                config,
                space,
                budget=budget,
                per_candidate=per_candidate,
                time_limit_s=self.wb.evaluate_time_limit_s,
            )
        except ConfigError as e:
            self.wb._say(where, f"Refused — {e}.", error=True)
            return False
        if not started:
            self.wb._say(where, "A search is already running.", error=True)
            return False
        self.wb._say(where, "")
        return True

    def validate(self, client_id: int | None, holdout: int, *, where: Any = None) -> bool:
        if not self.wb._gate(client_id, "validate a tuned candidate"):
            return False
        try:
            ok = self.tuner.validate(holdout)
        except ConfigError as e:
            self.wb._say(where, f"Refused — {e}.", error=True)
            return False
        if not ok:
            self.wb._say(where, "Nothing to validate yet, or a run is under way.", error=True)
            return False
        self.wb._say(where, "")
        return True

    def apply(self, client_id: int | None, *, where: Any = None) -> bool:
        """The best candidate in force: its sets as an edit, its gains as SetControl."""
        if not self.wb._gate(client_id, "apply a tuned candidate"):
            return False
        s = self.tuner.status
        if s.best_fuzzy is None:
            self.wb._say(where, "No candidate yet.", error=True)
            return False
        fuzzy = s.best_fuzzy
        # the gains first: a refusal there leaves the sets as they were too
        if s.best_control and not self.wb.set_gains(client_id, s.best_control, where=where):
            return False
        if not self.wb.change(client_id, lambda t: t.with_fuzzy(fuzzy), where=where):
            return False
        best = s.best
        self.wb._say(where, f"Candidate #{best.number if best else '?'} in force.")
        return True

    def save(self, client_id: int | None, name: str, *, where: Any = None) -> bool:
        if not self.wb._gate(client_id, "save a tuned preset"):
            return False
        from core.presets import check_name, save_preset

        try:
            check_name(name)  # a name from a browser, never a path
        except ConfigError as e:
            self.wb._say(where, f"Refused — {e.message}.", error=True)
            return False
        parts = self.tuner.preset_parts()
        if parts is None:
            self.wb._say(where, "No candidate yet.", error=True)
            return False

        fuzzy, control, prov = parts
        try:
            path = save_preset(
                fuzzy,
                name,
                self.wb.presets_dir,
                note=f"Auto-tune: {prov.get('verdict', '')}",
                control=control,
                provenance=prov,
                force=False,
            )
        except (ConfigError, OSError) as e:
            self.wb._say(where, f"Refused — {e}.", error=True)
            return False
        self.wb.presets_changed()
        self.wb._say(where, f"Saved preset “{name}” ({path}).")
        return True

    # --- render thread -------------------------------------------------------------------
    def update(self) -> None:
        s = self.tuner.status
        if s.serial == self._serial:
            return
        self._serial = s.serial
        self.plot.data = _plot_data(s)
        self.progress.visible = s.running
        self.progress.value = round(100.0 * s.fraction, 1)
        self.progress.animated = s.running
        self.figures.content = status_html(s)
        if s.sets_png is not None and s.sets_png is not self._png_shown:
            self._png_shown = s.sets_png
            from PIL import Image

            self.sets.image = np.asarray(Image.open(io.BytesIO(s.sets_png)).convert("RGB"))
            self.sets.visible = True
        with self._lock:
            controls = list(self._controls.values())
        for c in controls:
            c.start.visible = not s.running
            c.cancel.visible = s.running
            ready = s.best is not None and not s.running
            c.validate.disabled = not ready
            c.apply.disabled = s.best_fuzzy is None
            c.save.disabled = s.best_fuzzy is None
