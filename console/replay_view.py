"""The replay's GUI: the "Replay" folder of the Run tab, the report, the render switch.

:class:`ReplayControls` owns a :class:`console.replay.Replayer` (the player) and is
its GUI: operators get the "Replay" folder in the Run tab (callbacks only pass the
panel's operator gate and enqueue a replay command), everyone sees the report
(:func:`report_html`), and :meth:`ReplayControls.shown` tells the render loop whether
to draw the live session's snapshot or the replay's. While a replay is shown, the live
run's commands are held (STOP ALL FISH and Pause always go through).
"""

from __future__ import annotations

import dataclasses
import html
import logging
import threading
import time
from dataclasses import dataclass
from typing import TypeAlias

import viser
from viser._messages import GuiSliderMark  # (viser exports the type only here)

from console.access import handle_removed, refuse
from console.commands import Command, Pause
from console.panel import Panel
from console.recorder import Recording, RunsFolder
from console.replay import (
    REPLAY_SPEEDS,
    ReplayCommand,
    Replayer,
    ReplayEvent,
    ReplayLeave,
    ReplayLog,
    ReplayOpen,
    ReplayPause,
    ReplayPlay,
    ReplaySeek,
    ReplaySpeed,
    ReplayState,
    ReplayStep,
)
from console.snapshot import Snapshot, Speed
from console.status import WORLD_KINDS, WORLD_LABELS
from core.config import Config
from core.world import ControllerFactory

__all__ = ["ReplayControls", "report_html"]

logger = logging.getLogger(__name__)

NO_RECORDINGS = "(no recordings yet)"
NO_JUMP: str = "(jump to an action or a situation change)"
MAX_MARKS = 200
"""At most this many operator actions are marked on the timeline slider."""

_PlayerWidget: TypeAlias = (
    viser.GuiButtonHandle | viser.GuiDropdownHandle[str] | viser.GuiSliderHandle[float]
)
"""A widget of the player (hidden while no replay is shown)."""


@dataclass
class _Operator:
    """The client-scoped replay widgets of one operator's browser."""

    client: viser.ClientHandle
    folder: viser.GuiFolderHandle
    play: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    speed: viser.GuiDropdownHandle[str]
    slider: viser.GuiSliderHandle[float]
    """The tick shown, by its log time [s]."""
    back: viser.GuiButtonHandle
    forward: viser.GuiButtonHandle
    live: viser.GuiButtonHandle
    """Back to live (shown only on a console with a live run)."""
    path: viser.GuiTextHandle
    open: viser.GuiButtonHandle
    recordings: viser.GuiDropdownHandle[str]
    """The runs folder's recordings, newest first (:class:`console.recorder.RunsFolder`)."""
    refresh: viser.GuiButtonHandle
    open_recording: viser.GuiButtonHandle
    jump: viser.GuiDropdownHandle[str]
    """The replay's operator actions and situation changes, to jump to."""
    listed: tuple[Recording, ...] = ()
    events: tuple[ReplayEvent, ...] = ()
    last_key: tuple[bool, bool, Speed, ReplayLog | None] | None = None
    last_log: ReplayLog | None = None
    last_slider_s: float = 0.0
    seek_wall: float = 0.0
    """When this browser last moved the slider (its own drags win for a moment)."""

    @property
    def shown(self) -> tuple[_PlayerWidget, ...]:
        """The widgets that exist only while a replay is shown."""
        return (
            self.play,
            self.pause,
            self.speed,
            self.slider,
            self.back,
            self.forward,
            self.live,
            self.jump,
        )


