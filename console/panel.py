"""The console's control panel: shared status and plots, per-browser controls.

Docked on the right, in a tab group (``Run`` now; ``Fuzzy`` is kept for the fuzzy
workbench). What every browser sees is server-scoped and drawn once per update:
the status table and the uPlot telemetry. What a browser can *do* is client-scoped:

- an operator gets the run controls (Start/Pause/Step, scenario and seed, Reset,
  speed, world, goal, the red STOP) and can drag the goal, click to place it, and
  drag the box or a fish while the simulator is paused;
- a visitor gets no controls at all; when the console listens beyond loopback
  every browser starts as a visitor and becomes an operator by entering the
  passphrase;
- everyone gets their own layer checkboxes and a "Top view" button, which only
  change their own view.

Every command goes through :meth:`Panel.submit`, which passes the sending client's id
through the server-side gate (:class:`console.access.OperatorGate`): a visitor that
sends a GUI message by hand reaches either nothing (client-scoped controls only exist in
operators' browsers) or this check. Callbacks never touch control state; they enqueue
frozen commands (:mod:`console.commands`) on the session. Bad values are refused with a
notification in that browser. The status table and the plots' data are computed by
:mod:`console.status`; this module only builds the widgets and puts values into them.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import viser
import viser.uplot as uplot

from console.access import (
    Access,
    ConsoleServer,
    OperatorGate,
    handle_removed,
    masked_input_html,
    refuse,
)
from console.commands import (
    CONSOLE,
    Command,
    Origin,
    Pause,
    Reset,
    SelectWorld,
    SetGoal,
    SetPose,
    SetSpeed,
    Start,
    Step,
    StopAll,
)
from console.export import ExportError, export_name, plots_csv, plots_png, top_view_png
from console.legend import legend_html
from console.scene import (
    LAYER_DEFAULTS_OPERATOR,
    LAYER_DEFAULTS_VISITOR,
    LAYERS,
    PALETTE,
    TankScene,
)
from console.session import Session
from console.shortcuts import add_shortcuts
from console.snapshot import SITUATION_CODES, RunState, Snapshot, Speed
from console.status import (
    WORLD_KINDS,
    WORLD_LABELS,
    css_hex,
    status_html,
    telemetry_plots,
    world_options,
)
from core.config import Config
from core.geometry import Pose

__all__ = ["Panel"]

EXPORTS: tuple[str, ...] = ("Top view PNG", "Plots PNG", "Plots CSV")
"""The View folder's export buttons (:mod:`console.export`)."""

logger = logging.getLogger(__name__)

PANEL_WIDTH_PX = 340
"""The docked panel's width [px] (the Fuzzy tab's wide workbench widens one browser's)."""
SCENARIOS: tuple[str, ...] = ("paper", "random")
MAX_SEED = 2**31 - 1


@dataclass(frozen=True, slots=True)
class _RunControls:
    """An operator's run controls (the "Run control" and "Scenario and world" folders)."""

    folder: viser.GuiFolderHandle
    stop: viser.GuiButtonHandle
    start: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    step: viser.GuiButtonHandle
    speed: viser.GuiDropdownHandle[str]
    goal: viser.GuiVector2Handle
    setup: viser.GuiFolderHandle
    scenario: viser.GuiDropdownHandle[str]
    seed: viser.GuiNumberHandle[int]
    reset: viser.GuiButtonHandle
    world: viser.GuiDropdownHandle[str]


@dataclass(frozen=True, slots=True)
class _AccessWidgets:
    """A visitor's banner and passphrase field (removed when it becomes an operator)."""

    banner: viser.GuiMarkdownHandle
    folder: viser.GuiFolderHandle
    passphrase: viser.GuiTextHandle
    unlock: viser.GuiButtonHandle


