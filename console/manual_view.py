"""The Run tab's Manual folder: an operator takes one fish over by hand and gives it back.

Each operator's browser gets the folder (visitors never do, and every command still
goes through the panel's operator gate, :meth:`console.panel.Panel.submit`): a fish
picker (fish 0 first), **Take over** / **Release**, a **Speed gear** slider (0-15) and
a **Direction gear** slider (0-14, 7 straight), and keys where viser delivers them
(its command palette's hotkeys, :mod:`console.shortcuts`): I / K speed gear up / down,
J / L direction gear left / right, M stop (speed gear 0, straight). W, A, S, D and the
arrows stay viser's camera keys. The session turns the gears into commands through the
one gear mapping and sends them as it sends the controller's (:mod:`console.session`,
"manual override").

The dead-man: while a browser steers a fish, a thread here pings that browser's
websocket every :data:`PING_EVERY_S` (the browser answers by itself while its tab is
alive) and passes each answer on as a :class:`~console.commands.Heartbeat`. The
session stops the fish when neither input nor an answer has come for
``console.manual_timeout_s``; a disconnect stops it at once
(:class:`~console.commands.OperatorGone`). STOP ALL FISH ends manual control.

Public names: :class:`ManualControls`, :data:`PING_EVERY_S`, :data:`MANUAL_KEYS`.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import viser
from viser._messages import HotkeyKey  # (viser exports the type only here)

from console.access import ConsoleServer, handle_removed, refuse
from console.commands import (
    Command,
    Heartbeat,
    ManualDrive,
    OperatorGone,
    Origin,
    Release,
    TakeOver,
)
from console.session import Session
from console.snapshot import ManualState, Snapshot
from hw.gears import STRAIGHT

if TYPE_CHECKING:
    from console.panel import Panel

__all__ = ["MANUAL_KEYS", "PING_EVERY_S", "ManualControls"]

logger = logging.getLogger(__name__)

PING_EVERY_S = 0.25
"""How often a steering browser is pinged [s] (well inside the 1 s dead-man)."""

FISH_OPTIONS: tuple[str, ...] = ("fish 0", "fish 1")

MANUAL_KEYS: tuple[tuple[HotkeyKey, str, int, int], ...] = (
    ("I", "Manual: faster", +1, 0),
    ("K", "Manual: slower", -1, 0),
    ("J", "Manual: turn left", 0, -1),
    ("L", "Manual: turn right", 0, +1),
    ("M", "Manual: stop the fish", 0, 0),
)
"""Key, palette label, speed-gear step, direction-gear step (M: gears 0 and 7)."""


@dataclass
class _Widgets:
    """One operator browser's Manual folder."""

    client: viser.ClientHandle
    folder: viser.GuiFolderHandle
    fish: viser.GuiDropdownHandle[str]
    take: viser.GuiButtonHandle
    release: viser.GuiButtonHandle
    speed: viser.GuiSliderHandle[int]
    direction: viser.GuiSliderHandle[int]
    status: viser.GuiMarkdownHandle
    shown: str = ""
    synced: tuple[int, int] | None = None


