"""The one top-view plotter: static PNG pictures of the tank with matplotlib.

Compute, then plot (python-control style): these functions only draw what a decision
(:func:`plot_decision`, ``boxfish plan --png``) or a run (:func:`plot_trial`,
``boxfish trial --plot``) already holds. Both draw on the same tank, box, fish and goal,
in the tank frame [m], with matplotlib's object API (no pyplot state, safe in threads).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from core.config import Config
from core.decision import Decision, Situation
from core.geometry import Circle, Pose, rectangle_corners
from core.geometry import Path as GeoPath
from trials.log import TrialLog, read_log
from trials.results import TrialResult, TrialTrace

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["FISH_COLOURS", "SITUATION_COLOURS", "plot_decision", "plot_trial", "plot_trials"]

FISH_COLOURS = ("#f2c14e", "#f08a24")
"""Fish 0 yellow and fish 1 orange, like the paper's fish."""
SITUATION_COLOURS = {
    Situation.SYN: "#2a9d8f",
    Situation.NSYN: "#8ab17d",
    Situation.NFAD: "#e76f51",
    Situation.FP: "#457b9d",
    Situation.NFP: "#9d4edd",
}
_BOX_FACE = "#c8a165"
_BOX_EDGE = "#6b4f2a"
_GOAL = "#1f77b4"


def _figure(tank: tuple[float, float]) -> tuple[Figure, Axes]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.6, 7.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _tank(ax, tank)
    return fig, ax


def _tank(ax: Axes, tank: tuple[float, float]) -> None:
    from matplotlib.patches import Rectangle

    tl, tw = tank
    ax.add_patch(Rectangle((0.0, 0.0), tl, tw, facecolor="#dcefff", edgecolor="#1d3557", lw=2))
    ax.set_xlim(-0.05, tl + 0.05)
    ax.set_ylim(-0.05, tw + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color="#b8d4ea", lw=0.5)


def _goal(ax: Axes, goal: tuple[float, float], radius: float) -> None:
    from matplotlib.patches import Circle as CirclePatch

    ax.add_patch(CirclePatch(goal, radius, color=_GOAL, alpha=0.25))
    ax.plot([goal[0]], [goal[1]], "*", color=_GOAL, ms=14, label="goal")


def _box(ax: Axes, box: Pose, size: tuple[float, float], **kw: Any) -> None:
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(rectangle_corners(box, size[0], size[1]), closed=True, **kw))


def _fish(ax: Axes, pose: Pose, length: float, colour: str) -> None:
    tx = pose.x - length * math.cos(pose.heading)
    ty = pose.y - length * math.sin(pose.heading)
    ax.plot([tx, pose.x], [ty, pose.y], color=colour, lw=6, solid_capstyle="round")
    ax.plot([pose.x], [pose.y], "o", color="#333333", ms=4)


def _attack_regions(ax: Axes, points: list[tuple[Pose, float]]) -> None:
    """Semicircles behind attacking points (pose of the point, region radius)."""
    from matplotlib.patches import Wedge

    for p, radius in points:
        deg = math.degrees(p.heading)
        ax.add_patch(Wedge(p.xy, radius, deg + 90.0, deg + 270.0, color="#2a9d8f", alpha=0.35))


def _circle(ax: Axes, c: Circle, **kw: Any) -> None:
    from matplotlib.patches import Circle as CirclePatch

    ax.add_patch(CirclePatch((c.cx, c.cy), c.radius, fill=False, **kw))


def _path(ax: Axes, p: GeoPath, **kw: Any) -> None:
    pts = p.sample(0.01)
    ax.plot([q[0] for q in pts], [q[1] for q in pts], **kw)


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    return out


def plot_decision(
    decision: Decision, fish: tuple[Pose, ...], config: Config, path: str | os.PathLike[str]
) -> Path:
    """Draw one decision: the box and the pushing heading, attacking regions and points,
    forbidden and comfortable circles, each fish's path coloured by its situation, and
    its role and situation as a label."""
    fig, ax = _figure((config.tank.length_m, config.tank.width_m))
    _goal(ax, decision.goal, config.cca.goal_radius_m)
    if decision.box is not None:
        b = decision.box
        _box(ax, b, decision.box_size(config.box), facecolor=_BOX_FACE, edgecolor=_BOX_EDGE, lw=1.5)
        ax.arrow(
            b.x, b.y, 0.25 * math.cos(b.heading), 0.25 * math.sin(b.heading),
            width=0.008, color=_BOX_EDGE,
        )  # fmt: skip
    if decision.sides is not None:
        _attack_regions(ax, [(s.point, s.region_radius) for s in decision.sides])
        for side in decision.sides:
            for c in side.forbidden:
                _circle(ax, c, color="#e63946", lw=1, ls="--")
            ax.plot([side.point.x], [side.point.y], "x", color="#e63946", ms=8)
    for fd, pose in zip(decision.fish, fish):
        colour = FISH_COLOURS[fd.index % 2]
        for c in fd.comfortable:
            _circle(ax, c, color=colour, lw=0.8, ls=":")
        if fd.path is not None:
            _path(ax, fd.path, color=SITUATION_COLOURS[fd.situation], lw=2)
        _fish(ax, pose, config.fish.length_m, colour)
        ax.annotate(
            f"fish {fd.index}: {fd.role.value} / {fd.situation.value}",
            pose.xy,
            xytext=(8, 8),
            textcoords="offset points",
            fontsize=9,
            color=SITUATION_COLOURS[fd.situation],
            weight="bold",
        )
    ax.set_title(f"t = {decision.time_s:.1f} s   theta = {math.degrees(decision.theta):.0f} deg")
    return _save(fig, path)


