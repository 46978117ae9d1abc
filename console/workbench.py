"""The console's Fuzzy tab: a workbench for the paper's two fuzzy controllers.

For the synchronising controller (WL, WR -> VL, VR) and the pushing controller
(theta -> VL, VR) of Section III-D, in the spirit of MATLAB's Fuzzy Logic Designer:

- membership-function editor: each variable's sets drawn together in one uPlot over its
  universe, the current input (or output) of the running trial marked on it; for
  operators, each set's breakpoints as a multi-handle slider and as number inputs (a
  Gaussian's mean and sigma; its slider spans mean +- sigma), its shape (triangle,
  trapezoid, shoulder, Gaussian), adding and removing sets, and the universe bounds;
- rule table and rule viewer: each rule's firing strength for the current inputs as a
  bar, the inputs and outputs; operators edit the consequents (one dropdown per rule),
  a picked rule's antecedents (a set, or any) and weight, the AND operator (min or
  product), and can reset the consequents to the paper's; rules that adding or removing
  a set made are marked new until edited; each table names the snapshot it shows in its
  ``data-seq`` attribute (``table.wbt[data-controller=sync]``), the state a test of the
  viewer waits for;
- probe: an operator sets the inputs by hand (WL, WR; theta) while the run is paused or
  not running, and the rule viewer, the plots' markers and the surface's ring show the
  controller in force there (it is evaluated, never stepped; ``data-probe`` on the
  table); "Live input" or starting the run gives the trial's inputs back;
- a wide layout: "Wide workbench" widens that operator's docked panel, so the plots and
  sliders have room (breakpoints are typed to the input step, 1 cm for costs);
- control surface: VL and VR over WL x WR as heat maps (a colormap written here with
  numpy), VL and VR against theta as curves; recomputed on a worker thread after each
  change;
- defuzzification switch (eq. (4) centre average or Mamdani centroid), presets (save,
  load, reset to the paper defaults; the preset in force and unsaved changes shown), and
  an Evaluate button scoring the tuning on N seeded random trials against a baseline the
  operator picks (the paper defaults or any preset) on the same seeds.

Every change goes to the running controller as one :class:`~console.commands.SetFuzzy`
through :meth:`Panel.submit` (the operator gate), so it takes effect at the next tick
with no restart. The fuzzy logic stays in core: edits are :class:`~console.tuning.Tuning`
methods over ``core.fuzzy_spec``'s edits, which validate them; a refused edit shows
core's message next to the control, the control shows the value in force again, and
nothing in force changes. Visitors see the tab without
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from console.access import handle_removed
from console.autotune import AutoTuner
from console.autotune_view import AutoTuneView
from console.commands import SetControl, SetFuzzy
from console.panel import PANEL_WIDTH_PX, Panel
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
from core.fuzzy_spec import (
    AND_METHODS,
    SHAPES,
    ControllerSpec,
    SetSpec,
    VariableSpec,
    add_set,
    remove_set,
    replace_and,
    replace_antecedent,
    replace_weight,
    reshape_set,
    shoulder_side,
)
from core.presets import check_name, list_presets, read_preset, save_preset

__all__ = ["Workbench"]

logger = logging.getLogger(__name__)

PLOT_HZ = 4.0
"""Rule viewer and input markers refresh rate [Hz]."""
NO_PRESET = "(no presets yet)"
PAPER_BASELINE = "paper defaults"
"""The Evaluate baseline that is the paper's sets and rules (the others are presets)."""
WIDE_PX = 900
"""The docked panel's width in an operator's browser with "Wide workbench" on [px]."""
ANY = "any"
"""A rule's antecedent that does not ask about an input."""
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
    """One multi-handle slider per set: its breakpoints (a Gaussian's mean +- sigma)."""
    pick: viser.GuiDropdownHandle[str]
    """The set whose breakpoints ``points`` shows."""
    points: list[viser.GuiNumberHandle[float]]
    """The picked set's breakpoints a-d (a Gaussian's mean, sigma) as numbers (unused
    ones hidden)."""
    shape: viser.GuiDropdownHandle[str]
    """The picked set's shape (:data:`core.fuzzy_spec.SHAPES`)."""
    new_label: viser.GuiTextHandle
    add: viser.GuiButtonHandle
    remove: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle
    synced_universe: tuple[float, float] | None = None
    synced_points: tuple[str, SetSpec] | None = None


