"""The Run tab's Model folder: excite a fish, watch the plan's progress, stop it, fit it.

Each operator's browser gets the folder (visitors never do, and every command goes
through the panel's operator gate, :meth:`console.panel.Panel.submit`): a fish picker,
a **Holds** slider (every step's hold times this: 1 reaches steady state, below 1 is a
try-out), **Excite** (:class:`~console.commands.Excite`: the session runs
:mod:`trials.excite` in its current world, recorded like every run), **STOP** (the
same :class:`~console.commands.StopAll` as STOP ALL FISH, which ends an excitation
too), a status line with the plan's progress (``step k/n (name) · recover: ...``, the
closest approach to a wall, the recording), and **Fit**.

**Fit** identifies the fish's model from the excitation's recording
(:func:`trials.fit.fit_logs`) and replays the recorded gears open-loop through the
simulator with the fitted model and with the starting model (:func:`trials.fit.validate`);
the folder then shows the fitted values beside the starting ones and the errors, and
draws on this browser's top view the recorded path (white), the fitted model's
(green) and the starting model's (orange). The fit runs on a thread of its own (it
reads a closed file; no control state).

Public names: :class:`ModelControls`, :func:`status_text`.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from console.access import handle_removed, refuse
from console.commands import Excite, StopAll
from console.snapshot import ExcitationState, Snapshot

if TYPE_CHECKING:
    from console.panel import Panel
    from console.session import Session
    from core.config import Config
    from trials.fit import FitResult, Validation

__all__ = ["OVERLAY", "ModelControls", "status_text"]

logger = logging.getLogger(__name__)

FISH_OPTIONS: tuple[str, ...] = ("fish 0", "fish 1")
OVERLAY = "/model"
"""Scene nodes of the fit's overlay (per browser): ``/model/recorded``,
``/model/fitted``, ``/model/start``."""
_OVERLAY_RGB = {"recorded": (240, 240, 240), "fitted": (60, 200, 90), "start": (255, 150, 40)}
_Z_OVERLAY = {"start": 0.010, "fitted": 0.011, "recorded": 0.012}
"""Heights of the overlay's paths [m]: the recorded one on top, the fitted one next."""


@dataclass
class _Widgets:
    """One operator browser's Model folder."""

    client: viser.ClientHandle
    folder: viser.GuiFolderHandle
    fish: viser.GuiDropdownHandle[str]
    holds: viser.GuiSliderHandle[float]
    excite: viser.GuiButtonHandle
    stop: viser.GuiButtonHandle
    fit: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle
    result: viser.GuiMarkdownHandle
    shown: str = ""
    fit_enabled: bool | None = None
    fitting: bool = False
    fit_text: str = ""
    fit_shown: str = ""
    overlay: list[Any] = field(default_factory=list)


