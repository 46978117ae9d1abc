"""The Run tab's status and plots, computed from a snapshot: pure functions, no GUI.

:func:`status_html` is the status table every browser sees (run state, time, each
fish's role, situation, command and radio gears, the box, success, the latest message
and error); :func:`telemetry_plots` is the data of the three uPlot charts under it.
:class:`console.panel.Panel` only puts them into its widgets. Units are converted here,
for display only: mm/s, degrees.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import numpy as np

from console.snapshot import SITUATION_CODES, RunState, Snapshot, Telemetry, WorldKind
from core.decision import Role
from trials.palette import PALETTE, css_hex

__all__ = [
    "WORLD_KINDS",
    "WORLD_LABELS",
    "TelemetryPlots",
    "css_hex",
    "header_clock_s",
    "measured_rate_text",
    "situation_name",
    "status_html",
    "telemetry_plots",
    "world_options",
]

WORLD_LABELS: dict[WorldKind, str] = {
    "sim": "Simulator",
    "hil": "Hardware in the loop",
    "hw": "Hardware (tank)",
}
"""How each world kind is named in the panel."""
WORLD_KINDS: tuple[WorldKind, ...] = ("sim", "hil", "hw")
"""The worlds the panel's World picker offers, in its order."""


def world_options(hw_available: bool) -> tuple[str, ...]:
    """The World picker's labels, one per :data:`WORLD_KINDS`; without ``hw.tank``
    the two worlds that run the camera and radio code are marked unavailable."""
    return tuple(
        WORLD_LABELS[k] if k == "sim" or hw_available else f"{WORLD_LABELS[k]} (unavailable)"
        for k in WORLD_KINDS
    )


_STATE_COLOURS = {
    RunState.READY: "#5c6c80",
    RunState.RUNNING: "#16a34a",
    RunState.PAUSED: "#b45309",
    RunState.STOPPED: "#dc2626",
    RunState.SUCCESS: "#15803d",
    RunState.TIMEOUT: "#b91c1c",
    RunState.ERROR: "#b91c1c",
}


def situation_name(code: float) -> str:
    """Situation name of a timeline code (``""`` for none)."""
    for s, c in SITUATION_CODES.items():
        if c == int(code):
            return s.value
    return ""


def _fish_rows(snap: Snapshot, i: int) -> str:
    """The two table rows of fish ``i``: role, situation and W; command, speed, gears."""
    d = snap.decision
    f = {f.index: f for f in d.fish}.get(i) if d is not None else None
    cmd = snap.commands[i] if i < len(snap.commands) else None
    gears = snap.gears[i] if snap.gears is not None and i < len(snap.gears) else None
    act = snap.actual_speed[i] if i < len(snap.actual_speed) else math.nan
    colour = css_hex(PALETTE.fish[i])
    if d is not None and f is not None:
        sit = f.situation
        badge = (
            f'<span style="background:{PALETTE.situation_hex(sit)};color:#fff;'
            f'border-radius:3px;padding:0 4px;font-weight:600">{sit.value}</span>'
        )
        role = f.role.value
        w = d.WL if f.role is Role.LEFT else d.WR
        w_txt = f"{'WL' if f.role is Role.LEFT else 'WR'} {w:.2f} m"
    else:
        badge, role, w_txt = "—", "—", "—"
    manual = snap.manual_of(i)
    if manual is not None:  # an operator steers it: say so before anything else
        held = f" · stopped: {html.escape(manual.stopped)}" if manual.stopped else ""
        badge = (
            '<span style="background:#b8500f;color:#fff;border-radius:3px;padding:0 4px;'
            f'font-weight:700">MANUAL</span>{held}'
        )
    if cmd is not None:
        cmd_txt = f"{cmd.speed * 1000:.0f} mm/s, {math.degrees(cmd.turn_rate):+.0f}°/s"
    else:
        cmd_txt = "—"
    act_txt = f"{act * 1000:.0f} mm/s" if math.isfinite(act) else "—"
    if gears is not None:
        sharp = " · sharp" if gears.turn_mode else ""
        g_txt = f"speed {gears.speed_gear} · dir {gears.direction_gear}{sharp}"
    else:
        g_txt = "—"
    return (
        f'<tr><td><span style="color:{colour};font-size:1.2em">●</span> '
        f"<b>Fish {i}</b></td>"
        f"<td>{role}</td><td>{badge}</td><td>{w_txt}</td></tr>"
        f'<tr class="sub"><td></td><td colspan="3">cmd {cmd_txt} · actual {act_txt}'
        f"<br>gears {g_txt}</td></tr>"
    )


def header_clock_s(snap: Snapshot) -> float:
    """The time the header shows [s]: the world's while the episode goes on, and the
    episode's end once it is over (when the goal was reached, or the time limit), while
    the fish glide to rest and the world's clock runs on."""
    if snap.state is RunState.SUCCESS and snap.success_time_s is not None:
        return snap.success_time_s
    if snap.state is RunState.TIMEOUT and snap.result is not None:
        return snap.result.time_s
    return snap.time_s