class ManualControls:
    """The Manual folder of every operator's browser, and the dead-man's pings.

    Args:
        server: the console's server (pings go through it).
        panel: the panel (operator gate, Run tab, operator hooks).
        session: the session the commands go to.
    """

    def __init__(self, server: ConsoleServer, panel: Panel, session: Session) -> None:
        self.server = server
        self.panel = panel
        self.session = session
        self._widgets: dict[int, _Widgets] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.pings_answered = 0
        panel.operator_hooks.append(self._on_operator)
        server.on_client_disconnect(self._on_disconnect)
        self._pinger = threading.Thread(target=self._ping_loop, name="boxfish-deadman", daemon=True)
        self._pinger.start()

    def close(self) -> None:
        self._stop.set()
        self._pinger.join(2.0)

    def widgets(self, client_id: int) -> _Widgets | None:
        """One browser's folder (tests)."""
        with self._lock:
            return self._widgets.get(client_id)

    # --- commands ---------------------------------------------------------------------
    def _origin(self, client_id: int | None) -> Origin:
        return self.panel.origin(client_id)

    def _send(self, event: viser.GuiEvent, command: Command) -> bool:
        return self.panel.submit(event.client_id, command, client=event.client)

    def _fish(self, w: _Widgets) -> int:
        try:
            return FISH_OPTIONS.index(str(w.fish.value))
        except ValueError:
            return 0

    # --- building ---------------------------------------------------------------------
    def _on_operator(self, client: viser.ClientHandle) -> None:
        if not self.panel.live_controls:
            return  # a console that only replays has no fish to steer
        gui = client.gui
        with self.panel.in_run_tab():
            folder = gui.add_folder("Manual", order=12, expand_by_default=False)
        with folder:
            fish = gui.add_dropdown("Fish", FISH_OPTIONS, initial_value=FISH_OPTIONS[0])
            take = gui.add_button(
                "Take over",
                icon=viser.Icon.HAND_GRAB,
                color="orange",
                hint="Steer this fish by hand; the controller steers the other around it",
            )
            release = gui.add_button(
                "Release",
                icon=viser.Icon.HAND_OFF,
                hint="Give the fish back to the controller (it picks up from where it is)",
            )
            speed = gui.add_slider("Speed gear", min=0, max=15, step=1, initial_value=0)
            direction = gui.add_slider(
                "Direction gear", min=0, max=14, step=1, initial_value=STRAIGHT
            )
            status = gui.add_markdown(
                "The controller steers both fish. Keys while steering: **I**/**K** "
                "speed gear up/down, **J**/**L** turn left/right, **M** stop."
            )
        w = _Widgets(client, folder, fish, take, release, speed, direction, status)
        with self._lock:
            self._widgets[client.client_id] = w

        @take.on_click
        def _(event: viser.GuiEvent) -> None:
            self._send(event, TakeOver(self._fish(w)))
            w.synced = None

        @release.on_click
        def _(event: viser.GuiEvent) -> None:
            self._send(event, Release(self._fish(w)))

        def drive(event: viser.GuiEvent) -> None:
            if event.client is None:  # set from the server (a sync)
                return
            self._drive(event, w, int(w.speed.value), int(w.direction.value))

        speed.on_update(drive)
        direction.on_update(drive)
        for key, label, dv, dd in MANUAL_KEYS:
            handle = gui.add_command(label, hotkey=key, icon=viser.Icon.STEERING_WHEEL)

            @handle.on_trigger
            def _(event: viser.CommandEvent, dv: int = dv, dd: int = dd) -> None:
                if dv == 0 and dd == 0:
                    sg, dg = 0, STRAIGHT
                else:
                    sg = min(15, max(0, int(w.speed.value) + dv))
                    dg = min(14, max(0, int(w.direction.value) + dd))
                self._drive(event, w, sg, dg)

    def _drive(
        self, event: viser.GuiEvent | viser.CommandEvent, w: _Widgets, sg: int, dg: int
    ) -> None:
        i = self._fish(w)
        m = self.session.latest.manual_of(i)
        client = event.client
        if m is None or m.owner != event.client_id:
            if client is not None:
                refuse(client, f"Take fish {i} over first (Manual folder).")
            return
        if self.panel.submit(event.client_id, ManualDrive(i, sg, dg), client=client):
            w.speed.value, w.direction.value = sg, dg
            w.synced = (sg, dg)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._widgets.pop(client.client_id, None)
        snap = self.session.latest
        if any(m.owner == client.client_id for m in snap.manual):
            # not through the gate: it only stops fish, and its browser is gone
            self.session.submit(OperatorGone(), self._origin(client.client_id))

    # --- the dead-man's pings ------------------------------------------------------------
    def _ping_loop(self) -> None:
        while not self._stop.wait(PING_EVERY_S):
            owners = {m.owner for m in self.session.latest.manual if m.owner is not None}
            timeout = self.session.config.console.manual_timeout_s / 2
            for cid in owners:
                if self.server.ping(cid, timeout):
                    self.pings_answered += 1
                    self.session.submit(Heartbeat(), self._origin(cid))

    # --- render thread ------------------------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Keep each folder's status line (and sliders, after a stop) as the session says."""
        with self._lock:
            widgets = list(self._widgets.values())
        for w in widgets:
            try:
                self._sync(w, snap)
            except Exception as e:  # one browser's failure must not stop the others'
                if not handle_removed(e):  # its browser left while this frame ran
                    logger.exception("syncing the Manual folder of client %d", w.client.client_id)

    def _sync(self, w: _Widgets, snap: Snapshot) -> None:
        i = self._fish(w)
        m = snap.manual_of(i)
        text = status_text(m, i, w.client.client_id)
        if text != w.shown:
            w.shown = text
            w.status.content = text
        if m is not None and m.owner == w.client.client_id:
            gears = (m.speed_gear, m.direction_gear)
            if w.synced != gears:  # a stop or a take-over reset them
                w.synced = gears
                w.speed.value, w.direction.value = gears


def status_text(m: ManualState | None, fish: int, client_id: int) -> str:
    """The Manual folder's line about ``fish`` for browser ``client_id``."""
    if m is None:
        return f"The controller steers fish {fish}."
    who = (
        "You steer"
        if m.owner == client_id
        else ("Nobody steers (browser gone)" if m.owner is None else "Another operator steers")
    )
    gears = f"speed gear {m.speed_gear}, direction gear {m.direction_gear}"
    line = f"**MANUAL** · {who} fish {fish}: {gears}"
    if m.stopped:
        line += f"  \n**Stopped:** {m.stopped}"
    return line