@dataclass(frozen=True, slots=True)
class _RuleEditor:
    """One controller's rules in one operator's browser."""

    folder: viser.GuiFolderHandle
    rules: list[viser.GuiDropdownHandle[str]]
    """Each rule's consequents."""
    reset: viser.GuiButtonHandle
    message: viser.GuiMarkdownHandle
    and_method: viser.GuiDropdownHandle[str]
    pick: viser.GuiDropdownHandle[str]
    """The rule whose antecedents and weight ``when`` and ``weight`` show."""
    when: dict[str, viser.GuiDropdownHandle[str]]
    """The picked rule's set of each input (or ``any``)."""
    weight: viser.GuiNumberHandle[float]


@dataclass(frozen=True, slots=True)
class _ProbeEditor:
    """One controller's probe in one operator's browser: its inputs set by hand."""

    folder: viser.GuiFolderHandle
    sliders: dict[str, viser.GuiSliderHandle[float]]
    """One slider per input, in its display unit."""
    live: viser.GuiButtonHandle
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
    baseline: viser.GuiDropdownHandle[str]
    """What Evaluate compares with: the paper defaults or a preset."""
    evaluate: viser.GuiButtonHandle
    cancel: viser.GuiButtonHandle
    eval_message: viser.GuiMarkdownHandle
    wide: viser.GuiCheckboxHandle
    variables: dict[tuple[str, str], _VarEditor] = field(default_factory=dict)
    rules: dict[str, _RuleEditor] = field(default_factory=dict)
    probes: dict[str, _ProbeEditor] = field(default_factory=dict)
    picked_sets: dict[tuple[str, str], str] = field(default_factory=dict)
    """The set each variable editor shows, kept across rebuilds."""
    picked_rules: dict[str, int] = field(default_factory=dict)
    """The rule each rule editor shows, kept across rebuilds."""
    opened: set[str] = field(default_factory=set)
    """Editor folders this operator has used: rebuilt open."""
    shown: int = -1
    """Tuning revision the widgets show (-1: resync)."""
    presets_shown: int = -1
    probe_running: bool | None = None
    """Whether the probe sliders show as disabled (a run is under way)."""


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
        self._probe: dict[str, dict[str, float]] = {}
        """Per controller being probed: its inputs set by hand [SI] (under the lock)."""
        self._fresh: dict[str, frozenset[tuple[tuple[str, str], ...]]] = {}
        """Per controller: the antecedents of rules made by adding or removing a set and
        not edited since (marked new)."""
        self._used_folders: set[str] = set()
        """Controllers whose folder an operator has worked in: rebuilt open."""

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
            folder = gui.add_folder(
                title, order=order, expand_by_default=name == "sync" or name in self._used_folders
            )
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
            wide = gui.add_checkbox(
                "Wide workbench",
                False,
                hint="Widen this browser's panel: room for the plots and sliders",
                order=2.8,
            )
        with self.score:
            trials = gui.add_number("Trials N", 100, min=1, max=5000, step=1, order=3.1)
            seed = gui.add_number("First seed", 0, min=0, max=2**31 - 1, step=1, order=3.2)
            baselines = self._baseline_options()
            baseline = gui.add_dropdown(
                "Baseline",
                baselines,
                initial_value=PAPER_BASELINE,
                hint="What this tuning is compared with: the paper defaults or a preset",
                order=3.25,
            )
            evaluate = gui.add_button(
                "Evaluate",
                icon=viser.Icon.CHART_BAR,
                order=3.3,
                hint="N seeded random trials with this tuning and with the baseline, same seeds",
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
            baseline=baseline,
            evaluate=evaluate,
            cancel=cancel,
            eval_message=eval_message,
            wide=wide,
            presets_shown=self._presets_serial,
        )

        @wide.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            # this browser's layout only: no gate (a visitor has no such checkbox)
            width = WIDE_PX if bool(event.target.value) else PANEL_WIDTH_PX
            event.client.gui.main_panel.set_width(width)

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
            self.evaluate(
                event.client_id,
                trials,
                seed,
                baseline=str(ed.baseline.value),
                where=ed.eval_message,
            )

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
            ed.probes[name] = self._build_probe_editor(ed, name, spec)
            ed.rules[name] = self._build_rule_editor(ed, name, spec)

    def _build_var_editor(
        self, ed: _Editor, name: ControllerName, v: str, var: VariableSpec, order: float
    ) -> _VarEditor:
        gui = ed.client.gui
        unit = unit_of(v)
        lo, hi = (float(b) for b in var.universe)
        where = f"{name}.{v}"
        folder = gui.add_folder(f"Edit {v}", order=order, expand_by_default=where in ed.opened)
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
                gauss = s.shape == "gaussian"
                sliders[label] = gui.add_multi_slider(
                    label,
                    min=unit.show(lo),
                    max=unit.show(hi),
                    step=unit.step,
                    initial_value=tuple(unit.show(p) for p in _slider_si(s, lo, hi)),
                    hint=f"gaussian {label}: drag mean ± sigma"
                    if gauss
                    else f"{_shape_of(s, (lo, hi))} {label}: drag a breakpoint",
                    order=1.0 + 0.01 * j,
                )
            labels = tuple(var.sets)
            picked = ed.picked_sets.get((name, v))
            picked = picked if picked in var.sets else labels[0]
            pick = gui.add_dropdown("Set", labels, initial_value=picked, order=2.0)
            first = var.sets[picked]
            shape = gui.add_dropdown(
                "Shape",
                SHAPES,
                initial_value=_shape_of(first, (lo, hi)),
                hint="The picked set's shape, over about the same centre and support",
                order=2.1,
            )
            points: list[viser.GuiNumberHandle[float]] = []
            names = _point_names(first)
            for i in range(4):
                value = _round(unit.show(first.points[i]), unit) if i < len(first.points) else 0.0
                points.append(
                    gui.add_number(
                        f"{names[i] if i < len(names) else 'abcd'[i]} [{unit.label}]",
                        value,
                        step=unit.step,
                        visible=i < len(first.points),
                        order=3.0 + 0.01 * i,
                    )
                )
            new_label = gui.add_text("New set", "", hint="letters, digits and _", order=3.5)
            add = gui.add_button("Add set", icon=viser.Icon.PLUS, order=3.6)
            remove = gui.add_button("Remove picked set", icon=viser.Icon.TRASH, order=3.7)
            message = gui.add_markdown("", order=4.0)
        ve = _VarEditor(
            controller=name,
            variable=v,
            unit=unit,
            folder=folder,
            universe=universe,
            sliders=sliders,
            pick=pick,
            points=points,
            shape=shape,
            new_label=new_label,
            add=add,
            remove=remove,
            message=message,
        )
        ve.synced_universe = (lo, hi)
        ve.synced_points = (picked, first)
        key = f"fuzzy.{name}"

        def used() -> None:
            ed.opened.add(where)
            self._used_folders.add(name)

        def refused_value() -> None:
            # the field shows the value in force again (item 5.7)
            ve.synced_points = None
            ve.synced_universe = None
            self._resync(ed.client.client_id)

        @universe.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            used()
            cur = self._var(name, v).universe
            shown = tuple(float(x) for x in event.target.value)
            new = tuple(_typed(s, c, unit) for s, c in zip(shown, cur, strict=True))
            ok = self.change(
                event.client_id, lambda t: t.with_universe(name, v, new[0], new[1]), where=message
            )
            if not ok:
                refused_value()

        for label, slider in sliders.items():

            @slider.on_update
            def _(event: viser.GuiEvent, label: str = label) -> None:
                if event.client is None:
                    return
                var_now = self._var(name, v)
                s = var_now.sets.get(label)
                if s is None:
                    return
                lo_, hi_ = var_now.universe
                cur = _slider_si(s, lo_, hi_)
                shown = tuple(float(x) for x in event.target.value)
                if len(shown) != len(cur):
                    return
                got = tuple(
                    _snap(_from_shown(x, c, unit), lo_, hi_)
                    for x, c in zip(shown, cur, strict=True)
                )
                if got == tuple(cur):
                    return
                used()
                new = _points_of_slider(s, got)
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
            ed.picked_sets[(name, v)] = str(event.target.value)
            self._show_points(ve, self._var(name, v), str(event.target.value))

        @shape.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            label, want = str(pick.value), str(event.target.value)
            var_now = self._var(name, v)
            s = var_now.sets.get(label)
            if s is None or _shape_of(s, var_now.universe) == want:
                return
            used()
            ok = self.change(
                event.client_id,
                _spec_edit(name, lambda sp: reshape_set(sp, v, label, want, key=key)),
                where=message,
            )
            if not ok:
                refused_value()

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
                    refused_value()
                    return
                new = _typed(shown, s.points[i], unit)
                if s.shape != "gaussian" or i == 0:
                    new = _snap(new, *var_now.universe)
                if new == s.points[i]:
                    return
                used()
                ok = self.change(
                    event.client_id,
                    lambda t: t.with_point(name, v, label, i, new),
                    where=message,
                )
                if ok:
                    ve.synced_points = (label, self._var(name, v).sets[label])
                else:
                    refused_value()

        @add.on_click
        def _(event: viser.GuiEvent) -> None:
            label = str(new_label.value).strip()
            used()
            added: list[int] = []

            def edit(t: Tuning) -> Tuning:
                spec, rows = add_set(t.spec(name), v, label, key=key)
                added[:] = rows
                return t.with_spec(name, spec)

            def mark(old: Tuning, new: Tuning) -> None:
                self._mark_new(name, new.spec(name), added)

            if self.change(event.client_id, edit, where=message, on_success=mark):
                ed.picked_sets[(name, v)] = label
                rules = f" and {len(added)} rule(s), marked new" if added else ""
                self._say(message, f"Added set {label}{rules}.")

        @remove.on_click
        def _(event: viser.GuiEvent) -> None:
            label = str(pick.value)
            used()
            changed: list[int] = []

            def edit(t: Tuning) -> Tuning:
                spec, rows = remove_set(t.spec(name), v, label, key=key)
                changed[:] = rows
                return t.with_spec(name, spec)

            def mark(old: Tuning, new: Tuning) -> None:
                self._mark_new(name, new.spec(name), changed)

            if self.change(event.client_id, edit, where=message, on_success=mark):
                ed.picked_sets.pop((name, v), None)
                self._say(message, f"Removed set {label}.")

        return ve

    def _build_probe_editor(
        self, ed: _Editor, name: ControllerName, spec: ControllerSpec
    ) -> _ProbeEditor:
        gui = ed.client.gui
        where = f"{name}.probe"
        folder = gui.add_folder("Probe by hand", order=99.0, expand_by_default=where in ed.opened)
        sliders: dict[str, viser.GuiSliderHandle[float]] = {}
        with folder:
            for k, n in enumerate(spec.inputs):
                unit = unit_of(n)
                lo, hi = (float(b) for b in spec.inputs[n].universe)
                now = self._probe.get(name, {}).get(n, (lo + hi) / 2.0)
                sliders[n] = gui.add_slider(
                    f"{n} [{unit.label}]",
                    min=unit.show(lo),
                    max=unit.show(hi),
                    step=unit.step,
                    initial_value=_round(unit.show(now), unit),
                    hint=f"{n} set by hand (paused or not running)",
                    order=float(k),
                )
            live = gui.add_button("Live input", icon=viser.Icon.PLAYER_PLAY, order=10.0)
            message = gui.add_markdown(
                "<small>Moving a slider evaluates the controller in force at those inputs "
                "(the run paused or not running); Live input, or starting the run, gives "
                "the trial's inputs back.</small>",
                order=11.0,
            )
        pe = _ProbeEditor(folder, sliders, live, message)

        for slider in sliders.values():

            @slider.on_update
            def _(event: viser.GuiEvent) -> None:
                if event.client is None:
                    return
                ed.opened.add(where)
                self._used_folders.add(name)
                inputs = {n: unit_of(n).si(float(h.value)) for n, h in sliders.items()}
                self.probe(event.client_id, name, inputs, where=message)

        @live.on_click
        def _(event: viser.GuiEvent) -> None:
            self.release(event.client_id, name, where=message)

        return pe

    def _build_rule_editor(
        self, ed: _Editor, name: ControllerName, spec: ControllerSpec
    ) -> _RuleEditor:
        gui = ed.client.gui
        where = f"{name}.rules"
        folder = gui.add_folder("Edit rules", order=101.0, expand_by_default=where in ed.opened)
        options = tuple(format_consequent(c) for c in consequent_options(spec))
        inputs = list(spec.inputs)
        handles: list[viser.GuiDropdownHandle[str]] = []
        n = float(len(spec.rules))
        key = f"fuzzy.{name}"
        with folder:
            and_method: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "AND",
                tuple(str(m) for m in AND_METHODS),
                initial_value=spec.and_method,
                hint="How a rule's antecedents combine: min (the paper's) or product",
                order=-1.0,
            )
            for k, rule in enumerate(spec.rules):
                handles.append(
                    gui.add_dropdown(
                        self._rule_label(name, spec, k),
                        options,
                        initial_value=format_consequent(rule.then),
                        hint=f"IF {_antecedent_text(rule.when, inputs)} THEN …",
                        order=float(k),
                    )
                )
            picked = min(ed.picked_rules.get(name, 0), len(spec.rules) - 1)
            rule = spec.rules[picked]
            pick = gui.add_dropdown(
                "Rule",
                tuple(f"R{k + 1}" for k in range(len(spec.rules))),
                initial_value=f"R{picked + 1}",
                hint="The rule whose antecedents and weight are edited below",
                order=n + 0.1,
            )
            when = {
                v: gui.add_dropdown(
                    f"IF {v} is",
                    (*spec.inputs[v].sets, ANY),
                    initial_value=rule.when.get(v, ANY),
                    order=n + 0.2 + 0.01 * i,
                )
                for i, v in enumerate(inputs)
            }
            weight = gui.add_number(
                "Weight", rule.weight, min=0.0, max=1.0, step=0.01, order=n + 0.3
            )
            reset = gui.add_button("Reset to paper rules", icon=viser.Icon.REFRESH, order=n + 0.4)
            message = gui.add_markdown("", order=n + 0.5)
        re_ = _RuleEditor(folder, handles, reset, message, and_method, pick, when, weight)

        def used() -> None:
            ed.opened.add(where)
            self._used_folders.add(name)

        def edited(k: int) -> Callable[[Tuning, Tuning], None]:
            def unmark(old: Tuning, new: Tuning) -> None:
                self._unmark(name, old.spec(name), k)

            return unmark

        for k, handle in enumerate(handles):

            @handle.on_update
            def _(event: viser.GuiEvent, k: int = k) -> None:
                if event.client is None:
                    return
                used()
                text = str(event.target.value)

                def edit(t: Tuning) -> Tuning:
                    return t.with_consequent(name, k, parse_consequent(text, t.spec(name)))

                self.change(event.client_id, edit, where=message, resync=True, on_success=edited(k))

        @pick.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            ed.picked_rules[name] = _rule_index(str(event.target.value))
            self._show_rule(re_, self._tuning.spec(name), ed.picked_rules[name])

        for v, dd in when.items():

            @dd.on_update
            def _(event: viser.GuiEvent, v: str = v) -> None:
                if event.client is None:
                    return
                k = _rule_index(str(pick.value))
                value = str(event.target.value)
                label = None if value == ANY else value
                spec_now = self._tuning.spec(name)
                if k >= len(spec_now.rules) or spec_now.rules[k].when.get(v) == label:
                    return
                used()
                ed.picked_rules[name] = k
                self.change(
                    event.client_id,
                    _spec_edit(name, lambda sp: replace_antecedent(sp, k, v, label, key=key)),
                    where=message,
                    resync=True,
                    on_success=edited(k),
                )

        @weight.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            k = _rule_index(str(pick.value))
            spec_now = self._tuning.spec(name)
            try:
                w = float(event.target.value)
            except (TypeError, ValueError):
                w = math.nan
            if k < len(spec_now.rules) and spec_now.rules[k].weight == w:
                return
            used()
            self.change(
                event.client_id,
                _spec_edit(name, lambda sp: replace_weight(sp, k, w, key=key)),
                where=message,
                resync=True,
                on_success=edited(k),
            )

        @and_method.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            method = str(event.target.value)
            if self._tuning.spec(name).and_method == method:
                return
            used()
            self.change(
                event.client_id,
                _spec_edit(name, lambda sp: replace_and(sp, method, key=key)),
                where=message,
                resync=True,
            )

        @reset.on_click
        def _(event: viser.GuiEvent) -> None:
            used()
            self.change(
                event.client_id, lambda t: t.with_paper_rules(name), where=message, resync=True
            )

        return re_

    # --- the operations (any thread) ----------------------------------------------------
    def change(
        self,
        client_id: int | None,
        edit: Callable[[Tuning], Tuning],
        *,
        where: viser.GuiMarkdownHandle | None = None,
        resync: bool = False,
        send_all: bool = False,
        on_success: Callable[[Tuning, Tuning], None] | None = None,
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
            on_success: called with (old, new) under the lock once ``new`` is in force
                (the new-rule marks follow the edit that made them).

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
            if new.saved is not old.saved:
                self._fresh.clear()  # a preset loaded or the paper defaults put back
            if on_success is not None:
                on_success(old, new)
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
        baseline: str | None = None,
        where: viser.GuiMarkdownHandle | None = None,
    ) -> bool:
        """Score the tuning in force against a baseline on ``trials`` paired trials.

        Args:
            client_id: the browser asking.
            trials: trials per tuning (1-5000).
            seed: the first seed.
            baseline: :data:`PAPER_BASELINE`, a preset's name (its fuzzy tuning,
                validated), or None for the last saved or loaded preset.
            where: the markdown for the outcome.
        """
        if not self._gate(client_id, "evaluate a tuning"):
            return False
        if not 1 <= trials <= 5000 or seed < 0:
            self._say(where, "N must be 1-5000 and the seed >= 0.", error=True)
            return False
        t = self._tuning
        if baseline is None:
            base, base_label = t.saved, t.baseline_label
        elif baseline == PAPER_BASELINE:
            base, base_label = FuzzyConfig(), PAPER_BASELINE
        else:
            try:
                base = read_preset(check_name(baseline), self.presets_dir)[0]
            except ConfigError as e:
                self._say(where, f"Refused baseline “{baseline}” — {e}.", error=True)
                return False
            base_label = f"preset “{baseline}”"
        if t.fuzzy == base:
            current_label = base_label
        elif t.dirty or t.preset is None:
            current_label = f"this tuning (rev. {t.revision})"
        else:
            current_label = t.baseline_label
        started = self.evaluator.start(
            t.fuzzy,
            base,
            trials=trials,
            seed=seed,
            time_limit_s=self.evaluate_time_limit_s,
            current_label=current_label,
            baseline_label=base_label,
        )
        if not started:
            self._say(where, "An evaluation is already running.", error=True)
            return False
        self._say(where, "")
        return True

    def probe(
        self,
        client_id: int | None,
        name: ControllerName,
        inputs: Mapping[str, float],
        *,
        where: viser.GuiMarkdownHandle | None = None,
    ) -> bool:
        """Show controller ``name`` at inputs set by hand [SI] in the rule viewer, the
        plots and the surface, until :meth:`release` or the run starts.

        The controller in force is evaluated (a pure function of the inputs); nothing is
        stepped or sent, and the run is untouched. Refused while a run is under way.
        """
        if not self._gate(client_id, "probe the fuzzy controllers"):
            return False
        if self.session.latest.running:
            self._say(
                where,
                "Refused — a run is under way: pause it to probe the controller by hand.",
                error=True,
            )
            return False
        ctrl = self._controllers[CONTROLLERS.index(name)]
        try:
            given = {n: float(inputs[n]) for n in ctrl.inputs}
            trace = ctrl.evaluate_trace(**given)
        except (KeyError, TypeError, ValueError) as e:
            self._say(where, f"Refused — probe inputs: {e}", error=True)
            return False
        with self._lock:
            self._probe[name] = dict(trace.inputs)
        self._last_plot = 0.0  # the viewer shows it at the next render
        self._say(where, "")
        return True

    def release(
        self,
        client_id: int | None,
        name: ControllerName,
        *,
        where: viser.GuiMarkdownHandle | None = None,
    ) -> bool:
        """The trial's inputs back in controller ``name``'s viewer (the probe released)."""
        if not self._gate(client_id, "release the probe"):
            return False
        with self._lock:
            self._probe.pop(name, None)
        self._last_plot = 0.0
        self._say(where, "")
        return True

    @property
    def probing(self) -> dict[str, dict[str, float]]:
        """Per controller being probed, its inputs set by hand [SI] (a copy)."""
        with self._lock:
            return {n: dict(v) for n, v in self._probe.items()}

    def fresh_rules(self, name: ControllerName) -> tuple[int, ...]:
        """Indices of controller ``name``'s rules marked new (made by adding or removing
        a set, not edited since)."""
        marks = self._fresh.get(name, frozenset())
        spec = self._tuning.spec(name)
        return tuple(k for k, r in enumerate(spec.rules) if tuple(r.when.items()) in marks)

    def _mark_new(self, name: str, spec: ControllerSpec, rows: Sequence[int]) -> None:
        marks = set(self._fresh.get(name, frozenset()))
        marks.update(tuple(spec.rules[k].when.items()) for k in rows)
        self._fresh[name] = frozenset(marks)

    def _unmark(self, name: str, old: ControllerSpec, k: int) -> None:
        marks = self._fresh.get(name)
        if marks and k < len(old.rules):
            self._fresh[name] = marks - {tuple(old.rules[k].when.items())}

    def _rule_label(self, name: ControllerName, spec: ControllerSpec, k: int) -> str:
        when = " ".join(spec.rules[k].when.get(n, "·") for n in spec.inputs)
        new = " ● new" if k in self.fresh_rules(name) else ""
        return f"R{k + 1}  {when}{new}"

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

    def _baseline_options(self) -> tuple[str, ...]:
        try:
            names = list_presets(self.presets_dir)
        except OSError:
            names = []
        return (PAPER_BASELINE, *names)

    def _show_rule(self, re_: _RuleEditor, spec: ControllerSpec, k: int) -> None:
        """The picked rule's antecedents and weight in its editor."""
        if not 0 <= k < len(spec.rules):
            return
        rule = spec.rules[k]
        for v, dd in re_.when.items():
            want = rule.when.get(v, ANY)
            if dd.value != want:
                dd.value = want
        if re_.weight.value != rule.weight:
            re_.weight.value = rule.weight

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
        names = _point_names(s)
        for i, box in enumerate(ve.points):
            if i < len(s.points):
                value = _round(ve.unit.show(s.points[i]), ve.unit)
                if box.value != value:
                    box.value = value
                text = f"{names[i]} [{ve.unit.label}]"
                if box.label != text:
                    box.label = text
                if not box.visible:
                    box.visible = True
            elif box.visible:
                box.visible = False
        shape = _shape_of(s, var.universe)
        if ve.shape.value != shape:
            ve.shape.value = shape
        ve.synced_points = (label, s)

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
            if snap.running and self._probe:
                with self._lock:
                    self._probe.clear()  # the run started: the trial's inputs are shown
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
                    self._sync_editor(ed, t, snap)
                except Exception as e:  # one browser's failure must not stop the others'
                    if not handle_removed(e):  # its browser left while this frame ran
                        logger.exception(
                            "syncing the fuzzy editors of client %d", ed.client.client_id
                        )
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
            ed.probes.clear()
            ed.probe_running = None
            for name in CONTROLLERS:
                self._build_controller_editors(ed, name)
            ed.shown = -1

    def _sync_editor(self, ed: _Editor, t: Tuning, snap: Snapshot) -> None:
        if ed.presets_shown != self._presets_serial and ed.presets is not None:
            ed.presets_shown = self._presets_serial
            options = self._preset_options()
            if tuple(ed.presets.options) != options:
                ed.presets.options = options
            if t.preset in options and ed.presets.value != t.preset:
                ed.presets.value = t.preset
            baselines = self._baseline_options()
            if tuple(ed.baseline.options) != baselines:
                chosen = str(ed.baseline.value)
                ed.baseline.options = baselines
                if chosen in baselines and ed.baseline.value != chosen:
                    ed.baseline.value = chosen
        if ed.probe_running != snap.running:
            ed.probe_running = snap.running
            for pe in ed.probes.values():
                for slider in pe.sliders.values():
                    slider.disabled = snap.running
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
            for k, (handle, rule) in enumerate(zip(re_.rules, spec.rules, strict=False)):
                text = format_consequent(rule.then)
                if handle.value != text:
                    handle.value = text
                label = self._rule_label(name, spec, k)  # type: ignore[arg-type]
                if handle.label != label:
                    handle.label = label
            if re_.and_method.value != spec.and_method:
                re_.and_method.value = spec.and_method
            self._show_rule(re_, spec, _rule_index(str(re_.pick.value)))
        for name, pe in ed.probes.items():
            spec = t.spec(name)  # type: ignore[arg-type]
            for n, slider in pe.sliders.items():
                u = unit_of(n)
                lo, hi = (u.show(float(b)) for b in spec.inputs[n].universe)
                if (slider.min, slider.max) != (lo, hi):
                    slider.min, slider.max = lo, hi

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
            shown = tuple(u.show(p) for p in _slider_si(s, lo, hi))
            if len(slider.value) != len(shown) or any(
                abs(a - b) > half for a, b in zip(slider.value, shown, strict=True)
            ):
                slider.value = shown
        picked = str(ve.pick.value)
        s = var.sets.get(picked)
        if s is not None and ve.synced_points != (picked, s):
            self._show_points(ve, var, picked)

    # --- live views ------------------------------------------------------------------
    def _traces(self, snap: Snapshot, t: Tuning) -> dict[str, tuple[FuzzyTrace | None, str]]:
        """Per controller: the trace to show and a note about it (a probe's first)."""
        out = self._live_traces(snap)
        for k, name in enumerate(CONTROLLERS):
            inputs = self._probe.get(name)
            if inputs is None:
                continue
            try:
                trace = self._controllers[k].evaluate_trace(**inputs)
            except (TypeError, ValueError):  # a structure edit renamed the inputs
                continue
            out[name] = (trace, "probe: inputs set by hand (Live input gives the trial's back)")
        return out

    def _live_traces(self, snap: Snapshot) -> dict[str, tuple[FuzzyTrace | None, str]]:
        """Per controller: the trial's trace (or the push preview) and a note about it."""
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
            content = rules_html(
                name,
                spec,
                paper_rules(name),
                trace,
                note=note,
                seq=snap.seq,
                fresh=self.fresh_rules(name),
                probe=name in self._probe,
            )
            if self._rules_key.get(name) != content:
                self._rules_key[name] = content
                ui.rules.content = content
            self._surface_marker(name, ui, trace)
        if not self._probe:
            self._follow_live(traces)

    def _follow_live(self, traces: Mapping[str, tuple[FuzzyTrace | None, str]]) -> None:
        """Not probing: the probe sliders show the trial's inputs (a start for a probe)."""
        for ed in list(self._editors.values()):
            try:
                self._follow_editor(ed, traces)
            except RuntimeError as e:
                if not handle_removed(e):  # its browser left or rebuilt its folder
                    raise

    def _follow_editor(
        self, ed: _Editor, traces: Mapping[str, tuple[FuzzyTrace | None, str]]
    ) -> None:
        for name, pe in ed.probes.items():
            trace = traces.get(name, (None, ""))[0]
            if trace is None:
                continue
            for n, slider in pe.sliders.items():
                x = trace.inputs.get(n)
                if x is None or not math.isfinite(x):
                    continue
                u = unit_of(n)
                shown = min(max(_round(u.show(x), u), slider.min), slider.max)
                if abs(slider.value - shown) > 0.5 * u.step:
                    slider.value = shown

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