class ReplayControls:
    """The console's replay: the player, its GUI and the render loop's switch.

    Args:
        server: the viser server.
        panel: the control panel (Run tab, operator gate, live-command hold; opening a
            replay pauses the live run through it).
        config: the console's configuration.
        log: a replay to show from the start (``--replay``): the console has no live
            run then. None: start live; operators open recordings or logs by path.
        controller_factory: re-decides logs opened later.
        runs: the folder of the console's recordings, listed for operators to open.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        panel: Panel,
        config: Config,
        *,
        log: ReplayLog | None = None,
        controller_factory: ControllerFactory | None = None,
        runs: RunsFolder | None = None,
    ) -> None:
        self.server = server
        self.runs = runs
        self._listing: tuple[Recording, ...] = ()
        self._listing_key: object = None
        self.panel = panel
        self.config = config
        self.live = log is None
        self.replayer = Replayer(
            config, log=log, live=self.live, controller_factory=controller_factory
        )
        self._ops: dict[int, _Operator] = {}
        self._ops_lock = threading.Lock()
        self._requests: dict[int, viser.ClientHandle] = {}
        self._request_n = 0
        self._held_notified: dict[int, float] = {}
        # render-thread state
        self._out_seq = 0
        self._switched = False
        self._last_src: Snapshot | None = None
        self._last_out: Snapshot | None = None
        self._report_key: tuple[object, ...] | None = None
        self._last_widgets = 0.0
        self._answered = 0

        with panel.run_tab:
            self.report = server.gui.add_html("", order=45, visible=False)
        panel.hold = self._hold
        panel.operator_hooks.append(self._on_operator)  # on connect and on unlocking
        server.on_client_disconnect(self._on_disconnect)
        self.replayer.start()

    def close(self) -> None:
        self.replayer.close()

    def operator(self, client_id: int) -> _Operator | None:
        """The replay widgets of one operator's browser (for tests)."""
        with self._ops_lock:
            return self._ops.get(client_id)

    # --- the render loop's switch ------------------------------------------------------
    def shown(self, live: Snapshot) -> Snapshot:
        """The snapshot to draw: the replay's while one is shown, else ``live``.

        The scene and the panel skip a snapshot whose ``seq`` they have drawn, and the
        two sources count separately; from the first switch on, every snapshot shown
        is renumbered from one counter that only goes up, and a replayed one carries
        the log's name and the world it was recorded on, when the log says
        (:attr:`Snapshot.replay_of <console.snapshot.Snapshot.replay_of>`).
        Render thread only.
        """
        st = self.replayer.latest
        src = st.snapshot if st.snapshot is not None else live
        if not self._switched:
            if src is live:
                return live
            self._switched = True
            self._out_seq = live.seq
        if src is not self._last_src or self._last_out is None:
            self._last_src = src
            self._out_seq += 1
            # a replayed snapshot names its log: the header says what is shown
            of = None
            if src is not live and st.log is not None:
                of = st.log.name
                recorded = [WORLD_LABELS[k] for k in WORLD_KINDS if k == st.log.world]
                if recorded:  # the log says which world it was recorded on
                    of += f" (recorded on {recorded[0]})"
            self._last_out = dataclasses.replace(src, seq=self._out_seq, replay_of=of)
        return self._last_out

    # --- live commands while a replay is shown ------------------------------------
    def _hold(self, command: Command, client: viser.ClientHandle | None) -> bool:
        """Panel hook: hold the live run's commands while a replay is shown or opened
        (the panel never asks about STOP ALL FISH; Pause is let through)."""
        st = self.replayer.latest
        if not (st.showing or st.loading) or isinstance(command, Pause):
            return False
        if client is not None:
            now = time.monotonic()
            # drags send many commands a second: one notification per few seconds
            if now - self._held_notified.get(client.client_id, 0.0) > 3.0:
                self._held_notified[client.client_id] = now
                why = (
                    "A replay is showing: press “Back to live” to steer the run."
                    if self.live
                    else "This console replays a log: there is no live run to steer."
                )
                refuse(client, why)
        return True

    # --- operator widgets --------------------------------------------------------------
    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._ops_lock:
            self._ops.pop(client.client_id, None)
        self._held_notified.pop(client.client_id, None)

    def _send(self, event: viser.GuiEvent, command: ReplayCommand, what: str) -> bool:
        """The panel's operator gate, then the player's queue."""
        if not self.panel.gate.allow(event.client_id, what, client=event.client):
            return False
        self.replayer.submit(command)
        return True

    def _on_operator(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        st = self.replayer.latest
        log = st.log
        t0, t1, dt = self._range(log)
        speeds: tuple[str, ...] = tuple(s.value for s in REPLAY_SPEEDS)
        with self.panel.in_run_tab():
            folder = gui.add_folder("Replay", order=20, expand_by_default=True)
        with folder:
            play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, color="green", order=20.1)
            pause = gui.add_button("Pause replay", icon=viser.Icon.PLAYER_PAUSE, order=20.2)
            speed = gui.add_dropdown(
                "Replay speed", speeds, initial_value=st.speed.value, order=20.3
            )
            slider = gui.add_slider(
                "Time [s]", min=t0, max=t1, step=dt, initial_value=st.time_s or t0, order=20.4
            )
            back = gui.add_button("Back one tick", icon=viser.Icon.PLAYER_TRACK_PREV, order=20.5)
            forward = gui.add_button(
                "Forward one tick", icon=viser.Icon.PLAYER_TRACK_NEXT, order=20.6
            )
            live = gui.add_button(
                "Back to live",
                icon=viser.Icon.ARROW_BACK_UP,
                hint="Stop showing the replay; the live run's controls work again",
                visible=self.live,
                order=20.7,
            )
            jump: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Jump to",
                (NO_JUMP,),
                hint="An operator action or a change of situation: the replay goes there",
                order=20.65,
            )
            recordings = gui.add_dropdown(
                "Recording",
                self._recording_options(),
                hint="Every run this console recorded (date · scenario · world · outcome · "
                "duration), newest first",
                order=20.75,
            )
            open_recording = gui.add_button(
                "Open recording",
                icon=viser.Icon.PLAYER_PLAY,
                hint="Pauses the live run and replays the recording",
                order=20.76,
            )
            refresh = gui.add_button("Refresh list", icon=viser.Icon.REFRESH, order=20.77)
            path = gui.add_text(
                "Log file",
                log.path if log is not None else "",
                hint="Or any boxfish trial --log file on the console's machine",
                order=20.8,
            )
            open_ = gui.add_button(
                "Open replay",
                icon=viser.Icon.FOLDER_OPEN,
                hint="Pauses the live run and shows the log",
                order=20.9,
            )
        op = _Operator(
            client=client,
            folder=folder,
            play=play,
            pause=pause,
            speed=speed,
            slider=slider,
            back=back,
            forward=forward,
            live=live,
            path=path,
            open=open_,
            recordings=recordings,
            refresh=refresh,
            open_recording=open_recording,
            jump=jump,
            listed=self._listing,
            last_log=log,
        )
        buttons: tuple[tuple[viser.GuiButtonHandle, ReplayCommand, str], ...] = (
            (op.play, ReplayPlay(), "play the replay"),
            (op.pause, ReplayPause(), "pause the replay"),
            (op.back, ReplayStep(-1), "step the replay"),
            (op.forward, ReplayStep(1), "step the replay"),
            (op.live, ReplayLeave(), "go back to live"),
        )
        for button, command, what in buttons:

            @button.on_click
            def _(
                event: viser.GuiEvent, command: ReplayCommand = command, what: str = what
            ) -> None:
                self._send(event, command, what)

        @op.speed.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:  # set from the server (a sync): not an operator's
                return
            try:
                speed = Speed(event.target.value)
            except ValueError:
                refuse(event.client, f"Unknown replay speed {event.target.value!r}.")
                return
            self._send(event, ReplaySpeed(speed), "set the replay speed")

        @op.slider.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            try:
                t = float(event.target.value)
            except (TypeError, ValueError):
                return
            op.seek_wall = time.monotonic()
            self._send(event, ReplaySeek(t), "scrub the replay")

        @op.refresh.on_click
        def _(event: viser.GuiEvent) -> None:
            self._refresh_listing(force=True)

        @op.open_recording.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            label = str(op.recordings.value)
            chosen = [r for r in op.listed if r.label() == label]
            if not chosen:
                refuse(event.client, "No recording chosen (the list is empty, or refresh it).")
                return
            self._open(event, chosen[0].path)

        @op.jump.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            text = str(event.target.value)
            hit = [e for e in op.events if e.text == text]
            if hit:
                op.seek_wall = time.monotonic()
                self._send(event, ReplaySeek(hit[0].time_s), "jump in the replay")

        @op.open.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            path = str(op.path.value).strip()
            if not path:
                refuse(event.client, "Give the path of a log (boxfish trial --log FILE).")
                return
            self._open(event, path)

        with self._ops_lock:
            self._ops[client.client_id] = op
        self._sync_operator(op, st, force=True)

    def _open(self, event: viser.GuiEvent, path: str) -> None:
        """Open ``path`` for an operator: the gate, then pause the live run and load it."""
        if event.client is None:
            return
        if not self.panel.gate.allow(event.client_id, "open a replay", client=event.client):
            return
        # the live run must not go on unseen while the replay is shown
        self.panel.submit(event.client_id, Pause(), client=event.client)
        with self._ops_lock:
            self._request_n += 1
            request = self._request_n
            self._requests[request] = event.client
        self.replayer.submit(ReplayOpen(path, request))

    # --- the recordings list ----------------------------------------------------------
    def _recording_options(self) -> tuple[str, ...]:
        labels = tuple(r.label() for r in self._listing)
        return labels or (NO_RECORDINGS,)

    def _refresh_listing(self, *, force: bool = False) -> None:
        """Read the runs folder again (at start, after each recorded run ends, and on
        Refresh list) and give every operator's list the new entries."""
        if self.runs is None:
            return
        rec = self.panel.session.latest.recording
        key = (rec.path, rec.closed) if rec is not None else None
        if not force and key == self._listing_key:
            return
        self._listing_key = key
        self._listing = tuple(self.runs.list())
        options = self._recording_options()
        with self._ops_lock:
            ops = list(self._ops.values())
        for op in ops:
            op.listed = self._listing
            if tuple(op.recordings.options) != options:
                current = str(op.recordings.value)
                op.recordings.options = options
                if current in options:
                    op.recordings.value = current

    @staticmethod
    def _range(log: ReplayLog | None) -> tuple[float, float, float]:
        if log is None:
            return (0.0, 1.0, 0.1)
        dt = log.period_s
        return (log.start_s, max(log.end_s, log.start_s + dt), dt)

    def _sync_operator(self, op: _Operator, st: ReplayState, *, force: bool = False) -> None:
        key = (st.log is not None, st.playing, st.speed, st.log)
        if force or key != op.last_key:
            op.last_key = key
            for h in op.shown:
                h.visible = st.showing and (h is not op.live or self.live)
            op.play.disabled = st.playing
            op.pause.disabled = not st.playing
            if op.speed.value != st.speed.value:
                op.speed.value = st.speed.value
        if st.log is not None and st.log is not op.last_log:
            op.last_log = st.log
            t0, t1, dt = self._range(st.log)
            op.slider.step = dt
            op.slider.min = t0
            op.slider.max = t1
            op.path.value = st.log.path
            # the timeline: operator actions as marks on the slider, and everything
            # (actions and situation changes) in the jump list
            events = st.log.events
            acts = [e for e in events if e.kind == "action"][:MAX_MARKS]
            # (viser sets a slider's marks only at creation: its private prop, synced
            # like the public ones)
            op.slider._marks = tuple(GuiSliderMark(e.time_s, None) for e in acts) or None
            op.jump.options = (NO_JUMP,) + tuple(e.text for e in events)
            op.jump.value = NO_JUMP
            op.events = events  # last: the widgets above already show them
        if st.log is not None and time.monotonic() - op.seek_wall > 0.6:
            t = st.time_s
            if force or abs(t - op.last_slider_s) > 1e-6:
                op.last_slider_s = t
                op.slider.value = t

    # --- render thread -----------------------------------------------------------------
    def update(self) -> None:
        """Refresh the report (everyone) and each operator's widgets; answer opens.
        Call it every render tick."""
        st = self.replayer.latest
        self._update_report(st)
        self._refresh_listing()
        if st.answer is not None and st.answer[0] > self._answered:
            request, ok, text = st.answer
            self._answered = request
            with self._ops_lock:
                client = self._requests.pop(request, None)
            if client is not None:  # a gone browser costs nothing: viser buffers the notice
                if ok:
                    client.add_notification("Replay", text, color="green", auto_close_seconds=6.0)
                else:
                    refuse(client, text)
        now = time.monotonic()
        if now - self._last_widgets < 0.1:  # widgets follow the replay at 10 Hz
            return
        self._last_widgets = now
        with self._ops_lock:
            ops = list(self._ops.values())
        for op in ops:
            try:
                self._sync_operator(op, st)
            except Exception as e:  # one browser's failure must not stop the others'
                if not handle_removed(e):  # its browser left while this frame ran
                    logger.exception("syncing the replay widgets of client %d", op.client.client_id)

    def _update_report(self, st: ReplayState) -> None:
        key = (st.log, st.index, st.playing, st.speed, st.loading, st.note)
        if key == self._report_key:
            return
        self._report_key = key
        visible = st.showing or bool(st.loading) or bool(st.note)
        if visible:
            self.report.content = report_html(st, self.config)
        if self.report.visible != visible:
            self.report.visible = visible


