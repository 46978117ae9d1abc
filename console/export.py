"""What the View folder's Export buttons send: the top view as PNG, the plots as PNG and CSV.

Pure functions of a snapshot; :class:`console.panel.Panel` hands their bytes to the
browser that asked (``client.send_file_download``).

- The top view is the one top-view plotter's picture of the snapshot
  (:func:`trials.plot.decision_png`, the drawing ``boxfish plan --png`` makes), with the
  trails and the legend: drawn on the server, so it does not depend on the browser's
  WebGL (software rendering is slow and a tilted camera would be exported tilted) and
  it is the same picture whichever browser asks.
- The plots are the Run tab's three charts from the same data
  (:func:`console.status.telemetry_plots`), drawn by :func:`trials.plot.telemetry_png`.
- The CSV is the snapshot's telemetry, one row per control tick of the last minute, in
  the units the charts show (mm/s, degrees, m); a value not known is an empty field.
"""

from __future__ import annotations

import csv
import io
import math

from console.snapshot import SITUATION_CODES, Snapshot
from console.status import situation_name, telemetry_plots
from core.config import Config

__all__ = ["CSV_COLUMNS", "ExportError", "export_name", "plots_csv", "plots_png", "top_view_png"]

CSV_COLUMNS = (
    "t_s",
    "cmd_speed_0_mm_s",
    "act_speed_0_mm_s",
    "cmd_speed_1_mm_s",
    "act_speed_1_mm_s",
    "theta_deg",
    "distance_m",
    "situation_0",
    "situation_1",
)
"""The header of :func:`plots_csv`."""


class ExportError(ValueError):
    """Nothing to export (yet)."""


def export_name(snap: Snapshot, what: str, suffix: str) -> str:
    """A file name that says what was exported and when: ``boxfish-paper-s0-12.3s-top.png``."""
    scenario = "".join(c if c.isalnum() or c in "-_" else "_" for c in snap.scenario) or "run"
    return f"boxfish-{scenario}-s{snap.seed}-{snap.time_s:.1f}s-{what}.{suffix}"


def top_view_png(snap: Snapshot, config: Config) -> bytes:
    """The top view of ``snap`` with its trails and the legend (PNG).

    Raises:
        ExportError: the controller has not decided anything yet.
    """
    from trials.plot import decision_png

    d = snap.decision
    if d is None:
        raise ExportError("Nothing to export yet: the controller has not decided.")
    tr = snap.trails
    return decision_png(d, snap.fish_poses, config, trails=(tr.fish[0], tr.fish[1], tr.box))


def plots_png(snap: Snapshot) -> bytes:
    """The Run tab's three charts of ``snap`` (PNG)."""
    from trials.plot import telemetry_png

    p = telemetry_plots(snap.telemetry)
    names = tuple(s.value for s in SITUATION_CODES)
    return telemetry_png(p.speed, p.box, p.situation, names)


def _num(v: float, scale: float = 1.0, digits: int = 4) -> str:
    return f"{v * scale:.{digits}f}" if math.isfinite(v) else ""


def _situation(code: float) -> str:
    return situation_name(code) if math.isfinite(code) else ""


def plots_csv(snap: Snapshot) -> bytes:
    """The telemetry of ``snap`` as CSV (UTF-8), columns :data:`CSV_COLUMNS`."""
    tel = snap.telemetry
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for k in range(len(tel)):
        w.writerow(
            (
                _num(float(tel.t[k]), digits=3),
                _num(float(tel.cmd_speed[0][k]), 1000.0, 1),
                _num(float(tel.act_speed[0][k]), 1000.0, 1),
                _num(float(tel.cmd_speed[1][k]), 1000.0, 1),
                _num(float(tel.act_speed[1][k]), 1000.0, 1),
                _num(math.degrees(float(tel.theta[k])), digits=2),
                _num(float(tel.distance[k]), digits=4),
                _situation(float(tel.situation[0][k])),
                _situation(float(tel.situation[1][k])),
            )
        )
    return out.getvalue().encode("utf-8")