class ModelControls:
    """The Model folder of every operator's browser.

    Args:
        server: the console's server.
        panel: the panel (operator gate, Run tab, operator hooks).
        session: the session the commands go to.
    """

    def __init__(self, server: viser.ViserServer, panel: Panel, session: Session) -> None:
        self.server = server
        self.panel = panel
        self.session = session
        self._widgets: dict[int, _Widgets] = {}
        self._lock = threading.Lock()
        self.fits_done = 0
        """Fits finished (shown or failed), for tests to wait on."""
        """Why Fit cannot run in this console ("" when it can), checked once."""
        panel.operator_hooks.append(self._on_operator)
        server.on_client_disconnect(self._on_disconnect)

    def widgets(self, client_id: int) -> _Widgets | None:
        """One browser's folder (tests)."""
        with self._lock:
            return self._widgets.get(client_id)

    def _fish(self, w: _Widgets) -> int:
        try:
            return FISH_OPTIONS.index(str(w.fish.value))
        except ValueError:
            return 0

    # --- building ---------------------------------------------------------------------
    def _on_operator(self, client: viser.ClientHandle) -> None:
        if not self.panel.live_controls:
            return  # a console that only replays has no fish to excite
        gui = client.gui
        with self.panel.in_run_tab():
            folder = gui.add_folder("Model", order=13, expand_by_default=False)
        with folder:
            fish = gui.add_dropdown("Fish", FISH_OPTIONS, initial_value=FISH_OPTIONS[0])
            holds = gui.add_slider(
                "Holds",
                min=0.1,
                max=1.0,
                step=0.1,
                initial_value=1.0,
                hint="Every step's hold times this: 1 reaches steady state (the fit needs "
                "it); less is a quick try-out",
            )
            excite = gui.add_button(
                "Excite",
                icon=viser.Icon.WAVE_SINE,
                color="orange",
                hint="Drive this fish through the excitation plan, kept off the walls; "
                "the other fish is held stopped; recorded like every run",
            )
            stop = gui.add_button(
                "STOP", icon=viser.Icon.HAND_STOP, color="red", hint="Stop every fish"
            )
            fit = gui.add_button(
                "Fit",
                icon=viser.Icon.CHART_LINE,
                hint="Fit the fish's model to the excitation's recording; overlay the "
                "recorded path and the simulated ones",
                disabled=True,
            )
            status = gui.add_markdown("No excitation since the last reset.")
            result = gui.add_markdown("")
        w = _Widgets(client, folder, fish, holds, excite, stop, fit, status, result)
        with self._lock:
            self._widgets[client.client_id] = w

        @excite.on_click
        def _(event: viser.GuiEvent) -> None:
            scale = round(float(w.holds.value), 2)
            self.panel.submit(
                event.client_id, Excite(self._fish(w), hold_scale=scale), client=event.client
            )

        @stop.on_click
        def _(event: viser.GuiEvent) -> None:
            self.panel.submit(event.client_id, StopAll("STOP (Model folder)"), client=event.client)

        @fit.on_click
        def _(event: viser.GuiEvent) -> None:
            if not self.panel.gate.allow(event.client_id, "Fit", client=event.client):
                return
            ex = self.session.latest.excitation
            if ex is None or not ex.over or not ex.log:
                refuse(event.client, "Excite a fish (to the end or STOP) first.")
                return
            if w.fitting:
                return
            w.fitting = True
            w.fit_text = "Fitting..."
            threading.Thread(
                target=self._fit, args=(w, ex), name="boxfish-fit", daemon=True
            ).start()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._widgets.pop(client.client_id, None)

    # --- fit (its own thread) -------------------------------------------------------------
    def _fit(self, w: _Widgets, ex: ExcitationState) -> None:
        try:
            from trials import fit  # numpy/scipy work: loaded when first fitted

            config = self.session.config
            i = ex.progress.fish
            assert ex.log is not None
            result = fit.fit_logs([ex.log], fish=i, base=config)
            fitted = result.config(config)
            validation = fit.validate([ex.log], fitted, config, fish=[i])
            w.fit_text = _fit_text(result, validation, i, config)
            self._draw_overlay(w, validation, i)
        except Exception as e:  # the fit's own thread: say it in the folder
            logger.exception("Model folder: the fit failed")
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            w.fit_text = f"**Fit failed:** {first}"
        finally:
            w.fitting = False
            self.fits_done += 1

    def _draw_overlay(self, w: _Widgets, validation: Validation, fish: int) -> None:
        """Recorded vs simulated paths on this browser's top view."""
        for h in w.overlay:
            try:
                h.remove()
            except Exception:  # gone with its browser
                pass
        w.overlay = []
        paths = _paths(validation, fish)
        for kind, polylines in paths.items():
            z = _Z_OVERLAY[kind]
            segs = [_segments(np.asarray(p, dtype=float), z) for p in polylines if len(p) >= 2]
            if not segs:
                continue
            h = w.client.scene.add_line_segments(
                f"{OVERLAY}/{kind}",
                points=np.concatenate(segs),
                colors=_OVERLAY_RGB[kind],
                thickness=2.5,
                thickness_units="screen",
            )
            w.overlay.append(h)

    # --- render thread ------------------------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Keep each folder's status (and the Fit button) as the session says."""
        with self._lock:
            widgets = list(self._widgets.values())
        for w in widgets:
            try:
                self._sync(w, snap)
            except Exception as e:  # one browser's failure must not stop the others
                if not handle_removed(e):
                    logger.exception("syncing the Model folder of client %d", w.client.client_id)

    def _sync(self, w: _Widgets, snap: Snapshot) -> None:
        ex = snap.excitation
        text = status_text(ex)
        if text != w.shown:
            w.shown = text
            w.status.content = text
        enabled = ex is not None and ex.over and bool(ex.log) and not w.fitting
        if enabled != w.fit_enabled:
            w.fit_enabled = enabled
            w.fit.disabled = not enabled
        if w.fit_text != w.fit_shown:
            w.fit_shown = w.fit_text
            w.result.content = w.fit_text