def measured_rate_text(snap: Snapshot) -> str:
    """What the header adds to the chosen speed while running: the rate measured
    (`` (×1.0 measured)``), or nothing before there is one (the session measures the
    first after two seconds of a run, and none before Start or after Reset)."""
    rate = snap.realtime_factor
    if snap.state is RunState.RUNNING and math.isfinite(rate) and rate > 0:
        return f" (×{rate:.1f} measured)"
    return ""


def status_html(snap: Snapshot) -> str:
    """The status table of ``snap``, as the Run tab shows it (HTML)."""
    state_colour = _STATE_COLOURS[snap.state]
    # a replay shows a recording, whatever world it was recorded on
    world = f"Replay of {snap.replay_of}" if snap.replay_of else WORLD_LABELS[snap.world_kind]
    d = snap.decision
    rows = [_fish_rows(snap, i) for i in (0, 1)]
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
    speed = snap.speed.value if snap.world_kind != "hw" or snap.replay_of else "real time"
    rtf = measured_rate_text(snap)
    err = ""
    if snap.error:
        err = (
            '<div style="margin-top:4px;padding:4px 6px;background:#fee2e2;color:#991b1b;'
            f'border-radius:4px">{html.escape(snap.error)}</div>'
        )
    note = html.escape(d.note) if d is not None and d.note else ""
    rec = recording_html(snap)
    return (
        "<style>.bf td{padding:1px 4px;vertical-align:top}.bf .sub td{color:#5c6c80;"
        "font-size:0.85em;padding-bottom:4px}</style>"
        '<div style="font-size:0.9em;line-height:1.35">'
        f'<div><span style="background:{state_colour};color:#fff;border-radius:4px;'
        f'padding:1px 6px;font-weight:600">{snap.state.value.upper()}</span> '
        f"<b>{header_clock_s(snap):6.1f} s</b> · {html.escape(snap.scenario)} "
        f"(seed {snap.seed}) · {html.escape(world)} · {speed}{rtf}</div>"
        f'<table class="bf" style="width:100%;margin-top:4px">{"".join(rows)}</table>'
        f"<div>Box: {box_txt}</div>"
        f"<div>Success: {success}</div>"
        f'<div style="color:#5c6c80;font-size:0.85em">{html.escape(snap.message)}'
        f"{' · ' + note if note else ''}</div>"
        f"{rec}{err}</div>"
    )


def recording_html(snap: Snapshot) -> str:
    """The status table's recording line: where the run is recorded, and, only when
    there are any, the records dropped and the writers that failed."""
    r = snap.recording
    if r is None or snap.replay_of:
        return ""
    extra = f" and {html.escape(r.extra)}" if r.extra and r.extra != r.path else ""
    line = (
        '<div style="color:#5c6c80;font-size:0.85em"><span style="color:#dc2626">●</span> '
        f"recorded to {html.escape(r.path)}{extra}"
    )
    if r.dropped:
        line += f' · <b style="color:#b45309">{r.dropped} records dropped</b> (disk too slow)'
    for e in r.errors:
        line += f'<br><b style="color:#991b1b">{html.escape(e)}</b>'
    return line + "</div>"


@dataclass(frozen=True, slots=True)
class TelemetryPlots:
    """uPlot data of the Run tab's charts (time first, then one array per series).

    Attributes:
        speed: t [s]; commanded and actual speed of fish 0, then of fish 1 [mm/s].
        box: t [s]; the box's theta to the goal [deg] and its distance to it [m].
        situation: t [s]; the situation code of fish 0 and fish 1 (-1 none).
    """

    speed: tuple[np.ndarray, ...]
    box: tuple[np.ndarray, ...]
    situation: tuple[np.ndarray, ...]


def telemetry_plots(tel: Telemetry) -> TelemetryPlots:
    """The charts' data from a snapshot's telemetry (a flat line before any sample).

    NaN and infinities become 0: uPlot draws them as gaps or not at all.
    """
    if len(tel) == 0:
        t = np.zeros(1)
        z = np.zeros(1)
        return TelemetryPlots(speed=(t, z, z, z, z), box=(t, z, z), situation=(t, z - 1, z - 1))

    def clean(a: np.ndarray, scale: float = 1.0) -> np.ndarray:
        return np.nan_to_num(a * scale, nan=0.0, posinf=0.0, neginf=0.0)

    t = tel.t
    return TelemetryPlots(
        speed=(
            t,
            clean(tel.cmd_speed[0], 1000.0),
            clean(tel.act_speed[0], 1000.0),
            clean(tel.cmd_speed[1], 1000.0),
            clean(tel.act_speed[1], 1000.0),
        ),
        box=(t, clean(tel.theta, 180.0 / math.pi), clean(tel.distance)),
        situation=(t, tel.situation[0].copy(), tel.situation[1].copy()),
    )