def report_html(st: ReplayState, config: Config) -> str:
    """The replay report: the file, where the replay is, and the determinism check.

    Args:
        st: the player's state.
        config: the console's configuration (a trial run with other sizes says so).
    """
    parts = [
        "<style>.bfr div{margin-top:2px}.bfr .sub{color:#5c6c80;font-size:0.85em}</style>"
        '<div class="bfr" style="font-size:0.9em;line-height:1.35;padding:4px 6px;'
        'border:1px solid #cbd5e1;border-radius:4px">'
    ]
    log = st.log
    if log is not None:
        n = len(log.ticks)
        parts.append(
            f"<div><b>Replay</b> {html.escape(log.name)} · {html.escape(log.scenario)} "
            f"(seed {log.seed}) · tick {st.index + 1}/{n} · "
            f"{st.time_s:.1f} of {log.start_s:.1f}–{log.end_s:.1f} s · {st.speed.value} · "
            f"{'playing' if st.playing else 'paused'}</div>"
        )
        colour = "#15803d" if log.matches else "#b91c1c"
        parts.append(
            f'<div style="color:{colour}">{"✓" if log.matches else "✗"} '
            f"{html.escape(log.check_text)}</div>"
        )
        if not log.matches:
            here = log.mismatches_at(st.index)
            items = "".join(f"<li>{html.escape(str(m))}</li>" for m in (here or log.mismatches[:4]))
            which = "at this tick" if here else "the first ones"
            more = len(log.mismatches) - (len(here) if here else min(4, len(log.mismatches)))
            tail = f"<li>… and {more} more</li>" if more > 0 and not here else ""
            parts.append(
                f'<div class="sub">Differences {which}:<ul style="margin:0;'
                f'padding-left:16px">{items}{tail}</ul></div>'
            )
        if log.result is not None:
            r = log.result
            outcome = "success" if r.get("success") else "no success"
            parts.append(
                f'<div class="sub">Logged result: {outcome} at '
                f"{float(r.get('time_s', 0.0)):.1f} s</div>"
            )
        notes = list(log.notes)
        c = config
        if (log.config.tank, log.config.box, log.config.fish) != (c.tank, c.box, c.fish):
            notes.append(
                "the trial's tank, box or fish sizes differ from this console's: "
                "the scene draws them at this console's sizes"
            )
        for note in notes:
            parts.append(f'<div class="sub">{html.escape(note)}</div>')
    if st.loading:
        parts.append(f"<div>{html.escape(st.loading)}…</div>")
    if st.note:
        parts.append(
            '<div style="padding:2px 4px;background:#fee2e2;color:#991b1b;'
            f'border-radius:3px">{html.escape(st.note)}</div>'
        )
    parts.append("</div>")
    return "".join(parts)
