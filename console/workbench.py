"""The console's Fuzzy tab: a workbench for the paper's two fuzzy controllers.

For the synchronising controller (WL, WR -> VL, VR) and the pushing controller
(theta -> VL, VR) of Section III-D, in the spirit of MATLAB's Fuzzy Logic Designer:

- membership-function editor: each variable's sets drawn together in one uPlot over its
  universe, the current input (or output) of the running trial marked on it; for
  operators, each set's breakpoints as a multi-handle slider and as number inputs, and
  the universe bounds;
- rule table and rule viewer: each rule's firing strength for the current inputs as a
  bar, the inputs and outputs; operators edit the consequents (one dropdown per rule)
  and can reset them to the paper's; each table names the snapshot it shows in its
  ``data-seq`` attribute (``table.wbt[data-controller=sync]``), the state a test of the
  viewer waits for;
- control surface: VL and VR over WL x WR as heat maps (a colormap written here with
  numpy), VL and VR against theta as curves; recomputed on a worker thread after each
  change;
- defuzzification switch (eq. (4) centre average or Mamdani centroid), presets (save,
  load, reset to the paper defaults; the preset in force and unsaved changes shown), and
  an Evaluate button scoring the tuning on N seeded random trials against the last saved
  preset (or the paper defaults) on the same seeds.

Every change goes to the running controller as one :class:`~console.commands.SetFuzzy`
through :meth:`Panel.submit` (the operator gate), so it takes effect at the next tick
with no restart. The fuzzy logic stays in core: edits are :class:`~console.tuning.Tuning`
methods over ``core.fuzzy.replace_*``, which validate them; a refused edit shows core's
message next to the control and nothing in force changes. Visitors see the tab without
any controls, and a hand-made message from one reaches the same gate.

Threads: GUI callbacks (viser's pool) compute the new tuning under a lock and enqueue
it; the render thread (:meth:`Workbench.update`) draws plots, viewers and the editors'
values; a worker thread computes surfaces; :class:`~console.tuning.Evaluator` runs the
trials in background processes.
"""

from __future__ import annotations

import dataclasses
import html
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from console.autotune import AutoTuner
from console.autotune_view import AutoTuneView
from console.commands import SetControl, SetFuzzy
from console.panel import Panel
from console.session import Session
from console.snapshot import Snapshot
from console.tuning import (
    CONTROLLERS,
    DEFUZZ_LABELS,
    TITLES,
    ControllerName,
    DisplayUnit,
    EvalStatus,
    Evaluator,
    Tuning,
    consequent_options,
    format_consequent,
    parse_consequent,
    refusal,
    structure,
    unit_of,
)
from console.workbench_render import (
    OUTPUT_COLOURS,
    Surface,
    compute_surface,
    curve_data,
    header_html,
    membership_data,
    paper_rules,
    results_html,
    rgba,
    rules_html,
    set_colours,
)
from core.config import Config, ConfigError, FuzzyConfig, config_from_dict
from core.decision import FuzzyTrace
from core.fuzzy import FuzzyController, Variable
from core.fuzzy_spec import ControllerSpec, VariableSpec
from core.presets import check_name, list_presets, read_preset, save_preset

__all__ = ["Workbench"]

logger = logging.getLogger(__name__)

PLOT_HZ = 4.0
"""Rule viewer and input markers refresh rate [Hz]."""
NO_PRESET = "(no presets yet)"
_DEFUZZ_BY_LABEL = {v: k for k, v in DEFUZZ_LABELS.items()}

_DESCRIPTION = {
    "WL": "cost of the left role",
    "WR": "cost of the right role",
    "VL": "left fish speed",
    "VR": "right fish speed",
    "theta": "box heading − goal bearing",
}
# ------------------------------------------------------------------- per browser


@dataclass
class _VarEditor:
    """One variable's editor in one operator's browser."""

    controller: ControllerName
    variable: str
    unit: DisplayUnit
    folder: viser.GuiFolderHandle
    universe: viser.GuiVector2Handle
    sliders: dict[str, viser.GuiMultiSliderHandle[float]]
    """One multi-handle slider per set: its breakpoints."""
    pick: viser.GuiDropdownHandle[str]
    """The set whose breakpoints ``points`` shows."""
    points: list[viser.GuiNumberHandle[float]]
    """The picked set's breakpoints a-d as numbers (unused ones hidden)."""
    message: viser.GuiMarkdownHandle
    synced_universe: tuple[float, float] | None = None
    synced_points: tuple[str, tuple[float, ...]] | None = None


@dataclass(frozen=True, slots=True)
class _RuleEditor:
    """One controller's rule consequents in one operator's browser."""

    folder: viser.GuiFolderHandle
    rules: list[viser.GuiDropdownHandle[str]]
    reset: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle


@dataclass
class _Editor:
    """The workbench controls of one operator's browser."""

    client: viser.ClientHandle
    tools: viser.GuiFolderHandle
    defuzz: viser.GuiDropdownHandle[str]
    presets: viser.GuiDropdownHandle[str]
    name: viser.GuiTextHandle
    """The preset name to save as."""
    message: viser.GuiMarkdownHandle
    trials: viser.GuiNumberHandle[int]
    seed: viser.GuiNumberHandle[int]
    evaluate: viser.GuiButtonHandle
    cancel: viser.GuiButtonHandle
    eval_message: viser.GuiMarkdownHandle
    variables: dict[tuple[str, str], _VarEditor] = field(default_factory=dict)
    rules: dict[str, _RuleEditor] = field(default_factory=dict)
    shown: int = -1
    """Tuning revision the widgets show (-1: resync)."""
    presets_shown: int = -1


