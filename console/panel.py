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

Every command goes through :meth:`Panel.submit`, which checks the sending client's
id against :class:`Access` on the server: a visitor that sends a GUI message by hand
reaches either nothing (client-scoped controls only exist in operators' browsers) or
this check. Callbacks never touch control state; they enqueue frozen commands on the
session. Bad values are refused with a notification in that browser.
"""

from __future__ import annotations

import hmac
import html
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import viser
import viser.uplot as uplot

from console.commands import (
    Command,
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
from console.scene import (
    LAYER_DEFAULTS_OPERATOR,
    LAYER_DEFAULTS_VISITOR,
    LAYERS,
    PALETTE,
    TankScene,
)
from console.session import Session
from console.snapshot import SITUATION_CODES, RunState, Snapshot, Speed
from core.config import Config
from core.decision import Role
from core.geometry import Pose

__all__ = ["Access", "Panel", "is_loopback", "refuse"]

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})

SCENARIOS = ("paper", "random")
WORLD_LABELS = {"sim": "Simulator", "hw": "Hardware (tank)"}
MAX_SEED = 2**31 - 1


def is_loopback(host: str) -> bool:
    """Whether ``host`` is the loopback address the console trusts without a passphrase.

    Deliberately narrow: only 127.0.0.1, localhost and ::1. Any other address
    (0.0.0.0, a LAN address, even 127.0.0.2) counts as listening beyond loopback.
    """
    return host.strip().lower() in LOOPBACK_HOSTS


class Access:
    """Which clients may steer. Thread-safe; checked on every command.

    Args:
        open_to_all: every client is an operator (loopback bind).
        passphrase: the operator passphrase (required when not ``open_to_all``).
        max_failures: wrong attempts before a client is locked out for ``lockout_s``.
        lockout_s: lockout after too many wrong attempts [s].
    """

    def __init__(
        self,
        *,
        open_to_all: bool,
        passphrase: str = "",
        max_failures: int = 5,
        lockout_s: float = 30.0,
    ) -> None:
        self.open_to_all = open_to_all
        self._passphrase = passphrase.encode()
        self._operators: set[int] = set()
        self._failures: dict[int, tuple[int, float]] = {}
        self._max_failures = max_failures
        self._lockout_s = lockout_s
        self._lock = threading.Lock()

    def is_operator(self, client_id: int | None) -> bool:
        if client_id is None:
            return False
        if self.open_to_all:
            return True
        with self._lock:
            return client_id in self._operators

    def try_passphrase(self, client_id: int, attempt: str) -> Literal["granted", "wrong", "locked"]:
        """Grant operator rights to ``client_id`` if ``attempt`` is the passphrase."""
        now = time.monotonic()
        with self._lock:
            count, since = self._failures.get(client_id, (0, now))
            if count >= self._max_failures and now - since < self._lockout_s:
                return "locked"
            if count >= self._max_failures:
                count = 0
            if self._passphrase and hmac.compare_digest(attempt.encode(), self._passphrase):
                self._operators.add(client_id)
                self._failures.pop(client_id, None)
                return "granted"
            self._failures[client_id] = (count + 1, now)
            return "wrong"

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._operators.discard(client_id)
            self._failures.pop(client_id, None)


@dataclass
class _ClientView:
    """The client-scoped widgets of one browser."""

    client: viser.ClientHandle
    layers: dict[str, bool]
    view_folder: Any = None
    access_folder: Any = None
    controls: Any = None
    setup: Any = None
    start: Any = None
    pause: Any = None
    step: Any = None
    speed: Any = None
    world: Any = None
    goal: Any = None
    scenario: Any = None
    seed: Any = None
    banner: Any = None
    passphrase: Any = None
    last_state: RunState | None = None
    last_speed: Speed | None = None
    last_goal: tuple[float, float] | None = None
    last_world: tuple[str, str | None] | None = None
    drags: dict[str, tuple[float, float]] = field(default_factory=dict)


def refuse(client: viser.ClientHandle | None, message: str) -> None:
    """A red "Refused" notice in one browser (nothing when it is gone or unknown)."""
    if client is None:
        return
    try:
        client.add_notification("Refused", message, color="red", auto_close_seconds=5.0)
    except Exception:  # the browser may be gone already
        pass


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
        self._plot_period = 1.0 / plot_hz
        self._last_plot = 0.0
        self._last_status = ""
        self._last_status_time = 0.0
        self._status_seq = -1
        self._plot_seq = -1
        self._last_status_state: RunState | None = None
        self._views: dict[int, _ClientView] = {}
        self._views_lock = threading.Lock()
        self.refused: list[tuple[int | None, str]] = []
        """(client id, what) of refused commands, newest last (for tests and audits)."""
        self.operator_hooks: list[Callable[[viser.ClientHandle], None]] = []
        """Called with a browser's client when it becomes an operator (on connect, or on
        the passphrase): other tabs add their operator controls (see console.hwview)."""
        self._click_claims: dict[int, Callable[[viser.SceneClickEvent], None]] = {}
        self._build_shared()
        self._bind_scene()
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
        gui.main_panel.set_width(340)
        self.tabs = gui.add_tab_group()
        self.run_tab = self.tabs.add_tab("Run", icon=viser.Icon.PLAYER_PLAY)
        self.fuzzy_tab = self.tabs.add_tab("Fuzzy", icon=viser.Icon.STACK_2)
        """Filled by :class:`console.workbench.Workbench` (the fuzzy workbench)."""
        with self.run_tab:
            self.status = gui.add_html(self._status_html(self.session.latest), order=50)
            self.plot_speed = gui.add_uplot(
                data=(np.zeros(1),) * 5,
                series=(
                    uplot.Series(label="t [s]"),
                    uplot.Series(
                        label="cmd 0", stroke=_hex(PALETTE.fish_dark[0]), width=1.5, dash=(4, 3)
                    ),
                    uplot.Series(label="act 0", stroke=_hex(PALETTE.fish_dark[0]), width=2),
                    uplot.Series(
                        label="cmd 1", stroke=_hex(PALETTE.fish_dark[1]), width=1.5, dash=(4, 3)
                    ),
                    uplot.Series(label="act 1", stroke=_hex(PALETTE.fish_dark[1]), width=2),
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
                    uplot.Series(label="θ [deg]", stroke=_hex(PALETTE.box), width=2, scale="deg"),
                    uplot.Series(
                        label="to goal [m]", stroke=_hex(PALETTE.goal), width=2, scale="m"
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
                    uplot.Series(label="fish 0", stroke=_hex(PALETTE.fish_dark[0]), width=3),
                    uplot.Series(
                        label="fish 1", stroke=_hex(PALETTE.fish_dark[1]), width=3, dash=(6, 3)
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

        @goal.on_drag
        async def _(event: viser.SceneNodeDragEvent) -> None:
            if event.phase == "start" and not self._allowed(event.client_id, "move the goal"):
                self._notify_view_only(event.client)
                return
            if event.phase in ("update", "end"):
                x, y, _z = event.end_position
                self.submit(event.client_id, SetGoal(float(x), float(y)), client=event.client)

        box = self.scene.box

        @box.on_drag
        async def _(event: viser.SceneNodeDragEvent) -> None:
            self._drag_pose(event, "box", rotate=False)

        @box.on_drag("left", modifier="shift")
        async def _(event: viser.SceneNodeDragEvent) -> None:
            self._drag_pose(event, "box", rotate=True)

        for i, fish in enumerate(self.scene.fish):
            target: Literal[0, 1] = 0 if i == 0 else 1

            @fish.on_drag
            async def _(event: viser.SceneNodeDragEvent, target: Literal[0, 1] = target) -> None:
                self._drag_pose(event, target, rotate=False)

            @fish.on_drag("left", modifier="shift")
            async def _(event: viser.SceneNodeDragEvent, target: Literal[0, 1] = target) -> None:
                self._drag_pose(event, target, rotate=True)

    def _drag_pose(
        self, event: viser.SceneNodeDragEvent, target: Literal["box", 0, 1], *, rotate: bool
    ) -> None:
        """Move (or, with shift, turn) the box or a fish by dragging it."""
        snap = self.session.latest
        name = "box" if target == "box" else f"fish {target}"
        key = f"{target}"
        view = self._views.get(event.client_id)
        if event.phase == "start":
            if not self._allowed(event.client_id, f"move the {name}"):
                self._notify_view_only(event.client)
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
        with self.run_tab:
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
                traceback.print_exc()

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
        self.access.forget(client.client_id)
        self.scene.forget_client(client.client_id)

    def _build_view(self, view: _ClientView) -> None:
        gui = view.client.gui
        view.view_folder = gui.add_folder(
            "View (this browser only)", order=80, expand_by_default=True
        )
        with view.view_folder:
            top = gui.add_button("Top view", icon=viser.Icon.FOCUS_CENTERED, order=80.0)

            @top.on_click
            def _(event: viser.GuiEvent) -> None:
                if event.client is not None:
                    self.scene.fit_camera(event.client)

            for k, layer in enumerate(LAYERS):
                box = gui.add_checkbox(
                    layer.capitalize(),
                    view.layers[layer],
                    hint=f"Show the {layer} layer in this browser",
                    order=81.0 + k,
                )

                @box.on_update
                def _(event: viser.GuiEvent, layer: str = layer) -> None:
                    if event.client is None:
                        return
                    value = bool(event.target.value)
                    view.layers[layer] = value
                    self.scene.set_layers(event.client, {layer: value})

    def _build_access(self, view: _ClientView) -> None:
        gui = view.client.gui
        view.banner = gui.add_markdown(
            "**Visitor** — you are watching the run. "
            "Operators unlock the controls with the passphrase.",
            order=10,
        )
        view.access_folder = gui.add_folder("Operator access", order=11, expand_by_default=False)
        with view.access_folder:
            text = gui.add_text("Passphrase", "", hint="Ask the lab operator", order=11.1)
            view.passphrase = text
            unlock = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN, order=11.2)

        @unlock.on_click
        def _(event: viser.GuiEvent) -> None:
            client = event.client
            if client is None or event.client_id is None:
                return
            attempt = str(text.value)
            text.value = ""
            result = self.access.try_passphrase(event.client_id, attempt)
            if result == "granted":
                if view.access_folder is not None:
                    view.access_folder.remove()
                    view.access_folder = None
                if view.banner is not None:
                    view.banner.remove()
                    view.banner = None
                with self.run_tab:
                    self._build_controls(view)
                self._operator_hooks(client)
                client.add_notification(
                    "Controls unlocked",
                    "You are an operator in this browser.",
                    auto_close_seconds=4.0,
                    color="green",
                )
            elif result == "locked":
                refuse(client, "Too many wrong attempts; wait 30 s.")
            else:
                refuse(client, "Wrong passphrase.")

    def _build_controls(self, view: _ClientView) -> None:
        if not self.live_controls:
            return
        gui = view.client.gui
        snap = self.session.latest
        view.controls = gui.add_folder("Run control", order=10, expand_by_default=True)
        with view.controls:
            stop = gui.add_button(
                "STOP ALL FISH",
                color="red",
                icon=viser.Icon.HAND_STOP,
                hint="Stops every fish at once (simulator and tank)",
                order=10.0,
            )
            view.start = gui.add_button(
                "Start",
                color="green",
                icon=viser.Icon.PLAYER_PLAY,
                disabled=snap.state in (RunState.RUNNING, RunState.ERROR),
                order=10.1,
            )
            view.pause = gui.add_button(
                "Pause",
                icon=viser.Icon.PLAYER_PAUSE,
                disabled=snap.state is not RunState.RUNNING,
                order=10.2,
            )
            view.step = gui.add_button(
                "Step",
                icon=viser.Icon.PLAYER_TRACK_NEXT,
                hint="One control period, then pause",
                order=10.3,
            )
            view.speed = gui.add_dropdown(
                "Speed", tuple(s.value for s in Speed), initial_value=snap.speed.value, order=10.4
            )
            view.goal = gui.add_vector2(
                "Goal [m]",
                snap.goal,
                step=0.01,
                hint="Or drag the green goal, or click the water to place it",
                order=10.5,
            )
        view.setup = gui.add_folder("Scenario and world", order=70, expand_by_default=True)
        with view.setup:
            view.scenario = gui.add_dropdown(
                "Scenario",
                SCENARIOS,
                initial_value=snap.scenario if snap.scenario in SCENARIOS else "paper",
                order=70.1,
            )
            view.seed = gui.add_number(
                "Seed", int(snap.seed), min=0, max=MAX_SEED, step=1, order=70.2
            )
            reset = gui.add_button(
                "Reset", icon=viser.Icon.REFRESH, hint="Start over from the scenario", order=70.3
            )
            world_options = (
                WORLD_LABELS["sim"],
                WORLD_LABELS["hw"] if snap.hw_available else "Hardware (unavailable)",
            )
            view.world = gui.add_dropdown(
                "World",
                world_options,
                initial_value=world_options[0 if snap.world_kind == "sim" else 1],
                order=70.4,
            )
            gui.add_markdown(
                "<small>Pause, then drag the box or a fish to set a situation "
                "(shift-drag turns it).</small>",
                order=70.5,
            )
        client_id = view.client.client_id
        view.last_speed = snap.speed
        view.last_goal = snap.goal
        view.last_state = snap.state

        @stop.on_click
        def _(event: viser.GuiEvent) -> None:
            self.submit(event.client_id, StopAll("STOP pressed"), client=event.client)

        view.start.on_click(lambda e: self.submit(e.client_id, Start(), client=e.client))
        view.pause.on_click(lambda e: self.submit(e.client_id, Pause(), client=e.client))
        view.step.on_click(lambda e: self.submit(e.client_id, Step(), client=e.client))

        @view.speed.on_update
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

        @view.goal.on_update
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

        @reset.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            scenario = str(view.scenario.value)
            if scenario not in SCENARIOS:
                refuse(event.client, f"Unknown scenario {scenario!r}.")
                return
            try:
                seed = int(view.seed.value)
            except (TypeError, ValueError):
                refuse(event.client, "The seed must be a whole number.")
                return
            if not 0 <= seed <= MAX_SEED:
                refuse(event.client, f"The seed must be in 0-{MAX_SEED}.")
                return
            self.submit(event.client_id, Reset(scenario, seed), client=event.client)

        @view.world.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            value = str(event.target.value)
            kind = "sim" if value == WORLD_LABELS["sim"] else "hw"
            if kind == "hw" and not self.session.latest.hw_available:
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

        self._sync_controls(view, snap)

    # --- commands -----------------------------------------------------------------------
    def submit(
        self, client_id: int | None, command: Command, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Forward ``command`` to the session if ``client_id`` is an operator.

        The one gate between browsers and the control loop. Returns whether the
        command was accepted.
        """
        if not self._allowed(client_id, type(command).__name__):
            if client is not None:
                self._notify_view_only(client)
            return False
        if self.hold is not None and not isinstance(command, StopAll):
            if self.hold(command, client):
                return False
        self.session.submit(command)
        return True

    def allow(
        self, client_id: int | None, what: str, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """The operator gate alone, for commands that go to another queue than the
        session's (console.replay): whether ``client_id`` may steer; a refused browser
        is told it is view-only."""
        if self._allowed(client_id, what):
            return True
        self._notify_view_only(client)
        return False

    def _allowed(self, client_id: int | None, what: str) -> bool:
        if self.access.is_operator(client_id):
            return True
        self.refused.append((client_id, what))
        del self.refused[:-100]
        return False

    def _notify_view_only(self, client: viser.ClientHandle | None) -> None:
        if client is not None:
            refuse(client, "This browser is view-only. Enter the operator passphrase to steer.")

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
            status = self._status_html(snap)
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
            if view.controls is not None:
                try:
                    self._sync_controls(view, snap)
                except Exception:  # a browser that just left
                    pass

    def _sync_controls(self, view: _ClientView, snap: Snapshot) -> None:
        if view.last_state is not snap.state:
            view.last_state = snap.state
            view.start.disabled = snap.state in (RunState.RUNNING, RunState.ERROR)
            view.pause.disabled = snap.state is not RunState.RUNNING
            view.step.disabled = snap.state is RunState.ERROR
        if view.last_speed is not snap.speed:
            view.last_speed = snap.speed
            view.speed.value = snap.speed.value
        g = snap.goal
        if (
            view.last_goal is None
            or math.hypot(g[0] - view.last_goal[0], g[1] - view.last_goal[1]) > 1e-3
        ):
            view.last_goal = g
            view.goal.value = (round(g[0], 3), round(g[1], 3))
        # the world in force (a refused switch to the tank falls back to the simulator)
        world = (snap.world_kind, snap.error)
        if view.last_world != world:
            view.last_world = world
            options = tuple(view.world.options)
            label = options[0] if snap.world_kind == "sim" else options[-1]
            if view.world.value != label:
                view.world.value = label

    def _update_plots(self, snap: Snapshot) -> None:
        tel = snap.telemetry
        if len(tel) == 0:
            t = np.zeros(1)
            z = np.zeros(1)
            self.plot_speed.data = (t, z, z, z, z)
            self.plot_box.data = (t, z, z)
            self.plot_situation.data = (t, z - 1, z - 1)
            return
        t = tel.t

        def clean(a: np.ndarray, scale: float = 1.0) -> np.ndarray:
            return np.nan_to_num(a * scale, nan=0.0, posinf=0.0, neginf=0.0)

        self.plot_speed.data = (
            t,
            clean(tel.cmd_speed[0], 1000.0),
            clean(tel.act_speed[0], 1000.0),
            clean(tel.cmd_speed[1], 1000.0),
            clean(tel.act_speed[1], 1000.0),
        )
        self.plot_box.data = (t, clean(tel.theta, 180.0 / math.pi), clean(tel.distance))
        self.plot_situation.data = (t, tel.situation[0].copy(), tel.situation[1].copy())

    # --- status -------------------------------------------------------------------------
    def _status_html(self, snap: Snapshot) -> str:
        state_colour = {
            RunState.READY: "#5c6c80",
            RunState.RUNNING: "#16a34a",
            RunState.PAUSED: "#b45309",
            RunState.STOPPED: "#dc2626",
            RunState.SUCCESS: "#15803d",
            RunState.TIMEOUT: "#b91c1c",
            RunState.ERROR: "#b91c1c",
        }[snap.state]
        world = WORLD_LABELS[snap.world_kind]
        d = snap.decision
        rows = []
        by_index = {f.index: f for f in d.fish} if d is not None else {}
        for i in (0, 1):
            f = by_index.get(i)
            cmd = snap.commands[i] if i < len(snap.commands) else None
            gears = snap.gears[i] if snap.gears is not None and i < len(snap.gears) else None
            act = snap.actual_speed[i] if i < len(snap.actual_speed) else math.nan
            colour = _hex(PALETTE.fish[i])
            if f is not None:
                sit = f.situation
                badge = (
                    f'<span style="background:{PALETTE.situation_hex(sit)};color:#fff;'
                    f'border-radius:3px;padding:0 4px;font-weight:600">{sit.value}</span>'
                )
                role = f.role.value
                w = d.WL if f.role is Role.LEFT else d.WR  # type: ignore[union-attr]
                w_txt = f"{'WL' if f.role is Role.LEFT else 'WR'} {w:.2f} m"
            else:
                badge, role, w_txt = "—", "—", "—"
            if cmd is not None:
                cmd_txt = f"{cmd.speed * 1000:.0f} mm/s, {math.degrees(cmd.turn_rate):+.0f}°/s"
            else:
                cmd_txt = "—"
            act_txt = f"{act * 1000:.0f} mm/s" if math.isfinite(act) else "—"
            if gears is not None:
                sg = getattr(gears, "speed_gear", "?")
                dg = getattr(gears, "direction_gear", "?")
                sharp = " · sharp" if getattr(gears, "turn_mode", 0) else ""
                g_txt = f"speed {sg} · dir {dg}{sharp}"
            else:
                g_txt = "—"
            rows.append(
                f'<tr><td><span style="color:{colour};font-size:1.2em">●</span> '
                f"<b>Fish {i}</b></td>"
                f"<td>{role}</td><td>{badge}</td><td>{w_txt}</td></tr>"
                f'<tr class="sub"><td></td><td colspan="3">cmd {cmd_txt} · actual {act_txt}'
                f"<br>gears {g_txt}</td></tr>"
            )
        box = snap.box_pose
        if box is not None:
            dist = math.hypot(box.x - snap.goal[0], box.y - snap.goal[1])
            theta = f"{math.degrees(d.theta):+.1f}°" if d is not None and d.box is not None else "—"
            box_txt = f"θ {theta} · {dist:.2f} m to goal"
        else:
            box_txt = "not seen"
        if snap.state is RunState.SUCCESS and snap.success_time_s is not None:
            success = f'<b style="color:#15803d">yes, at {snap.success_time_s:.1f} s</b>'
        elif d is not None and d.goal_reached:
            success = '<b style="color:#15803d">yes</b>'
        else:
            success = "not yet"
        speed = snap.speed.value if snap.world_kind == "sim" else "real time"
        rtf = f" (×{snap.realtime_factor:.1f} measured)" if snap.realtime_factor > 0 else ""
        err = ""
        if snap.error:
            err = (
                '<div style="margin-top:4px;padding:4px 6px;background:#fee2e2;color:#991b1b;'
                f'border-radius:4px">{html.escape(snap.error)}</div>'
            )
        note = html.escape(d.note) if d is not None and d.note else ""
        return (
            "<style>.bf td{padding:1px 4px;vertical-align:top}.bf .sub td{color:#5c6c80;"
            "font-size:0.85em;padding-bottom:4px}</style>"
            '<div style="font-size:0.9em;line-height:1.35">'
            f'<div><span style="background:{state_colour};color:#fff;border-radius:4px;'
            f'padding:1px 6px;font-weight:600">{snap.state.value.upper()}</span> '
            f"<b>{snap.time_s:6.1f} s</b> · {html.escape(snap.scenario)} (seed {snap.seed}) · "
            f"{world} · {speed}{rtf}</div>"
            f'<table class="bf" style="width:100%;margin-top:4px">{"".join(rows)}</table>'
            f"<div>Box: {box_txt}</div>"
            f"<div>Success: {success}</div>"
            f'<div style="color:#5c6c80;font-size:0.85em">{html.escape(snap.message)}'
            f"{' · ' + note if note else ''}</div>"
            f"{err}</div>"
        )

    # --- introspection for tests -------------------------------------------------------
    def view_of(self, client_id: int) -> _ClientView | None:
        with self._views_lock:
            return self._views.get(client_id)

    def operator_ids(self) -> list[int]:
        with self._views_lock:
            return [cid for cid in self._views if self.access.is_operator(cid)]


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def situation_name(code: float) -> str:
    """Situation name of a timeline code (``""`` for none)."""
    for s, c in SITUATION_CODES.items():
        if c == int(code):
            return s.value
    return ""
