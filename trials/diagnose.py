"""Where a trial's time went: counters for ``boxfish trial/batch --diagnose``.

A :class:`Diagnostics` watches every tick of :class:`trials.episode.Episode` (the
observation, the decision and, from the simulator, the true poses) and counts what a
developer otherwise finds with per-tick traces:

- **SYN episodes** (both fish pushing) and how each one *ended*: the fish that left
  fell behind the face, slid sideways off its point, turned past the feasible angle,
  ran ahead of the face, or the controller switched faces; an episode ending at the
  goal is not a break.
- **Box motion** [m] while both fish push (``SYN``), while a fish touches the box
  otherwise (``touching``: a head, middle or tail point within half a fish width plus
  ``_TOUCH_M`` of the box) and with nobody touching it (``free``: wakes, disturbance,
  glide).
- **Path growth** [m]: how much longer the path a fish follows became from one tick to
  the next than what it had left, by cause (``face switch``, ``role swap``, ``left
  region`` after SYN/NSYN/NFAD, ``replanned`` otherwise). A fish that follows its path
  adds nothing, so this is the approach distance the trial wasted.
- **Waits** (``NSYN``: a fish at its point waiting for the other) and how each one
  ended: ``both pushing`` (the other fish arrived) or, a lost wait, the waiting fish
  turned past the feasible angle, slid sideways, fell behind or ran ahead of the face,
  or the controller switched faces.
- **Close approach** [s]: time both fish were approaching (FP/NFP) with their heads
  within ``CLOSE_M`` of each other: two fish that swim the same loops side by side
  block each other's paths.
- **Closest approach** of the box centre to the goal and the final gap between the
  box and the nearest wall.
- **The failure mode** (:mod:`trials.modes`): a failed or slow trial named by one mode
  (near miss, held at wall, fish locked, tipped out, circling, slow push, other) from a
  :class:`trials.modes.Sample` kept every tick.

Only :mod:`core` geometry is used; nothing here changes the trial.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from core.config import Config
from core.decision import Decision, FishDecision, Role, Situation
from core.geometry import Pose, rectangle_corners, wrap_angle
from core.regions import in_box
from core.world import Observation
from trials.modes import MODES, SLOW_S, Sample, classify, mode_table

__all__ = [
    "Diagnostics",
    "aggregate",
    "format_modes",
    "format_report",
    "format_trial",
    "SYN_ENDS",
    "WAIT_ENDS",
    "GROWTH_CAUSES",
]

SYN_ENDS = ("fell behind", "slid sideways", "turned away", "ahead of face", "face switch")
"""How a SYN episode can end other than at the goal (the leaving fish's offset from its
attacking point, or another face)."""
WAIT_ENDS = ("both pushing", *SYN_ENDS)
"""How a wait (NSYN) can end other than at the goal: the other fish arrived, or the
waiting fish lost its place (as :data:`SYN_ENDS`)."""
GROWTH_CAUSES = ("face switch", "role swap", "left region", "replanned")
"""Why the path a fish follows grew."""
BOX_MOTION = ("SYN", "touching", "free")

_TOUCH_M = 0.01
"""A fish point this much beyond half a fish width from the box touches it [m]."""
_GROWTH_MIN_M = 0.05
"""Path growth below this per tick is tracking noise, not a new path [m]."""
CLOSE_M = 0.15
"""Two approaching fish whose heads are this close swim side by side [m]."""
_IAR = (Situation.SYN, Situation.NSYN, Situation.NFAD)
_FP = (Situation.FP, Situation.NFP)


def _situation(d: Decision, index: int) -> Situation | None:
    """The situation of fish ``index`` in ``d`` (None if it has no decision)."""
    return next((f.situation for f in d.fish if f.index == index), None)


def _both_syn(d: Decision) -> bool:
    """Both fish pushing (criteria 1-3 hold for each)."""
    return len(d.fish) == 2 and all(f.situation is Situation.SYN for f in d.fish)


class Diagnostics:
    """Counters over one trial; feed it every tick with :meth:`tick`.

    Args:
        config: the configuration of the trial.
    """

    def __init__(self, config: Config) -> None:
        self._cfg = config
        self._prev: Decision | None = None
        self._prev_box: Pose | None = None
        self._prev_fish: tuple[Pose, ...] | None = None
        self._syn_start: float | None = None
        self.first_syn_s: float | None = None
        self.syn_episodes = 0
        self.syn_s = 0.0
        self.syn_ends: dict[str, int] = dict.fromkeys(SYN_ENDS, 0)
        self.box_motion_m: dict[str, float] = dict.fromkeys(BOX_MOTION, 0.0)
        self.path_growth_m: dict[str, float] = dict.fromkeys(GROWTH_CAUSES, 0.0)
        self.waits = 0
        self.wait_ends: dict[str, int] = dict.fromkeys(WAIT_ENDS, 0)
        self.approach_close_s = 0.0
        self.closest_m = math.inf
        self.closest_at_s = 0.0
        self.final_wall_gap_m = math.inf
        self.samples: list[Sample] = []
        """Every tick, for the failure mode (:func:`trials.modes.classify`)."""
        self._goal: tuple[float, float] | None = None
        self._dt = 1.0 / config.control.rate_hz

    # ----------------------------------------------------------------- per tick
    def tick(
        self,
        t: float,
        obs: Observation,
        decision: Decision,
        box: Pose | None,
        fish: Sequence[Pose] | None,
    ) -> None:
        """Count one tick: ``box``/``fish`` are the poses to judge by (true ones from
        the simulator, else the camera's; None when not seen)."""
        prev = self._prev
        both_syn = _both_syn(decision)
        goal = decision.goal
        self._goal = goal
        d = math.nan
        gap = math.inf
        lost = 0
        if box is not None:
            d = math.hypot(box.x - goal[0], box.y - goal[1])
            if d < self.closest_m:
                self.closest_m, self.closest_at_s = d, t
            self.final_wall_gap_m = gap = self._wall_gap(box)
            if self._prev_box is not None:
                moved = math.hypot(box.x - self._prev_box.x, box.y - self._prev_box.y)
                self.box_motion_m[self._motion_kind(prev, box, fish)] += moved
        if both_syn:
            self.syn_s += self._dt
            if self._syn_start is None:
                self._syn_start = t
                self.syn_episodes += 1
                if self.first_syn_s is None:
                    self.first_syn_s = t
        elif self._syn_start is not None:
            self._syn_start = None
            if not decision.goal_reached:
                self.syn_ends[self._why_syn_ended(prev, decision, fish)] += 1
        for f in decision.fish:
            was = prev is not None and _situation(prev, f.index) is Situation.NSYN
            if f.situation is Situation.NSYN and not was:
                self.waits += 1
            elif was and f.situation is not Situation.NSYN and not decision.goal_reached:
                end = "both pushing" if f.situation is Situation.SYN else None
                self.wait_ends[end or self._why_left(prev, decision, fish, f)] += 1
                lost += end is None
        close = (
            fish is not None
            and len(fish) == 2
            and len(decision.fish) == 2
            and all(f.situation in _FP for f in decision.fish)
            and math.hypot(fish[0].x - fish[1].x, fish[0].y - fish[1].y) < CLOSE_M
        )
        if close:
            self.approach_close_s += self._dt
        engaged = any(f.situation in (Situation.SYN, Situation.NSYN) for f in decision.fish)
        xy = (box.x, box.y) if box is not None else (math.nan, math.nan)
        self.samples.append(Sample(t, d, xy, gap, both_syn, engaged, close, lost))
        if prev is not None and fish is not None and self._prev_fish is not None:
            self._count_growth(prev, decision, fish)
        self._prev = decision
        self._prev_box = box
        self._prev_fish = tuple(fish) if fish is not None else None

    def _motion_kind(self, prev: Decision | None, box: Pose, fish: Sequence[Pose] | None) -> str:
        """How the box moved over the last tick: by the decision in force then."""
        if prev is not None and _both_syn(prev):
            return "SYN"
        if fish is not None and any(self._touching(f, box) for f in fish):
            return "touching"
        return "free"

    def _touching(self, fish: Pose, box: Pose) -> bool:
        f = self._cfg.fish
        grow = 0.5 * f.width_m + _TOUCH_M
        return any(
            in_box(*fish.to_world(-u * f.length_m, 0.0), box, self._cfg, inflate=grow)
            for u in (0.0, 0.5, 1.0)
        )

    def _why_syn_ended(
        self, prev: Decision | None, now: Decision, fish: Sequence[Pose] | None
    ) -> str:
        # the fish that left: the one no longer in FAD (else the first)
        leaving = next(
            (f for f in now.fish if f.situation not in (Situation.SYN, Situation.NSYN)),
            now.fish[0],
        )
        return self._why_left(prev, now, fish, leaving)

    def _why_left(
        self,
        prev: Decision | None,
        now: Decision,
        fish: Sequence[Pose] | None,
        leaving: FishDecision,
    ) -> str:
        """Why the ``leaving`` fish left its attacking region (one of
        :data:`SYN_ENDS`): by where its head is now relative to its attacking point."""
        if prev is None or now.face != prev.face or now.sides is None or fish is None:
            return "face switch"
        cfg = self._cfg
        side = now.sides[0] if leaving.role is Role.LEFT else now.sides[1]
        head = fish[leaving.index]
        along, lateral = side.point.to_local(head.x, head.y)
        turn = abs(wrap_angle(head.heading - side.point.heading))
        if turn > cfg.cca.feasible_angle:
            return "turned away"
        if along > cfg.cca.face_tolerance_m:
            return "ahead of face"
        return "slid sideways" if abs(lateral) > abs(along) else "fell behind"

    def _count_growth(self, prev: Decision, now: Decision, fish: Sequence[Pose]) -> None:
        before = self._prev_fish
        assert before is not None
        for p, n in zip(prev.fish, now.fish, strict=False):
            if n.situation not in _FP or n.path is None:
                continue
            i = n.index
            swum = math.hypot(fish[i].x - before[i].x, fish[i].y - before[i].y)
            had = p.path.length if p.path is not None else 0.0
            grow = n.path.length - max(had - swum, 0.0)
            if grow <= _GROWTH_MIN_M:
                continue
            if now.face != prev.face:
                cause = "face switch"
            elif n.role is not p.role:
                cause = "role swap"
            elif p.situation in _IAR:
                cause = "left region"
            else:
                cause = "replanned"
            self.path_growth_m[cause] += grow

    def _wall_gap(self, box: Pose) -> float:
        """The box corner nearest a wall: its distance to that wall [m]."""
        t = self._cfg.tank
        corners = rectangle_corners(box, self._cfg.box.length_m, self._cfg.box.width_m)
        return min(min(x, y, t.length_m - x, t.width_m - y) for x, y in corners)

    # ----------------------------------------------------------------- results
    def result(self, success: bool = False, time_s: float | None = None) -> dict[str, Any]:
        """The counters as a JSON-ready dict; with the trial's outcome also its failure
        mode (``mode`` and ``mode_detail``: None for a success within
        :data:`trials.modes.SLOW_S`).

        Args:
            success: whether the trial succeeded.
            time_s: when it ended [s]; None leaves the mode out.
        """
        out: dict[str, Any] = {}
        if time_s is not None:
            named = classify(
                self.samples,
                success=success,
                time_s=time_s,
                goal_radius_m=self._cfg.cca.goal_radius_m,
                wall_block_m=self._cfg.cca.wall_block_m,
                goal=self._goal,
            )
            out["mode"], out["mode_detail"] = named if named is not None else (None, None)
        return out | {
            "first_syn_s": self.first_syn_s,
            "syn_episodes": self.syn_episodes,
            "syn_s": round(self.syn_s, 3),
            "syn_ends": dict(self.syn_ends),
            "box_motion_m": {k: round(v, 4) for k, v in self.box_motion_m.items()},
            "path_growth_m": {k: round(v, 4) for k, v in self.path_growth_m.items()},
            "waits": self.waits,
            "wait_ends": dict(self.wait_ends),
            "approach_close_s": round(self.approach_close_s, 3),
            "closest_m": None if math.isinf(self.closest_m) else round(self.closest_m, 4),
            "closest_at_s": round(self.closest_at_s, 3),
            "final_wall_gap_m": (
                None if math.isinf(self.final_wall_gap_m) else round(self.final_wall_gap_m, 4)
            ),
        }


# ------------------------------------------------------------------- many trials


def _median(xs: Iterable[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return float(statistics.median(vals)) if vals else None


def _mean(xs: Iterable[float]) -> float | None:
    vals = list(xs)
    return float(statistics.fmean(vals)) if vals else None


def aggregate(
    trials: Iterable[tuple[int, bool, Mapping[str, Any]]], goal_radius_m: float
) -> dict[str, Any]:
    """Successful and failed trials side by side: medians of the times and box motion,
    means of the per-trial counts; for failures also how many never reached SYN and
    how many came within twice ``goal_radius_m``; and under ``modes`` the failure
    modes (:func:`trials.modes.mode_table`: counts and seeds, failed and slow apart).

    Args:
        trials: ``(seed, success, Diagnostics.result(success, time_s))`` per trial.
        goal_radius_m: the success radius [m].
    """
    trials = list(trials)
    groups: dict[str, list[Mapping[str, Any]]] = {"success": [], "failure": []}
    for _, ok, d in trials:
        groups["success" if ok else "failure"].append(d)
    out: dict[str, Any] = {}
    for name, ds in groups.items():
        g: dict[str, Any] = {"trials": len(ds)}
        if ds:
            g["first_syn_s_median"] = _median(d["first_syn_s"] for d in ds)
            g["never_syn"] = sum(1 for d in ds if d["first_syn_s"] is None)
            g["syn_s_median"] = _median(d["syn_s"] for d in ds)
            g["syn_episodes_mean"] = _mean(d["syn_episodes"] for d in ds)
            g["syn_ends_mean"] = {k: _mean(d["syn_ends"][k] for d in ds) for k in SYN_ENDS}
            g["box_motion_m_median"] = {
                k: _median(d["box_motion_m"][k] for d in ds) for k in BOX_MOTION
            }
            g["path_growth_m_mean"] = {
                k: _mean(d["path_growth_m"][k] for d in ds) for k in GROWTH_CAUSES
            }
            g["waits_mean"] = _mean(d["waits"] for d in ds)
            g["wait_ends_mean"] = {k: _mean(d["wait_ends"][k] for d in ds) for k in WAIT_ENDS}
            g["approach_close_s_mean"] = _mean(d["approach_close_s"] for d in ds)
            if name == "failure":
                g["within_two_radii"] = sum(
                    1
                    for d in ds
                    if d["closest_m"] is not None and d["closest_m"] < 2.0 * goal_radius_m
                )
        out[name] = g
    out["modes"] = mode_table(trials)
    return out


def format_trial(d: Mapping[str, Any]) -> str:
    """One trial's :meth:`Diagnostics.result` for humans (indented under a trial)."""
    ends = ", ".join(f"{k} {v}" for k, v in d["syn_ends"].items() if v) or "none"
    motion = ", ".join(f"{k} {v:.2f}" for k, v in d["box_motion_m"].items())
    growth = ", ".join(f"{k} {v:.2f}" for k, v in d["path_growth_m"].items())
    first = "never" if d["first_syn_s"] is None else f"at {d['first_syn_s']:.1f} s"
    waits = ", ".join(f"{k} {v}" for k, v in d["wait_ends"].items() if v) or "none"
    return (
        f"  diagnose: first SYN {first}, {d['syn_episodes']} SYN episodes "
        f"({d['syn_s']:.1f} s), broken by: {ends}\n"
        f"    {d['waits']} waits (NSYN), ended by: {waits}; both fish approaching "
        f"within {CLOSE_M:.2f} m of each other for {d['approach_close_s']:.1f} s\n"
        f"    box moved [m]: {motion}\n"
        f"    path growth [m]: {growth}\n"
        f"    closest to the goal {d['closest_m']:.3f} m at {d['closest_at_s']:.1f} s; "
        f"box {d['final_wall_gap_m']:.3f} m from a wall at the end"
        + (f"\n    mode: {d['mode']} {json.dumps(d['mode_detail'])}" if d.get("mode") else "")
    )


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def format_report(agg: Mapping[str, Any]) -> str:
    """The :func:`aggregate` dict as a table for humans: successes | failures."""
    s, f = agg["success"], agg["failure"]
    head = ("", f"success ({s['trials']})", f"failure ({f['trials']})")
    rows: list[tuple[str, str, str]] = [head]

    def row(label: str, key: str, sub: str | None = None, spec: str = ".2f") -> None:
        def get(g: Mapping[str, Any]) -> str:
            if g["trials"] == 0 or key not in g:
                return "-"
            v = g[key] if sub is None else g[key][sub]
            return _fmt(v, spec)

        rows.append((label, get(s), get(f)))

    row("first SYN [s], median", "first_syn_s_median", spec=".1f")
    row("never in SYN [trials]", "never_syn", spec="d")
    row("time in SYN [s], median", "syn_s_median", spec=".1f")
    row("SYN episodes, mean", "syn_episodes_mean")
    for k in SYN_ENDS:
        row(f"  ended: {k}, mean", "syn_ends_mean", k)
    row("NSYN waits, mean", "waits_mean")
    for k in WAIT_ENDS:
        row(f"  ended: {k}, mean", "wait_ends_mean", k)
    row(f"approaching within {CLOSE_M:.2f} m [s], mean", "approach_close_s_mean", spec=".1f")
    for k in BOX_MOTION:
        row(f"box moved, {k} [m], median", "box_motion_m_median", k)
    for k in GROWTH_CAUSES:
        row(f"path growth, {k} [m], mean", "path_growth_m_mean", k)
    row("within 2 goal radii [trials]", "within_two_radii", spec="d")
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    text = "\n".join(f"{a:<{w0}}  {b:>{w1}}  {c:>12}" for a, b, c in rows)
    return text + "\n" + format_modes(agg["modes"])


def format_modes(modes: Mapping[str, Any]) -> str:
    """The mode table of :func:`aggregate` for humans: a line per mode with a count,
    failed and slow (successes over :data:`trials.modes.SLOW_S`), and the first seeds."""
    lines = [f"failure modes (slow: success after more than {SLOW_S:.0f} s)"]
    for m in MODES:
        f, s = modes["failed"][m], modes["slow"][m]
        if not (f["count"] or s["count"]):
            continue
        seeds = ", ".join(str(x) for x in (f["seeds"] + s["seeds"])[:6])
        lines.append(f"  {m:<13} failed {f['count']:>3}  slow {s['count']:>3}  seeds {seeds}")
    if len(lines) == 1:
        lines.append("  none")
    return "\n".join(lines)
