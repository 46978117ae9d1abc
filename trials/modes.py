"""Failure modes: every failed (and every slow) trial named by one mode, from the trial.

:class:`trials.diagnose.Diagnostics` keeps one :class:`Sample` per control tick; at the
end :func:`classify` reads them and names what the trial was doing when it failed (its
last :data:`WINDOW_S` seconds) or, for a success slower than :data:`SLOW_S`, what it
spent its time on (the whole trial). The rules are tried in the order of
:data:`MODES`; the first that holds names the trial:

``near miss``
    The box came within twice the goal radius and then drew away from the goal by
    more than a goal radius again: it passed beside the goal. The detail gives the
    closest approach, when, where, and on which side of the goal the box passed.
``held at wall``
    For at least half the window the box lay within ``2 * cca.wall_block_m`` of a wall
    and it came less than a goal radius closer to the goal.
``fish locked``
    For at least a quarter of the window both fish were approaching with their heads
    within :data:`trials.diagnose.CLOSE_M` of each other: they block each other.
``tipped out``
    At least :data:`_TIPPED_WAITS` waits (NSYN) in the window ended with the waiting fish
    losing its place rather than the other fish arriving, and the fish pushed for less
    than a fifth of the window.
``circling``
    For at least half the window neither fish was at its point (SYN/NSYN): the pair
    made no progress toward pushing.
``slow push``
    The rest, when the fish pushed together for at least :data:`_PUSH_SHARE` of the
    window: the time went on pushing (for a failure, the limit came while pushing).
``other``
    None of the above.

Constants here are definitions of the names, not tuning knobs: they decide which name
a trial gets, never what the controller does. The classifier is pure (no world, no
controller), so it is tested on constructed trials of each mode.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["MODES", "SLOW_S", "WINDOW_S", "Sample", "classify", "mode_table"]

MODES = (
    "near miss",
    "held at wall",
    "fish locked",
    "tipped out",
    "circling",
    "slow push",
    "other",
)
"""The failure modes, in the order the rules are tried."""
SLOW_S = 90.0
"""A success taking longer than this is slow and named too [s] (the p90 target)."""
WINDOW_S = 60.0
"""A failure is named by its last minute: what the trial was doing when time ran out [s]."""
_WALL_SHARE = 0.5
_LOCK_SHARE = 0.25
_TIPPED_WAITS = 3
_TIPPED_PUSH_SHARE = 0.2
_CIRCLING_SHARE = 0.5
_PUSH_SHARE = 0.3


@dataclass(frozen=True, slots=True)
class Sample:
    """One control tick of a trial, as the classifier needs it.

    Attributes:
        t: world time [s].
        goal_m: box centre to the goal [m] (nan when the box was not seen).
        box: the box centre [m] (nan when not seen).
        wall_gap_m: the box corner nearest a wall: its distance to that wall [m].
        pushing: both fish in SYN.
        engaged: at least one fish at its point (SYN or NSYN).
        close: both fish approaching (FP/NFP) with their heads close.
        lost_waits: waits (NSYN) that ended this tick with the fish losing its place.
    """

    t: float
    goal_m: float
    box: tuple[float, float]
    wall_gap_m: float
    pushing: bool
    engaged: bool
    close: bool
    lost_waits: int = 0


def _share(window: Sequence[Sample], flag: str) -> float:
    return sum(1 for s in window if getattr(s, flag)) / len(window) if window else 0.0


def _near_miss(
    samples: Sequence[Sample], goal: tuple[float, float] | None, radius: float
) -> dict[str, Any] | None:
    """The closest pass within ``2 * radius`` of the goal that the box drew away from
    by more than ``radius`` afterwards (None if there was none)."""
    # the farthest the box was from the goal after each tick
    after = [-math.inf] * len(samples)
    far = -math.inf
    for i in range(len(samples) - 1, -1, -1):
        after[i] = far
        if math.isfinite(samples[i].goal_m):
            far = max(far, samples[i].goal_m)
    passes = [
        i for i, s in enumerate(samples) if s.goal_m < 2.0 * radius and after[i] > s.goal_m + radius
    ]
    if not passes:
        return None
    best = min(passes, key=lambda i: samples[i].goal_m)
    closest = samples[best]
    detail: dict[str, Any] = {
        "closest_m": round(closest.goal_m, 4),
        "at_s": round(closest.t, 2),
        "where": [round(closest.box[0], 3), round(closest.box[1], 3)],
    }
    if goal is not None:
        # the box's direction of motion around the closest tick: which side of the
        # goal it passed on (the goal on its left: it passed to the right)
        a = samples[max(best - 5, 0)].box
        b = samples[min(best + 5, len(samples) - 1)].box
        mx, my = b[0] - a[0], b[1] - a[1]
        gx, gy = goal[0] - closest.box[0], goal[1] - closest.box[1]
        if math.hypot(mx, my) > 1e-6:
            cross = mx * gy - my * gx
            detail["passed"] = "right of the goal" if cross > 0 else "left of the goal"
    return detail


def classify(
    samples: Sequence[Sample],
    *,
    success: bool,
    time_s: float,
    goal_radius_m: float,
    wall_block_m: float,
    goal: tuple[float, float] | None = None,
) -> tuple[str, dict[str, Any]] | None:
    """The mode of a failed or slow trial, and what it was named by.

    Args:
        samples: every control tick of the trial, in order.
        success: whether the trial succeeded.
        time_s: when it ended [s].
        goal_radius_m: the success radius (``cca.goal_radius_m``).
        wall_block_m: ``cca.wall_block_m``.
        goal: the goal [m] (for the side a near miss passed on).

    Returns:
        ``(mode, detail)`` with ``mode`` one of :data:`MODES`, or None for a success
        within :data:`SLOW_S` (nothing to name).
    """
    if success and time_s <= SLOW_S:
        return None
    if not samples:
        return "other", {"why": "no ticks"}
    window = list(samples) if success else [s for s in samples if s.t >= time_s - WINDOW_S]
    if not window:
        window = list(samples)
    miss = _near_miss(samples, goal, goal_radius_m)
    if miss is not None:
        return "near miss", miss
    seen = [s.goal_m for s in window if math.isfinite(s.goal_m)]
    progress = seen[0] - seen[-1] if seen else 0.0
    at_wall = sum(1 for s in window if s.wall_gap_m < 2.0 * wall_block_m) / len(window)
    if at_wall >= _WALL_SHARE and progress < goal_radius_m:
        return "held at wall", {"share": round(at_wall, 3), "progress_m": round(progress, 3)}
    close = _share(window, "close")
    if close >= _LOCK_SHARE:
        return "fish locked", {"share": round(close, 3)}
    lost = sum(s.lost_waits for s in window)
    pushing = _share(window, "pushing")
    if lost >= _TIPPED_WAITS and pushing < _TIPPED_PUSH_SHARE:
        return "tipped out", {"lost_waits": lost, "push_share": round(pushing, 3)}
    idle = 1.0 - _share(window, "engaged")
    if idle >= _CIRCLING_SHARE:
        return "circling", {"share": round(idle, 3)}
    if pushing >= _PUSH_SHARE:
        return "slow push", {"push_share": round(pushing, 3), "progress_m": round(progress, 3)}
    return "other", {
        "push_share": round(pushing, 3),
        "idle_share": round(idle, 3),
        "progress_m": round(progress, 3),
    }


def mode_table(trials: Iterable[tuple[int, bool, Mapping[str, Any]]]) -> dict[str, Any]:
    """Counts per mode and the seeds of each, failures and slow successes apart.

    Args:
        trials: ``(seed, success, Diagnostics.result())`` per trial.

    Returns:
        ``{"failed": {mode: {"count", "seeds"}}, "slow": {...}}``, every mode present
        (count 0, no seeds, when none).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {
        kind: {m: {"count": 0, "seeds": []} for m in MODES} for kind in ("failed", "slow")
    }
    for seed, ok, d in trials:
        mode = d.get("mode")
        if mode is None:
            continue
        entry = out["slow" if ok else "failed"][mode]
        entry["count"] += 1
        entry["seeds"].append(seed)
    return out