@dataclass
class _ControllerUI:
    """The shared (every browser) part of one controller's folder."""

    folder: viser.GuiFolderHandle
    plots: dict[str, viser.GuiUplotHandle]
    """Each variable's membership functions."""
    rules: viser.GuiHtmlHandle
    """The rule viewer."""
    heatmap: viser.GuiImageHandle | None
    """The control surface of a controller with two inputs."""
    curves: viser.GuiUplotHandle | None
    """The control curves of a controller with one input."""
    caption: viser.GuiMarkdownHandle


# -------------------------------------------------------------------------- workbench


class Workbench:
    """The Fuzzy tab of one console.

    Args:
        server: the viser server.
        session: the session (its controller is retuned with SetFuzzy).
        panel: the panel (its ``fuzzy_tab``, and :meth:`Panel.submit`, the gate).
        config: the configuration; ``config.fuzzy`` is the tuning in force at start and
            ``config.console.presets_dir`` the presets folder.
        preset: the preset ``config.fuzzy`` came from (``--preset``), if any.
        evaluator: runs evaluations (default: :class:`~console.tuning.Evaluator`).
        autotuner: runs the Auto-tune searches (default:
            :class:`~console.autotune.AutoTuner`).
        plot_hz: refresh rate of the rule viewer and the markers [Hz].

    Attributes:
        evaluate_time_limit_s: simulated time limit of each evaluation trial [s]
            (None: ``config.episode.time_limit_s``).
        refusals: (client id, message) of refused edits, newest last (for tests).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        panel: Panel,
        config: Config,
        *,
        preset: str | None = None,
        evaluator: Evaluator | None = None,
        autotuner: AutoTuner | None = None,
        plot_hz: float = PLOT_HZ,
    ) -> None:
        self.server = server
        self.session = session
        self.panel = panel
        self.config = config
        self.presets_dir = config.console.presets_dir
        self.evaluator = evaluator if evaluator is not None else Evaluator(config)
        self.autotuner = autotuner if autotuner is not None else AutoTuner()
        self.evaluate_time_limit_s: float | None = None
        self.refusals: list[tuple[int | None, str]] = []
        self._plot_period = 1.0 / plot_hz
        saved = config.fuzzy if preset else FuzzyConfig()
        self._tuning = Tuning(fuzzy=config.fuzzy, saved=saved, preset=preset)
        self._lock = threading.Lock()
        """Guards the tuning: edits are computed and enqueued under it, in order."""
        self._gui_lock = threading.RLock()
        """Guards the GUI structure (editors being built, rebuilds)."""
        self._editors: dict[int, _Editor] = {}
        self._visitor_notes: dict[int, viser.GuiMarkdownHandle] = {}
        self._ui: dict[str, _ControllerUI] = {}
        self._structure = structure(config.fuzzy)
        self._structure_rev = self._tuning.revision
        self._presets_serial = 0
        self._closing = threading.Event()
        # render-thread state
        self._header_key: tuple[int, str | None, bool] | None = None
        self._last_plot = 0.0
        self._plot_key: dict[str, tuple[int, float | None]] = {}
        self._rules_key: dict[str, str] = {}
        self._eval_serial = -1
        self._surface: dict[str, tuple[int, Surface]] = {}
        """Per controller: (tuning revision, its surface), written by the worker."""
        self._surface_rev = -1
        self._surface_shown: dict[str, tuple[int, object]] = {}
        """Per controller: (revision, marker) drawn last (a pixel, or a rounded input)."""
        self._surface_due = threading.Event()
        self._controllers = self._tuning.controllers()

        self._build_shared()
        self.autotune = AutoTuneView(self, self.autotuner)
        panel.operator_hooks.append(self._on_operator)  # on connect and on unlocking
        server.on_client_connect(self._on_any_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._surface_thread = threading.Thread(
            target=self._surface_loop, name="boxfish-workbench-surface", daemon=True
        )
        self._surface_thread.start()
        self._surface_due.set()

    # --- public state ------------------------------------------------------------------
    @property
    def tuning(self) -> Tuning:
        """The tuning in force (as sent to the session)."""
        return self._tuning

    @property
    def controllers(self) -> tuple[FuzzyController, FuzzyController]:
        """The (sync, push) controllers last sent to the session (the ones in force from
        its next tick)."""
        return self._controllers

    def editor_of(self, client_id: int) -> _Editor | None:
        with self._gui_lock:
            return self._editors.get(client_id)

    def close(self) -> None:
        self._closing.set()
        self._surface_due.set()
        self.evaluator.close()
        self.autotuner.close()

    # --- shared GUI --------------------------------------------------------------------
    def _build_shared(self) -> None:
        gui = self.server.gui
        with self.panel.fuzzy_tab:
            self.header = gui.add_html(header_html(self._tuning), order=1)
            self.score = gui.add_folder("Score this tuning", order=3, expand_by_default=True)
            with self.score:
                self.progress = gui.add_progress_bar(0.0, order=3.5, visible=False)
                self.results = gui.add_html(results_html(EvalStatus()), order=3.6)
        for k, name in enumerate(CONTROLLERS):
            self._ui[name] = self._build_controller(name, 10.0 + k)

    def _build_controller(self, name: ControllerName, order: float) -> _ControllerUI:
        gui = self.server.gui
        spec = self._tuning.spec(name)
        ctrl = self._tuning.controller(name)
        title = f"{TITLES[name]}: {', '.join(spec.inputs)} → {', '.join(spec.outputs)}"
        with self.panel.fuzzy_tab:
            folder = gui.add_folder(title, order=order, expand_by_default=name == "sync")
        plots: dict[str, viser.GuiUplotHandle] = {}
        heatmap: viser.GuiImageHandle | None = None
        curves: viser.GuiUplotHandle | None = None
        with folder:
            for k, v in enumerate([*spec.inputs, *spec.outputs]):
                plots[v] = self._add_membership_plot(ctrl.variable(v), 10.0 * k + 1.0)
            rules = gui.add_html(rules_html(name, spec, paper_rules(name), None), order=100.0)
            caption = gui.add_markdown("", order=199.0)
            if len(spec.inputs) == 2:
                blank = np.full((10, 10, 3), 255, dtype=np.uint8)
                heatmap = gui.add_image(blank, format="png", order=200.0)
                caption.content = (
                    f"**Control surface** over {' × '.join(spec.inputs)} (ring: the current inputs)"
                )
            elif len(spec.inputs) == 1:
                curves = self._add_curves(name, spec, 200.0)
                caption.content = f"**Control curves** against {next(iter(spec.inputs))}"
        return _ControllerUI(folder, plots, rules, heatmap, curves, caption)

    def _add_membership_plot(self, var: Variable, order: float) -> viser.GuiUplotHandle:
        unit = unit_of(var.name)
        colours = set_colours(len(var.terms))
        series = [uplot.Series(label=f"{var.name} [{unit.label}]")]
        for label, colour in zip(var.terms, colours, strict=True):
            series.append(
                uplot.Series(
                    label=label,
                    stroke=colour,
                    fill=rgba(colour, 0.08),
                    width=2,
                    points={"show": False},
                )
            )
        series.append(
            uplot.Series(
                label="now", stroke="#111827", width=1.5, dash=(4, 3), points={"show": False}
            )
        )
        lo, hi = var.universe
        return self.server.gui.add_uplot(
            data=membership_data(var, unit),
            series=tuple(series),
            title=f"{var.name} · {_DESCRIPTION.get(var.name, '')} [{unit.label}]",
            scales={
                "x": uplot.Scale(time=False, auto=False, range=(unit.show(lo), unit.show(hi))),
                "y": uplot.Scale(auto=False, range=(0.0, 1.05)),
            },
            legend=uplot.Legend(show=True, live=False),
            height=140,
            aspect=2.0,
            order=order,
        )

    def _add_curves(
        self, name: ControllerName, spec: ControllerSpec, order: float
    ) -> viser.GuiUplotHandle:
        (x_name,) = spec.inputs
        xu = unit_of(x_name)
        lo, hi = spec.inputs[x_name].universe
        outs = list(spec.outputs)
        series = [uplot.Series(label=f"{x_name} [{xu.label}]")]
        for o in outs:
            series.append(
                uplot.Series(
                    label=o,
                    stroke=OUTPUT_COLOURS.get(o, "#334155"),
                    width=2,
                    points={"show": False},
                )
            )
        series.append(
            uplot.Series(
                label="now", stroke="#111827", width=1.5, dash=(4, 3), points={"show": False}
            )
        )
        x = np.linspace(lo, hi, 3)
        zeros = np.zeros(3)
        ou = unit_of(outs[0]) if outs else xu
        top = max((ou.show(spec.outputs[o].universe[1]) for o in outs), default=1.0)
        return self.server.gui.add_uplot(
            data=(x * xu.scale, *([zeros] * len(outs)), np.full(3, np.nan)),
            series=tuple(series),
            title=f"{', '.join(outs)} [{ou.label}] against {x_name} [{xu.label}]",
            scales={
                "x": uplot.Scale(time=False, auto=False, range=(xu.show(lo), xu.show(hi))),
                # a fixed range: uPlot's auto-range does not skip the marker's NaNs
                "y": uplot.Scale(auto=False, range=(0.0, 1.05 * top)),
            },
            legend=uplot.Legend(show=True, live=False),
            height=160,
            aspect=2.0,
            order=order,
        )

    # --- clients ---------------------------------------------------------------------
    def _on_any_connect(self, client: viser.ClientHandle) -> None:
        if self.panel.access.is_operator(client.client_id):
            return
        # every `with` on a server container is under the GUI lock: viser refuses a
        # container entered from two threads at once
        with self._gui_lock:
            if client.client_id in self._editors:
                return
            with self.panel.fuzzy_tab:
                note = client.gui.add_markdown(
                    "<small>View-only: operators tune the sets here; you see the tuning in "
                    "force, the rules firing and the surfaces live.</small>",
                    order=1.5,
                )
            self._visitor_notes[client.client_id] = note

    def _on_operator(self, client: viser.ClientHandle) -> None:
        """Build the editors in a browser that is (or just became) an operator's."""
        with self._gui_lock:
            if client.client_id in self._editors:
                return
            note = self._visitor_notes.pop(client.client_id, None)
            if note is not None:
                note.remove()
            # built whole, then published (the render thread takes the same lock); a
            # failure is logged at the panel's operator-hook boundary
            ed = self._build_tools(client)
            self.autotune.build(client)
            for name in CONTROLLERS:
                self._build_controller_editors(ed, name)
            self._editors[client.client_id] = ed

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._gui_lock:
            self._editors.pop(client.client_id, None)
            self._visitor_notes.pop(client.client_id, None)
            self.autotune.drop(client.client_id)

    # --- operator controls -------------------------------------------------------------
    def _build_tools(self, client: viser.ClientHandle) -> _Editor:
        """One operator's tuning, preset and evaluation controls (its editor, without the
        variables' and rules' editors yet)."""
        gui = client.gui
        t = self._tuning
        with self.panel.fuzzy_tab:
            tools = gui.add_folder("Tuning and presets", order=2, expand_by_default=True)
        with tools:
            defuzz = gui.add_dropdown(
                "Defuzzify",
                tuple(DEFUZZ_LABELS.values()),
                initial_value=DEFUZZ_LABELS[t.fuzzy.defuzz],
                hint="eq. (4): weighted average of the output sets' centres; centroid: "
                "Mamdani (clip, max, centre of area)",
                order=2.1,
            )
            options = self._preset_options()
            presets = gui.add_dropdown(
                "Preset",
                options,
                initial_value=t.preset if t.preset in options else None,
                order=2.2,
            )
            load = gui.add_button("Load preset", icon=viser.Icon.FOLDER_OPEN, order=2.3)
            name = gui.add_text("Save as", t.preset or "", hint="letters, digits, - _ .", order=2.4)
            save = gui.add_button("Save preset", icon=viser.Icon.DEVICE_FLOPPY, order=2.5)
            paper = gui.add_button(
                "Reset to paper defaults",
                icon=viser.Icon.REFRESH,
                order=2.6,
                hint="The paper's sets and rules, eq. (4)",
            )
            message = gui.add_markdown("", order=2.7)
        with self.score:
            trials = gui.add_number("Trials N", 100, min=1, max=5000, step=1, order=3.1)
            seed = gui.add_number("First seed", 0, min=0, max=2**31 - 1, step=1, order=3.2)
            evaluate = gui.add_button(
                "Evaluate",
                icon=viser.Icon.CHART_BAR,
                order=3.3,
                hint="N seeded random trials with this tuning and with the last saved preset "
                "(or the paper defaults), same seeds",
            )
            cancel = gui.add_button(
                "Cancel evaluation", icon=viser.Icon.X, order=3.4, visible=False
            )
            eval_message = gui.add_markdown("", order=3.45)

        ed = _Editor(
            client=client,
            tools=tools,
            defuzz=defuzz,
            presets=presets,
            name=name,
            message=message,
            trials=trials,
            seed=seed,
            evaluate=evaluate,
            cancel=cancel,
            eval_message=eval_message,
            presets_shown=self._presets_serial,
        )

        @ed.defuzz.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            method = _DEFUZZ_BY_LABEL.get(str(event.target.value), str(event.target.value))
            self.change(event.client_id, lambda t: t.with_defuzz(method), where=ed.message)

        @load.on_click
        def _(event: viser.GuiEvent) -> None:
            self.load(event.client_id, str(ed.presets.value), where=ed.message)

        @save.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save(event.client_id, str(ed.name.value).strip(), where=ed.message)

        @paper.on_click
        def _(event: viser.GuiEvent) -> None:
            self.reset_to_paper(event.client_id, where=ed.message)

        @ed.evaluate.on_click
        def _(event: viser.GuiEvent) -> None:
            try:
                trials, seed = int(ed.trials.value), int(ed.seed.value)
            except (TypeError, ValueError):
                self._say(ed.eval_message, "N and the seed must be whole numbers.", error=True)
                return
            self.evaluate(event.client_id, trials, seed, where=ed.eval_message)

        @ed.cancel.on_click
        def _(event: viser.GuiEvent) -> None:
            if self._gate(event.client_id, "cancel an evaluation"):
                self.evaluator.cancel()

        return ed

    def _build_controller_editors(self, ed: _Editor, name: ControllerName) -> None:
        ui = self._ui[name]
        spec = self._tuning.spec(name)
        for k, v in enumerate([*spec.inputs, *spec.outputs]):
            var = spec.inputs[v] if v in spec.inputs else spec.outputs[v]
            with ui.folder:
                ed.variables[(name, v)] = self._build_var_editor(ed, name, v, var, 10.0 * k + 2.0)
        with ui.folder:
            ed.rules[name] = self._build_rule_editor(ed, name, spec)

    def _build_var_editor(
        self, ed: _Editor, name: ControllerName, v: str, var: VariableSpec, order: float
    ) -> _VarEditor:
        gui = ed.client.gui
        unit = unit_of(v)
        lo, hi = (float(b) for b in var.universe)
        folder = gui.add_folder(f"Edit {v}", order=order, expand_by_default=False)
        with folder:
            universe = gui.add_vector2(
                f"Universe [{unit.label}]",
                (_round(unit.show(lo), unit), _round(unit.show(hi), unit)),
                step=unit.step,
                hint="Breakpoints on an edge follow it",
                order=0.0,
            )
            sliders: dict[str, viser.GuiMultiSliderHandle[float]] = {}
            for j, (label, s) in enumerate(var.sets.items()):
                sliders[label] = gui.add_multi_slider(
                    label,
                    min=unit.show(lo),
                    max=unit.show(hi),
                    step=unit.step,
                    initial_value=tuple(unit.show(p) for p in s.points),
                    hint=f"{s.shape} {label}: drag a breakpoint",
                    order=1.0 + 0.01 * j,
                )
            labels = tuple(var.sets)
            pick = gui.add_dropdown("Set", labels, initial_value=labels[0], order=2.0)
            first = var.sets[labels[0]]
            points: list[viser.GuiNumberHandle[float]] = []
            for i, letter in enumerate("abcd"):
                value = _round(unit.show(first.points[i]), unit) if i < len(first.points) else 0.0
                points.append(
                    gui.add_number(
                        f"{letter} [{unit.label}]",
                        value,
                        step=unit.step,
                        visible=i < len(first.points),
                        order=3.0 + 0.01 * i,
                    )
                )
            message = gui.add_markdown("", order=4.0)
        ve = _VarEditor(name, v, unit, folder, universe, sliders, pick, points, message)
        ve.synced_universe = (lo, hi)
        ve.synced_points = (labels[0], tuple(first.points))

        @universe.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            cur = self._var(name, v).universe
            shown = tuple(float(x) for x in event.target.value)
            new = tuple(_typed(s, c, unit) for s, c in zip(shown, cur, strict=True))
            self.change(
                event.client_id, lambda t: t.with_universe(name, v, new[0], new[1]), where=message
            )

        for label, slider in sliders.items():

            @slider.on_update
            def _(event: viser.GuiEvent, label: str = label) -> None:
                if event.client is None:
                    return
                var_now = self._var(name, v)
                cur = var_now.sets[label].points
                shown = tuple(float(x) for x in event.target.value)
                if len(shown) != len(cur):
                    return
                lo_, hi_ = var_now.universe
                new = tuple(
                    _snap(_from_shown(s, c, unit), lo_, hi_)
                    for s, c in zip(shown, cur, strict=True)
                )
                if new == tuple(cur):
                    return
                self.change(
                    event.client_id,
                    lambda t: t.with_points(name, v, label, new),
                    where=message,
                    resync=True,
                )

        @pick.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            self._show_points(ve, self._var(name, v), str(event.target.value))

        for i, box in enumerate(points):

            @box.on_update
            def _(event: viser.GuiEvent, i: int = i) -> None:
                if event.client is None:
                    return
                label = str(pick.value)
                var_now = self._var(name, v)
                s = var_now.sets.get(label)
                if s is None or i >= len(s.points):
                    return
                try:
                    shown = float(event.target.value)
                except (TypeError, ValueError):
                    return
                new = _snap(_typed(shown, s.points[i], unit), *var_now.universe)
                if new == s.points[i]:
                    return
                ok = self.change(
                    event.client_id,
                    lambda t: t.with_point(name, v, label, i, new),
                    where=message,
                )
                if ok:
                    ve.synced_points = (label, self._var(name, v).sets[label].points)

        return ve

    def _build_rule_editor(
        self, ed: _Editor, name: ControllerName, spec: ControllerSpec
    ) -> _RuleEditor:
        gui = ed.client.gui
        folder = gui.add_folder("Edit rules", order=101.0, expand_by_default=False)
        options = tuple(format_consequent(c) for c in consequent_options(spec))
        inputs = list(spec.inputs)
        handles: list[viser.GuiDropdownHandle[str]] = []
        with folder:
            for k, rule in enumerate(spec.rules):
                when = " ".join(rule.when.get(n, "·") for n in inputs)
                text = " AND ".join(f"{n} is {rule.when[n]}" for n in inputs if n in rule.when)
                handles.append(
                    gui.add_dropdown(
                        f"R{k + 1}  {when}",
                        options,
                        initial_value=format_consequent(rule.then),
                        hint=f"IF {text} THEN …",
                        order=float(k),
                    )
                )
            reset = gui.add_button(
                "Reset to paper rules", icon=viser.Icon.REFRESH, order=float(len(spec.rules))
            )
            message = gui.add_markdown("", order=float(len(spec.rules)) + 0.5)
        for k, handle in enumerate(handles):

            @handle.on_update
            def _(event: viser.GuiEvent, k: int = k) -> None:
                if event.client is None:
                    return
                text = str(event.target.value)

                def edit(t: Tuning) -> Tuning:
                    return t.with_consequent(name, k, parse_consequent(text, t.spec(name)))

                self.change(event.client_id, edit, where=message, resync=True)

        @reset.on_click
        def _(event: viser.GuiEvent) -> None:
            self.change(
                event.client_id, lambda t: t.with_paper_rules(name), where=message, resync=True
            )

        return _RuleEditor(folder, handles, reset, message)

    # --- the operations (any thread) ----------------------------------------------------
    def change(
        self,
        client_id: int | None,
        edit: Callable[[Tuning], Tuning],
        *,
        where: viser.GuiMarkdownHandle | None = None,
        resync: bool = False,
        send_all: bool = False,
    ) -> bool:
        """Apply ``edit`` to the tuning in force and send it to the session.

        The new tuning is built (and validated by core) from the current one under the
        lock and sent through :meth:`Panel.submit`; only if the sender is an operator
        does it become the tuning in force. A refused edit writes its reason into
        ``where`` (a markdown next to the control) and changes nothing.

        Args:
            client_id: the browser asking.
            edit: ``Tuning -> Tuning``; raises ConfigError to refuse.
            where: the markdown for the outcome, if any.
            resync: after a refusal, put the sender's widgets back to the tuning in force
                (sliders and dropdowns; typed numbers are left for the operator to fix).
            send_all: send both controllers even if one did not change (a preset).

        Returns:
            Whether the edit is in force.
        """
        client = self._client(client_id)
        with self._lock:
            old = self._tuning
            try:
                new = edit(old)
                sync = new.controller("sync") if send_all or _differs(old, new, "sync") else None
                push = new.controller("push") if send_all or _differs(old, new, "push") else None
            except ConfigError as e:
                text = refusal(e)
                self.refusals.append((client_id, text))
                del self.refusals[:-50]
                self._say(where, text, error=True)
                if resync:
                    self._resync(client_id)
                return False
            if sync is not None or push is not None:
                if not self.panel.submit(client_id, SetFuzzy(sync=sync, push=push), client=client):
                    self._resync(client_id)
                    return False
            elif not self._gate(client_id, "change the fuzzy tuning"):
                return False
            # controllers first: whoever sees the new tuning also gets its controllers
            self._controllers = (sync or self._controllers[0], push or self._controllers[1])
            self._tuning = new
        self._say(where, "")
        self._surface_due.set()
        return True

    def save(
        self, client_id: int | None, name: str, *, where: viser.GuiMarkdownHandle | None = None
    ) -> bool:
        """Save the tuning in force as preset ``name`` (atomic TOML in the presets folder)."""
        if not self._gate(client_id, "save a preset"):
            return False
        try:
            check_name(name)  # a name from a browser, never a path
        except ConfigError as e:
            self._say(where, f"Refused — {e.message}.", error=True)
            return False
        with self._lock:
            t = self._tuning
            try:
                path = save_preset(t.fuzzy, name, self.presets_dir)
            except (ConfigError, OSError) as e:
                self._say(where, f"Refused — could not save: {e}", error=True)
                return False
            self._tuning = t.saved_as(name)
        self._presets_serial += 1
        self._say(where, f"Saved preset “{name}” ({path}).")
        return True

    def load(
        self, client_id: int | None, name: str, *, where: viser.GuiMarkdownHandle | None = None
    ) -> bool:
        """Load preset ``name``: validated first; a bad file changes nothing."""
        if not self._gate(client_id, "load a preset"):
            return False
        if name == NO_PRESET or not name:
            self._say(where, "No preset chosen.", error=True)
            return False
        try:
            fuzzy, control, _ = read_preset(name, self.presets_dir)
        except ConfigError as e:
            self._say(where, f"Refused preset “{name}” — {e}. Nothing changed.", error=True)
            self.refusals.append((client_id, str(e)))
            return False
        # a tuned preset's gains first: a refusal there leaves the sets as they were too
        if control and not self.set_gains(client_id, control, where=where):
            return False
        ok = self.change(client_id, lambda t: t.loaded(name, fuzzy), where=where, send_all=True)
        if ok:
            self._say(where, f"Loaded preset “{name}”.")
        return ok

    def set_gains(
        self,
        client_id: int | None,
        keys: Mapping[str, Any],
        *,
        where: viser.GuiMarkdownHandle | None = None,
    ) -> bool:
        """Put ``[control]`` keys in force (a tuned candidate's or preset's gains): one
        SetControl through the gate; Evaluate and Auto-tune then run with them too."""
        try:
            config = config_from_dict({"control": dict(keys)}, base=self.session.config)
        except ConfigError as e:
            self._say(where, f"Refused — {e}. Nothing changed.", error=True)
            return False
        client = self._client(client_id)
        if not self.panel.submit(client_id, SetControl(config.control), client=client):
            return False
        self.evaluator.config = dataclasses.replace(self.evaluator.config, control=config.control)
        return True

    def reset_to_paper(
        self, client_id: int | None, *, where: viser.GuiMarkdownHandle | None = None
    ) -> bool:
        """The paper's sets, rules and eq. (4) (no preset)."""
        ok = self.change(
            client_id, lambda t: t.loaded(None, FuzzyConfig()), where=where, send_all=True
        )
        if ok:
            self._say(where, "Paper defaults in force.")
        return ok

    def evaluate(
        self,
        client_id: int | None,
        trials: int,
        seed: int = 0,
        *,
        where: viser.GuiMarkdownHandle | None = None,
    ) -> bool:
        """Score the tuning in force against its baseline on ``trials`` paired trials."""
        if not self._gate(client_id, "evaluate a tuning"):
            return False
        if not 1 <= trials <= 5000 or seed < 0:
            self._say(where, "N must be 1-5000 and the seed >= 0.", error=True)
            return False
        t = self._tuning
        started = self.evaluator.start(
            t.fuzzy,
            t.saved,
            trials=trials,
            seed=seed,
            time_limit_s=self.evaluate_time_limit_s,
            current_label=f"this tuning (rev. {t.revision})" if t.dirty else t.baseline_label,
            baseline_label=t.baseline_label,
        )
        if not started:
            self._say(where, "An evaluation is already running.", error=True)
            return False
        self._say(where, "")
        return True

    def config_in_force(self) -> Config:
        """The session's configuration with the tuning in force (an Auto-tune baseline)."""
        return self.session.config.replace(fuzzy=self._tuning.fuzzy)

    def presets_changed(self) -> None:
        """A preset was written: the browsers' preset lists refresh."""
        self._presets_serial += 1

    # --- helpers ---------------------------------------------------------------------
    def _gate(self, client_id: int | None, what: str) -> bool:
        """The operator check for actions that are not session commands."""
        return self.panel.gate.allow(client_id, what, client=self._client(client_id))

    def _client(self, client_id: int | None) -> viser.ClientHandle | None:
        if client_id is None:
            return None
        return self.server.get_clients().get(client_id)

    def _resync(self, client_id: int | None) -> None:
        ed = self._editors.get(client_id) if client_id is not None else None
        if ed is not None:
            ed.shown = -1

    @staticmethod
    def _say(where: viser.GuiMarkdownHandle | None, text: str, *, error: bool = False) -> None:
        """Write an outcome next to the control it is about (a gone browser costs
        nothing: viser buffers the update)."""
        if where is None:
            return
        content = (
            f'<span style="color:#b91c1c">⚠ {html.escape(text)}</span>'
            if error
            else (f'<span style="color:#166534">{html.escape(text)}</span>' if text else "")
        )
        if where.content != content:
            where.content = content

    def _var(self, name: ControllerName, variable: str) -> VariableSpec:
        spec = self._tuning.spec(name)
        return spec.inputs[variable] if variable in spec.inputs else spec.outputs[variable]

    def _preset_options(self) -> tuple[str, ...]:
        try:
            names = list_presets(self.presets_dir)
        except OSError:
            names = []
        return tuple(names) or (NO_PRESET,)

    def _show_points(self, ve: _VarEditor, var: VariableSpec, label: str) -> None:
        s = var.sets.get(label)
        if s is None:
            return
        for i, box in enumerate(ve.points):
            if i < len(s.points):
                value = _round(ve.unit.show(s.points[i]), ve.unit)
                if box.value != value:
                    box.value = value
                if not box.visible:
                    box.visible = True
            elif box.visible:
                box.visible = False
        ve.synced_points = (label, tuple(s.points))

    # --- render thread ---------------------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Refresh what changed: header, editors, viewers, markers, surfaces, scores.

        Call it every render tick; it never blocks on a browser being built (that
        frame is skipped).
        """
        if not self._gui_lock.acquire(blocking=False):
            return
        try:
            t = self._tuning
            if t.revision != self._structure_rev:
                self._structure_rev = t.revision
                if structure(t.fuzzy) != self._structure:
                    self._rebuild(t)
            key = (t.revision, t.preset, t.dirty)
            if key != self._header_key:
                self._header_key = key
                self.header.content = header_html(t)
            for ed in list(self._editors.values()):
                try:
                    self._sync_editor(ed, t)
                except Exception:  # one browser's failure must not stop the others' updates
                    logger.exception("syncing the fuzzy editors of client %d", ed.client.client_id)
            now = time.monotonic()
            if now - self._last_plot >= self._plot_period:
                self._last_plot = now
                self._show_live(snap, t)
            status = self.evaluator.status
            if status.serial != self._eval_serial:
                self._eval_serial = status.serial
                self._show_status(status)
            self.autotune.update()
        finally:
            self._gui_lock.release()

    def _rebuild(self, t: Tuning) -> None:
        """A preset with other sets or rules: new plots and editors."""
        self._structure = structure(t.fuzzy)
        for k, name in enumerate(CONTROLLERS):
            # replaced in place, never popped: readers on other threads always find
            # a controller's UI (the old one until the new one is in)
            self._ui[name].folder.remove()  # takes the operators' editors along
            self._ui[name] = self._build_controller(name, 10.0 + k)
        self._plot_key.clear()
        self._rules_key.clear()
        self._surface_shown.clear()
        for ed in self._editors.values():
            ed.variables.clear()
            ed.rules.clear()
            for name in CONTROLLERS:
                self._build_controller_editors(ed, name)
            ed.shown = -1

    def _sync_editor(self, ed: _Editor, t: Tuning) -> None:
        if ed.presets_shown != self._presets_serial and ed.presets is not None:
            ed.presets_shown = self._presets_serial
            options = self._preset_options()
            if tuple(ed.presets.options) != options:
                ed.presets.options = options
            if t.preset in options and ed.presets.value != t.preset:
                ed.presets.value = t.preset
        running = self.evaluator.running
        if ed.evaluate is not None and ed.evaluate.disabled != running:
            ed.evaluate.disabled = running
            ed.cancel.visible = running
        if ed.shown == t.revision:
            return
        ed.shown = t.revision
        label = DEFUZZ_LABELS[t.fuzzy.defuzz]
        if ed.defuzz is not None and ed.defuzz.value != label:
            ed.defuzz.value = label
        for (name, v), ve in ed.variables.items():
            spec = t.spec(name)  # type: ignore[arg-type]
            var = spec.inputs[v] if v in spec.inputs else spec.outputs[v]
            self._sync_var(ve, var)
        for name, re_ in ed.rules.items():
            spec = t.spec(name)  # type: ignore[arg-type]
            for handle, rule in zip(re_.rules, spec.rules, strict=False):
                text = format_consequent(rule.then)
                if handle.value != text:
                    handle.value = text

    def _sync_var(self, ve: _VarEditor, var: VariableSpec) -> None:
        u = ve.unit
        lo, hi = (float(b) for b in var.universe)
        if ve.synced_universe != (lo, hi):
            ve.synced_universe = (lo, hi)
            shown_u = (_round(u.show(lo), u), _round(u.show(hi), u))
            if tuple(ve.universe.value) != shown_u:  # not what its operator just typed
                ve.universe.value = shown_u
            for slider in ve.sliders.values():
                slider.min, slider.max = u.show(lo), u.show(hi)
        half = 0.5 * u.step + 1e-9
        for label, slider in ve.sliders.items():
            s = var.sets.get(label)
            if s is None:
                continue
            shown = tuple(u.show(p) for p in s.points)
            if len(slider.value) != len(shown) or any(
                abs(a - b) > half for a, b in zip(slider.value, shown, strict=True)
            ):
                slider.value = shown
        picked = str(ve.pick.value)
        s = var.sets.get(picked)
        if s is not None and ve.synced_points != (picked, tuple(s.points)):
            self._show_points(ve, var, picked)

    # --- live views ------------------------------------------------------------------
    def _traces(self, snap: Snapshot, t: Tuning) -> dict[str, tuple[FuzzyTrace | None, str]]:
        """Per controller: the trace to show and a note about it."""
        d = snap.decision
        got = {tr.controller: tr for tr in d.fuzzy} if d is not None else {}
        out: dict[str, tuple[FuzzyTrace | None, str]] = {}
        sync = got.get("sync")
        out["sync"] = (sync, "" if sync is not None else "the box is not seen")
        push = got.get("push")
        if push is not None:
            out["push"] = (push, "pushing: both fish in SYN")
        elif d is not None and d.box is not None:
            # not pushing yet: what the pushing controller in force would do at this
            # theta (core evaluates; nothing is sent)
            try:
                preview = self._controllers[1].evaluate_trace(theta=d.theta)
                out["push"] = (preview, "preview at the current θ: the fish are not both pushing")
            except (ConfigError, TypeError, ValueError):
                out["push"] = (None, "")
        else:
            out["push"] = (None, "the box is not seen")
        return out

    def _show_live(self, snap: Snapshot, t: Tuning) -> None:
        traces = self._traces(snap, t)
        for name in CONTROLLERS:
            ui = self._ui.get(name)
            if ui is None:
                continue
            spec = t.spec(name)
            trace, note = traces.get(name, (None, ""))
            ctrl_vars = {**spec.inputs, **spec.outputs}
            values: dict[str, float] = {}
            if trace is not None:
                values.update(trace.inputs)
                values.update(trace.outputs)
            for v, plot in ui.plots.items():
                marker = values.get(v)
                key = (t.revision, None if marker is None else round(marker, 5))
                if self._plot_key.get(f"{name}.{v}") == key:
                    continue
                self._plot_key[f"{name}.{v}"] = key
                var = Variable.from_spec(v, ctrl_vars[v])
                unit = unit_of(v)
                plot.data = membership_data(var, unit, marker)
                lo, hi = var.universe
                rng = (unit.show(lo), unit.show(hi))
                scales = plot.scales or {}
                if tuple(scales.get("x", {}).get("range", ())) != rng:
                    plot.scales = {
                        "x": uplot.Scale(time=False, auto=False, range=rng),
                        "y": uplot.Scale(auto=False, range=(0.0, 1.05)),
                    }
            content = rules_html(name, spec, paper_rules(name), trace, note=note, seq=snap.seq)
            if self._rules_key.get(name) != content:
                self._rules_key[name] = content
                ui.rules.content = content
            self._surface_marker(name, ui, trace)

    def _surface_marker(self, name: str, ui: _ControllerUI, trace: FuzzyTrace | None) -> None:
        """Draw the latest surface with the current inputs marked (when either changed)."""
        got = self._surface.get(name)
        if got is None:
            return
        rev, result = got
        point = [trace.inputs.get(v) for v in result.grid] if trace is not None else []
        if result.heatmap is not None and ui.heatmap is not None:
            hm = result.heatmap
            x, y = (point[0], point[1]) if len(point) == 2 else (None, None)
            px = hm.pixel(next(iter(hm.panels)), x, y) if x is not None and y is not None else None
            key = (rev, px)
            if self._surface_shown.get(name) != key:
                self._surface_shown[name] = key
                ui.heatmap.image = hm.with_marker(x, y)
            return
        if len(result.grid) != 1 or ui.curves is None:
            return
        ((x_name, xs),) = result.grid.items()
        x = point[0] if point else None
        key = (rev, None if x is None else round(x, 4))
        if self._surface_shown.get(name) == key:
            return
        self._surface_shown[name] = key
        ui.curves.data = curve_data(result, x)
        unit_x = unit_of(x_name)
        ou = unit_of(next(iter(result.values))) if result.values else unit_x
        spec = self._tuning.spec(name)  # type: ignore[arg-type]
        hi = max((ou.show(v.universe[1]) for v in spec.outputs.values()), default=1.0)
        rng = (unit_x.show(float(xs[0])), unit_x.show(float(xs[-1])))
        scales = {
            "x": uplot.Scale(time=False, auto=False, range=rng),
            "y": uplot.Scale(auto=False, range=(0.0, 1.05 * hi)),
        }
        if ui.curves.scales != scales:  # a universe changed
            ui.curves.scales = scales

    def _surface_loop(self) -> None:
        """Worker: recompute the surfaces of the latest tuning when it changes."""
        while not self._closing.is_set():
            self._surface_due.wait(0.5)
            self._surface_due.clear()
            if self._closing.is_set():
                return
            t = self._tuning
            if t.revision == self._surface_rev:
                continue
            try:
                for name in CONTROLLERS:
                    self._surface[name] = (t.revision, compute_surface(t.controller(name)))
                self._surface_rev = t.revision
            except Exception:  # the worker must outlive one bad tuning
                logger.exception("computing the control surfaces of revision %d", t.revision)

    # --- header and scores -------------------------------------------------------------
    def _show_status(self, s: EvalStatus) -> None:
        self.progress.visible = s.running or 0 < s.done < s.total
        self.progress.value = round(100.0 * s.fraction, 1)
        self.progress.animated = s.running
        self.results.content = results_html(s)


# ------------------------------------------------------------------------- helpers


def _differs(old: Tuning, new: Tuning, name: ControllerName) -> bool:
    a, b = old.fuzzy, new.fuzzy
    return (
        old.spec(name) != new.spec(name)
        or a.defuzz != b.defuzz
        or a.centroid_resolution != b.centroid_resolution
    )


def _round(v: float, unit: DisplayUnit) -> float:
    """A shown value rounded below the input step (keeps the widgets tidy)."""
    digits = max(0, -math.floor(math.log10(unit.step))) + 2
    return round(v, digits)


def _typed(shown: float, current_si: float, unit: DisplayUnit) -> float:
    """The SI value a typed number means (the current one if it is what is shown)."""
    if shown == _round(unit.show(current_si), unit):
        return float(current_si)
    return unit.si(shown)


def _from_shown(shown: float, current_si: float, unit: DisplayUnit) -> float:
    """The SI value a widget means: the current one if the widget still shows it
    (within half a step), so untouched breakpoints keep their exact values."""
    if abs(shown - unit.show(current_si)) <= 0.5 * unit.step + 1e-9:
        return float(current_si)
    return unit.si(shown)


def _snap(v: float, lo: float, hi: float) -> float:
    """Values within rounding of a universe edge are the edge (shoulders stay shoulders)."""
    tol = 1e-9 * (hi - lo)
    if abs(v - lo) <= tol:
        return float(lo)
    if abs(v - hi) <= tol:
        return float(hi)
    return v