def _spec_edit(
    name: ControllerName, edit: Callable[[ControllerSpec], ControllerSpec]
) -> Callable[[Tuning], Tuning]:
    """A tuning edit from a spec edit of controller ``name`` (core validates both)."""
    return lambda t: t.with_spec(name, edit(t.spec(name)))


def _shape_of(s: SetSpec, universe: tuple[float, float]) -> str:
    """The shape a set shows as (:data:`core.fuzzy_spec.SHAPES`: a trapezoid whose flat
    top reaches an edge is a shoulder)."""
    return "shoulder" if shoulder_side(s, universe) else s.shape


def _point_names(s: SetSpec) -> tuple[str, ...]:
    return ("mean", "σ") if s.shape == "gaussian" else tuple("abcd"[: len(s.points)])


def _slider_si(s: SetSpec, lo: float, hi: float) -> tuple[float, ...]:
    """A set's slider handles [SI]: its breakpoints, or a Gaussian's mean - sigma and
    mean + sigma (clamped into the universe)."""
    if s.shape == "gaussian":
        m, sigma = (float(p) for p in s.points)
        return (max(lo, m - sigma), min(hi, m + sigma))
    return tuple(float(p) for p in s.points)


def _points_of_slider(s: SetSpec, handles: tuple[float, ...]) -> tuple[float, ...]:
    """The set's points for slider handles [SI] (inverse of :func:`_slider_si`)."""
    if s.shape == "gaussian":
        u, v = handles
        return ((u + v) / 2.0, abs(v - u) / 2.0)
    return handles


def _antecedent_text(when: Mapping[str, str], inputs: Sequence[str]) -> str:
    return " AND ".join(f"{n} is {when[n]}" for n in inputs if n in when)


def _rule_index(text: str) -> int:
    """``"R5"`` -> 4."""
    try:
        return max(0, int(text.lstrip("R")) - 1)
    except ValueError:
        return 0
