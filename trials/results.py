"""What one episode and a batch of episodes report.

:class:`TrialResult` holds the metrics of one episode (its :meth:`~TrialResult.to_json`
keys are the ``boxfish trial --json`` keys); :class:`BatchResult` aggregates many, with
the Wilson interval of the success rate and the times over the successful trials;
:class:`TrialTrace` is what a top-view plot of a run needs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.config import Config
from core.geometry import Pose
from trials.stats import wilson_interval

__all__ = ["BatchResult", "TrialResult", "TrialTrace", "make_trace", "summarize"]


@dataclass(frozen=True)
class TrialTrace:
    """What a plot of one trial needs: the true poses at every control tick.

    Attributes:
        times: world time of each tick [s].
        box: box pose at each tick.
        fish: the fish's head poses at each tick.
        goal: the goal [m].
        goal_radius: success radius [m].
        tank: tank length and width [m].
        box_size: box length and width [m].
        attack_offset: lateral offset of the attacking points on the pushed face [m].
        attack_region_radius: radius of the attacking regions [m].
        face: the face pushed last, in quarter turns counter-clockwise from the box's
            rear face (``cca.push_faces``; the attacking regions are drawn there).
    """

    times: tuple[float, ...]
    box: tuple[Pose, ...]
    fish: tuple[tuple[Pose, ...], ...]
    goal: tuple[float, float]
    goal_radius: float
    tank: tuple[float, float]
    box_size: tuple[float, float]
    attack_offset: float
    attack_region_radius: float
    face: int = 0


@dataclass(frozen=True)
class TrialResult:
    """The metrics of one trial (JSON keys of the ``trial`` command).

    Attributes:
        scenario: scenario name.
        seed: the world's seed.
        success: the true box centre came within the goal radius.
        time_s: simulated time at success, or at the time limit [s].
        final_distance_m: box centre to goal at the end [m].
        final_heading_error_deg: the pushing heading (the box heading turned to the face
            the controller pushed last, see ``cca.push_faces``) minus the bearing from the
            box to the goal at the end, wrapped, signed (positive: the box points left of
            the goal) [deg].
        sync_gap_s: difference between the two fish's first arrivals in their attacking
            regions with a feasible direction (SYN or NSYN) [s]; None if one never did.
        box_path_m: length of the box centre's path [m].
        efficiency: straight-line box displacement / box path (0 when it never moved).
        situation_counts: fish-ticks spent in each situation (both fish counted).
        role_changes: how often the role assignment changed.
        wall_contacts: contacts of the box or a fish with a wall (0 if the world cannot
            tell).
        realtime_factor: simulated seconds per wall-clock second (not compared).
        trace: the poses for :func:`trials.plot.plot_trial` (not part of the JSON, not compared).
        diagnostics: :meth:`trials.diagnose.Diagnostics.result` when the trial ran with
            ``diagnose=True`` (then the JSON's ``diagnostics`` key), else None.
        faults: one object per injected fault (:meth:`hw.faults.FaultyWorld.report`:
            ``kind``, ``start_s``, ``duration_s``, ``fish``, ``blinding``, ``detected_s``,
            ``stopped_s``, ``recovered``, ``violations``); empty without faults.
    """

    scenario: str
    seed: int
    success: bool
    time_s: float
    final_distance_m: float
    final_heading_error_deg: float
    sync_gap_s: float | None
    box_path_m: float
    efficiency: float
    situation_counts: dict[str, int]
    role_changes: int
    wall_contacts: int
    realtime_factor: float = field(default=0.0, compare=False)
    trace: TrialTrace | None = field(default=None, compare=False, repr=False)
    diagnostics: dict[str, Any] | None = field(default=None, compare=False, repr=False)
    faults: tuple[dict[str, Any], ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The metrics as a JSON-ready dict (exactly the documented keys; ``diagnostics``
        only when there are some)."""
        out = {
            "scenario": self.scenario,
            "seed": self.seed,
            "success": self.success,
            "time_s": self.time_s,
            "final_distance_m": self.final_distance_m,
            "final_heading_error_deg": self.final_heading_error_deg,
            "sync_gap_s": self.sync_gap_s,
            "box_path_m": self.box_path_m,
            "efficiency": self.efficiency,
            "situation_counts": dict(self.situation_counts),
            "role_changes": self.role_changes,
            "wall_contacts": self.wall_contacts,
            "realtime_factor": self.realtime_factor,
            "faults": [dict(f) for f in self.faults],
        }
        if self.diagnostics is not None:
            out["diagnostics"] = self.diagnostics
        return out


@dataclass(frozen=True)
class BatchResult:
    """Many random trials, aggregated.

    Attributes:
        trials: number of trials.
        seed: trial ``i`` used scenario ``random`` seeded ``seed + i`` and world seed
            ``seed + i``.
        success_rate: fraction of successful trials.
        success_ci: 95 % Wilson interval of the success rate.
        median_time_s: median time to the goal over the *successful* trials [s] (None if
            none succeeded).
        p90_time_s: 90th percentile of the same times [s].
        results: the per-trial results, in trial order.
        wall_time_s: wall-clock time of the whole batch [s] (not compared).
        faults: with random faults, :func:`trials.faults.fault_figures` (the JSON's
            ``faults`` key; the aggregate above is then of the trials *with* faults).
    """

    trials: int
    seed: int
    success_rate: float
    success_ci: tuple[float, float]
    median_time_s: float | None
    p90_time_s: float | None
    results: tuple[TrialResult, ...]
    wall_time_s: float = field(default=0.0, compare=False)
    faults: dict[str, Any] | None = None

    @staticmethod
    def aggregate(
        seed: int, results: Sequence[TrialResult], wall_time_s: float = 0.0
    ) -> BatchResult:
        n = len(results)
        wins = sum(1 for r in results if r.success)
        times = [r.time_s for r in results if r.success]
        return BatchResult(
            trials=n,
            seed=seed,
            success_rate=wins / n if n else 0.0,
            success_ci=wilson_interval(wins, n),
            median_time_s=float(np.median(times)) if times else None,
            p90_time_s=float(np.percentile(times, 90.0)) if times else None,
            results=tuple(results),
            wall_time_s=wall_time_s,
        )

    def diagnostics(self, goal_radius_m: float) -> dict[str, Any] | None:
        """:func:`trials.diagnose.aggregate` of the trials' diagnostics (None unless every
        trial ran with ``diagnose=True``)."""
        pairs = [
            (r.seed, r.success, r.diagnostics) for r in self.results if r.diagnostics is not None
        ]
        if not pairs or len(pairs) < len(self.results):
            return None
        from trials.diagnose import aggregate

        return aggregate(pairs, goal_radius_m)

    def to_json(self) -> dict[str, Any]:
        """Aggregate and per-trial metrics as a JSON-ready dict (``faults`` only when
        the batch ran with random faults)."""
        out = {
            "trials": self.trials,
            "seed": self.seed,
            "success_rate": self.success_rate,
            "success_ci": list(self.success_ci),
            "median_time_s": self.median_time_s,
            "p90_time_s": self.p90_time_s,
            "time_stats_over": "successful trials",
            "wall_time_s": self.wall_time_s,
            "per_trial": [r.to_json() for r in self.results],
        }
        if self.faults is not None:
            out["faults"] = self.faults
        return out


def make_trace(
    cfg: Config,
    times: Sequence[float],
    boxes: Sequence[Pose],
    fish: Sequence[tuple[Pose, ...]],
    goal: tuple[float, float],
    face: int = 0,
) -> TrialTrace:
    """A :class:`TrialTrace` of these poses, with the sizes it is drawn with from ``cfg``
    (the attacking points of ``face``, the face pushed last)."""
    b = cfg.box
    side_offset = b.attack_offset_m if b.attack_offset_m is not None else b.length_m / 4.0
    return TrialTrace(
        times=tuple(times),
        box=tuple(boxes),
        fish=tuple(fish),
        goal=goal,
        goal_radius=cfg.cca.goal_radius_m,
        tank=(cfg.tank.length_m, cfg.tank.width_m),
        box_size=(cfg.box.length_m, cfg.box.width_m),
        attack_offset=side_offset if face % 2 else b.attack_offset,
        attack_region_radius=cfg.attack_region_radius,
        face=face,
    )


def summarize(results: Iterable[TrialResult]) -> str:
    """One line per trial, for humans."""
    lines = []
    for r in results:
        lines.append(
            f"{r.scenario:>12} seed {r.seed:<5} {'ok  ' if r.success else 'FAIL'} "
            f"{r.time_s:6.1f} s  {r.final_distance_m:5.2f} m  rt {r.realtime_factor:5.0f}x"
        )
    return "\n".join(lines)
