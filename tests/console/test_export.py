"""The View folder's exports, from real session snapshots (the download itself is
tested in a browser: test_legend_browser.py)."""

from __future__ import annotations

import csv
import dataclasses
import io
import math

import numpy as np
import pytest
from conftest import snapshot as wait_snapshot

from console.commands import Pause, SetSpeed, Start
from console.export import (
    CSV_COLUMNS,
    ExportError,
    export_name,
    plots_csv,
    plots_png,
    top_view_png,
)
from console.session import Session
from console.snapshot import RunState, Snapshot, Speed, Telemetry
from core.config import Config

CFG = Config.default()
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ran() -> Snapshot:
    """A paused run with a few seconds of telemetry."""
    s = Session(CFG)
    s.start()
    try:
        wait_snapshot(s, lambda x: x.decision is not None, "the first decision")
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        wait_snapshot(s, lambda x: len(x.telemetry) >= 50, "50 ticks of telemetry")
        s.submit(Pause())
        wait_snapshot(s, lambda x: x.state is RunState.PAUSED, "PAUSED")
        return s.flush()
    finally:
        s.close()


def test_the_csv_is_the_telemetry_in_the_charts_units(ran: Snapshot) -> None:
    rows = list(csv.reader(io.StringIO(plots_csv(ran).decode("utf-8"))))
    assert tuple(rows[0]) == CSV_COLUMNS
    tel = ran.telemetry
    assert len(rows) - 1 == len(tel)
    for k in (0, len(tel) // 2, len(tel) - 1):
        r = rows[1 + k]
        assert float(r[0]) == pytest.approx(tel.t[k], abs=1e-3)
        for i in (0, 1):
            act = tel.act_speed[i][k]
            if math.isfinite(act):
                assert float(r[2 + 2 * i]) == pytest.approx(act * 1000.0, abs=0.06)
            else:
                assert r[2 + 2 * i] == ""
        assert float(r[5]) == pytest.approx(math.degrees(tel.theta[k]), abs=0.006)
        assert float(r[6]) == pytest.approx(tel.distance[k], abs=1e-4)
        assert r[7] in ("SYN", "NSYN", "NFAD", "FP", "NFP", "")


def test_the_pictures_are_pngs_of_the_snapshot(ran: Snapshot) -> None:
    assert top_view_png(ran, CFG)[:8] == PNG
    assert plots_png(ran)[:8] == PNG
    name = export_name(ran, "top", "png")
    assert name == f"boxfish-paper-s0-{ran.time_s:.1f}s-top.png"


def test_nothing_to_export_is_a_clear_error(ran: Snapshot) -> None:
    undecided = dataclasses.replace(ran, decision=None)
    with pytest.raises(ExportError, match="not decided"):
        top_view_png(undecided, CFG)
    # no telemetry yet (a reset): a header and no rows, and the charts' flat line
    z = np.zeros(0)
    empty = dataclasses.replace(
        ran, telemetry=Telemetry(t=z, cmd_speed=(z, z), act_speed=(z, z), theta=z,
                                 distance=z, situation=(z, z))
    )  # fmt: skip
    assert plots_csv(empty).decode("utf-8").splitlines() == [",".join(CSV_COLUMNS)]
    assert plots_png(empty)[:8] == PNG