def plot_trial(
    result_or_log: TrialResult | TrialLog | TrialTrace | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    outline_every_s: float = 5.0,
) -> Path:
    """Draw the top view of a run: the goal and its radius, the box's and the fish's
    paths, box outlines every ``outline_every_s`` seconds, the attacking regions at the
    final box pose.

    Args:
        result_or_log: a result with a trace, a trace, a log read by
            :func:`trials.log.read_log`, or the path of a log file.
        path: the PNG to write.

    Raises:
        ValueError: a result without a trace, or nothing to draw.
        trials.log.LogError: a log file that cannot be read.
    """
    title = ""
    if isinstance(result_or_log, TrialResult):
        if result_or_log.trace is None:
            raise ValueError("plot_trial: the result has no trace (record_trace=False)")
        trace = result_or_log.trace
        r = result_or_log
        title = (
            f"{r.scenario} seed {r.seed}: {'success' if r.success else 'no success'} "
            f"in {r.time_s:.1f} s, {r.final_distance_m:.2f} m from goal"
        )
    elif isinstance(result_or_log, TrialTrace):
        trace = result_or_log
    else:
        log = result_or_log if isinstance(result_or_log, TrialLog) else read_log(result_or_log)
        trace = log.trace()
        name = log.scenario.name
        if log.result is not None:
            title = f"{name}: {'success' if log.result['success'] else 'no success'} in " + (
                f"{log.result['time_s']:.1f} s"
            )
        else:
            title = f"{name}: unfinished log ({len(log.ticks)} ticks)"
    if not trace.box:
        raise ValueError("plot_trial: nothing to draw (no poses)")
    fig, ax = _figure(trace.tank)
    _draw_trace(ax, trace, outline_every_s)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def plot_trials(
    panels: list[tuple[TrialTrace, str]],
    path: str | os.PathLike[str],
    *,
    columns: int = 3,
    outline_every_s: float = 10.0,
) -> Path:
    """Several runs side by side (``boxfish batch --diagnose --modes-png``: one trial of
    each failure mode), each drawn as :func:`plot_trial` draws one, titled.

    Raises:
        ValueError: no panels, or a panel with nothing to draw.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not panels:
        raise ValueError("plot_trials: nothing to draw (no panels)")
    cols = min(columns, len(panels))
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(5.2 * cols, 3.9 * rows), dpi=100)
    FigureCanvasAgg(fig)
    for k, (trace, title) in enumerate(panels):
        if not trace.box:
            raise ValueError(f"plot_trials: panel {k + 1} ({title}) has no poses")
        ax = fig.add_subplot(rows, cols, k + 1)
        _tank(ax, trace.tank)
        _draw_trace(ax, trace, outline_every_s)
        ax.set_title(title, fontsize=9)
    return _save(fig, path)


def _draw_trace(ax: Axes, trace: TrialTrace, outline_every_s: float) -> None:
    """The goal, the box's and the fish's paths, box outlines every
    ``outline_every_s``, the attacking regions at the final box pose."""
    _goal(ax, trace.goal, trace.goal_radius)
    next_outline = 0.0
    for t, box in zip(trace.times, trace.box, strict=True):
        if t + 1e-9 >= next_outline:
            _box(ax, box, trace.box_size, fill=False, ec=_BOX_EDGE, lw=0.7, alpha=0.6)
            next_outline += outline_every_s
    for box, style in ((trace.box[0], "--"), (trace.box[-1], "-")):
        _box(ax, box, trace.box_size, fill=False, ec=_BOX_EDGE, lw=2.0, ls=style)
    ax.plot(
        [b.x for b in trace.box], [b.y for b in trace.box], color=_BOX_EDGE, lw=2.0, label="box"
    )
    # the attacking regions of the face pushed last, at the final pose
    end = trace.box[-1]
    pushed = Pose(end.x, end.y, end.heading + trace.face * math.pi / 2.0)
    depth = trace.box_size[1] if trace.face % 2 else trace.box_size[0]
    points = []
    for side in (1.0, -1.0):
        px, py = pushed.to_world(-0.5 * depth, side * trace.attack_offset)
        points.append((Pose(px, py, pushed.heading), trace.attack_region_radius))
    _attack_regions(ax, points)
    n_fish = len(trace.fish[0]) if trace.fish else 0
    for i in range(n_fish):
        xs = [f[i].x for f in trace.fish]
        ys = [f[i].y for f in trace.fish]
        col = FISH_COLOURS[i % len(FISH_COLOURS)]
        ax.plot(xs, ys, color=col, lw=1.2, label=f"fish {i}")
        ax.plot([xs[0]], [ys[0]], marker="o", color=col)
        last = trace.fish[-1][i]
        ax.annotate(
            "",
            xy=(last.x, last.y),
            xytext=(last.x - 0.08 * math.cos(last.heading), last.y - 0.08 * math.sin(last.heading)),
            arrowprops={"arrowstyle": "->", "color": col, "lw": 2.0},
        )