@dataclass(frozen=True, slots=True)
class _ViewWidgets:
    """Everyone's "View (this browser only)" folder: top view and its lock, layer
    checkboxes, the legend and the export buttons."""

    folder: viser.GuiFolderHandle
    top: viser.GuiButtonHandle
    lock: viser.GuiCheckboxHandle
    layers: dict[str, viser.GuiCheckboxHandle]
    legend: viser.GuiCheckboxHandle
    legend_text: viser.GuiHtmlHandle
    export: viser.GuiButtonGroupHandle


@dataclass
class _ClientView:
    """The client-scoped widgets of one browser, and what they show."""

    client: viser.ClientHandle
    layers: dict[str, bool]
    """Which layers this browser shows (its checkboxes change it)."""
    view: _ViewWidgets | None = None
    """Built on connect, right after the view is registered."""
    access: _AccessWidgets | None = None
    """A visitor's, until it enters the passphrase."""
    controls: _RunControls | None = None
    """An operator's, on a console with a live run."""
    last_state: RunState | None = None
    last_speed: Speed | None = None
    last_goal: tuple[float, float] | None = None
    last_world: tuple[str, str | None] | None = None
    drags: dict[str, tuple[float, float]] = field(default_factory=dict)


class Panel:
    """The GUI of one console server.

    Args:
        server: the viser server.
        session: the session commands go to.
        scene: the scene (for drag handles, camera and layers).
        config: the configuration.
        access: who may steer.
        plot_hz: how often the plots are refreshed [Hz].
        live_controls: give operators the live run's controls (a replay-only console
            has none).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        scene: TankScene,
        config: Config,
        *,
        access: Access,
        plot_hz: float = 5.0,
        live_controls: bool = True,
    ) -> None:
        self.server = server
        self.live_controls = live_controls
        """Operators get the live run's controls (False: a console that only replays)."""
        self.hold: Callable[[Command, viser.ClientHandle | None], bool] | None = None
        """While it returns True for a command, :meth:`submit` holds the command back
        (console.replay, while a replay is shown); STOP ALL FISH is never held."""
        self.session = session
        self.scene = scene
        self.config = config
        self.access = access
        self.gate = OperatorGate(access)
        """The server-side operator check (:meth:`submit` and the other tabs use it)."""
        self._tab_lock = threading.Lock()
        """viser allows one ``with run_tab:`` at a time: browsers that connect (or unlock)
        at the same moment build their controls one after the other."""
        self._plot_period = 1.0 / plot_hz
        self._last_plot = 0.0
        self._last_status = ""
        self._last_status_time = 0.0
        self._status_seq = -1
        self._plot_seq = -1
        self._last_status_state: RunState | None = None
        self._views: dict[int, _ClientView] = {}
        self._views_lock = threading.Lock()
        self.operator_hooks: list[Callable[[viser.ClientHandle], None]] = []
        """Called with a browser's client when it becomes an operator (on connect, or on
        the passphrase): other tabs add their operator controls (see console.hwview)."""
        self._click_claims: dict[int, Callable[[viser.SceneClickEvent], None]] = {}
        self._drags_ended: dict[int, int] = {}
        self._build_shared()
        self._bind_scene()
        from console.model_view import ModelControls  # (it imports this module's types)

        self.model = ModelControls(server, self, session)
        """The Run tab's Model folder (operators): excite a fish, fit it."""
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    # --- shared GUI ------------------------------------------------------------------
    def _build_shared(self) -> None:
        gui = self.server.gui
        gui.configure_theme(
            show_share_button=False,
            show_logo=False,
            brand_color=PALETTE.left,
            control_width="large",
        )
        gui.set_panel_label("boxfish · operator console")
        gui.main_panel.dock_right()
        gui.main_panel.set_width(PANEL_WIDTH_PX)
        self.tabs = gui.add_tab_group()
        self.run_tab = self.tabs.add_tab("Run", icon=viser.Icon.PLAYER_PLAY)
        self.fuzzy_tab = self.tabs.add_tab("Fuzzy", icon=viser.Icon.STACK_2)
        """Filled by :class:`console.workbench.Workbench` (the fuzzy workbench)."""
        with self.run_tab:
            self.status = gui.add_html(status_html(self.session.latest), order=50)
            self.plot_speed = gui.add_uplot(
                data=(np.zeros(1),) * 5,
                series=(
                    uplot.Series(label="t [s]"),
                    uplot.Series(
                        label="cmd 0", stroke=css_hex(PALETTE.fish_dark[0]), width=1.5, dash=(4, 3)
                    ),
                    uplot.Series(label="act 0", stroke=css_hex(PALETTE.fish_dark[0]), width=2),
                    uplot.Series(
                        label="cmd 1", stroke=css_hex(PALETTE.fish_dark[1]), width=1.5, dash=(4, 3)
                    ),
                    uplot.Series(label="act 1", stroke=css_hex(PALETTE.fish_dark[1]), width=2),
                ),
                title="Fish speed [mm/s]: commanded vs actual",
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                legend=uplot.Legend(show=True, live=False),
                height=170,
                aspect=2.0,
                order=60,
            )
            self.plot_box = gui.add_uplot(
                data=(np.zeros(1),) * 3,
                series=(
                    uplot.Series(label="t [s]"),
                    uplot.Series(
                        label="θ [deg]", stroke=css_hex(PALETTE.box), width=2, scale="deg"
                    ),
                    uplot.Series(
                        label="to goal [m]", stroke=css_hex(PALETTE.goal), width=2, scale="m"
                    ),
                ),
                title="Box: θ to goal and distance",
                scales={
                    "x": uplot.Scale(time=False, auto=True),
                    "deg": uplot.Scale(auto=True),
                    "m": uplot.Scale(auto=True),
                },
                axes=(
                    uplot.Axis(),
                    uplot.Axis(scale="deg", label="deg"),
                    uplot.Axis(scale="m", side=1, label="m", grid=uplot.Axis_Grid(show=False)),
                ),
                legend=uplot.Legend(show=True, live=False),
                height=170,
                aspect=2.0,
                order=61,
            )
            names = tuple(s.value for s in SITUATION_CODES)
            self.plot_situation = gui.add_uplot(
                data=(np.zeros(1),) * 3,
                series=(
                    uplot.Series(label="t [s]"),
                    uplot.Series(label="fish 0", stroke=css_hex(PALETTE.fish_dark[0]), width=3),
                    uplot.Series(
                        label="fish 1", stroke=css_hex(PALETTE.fish_dark[1]), width=3, dash=(6, 3)
                    ),
                ),
                title="Situation timeline",
                scales={
                    "x": uplot.Scale(time=False, auto=True),
                    "y": uplot.Scale(auto=False, range=(-0.5, 4.5)),
                },
                axes=(
                    uplot.Axis(),
                    uplot.Axis(
                        splits=tuple(float(i) for i in range(len(names))), values=names, size=52
                    ),
                ),
                legend=uplot.Legend(show=True, live=False),
                height=150,
                aspect=2.4,
                order=62,
            )

    # --- scene interaction ---------------------------------------------------------------
    def _bind_scene(self) -> None:
        goal = self.scene.goal

        # (async: viser runs them in order on its event loop, so a gesture's commands
        # are queued in the order the page sent them, before its end is counted)
        @goal.on_drag
        async def _(event: viser.SceneNodeDragEvent) -> None:
            if event.phase == "start":
                self.gate.allow(event.client_id, "move the goal", client=event.client)
            elif event.phase in ("update", "end"):
                x, y, _z = event.end_position
                self.submit(event.client_id, SetGoal(float(x), float(y)), client=event.client)
            self._count_drag_end(event)

        box = self.scene.box

        @box.on_drag
        async def _(event: viser.SceneNodeDragEvent) -> None:
            self._drag_pose(event, "box", rotate=False)
            self._count_drag_end(event)

        @box.on_drag("left", modifier="shift")
        async def _(event: viser.SceneNodeDragEvent) -> None:
            self._drag_pose(event, "box", rotate=True)
            self._count_drag_end(event)

        for i, fish in enumerate(self.scene.fish):
            target: Literal[0, 1] = 0 if i == 0 else 1

            @fish.on_drag
            async def _(event: viser.SceneNodeDragEvent, target: Literal[0, 1] = target) -> None:
                self._drag_pose(event, target, rotate=False)
                self._count_drag_end(event)

            @fish.on_drag("left", modifier="shift")
            async def _(event: viser.SceneNodeDragEvent, target: Literal[0, 1] = target) -> None:
                self._drag_pose(event, target, rotate=True)
                self._count_drag_end(event)

    def _count_drag_end(self, event: viser.SceneNodeDragEvent) -> None:
        if event.phase == "end":
            with self._views_lock:
                n = self._drags_ended.get(event.client_id, 0)
                self._drags_ended[event.client_id] = n + 1

    def _drag_pose(
        self, event: viser.SceneNodeDragEvent, target: Literal["box", 0, 1], *, rotate: bool
    ) -> None:
        """Move (or, with shift, turn) the box or a fish by dragging it."""
        snap = self.session.latest
        name = "box" if target == "box" else f"fish {target}"
        key = f"{target}"
        view = self._views.get(event.client_id)
        if event.phase == "start":
            if not self.gate.allow(event.client_id, f"move the {name}", client=event.client):
                return
            if snap.world_kind != "sim":
                refuse(event.client, f"The {name} can only be moved in the simulator.")
                return
            if snap.running:
                refuse(event.client, f"Pause the run before moving the {name}.")
                return
        if view is None or not self.access.is_operator(event.client_id):
            return
        pose = snap.box_pose if target == "box" else snap.fish_poses[int(target)]
        if pose is None:
            return
        px, py, _z = event.end_position
        if event.phase == "start":
            sx, sy, _sz = event.start_position
            view.drags[key] = (sx - pose.x, sy - pose.y)
            return
        if snap.running or key not in view.drags:
            return
        if rotate:
            heading = math.atan2(py - pose.y, px - pose.x)
            new = Pose(pose.x, pose.y, heading)
        else:
            ox, oy = view.drags[key]
            new = Pose(float(px - ox), float(py - oy), pose.heading)
        self.submit(event.client_id, SetPose(target, new), client=event.client)
        if event.phase == "end":
            view.drags.pop(key, None)

    # --- clients ------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        operator = self.access.is_operator(client.client_id)
        view = _ClientView(
            client=client,
            layers=dict(LAYER_DEFAULTS_OPERATOR if operator else LAYER_DEFAULTS_VISITOR),
        )
        with self._views_lock:
            self._views[client.client_id] = view
        self.scene.fit_camera(client)

        @client.camera.on_update
        def _(camera: viser.CameraHandle) -> None:
            self.scene.fit_camera(camera.client, force=False)

        self.scene.set_layers(client, view.layers)
        with self.in_run_tab():
            if operator:
                self._build_controls(view)
            else:
                self._build_access(view)
            self._build_view(view)
        if operator:
            self._operator_hooks(client)

    def _operator_hooks(self, client: viser.ClientHandle) -> None:
        for hook in list(self.operator_hooks):
            try:
                hook(client)
            except Exception:  # one tab's failure must not cost the others their controls
                logger.exception("building operator controls for client %d", client.client_id)

    def claim_clicks(
        self, client_id: int, handler: Callable[[viser.SceneClickEvent], None] | None
    ) -> None:
        """Send one browser's scene clicks to ``handler`` instead of placing the goal
        (None gives them back), e.g. while its operator clicks calibration corners."""
        with self._views_lock:
            if handler is None:
                self._click_claims.pop(client_id, None)
            else:
                self._click_claims[client_id] = handler

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            self._views.pop(client.client_id, None)
            self._click_claims.pop(client.client_id, None)
            self._drags_ended.pop(client.client_id, None)
        self.access.forget(client.client_id)
        self.scene.forget_client(client.client_id)

    def _build_view(self, view: _ClientView) -> None:
        gui = view.client.gui
        operator = self.access.is_operator(view.client.client_id)
        folder = gui.add_folder("View (this browser only)", order=80, expand_by_default=True)
        with folder:
            top = gui.add_button("Top view", icon=viser.Icon.FOCUS_CENTERED, order=80.0)
            lock = gui.add_checkbox(
                "Lock top view",
                self.scene.top_view_locked(view.client.client_id),
                hint="Keep the camera straight above the tank (pan and zoom still work)",
                order=80.1,
            )
            boxes = {
                layer: gui.add_checkbox(
                    layer.capitalize(),
                    view.layers[layer],
                    hint=f"Show the {layer} layer in this browser",
                    order=81.0 + k,
                )
                for k, layer in enumerate(LAYERS)
            }
            # a visitor comes to see the method: the legend is on for them at first
            legend = gui.add_checkbox(
                "Legend", not operator, hint="What each mark and colour means", order=88.0
            )
            legend_text = gui.add_html(legend_html(), order=88.1, visible=not operator)
            export = gui.add_button_group(
                "Export", EXPORTS, hint="Download the top view or the plots", order=89.0
            )
        view.view = _ViewWidgets(
            folder=folder,
            top=top,
            lock=lock,
            layers=boxes,
            legend=legend,
            legend_text=legend_text,
            export=export,
        )
        if operator:
            add_shortcuts(self, view.client)

        @top.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.scene.fit_camera(event.client)

        @lock.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.scene.lock_top_view(event.client, bool(event.target.value))

        @legend.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None:
                legend_text.visible = bool(event.target.value)

        @export.on_click
        def _(event: viser.GuiEvent) -> None:
            client = event.client
            if client is None:
                return
            snap = self.session.latest
            what = str(event.target.value)
            try:
                if what == EXPORTS[0]:
                    name, data = export_name(snap, "top", "png"), top_view_png(snap, self.config)
                elif what == EXPORTS[1]:
                    name, data = export_name(snap, "plots", "png"), plots_png(snap)
                else:
                    name, data = export_name(snap, "plots", "csv"), plots_csv(snap)
            except ExportError as e:
                refuse(client, str(e))
                return
            client.send_file_download(name, data, save_immediately=True)

        for layer, box in boxes.items():

            @box.on_update
            def _(event: viser.GuiEvent, layer: str = layer) -> None:
                if event.client is None:
                    return
                value = bool(event.target.value)
                view.layers[layer] = value
                self.scene.set_layers(event.client, {layer: value})

    def _build_access(self, view: _ClientView) -> None:
        gui = view.client.gui
        banner = gui.add_markdown(
            "**Visitor** — you are watching the run. "
            "Operators unlock the controls with the passphrase.",
            order=10,
        )
        folder = gui.add_folder("Operator access", order=11, expand_by_default=False)
        with folder:
            text = gui.add_text("Passphrase", "", hint="Ask the lab operator", order=11.1)
            gui.add_html(masked_input_html(text), order=11.15)  # shown as discs, typed as text
            unlock = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN, order=11.2)
        view.access = _AccessWidgets(banner=banner, folder=folder, passphrase=text, unlock=unlock)

        @unlock.on_click
        def _(event: viser.GuiEvent) -> None:
            client = event.client
            if client is None or event.client_id is None:
                return
            attempt = str(text.value)
            text.value = ""
            address = self._remote_address(event.client_id)
            result = self.access.try_passphrase(event.client_id, attempt, address=address)
            if result == "granted":
                if view.access is not None:
                    view.access.folder.remove()
                    view.access.banner.remove()
                    view.access = None
                with self.in_run_tab():
                    self._build_controls(view)
                add_shortcuts(self, client)
                self._operator_hooks(client)
                client.add_notification(
                    "Controls unlocked",
                    "You are an operator in this browser.",
                    auto_close_seconds=4.0,
                    color="green",
                )
            elif result == "locked":
                wait_s = self.access.locked_for(event.client_id, address)
                refuse(client, f"Too many wrong attempts from this address; wait {wait_s:.0f} s.")
            else:
                refuse(client, "Wrong passphrase.")

    @contextlib.contextmanager
    def in_run_tab(self) -> Iterator[None]:
        """``with panel.in_run_tab():`` adds GUI elements to the Run tab. viser allows
        one ``with tab:`` at a time, and browsers connect (and unlock) on viser's
        thread pool, so every tab that builds per-browser controls in the Run tab goes
        through here: two browsers at the same moment build them one after the other."""
        with self._tab_lock, self.run_tab:
            yield

    def _remote_address(self, client_id: int) -> str | None:
        """The browser's IP address (the key of passphrase lockouts), when the server
        knows it (:class:`console.access.ConsoleServer`)."""
        if isinstance(self.server, ConsoleServer):
            return self.server.remote_address(client_id)
        return None

    def _build_controls(self, view: _ClientView) -> None:
        if not self.live_controls:
            return
        gui = view.client.gui
        snap = self.session.latest
        folder = gui.add_folder("Run control", order=10, expand_by_default=True)
        with folder:
            stop = gui.add_button(
                "STOP ALL FISH",
                color="red",
                icon=viser.Icon.HAND_STOP,
                hint="Stops every fish at once (simulator and tank)",
                order=10.0,
            )
            start = gui.add_button(
                "Start",
                color="green",
                icon=viser.Icon.PLAYER_PLAY,
                disabled=snap.state in (RunState.RUNNING, RunState.ERROR),
                order=10.1,
            )
            pause = gui.add_button(
                "Pause",
                icon=viser.Icon.PLAYER_PAUSE,
                disabled=snap.state is not RunState.RUNNING,
                order=10.2,
            )
            step = gui.add_button(
                "Step",
                icon=viser.Icon.PLAYER_TRACK_NEXT,
                hint="One control period, then pause",
                order=10.3,
            )
            speeds: tuple[str, ...] = tuple(s.value for s in Speed)
            speed = gui.add_dropdown("Speed", speeds, initial_value=snap.speed.value, order=10.4)
            goal = gui.add_vector2(
                "Goal [m]",
                snap.goal,
                step=0.01,
                hint="Or drag the green goal, or click the water to place it",
                order=10.5,
            )
        setup = gui.add_folder("Scenario and world", order=70, expand_by_default=True)
        with setup:
            scenario = gui.add_dropdown(
                "Scenario",
                SCENARIOS,
                initial_value=snap.scenario if snap.scenario in SCENARIOS else "paper",
                order=70.1,
            )
            seed = gui.add_number("Seed", int(snap.seed), min=0, max=MAX_SEED, step=1, order=70.2)
            reset = gui.add_button(
                "Reset", icon=viser.Icon.REFRESH, hint="Start over from the scenario", order=70.3
            )
            worlds = world_options(snap.hw_available)
            world = gui.add_dropdown(
                "World",
                worlds,
                initial_value=worlds[WORLD_KINDS.index(snap.world_kind)],
                order=70.4,
            )
            gui.add_markdown(
                "<small>Pause, then drag the box or a fish to set a situation "
                "(shift-drag turns it).</small>",
                order=70.5,
            )
        controls = _RunControls(
            folder=folder,
            stop=stop,
            start=start,
            pause=pause,
            step=step,
            speed=speed,
            goal=goal,
            setup=setup,
            scenario=scenario,
            seed=seed,
            reset=reset,
            world=world,
        )
        client_id = view.client.client_id
        view.last_speed = snap.speed
        view.last_goal = snap.goal
        view.last_state = snap.state

        @controls.stop.on_click
        def _(event: viser.GuiEvent) -> None:
            self.submit(event.client_id, StopAll("STOP pressed"), client=event.client)

        buttons: tuple[tuple[viser.GuiButtonHandle, Command], ...] = (
            (controls.start, Start()),
            (controls.pause, Pause()),
            (controls.step, Step()),
        )
        for button, command in buttons:

            @button.on_click
            def _(event: viser.GuiEvent, command: Command = command) -> None:
                self.submit(event.client_id, command, client=event.client)

        @controls.speed.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            try:
                speed = Speed(event.target.value)
            except ValueError:
                refuse(event.client, f"Unknown speed {event.target.value!r}.")
                return
            view.last_speed = speed
            self.submit(event.client_id, SetSpeed(speed), client=event.client)

        @controls.goal.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            try:
                x, y = (float(v) for v in event.target.value)
            except (TypeError, ValueError):
                refuse(event.client, "The goal needs two numbers [m].")
                return
            if not (math.isfinite(x) and math.isfinite(y)):
                refuse(event.client, "The goal needs two finite numbers [m].")
                return
            t = self.config.tank
            if not (0.0 <= x <= t.length_m and 0.0 <= y <= t.width_m):
                refuse(
                    event.client,
                    f"The goal must lie in the tank (0-{t.length_m} m, 0-{t.width_m} m); clamped.",
                )
            self.submit(event.client_id, SetGoal(x, y), client=event.client)

        @controls.reset.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            scenario = str(controls.scenario.value)
            if scenario not in SCENARIOS:
                refuse(event.client, f"Unknown scenario {scenario!r}.")
                return
            try:
                seed = int(controls.seed.value)
            except (TypeError, ValueError):
                refuse(event.client, "The seed must be a whole number.")
                return
            if not 0 <= seed <= MAX_SEED:
                refuse(event.client, f"The seed must be in 0-{MAX_SEED}.")
                return
            self.submit(event.client_id, Reset(scenario, seed), client=event.client)

        @controls.world.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            value = str(event.target.value)
            options = tuple(event.target.options)
            kind = WORLD_KINDS[options.index(value)] if value in options else "sim"
            if kind != "sim" and not self.session.latest.hw_available:
                refuse(event.client, "Hardware world unavailable: staying on the simulator.")
                event.target.value = WORLD_LABELS["sim"]
                return
            self.submit(event.client_id, SelectWorld(kind), client=event.client)

        # Operators place the goal with a plain click on the scene (client-scoped, so
        # visitors' browsers do not even send clicks).
        @view.client.scene.on_click()
        def _(event: viser.SceneClickEvent) -> None:
            claim = self._click_claims.get(client_id)
            if claim is not None:
                claim(event)
                return
            ox, oy, oz = event.ray_origin
            dx, dy, dz = event.ray_direction
            if abs(dz) < 1e-9:
                return
            s = -oz / dz
            if s <= 0:
                return
            x, y = ox + s * dx, oy + s * dy
            t = self.config.tank
            if not (0.0 <= x <= t.length_m and 0.0 <= y <= t.width_m):
                return
            self.submit(client_id, SetGoal(float(x), float(y)), client=event.client)

        view.controls = controls  # complete: the render thread may sync it from now on
        self._sync_controls(view, controls, snap)

    # --- commands -----------------------------------------------------------------------
    def submit(
        self, client_id: int | None, command: Command, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Forward ``command`` to the session if ``client_id`` is an operator.

        The one gate between browsers and the control loop. Returns whether the
        command was accepted.
        """
        if not self.gate.allow(client_id, type(command).__name__, client=client):
            return False
        if self.hold is not None and not isinstance(command, StopAll):
            if self.hold(command, client):
                return False
        self.session.submit(command, self.origin(client_id))
        return True

    def origin(self, client_id: int | None) -> Origin:
        """Who a browser is, as the run's recording names them (``operator ADDRESS``)."""
        if client_id is None:
            return CONSOLE
        address = self._remote_address(client_id) or f"client {client_id}"
        return Origin(client_id, f"operator {address}")

    @property
    def refused(self) -> list[tuple[int | None, str]]:
        """(client id, what) of refused commands, newest last (for tests and audits)."""
        return self.gate.refused

    # --- updates (render thread) -----------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Refresh the shared status (up to 10 Hz, at once when the state changes), the
        plots (``plot_hz``) and each operator's controls. Call it every render tick: an
        update held back by the rate limits goes out on a later tick."""
        now = time.monotonic()
        if snap.seq != self._status_seq and (
            snap.state is not self._last_status_state or now - self._last_status_time >= 0.1
        ):
            self._status_seq = snap.seq
            self._last_status_time = now
            self._last_status_state = snap.state
            status = status_html(snap)
            if status != self._last_status:
                self.status.content = status
                self._last_status = status
        if snap.seq != self._plot_seq and now - self._last_plot >= self._plot_period:
            self._plot_seq = snap.seq
            self._last_plot = now
            self._update_plots(snap)
        with self._views_lock:
            views = list(self._views.values())
        for view in views:
            controls = view.controls
            if controls is not None:
                try:
                    self._sync_controls(view, controls, snap)
                except Exception as e:  # one browser's failure must not stop the others'
                    if not handle_removed(e):  # (a browser that just left is no failure)
                        logger.exception(
                            "syncing the run controls of client %d", view.client.client_id
                        )
        self.model.update(self.session.latest)  # the live run's, even while a replay shows

    def _sync_controls(self, view: _ClientView, controls: _RunControls, snap: Snapshot) -> None:
        if view.last_state is not snap.state:
            view.last_state = snap.state
            controls.start.disabled = snap.state in (RunState.RUNNING, RunState.ERROR)
            controls.pause.disabled = snap.state is not RunState.RUNNING
            controls.step.disabled = snap.state is RunState.ERROR
        if view.last_speed is not snap.speed:
            view.last_speed = snap.speed
            controls.speed.value = snap.speed.value
        g = snap.goal
        if (
            view.last_goal is None
            or math.hypot(g[0] - view.last_goal[0], g[1] - view.last_goal[1]) > 1e-3
        ):
            view.last_goal = g
            controls.goal.value = (round(g[0], 3), round(g[1], 3))
        # the world in force (a refused switch to the tank falls back to the simulator)
        world = (snap.world_kind, snap.error)
        if view.last_world != world:
            view.last_world = world
            options = tuple(controls.world.options)
            label = options[WORLD_KINDS.index(snap.world_kind)]
            if controls.world.value != label:
                controls.world.value = label

    def _update_plots(self, snap: Snapshot) -> None:
        plots = telemetry_plots(snap.telemetry)
        self.plot_speed.data = plots.speed
        self.plot_box.data = plots.box
        self.plot_situation.data = plots.situation

    # --- introspection for tests -------------------------------------------------------
    def view_of(self, client_id: int) -> _ClientView | None:
        with self._views_lock:
            return self._views.get(client_id)

    def drags_ended(self, client_id: int) -> int:
        """How many drags (of the goal, the box or a fish) this browser has ended: the
        server has handled the gesture's last event, so whatever it moved is queued on
        the session (:meth:`Session.flush <console.session.Session.flush>` then waits
        for it to be applied). The published state a script or test waits on after a
        drag, instead of waiting for time."""
        with self._views_lock:
            return self._drags_ended.get(client_id, 0)

    def operator_ids(self) -> list[int]:
        with self._views_lock:
            return [cid for cid in self._views if self.access.is_operator(cid)]