def status_text(ex: ExcitationState | None) -> str:
    """The Model folder's status line."""
    if ex is None:
        line = "No excitation since the last reset."
    else:
        p = ex.progress
        head = f"**Excitation of fish {p.fish}**"
        if ex.over:
            head += f" · **{ex.outcome}** after {p.steps_done}/{p.total} steps"
        else:
            head += f" · {p.line()}"
        wall = f"{p.closest_wall_m:.2f} m" if p.closest_wall_m < 1e9 else "-"
        line = f"{head}  \nrecover segments {p.recovers} · closest to a wall {wall}"
        if p.skipped:
            line += f" · skipped {len(p.skipped)}"
        if ex.log:
            line += f"  \nrecording `{ex.log}`"
    return line


def _paths(validation: Validation, fish: int) -> dict[str, list[Any]]:
    """Fish ``fish``'s open-loop windows as paths by kind (``recorded``, ``fitted``,
    ``start``): ``(n, 2+)`` arrays of x, y [m] (``trials.fit.Validation``: per fish its
    ``windows``, each with ``recorded``, ``fitted`` and ``start_model`` poses)."""
    out: dict[str, list[Any]] = {k: [] for k in _OVERLAY_RGB}
    for fv in validation.fish:
        if fv.index != fish:
            continue
        for win in fv.windows:
            out["recorded"].append(win.recorded)
            out["fitted"].append(win.fitted)
            out["start"].append(win.start_model)
    return out


def _errors_text(validation: Validation, fish: int) -> list[str]:
    """The open-loop errors after each horizon, fitted beside starting model."""
    for fv in validation.fish:
        if fv.index != fish:
            continue
        errors = fv.errors
        rows = [
            "| after | fitted: position, heading | start: position, heading |",
            "|---:|---:|---:|",
        ]
        for h in validation.horizons_s:
            cells = []
            for m in ("fitted", "start"):
                e = errors.get(m, {}).get(f"{h:g}") or {}
                pos, head = e.get("position_m"), e.get("heading_deg")
                cells.append(
                    "-"
                    if pos is None or head is None
                    else f"{pos['median'] * 1000:.0f} mm, {head['median']:.1f}°"
                )
            rows.append(f"| {h:g} s | {cells[0]} | {cells[1]} |")
        return ["", "Open-loop replay (medians over the windows):", "", *rows]
    return []


def _segments(xy: np.ndarray, z: float) -> np.ndarray:
    """``(N, 2+)`` path points -> ``(N-1, 2, 3)`` line segments at height ``z``."""
    p = np.empty((xy.shape[0], 3), dtype=np.float32)
    p[:, :2] = xy[:, :2]
    p[:, 2] = z
    return np.stack([p[:-1], p[1:]], axis=1)


def _fit_text(result: FitResult, validation: Validation, fish: int, config: Config) -> str:
    """The fitted values beside the starting model's, and the validation's errors."""
    start = config.fish_for(fish)
    fits = [f for f in result.fish if f.index == fish]
    if not fits:
        return f"**Fit:** nothing could be fitted for fish {fish}."
    f = fits[0]
    rows = ["| gear | fitted mm/s | start mm/s |", "|---:|---:|---:|"]
    for g, v in enumerate(f.speed_table_mm_s):
        fitted = "-" if v is None else f"{v:.0f}"
        rows.append(f"| {g} | {fitted} | {start.speed_table_mm_s[g]:.0f} |")
    lines = [
        f"**Fit of fish {fish}** · speed τ {f.speed_tau_s:.2f} s (start {start.speed_tau_s:.2f})"
        f" · turn τ {f.turn_tau_s:.2f} s (start {start.turn_tau_s:.2f})",
        "",
        *rows,
    ]
    lines += _errors_text(validation, fish)
    lines += [
        "",
        "Top view: recorded path (white), fitted model (green), starting model (orange).",
    ]
    return "\n".join(lines)
