"""The one plotter: static PNG pictures of the tank and of a run's telemetry, with matplotlib.

Compute, then plot (python-control style): these functions only draw what a decision
(:func:`plot_decision`, ``boxfish plan --png``; :func:`decision_png`, the console's
"Export top view"), a run (:func:`plot_trial`, ``boxfish trial --plot``) or the console's
telemetry (:func:`telemetry_png`, its "Export plots") already holds. The top views draw
the tank, box, fish and goal in the tank frame [m] in the colours of the one palette
(:mod:`trials.palette`, which the console's scene uses too), with a legend of every mark
drawn beside the tank; matplotlib's object API (no pyplot state, safe in threads).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from core.config import Config
from core.decision import Decision, Role
from core.geometry import Circle, Pose, rectangle_corners
from core.geometry import Path as GeoPath
from trials.log import TrialLog, read_log
from trials.palette import (
    FAD_REACH_RADII,
    PALETTE,
    RGB,
    RING_CENTRE_FL,
    RING_RADIUS_FL,
    css_hex,
    legend_entries,
    mix,
)
from trials.results import TrialResult, TrialTrace

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from trials.fit import Validation

__all__ = [
    "FISH_COLOURS",
    "SITUATION_COLOURS",
    "decision_png",
    "plot_decision",
    "plot_trial",
    "plot_trials",
    "plot_validation",
    "telemetry_png",
]

FISH_COLOURS = (css_hex(PALETTE.fish[0]), css_hex(PALETTE.fish[1]))
"""Fish 0 yellow and fish 1 orange, like the paper's fish (:data:`trials.palette.PALETTE`)."""
SITUATION_COLOURS = {s: css_hex(rgb) for s, rgb in PALETTE.situation}
"""The situation rings' colours (:data:`trials.palette.PALETTE`)."""
_WHITE: RGB = (255, 255, 255)
_WATER = css_hex(mix(PALETTE.water, _WHITE, 0.55))
"""The water as viser's tone mapping shows :attr:`Palette.water`, for a flat picture."""
_GRID = css_hex(PALETTE.grid_cell)
_WALL = css_hex(PALETTE.wall)
_BOX_FACE = css_hex(PALETTE.box)
_BOX_EDGE = css_hex(PALETTE.box_edge)
_BOX_ARROW = css_hex(PALETTE.box_arrow)
_GOAL = css_hex(PALETTE.goal)
_DARK = (css_hex(PALETTE.fish_dark[0]), css_hex(PALETTE.fish_dark[1]))
_TRAIL = (css_hex(PALETTE.trail(0)), css_hex(PALETTE.trail(1)))
_TRAIL_BOX = css_hex(PALETTE.trail(None))

_DECISION_LEGEND = (
    "Fish 0 / fish 1",
    "Box",
    "Goal",
    "Comfortable circles",
    "Planned paths",
    "Trails",
    "Attacking regions",
    "Attacking points",
    "Forbidden circles",
    "Feasible directions",
)
"""The palette's legend entries a decision's picture draws (and every situation ring)."""
_TRIAL_LEGEND = (
    "Fish 0 / fish 1",
    "Box",
    "Goal",
    "Trails",
    "Attacking regions",
    "Attacking points",
)
"""Those a run's picture draws."""


def _side(role: Role) -> str:
    return css_hex(PALETTE.side(role))


def _new_figure(size: tuple[float, float], dpi: int) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _figure(tank: tuple[float, float]) -> tuple[Figure, Axes]:
    """A figure with the tank on the left and room for the legend on the right."""
    fig = _new_figure((12.4, 7.0), 110)
    ax = fig.add_subplot(1, 1, 1)
    _tank(ax, tank)
    return fig, ax


def _tank(ax: Axes, tank: tuple[float, float]) -> None:
    from matplotlib.patches import Rectangle

    tl, tw = tank
    ax.add_patch(Rectangle((0.0, 0.0), tl, tw, facecolor=_WATER, edgecolor=_WALL, lw=2))
    ax.set_xlim(-0.05, tl + 0.05)
    ax.set_ylim(-0.05, tw + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color=_GRID, lw=0.5)
    ax.set_axisbelow(False)


def _legend(ax: Axes, labels: Sequence[str], *, situations: bool) -> None:
    """The palette's legend (:func:`trials.palette.legend_entries`) of the marks named in
    ``labels``, and of the situation rings, beside the tank."""
    from matplotlib.legend_handler import HandlerTuple

    entries = [e for e in legend_entries() if e.label in labels]
    if situations:
        entries += [e for e in legend_entries() if e.mark == "ring"]
    handles = [tuple(_swatch(e.mark, rgb) for rgb in e.colours) for e in entries]
    names = [e.label if e.mark != "ring" else f"{e.label}: {e.note}" for e in entries]
    ax.legend(
        handles,
        names,
        handler_map={tuple: HandlerTuple(ndivide=None, pad=0.4)},
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        fontsize=9,
        frameon=False,
        handlelength=3.2,
        title="Legend",
        title_fontsize=10,
    )


def _swatch(mark: str, rgb: RGB) -> Artist:
    """A legend handle drawn like the mark (:data:`trials.palette.Mark`)."""
    from matplotlib.lines import Line2D

    c = css_hex(rgb)
    styles: dict[str, dict[str, Any]] = {
        "body": {"lw": 6, "solid_capstyle": "round"},
        "box": {"lw": 0, "marker": "s", "ms": 10, "mec": _BOX_EDGE},
        "disc": {"lw": 0, "marker": "o", "ms": 11, "alpha": 0.6},
        "line": {"lw": 1.2},
        "thick": {"lw": 3.0},
        "dashed": {"lw": 1.5, "ls": (0, (3, 2))},
        "faint": {"lw": 1.0},
        "faded": {"lw": 2.0},
        "ring": {"lw": 0, "marker": "o", "ms": 11, "mfc": "none", "mew": 2.5},
        "dot": {"lw": 0, "marker": "o", "ms": 6},
    }
    return Line2D([], [], color=c, **styles[mark])


def _goal(ax: Axes, goal: tuple[float, float], radius: float) -> None:
    from matplotlib.patches import Circle as CirclePatch

    ax.add_patch(CirclePatch(goal, radius, facecolor=_GOAL, alpha=0.22, lw=0))
    ax.add_patch(CirclePatch(goal, radius, fill=False, edgecolor=_GOAL, lw=1.5))
    ax.plot([goal[0]], [goal[1]], "+", color=_GOAL, ms=12, mew=2.5)


def _box(ax: Axes, box: Pose, size: tuple[float, float], **kw: Any) -> None:
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(rectangle_corners(box, size[0], size[1]), closed=True, **kw))


def _fish(ax: Axes, pose: Pose, length: float, colour: str) -> None:
    tx = pose.x - length * math.cos(pose.heading)
    ty = pose.y - length * math.sin(pose.heading)
    ax.plot([tx, pose.x], [ty, pose.y], color=colour, lw=6, solid_capstyle="round", zorder=4)
    ax.plot([pose.x], [pose.y], "o", color=_BOX_EDGE, ms=3, zorder=5)


def _ring(ax: Axes, pose: Pose, length: float, colour: str) -> None:
    """A situation ring round the fish's body, as the console draws it."""
    from matplotlib.patches import Circle as CirclePatch

    cx, cy = pose.to_world(RING_CENTRE_FL * length, 0.0)
    ax.add_patch(
        CirclePatch((cx, cy), RING_RADIUS_FL * length, fill=False, edgecolor=colour, lw=2.5)
    )


def _attack_regions(ax: Axes, points: list[tuple[Role, Pose, float]]) -> None:
    """Semicircles behind attacking points and the points (role, pose of the point,
    region radius), in the role's colour."""
    from matplotlib.patches import Wedge

    for role, p, radius in points:
        deg = math.degrees(p.heading)
        colour = _side(role)
        ax.add_patch(Wedge(p.xy, radius, deg + 90.0, deg + 270.0, color=colour, alpha=0.12))
        ax.add_patch(Wedge(p.xy, radius, deg + 90.0, deg + 270.0, fill=False, ec=colour, lw=2))
        ax.plot([p.x], [p.y], "o", color=colour, ms=6, zorder=5)


def _fad(ax: Axes, role: Role, p: Pose, radius: float, alpha: float) -> None:
    """The cone of feasible attacking directions behind an attacking point."""
    reach = FAD_REACH_RADII * radius
    colour = css_hex(PALETTE.fad(role))
    for a in (p.heading + math.pi - alpha, p.heading + math.pi + alpha):
        ax.plot([p.x, p.x + reach * math.cos(a)], [p.y, p.y + reach * math.sin(a)],
                color=colour, lw=1.0)  # fmt: skip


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
    fig.savefig(out, bbox_inches="tight")  # the legend beside the tank included
    return out


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def _decision_figure(
    decision: Decision,
    fish: Sequence[Pose | None],
    config: Config,
    trails: Sequence[np.ndarray] | None,
) -> Figure:
    fig, ax = _figure((config.tank.length_m, config.tank.width_m))
    if trails is not None:
        _trails(ax, trails)
    _goal(ax, decision.goal, config.cca.goal_radius_m)
    if decision.box is not None:
        b = decision.box
        _box(ax, b, decision.box_size(config.box), facecolor=_BOX_FACE, edgecolor=_BOX_EDGE, lw=1.5)
        a = 0.32 * config.box.length_m
        ax.annotate(
            "",
            xy=(b.x + a * math.cos(b.heading), b.y + a * math.sin(b.heading)),
            xytext=(b.x - a * math.cos(b.heading), b.y - a * math.sin(b.heading)),
            arrowprops={"arrowstyle": "-|>", "color": _BOX_ARROW, "lw": 2.0},
        )
    if decision.sides is not None:
        for side in decision.sides:
            _fad(ax, side.role, side.point, side.region_radius, config.cca.feasible_angle)
        _attack_regions(ax, [(s.role, s.point, s.region_radius) for s in decision.sides])
        for side in decision.sides:
            for c in side.forbidden:
                _circle(ax, c, color=_side(side.role), lw=1.3, ls=(0, (4, 3)))
    for fd in decision.fish:
        pose = fish[fd.index] if fd.index < len(fish) else None
        dark = _DARK[fd.index % 2]
        for c in fd.comfortable:
            _circle(ax, c, color=dark, lw=0.9)
        if fd.path is not None:
            _path(ax, fd.path, color=dark, lw=2.5)
        if pose is None:
            continue
        _ring(ax, pose, config.fish.length_m, SITUATION_COLOURS[fd.situation])
        _fish(ax, pose, config.fish.length_m, FISH_COLOURS[fd.index % 2])
        ax.annotate(
            f"fish {fd.index}: {fd.role.value} / {fd.situation.value}",
            pose.xy,
            xytext=(10, 10),
            textcoords="offset points",
            fontsize=9,
            color=_BOX_EDGE,
            weight="bold",
        )
    ax.set_title(f"t = {decision.time_s:.1f} s   θ = {math.degrees(decision.theta):+.1f}°")
    _legend(ax, _DECISION_LEGEND, situations=True)
    return fig


def _trails(ax: Axes, trails: Sequence[np.ndarray]) -> None:
    """Trails of fish 0, fish 1 and the box: ``(N, 2)`` positions [m] each."""
    for k, xy in enumerate(trails):
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        xy = xy[np.isfinite(xy).all(axis=1)]
        if xy.shape[0] < 2:
            continue
        colour = _TRAIL[k] if k < 2 else _TRAIL_BOX
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=2.0 if k == 2 else 1.6)


def plot_decision(
    decision: Decision,
    fish: Sequence[Pose | None],
    config: Config,
    path: str | os.PathLike[str],
    *,
    trails: Sequence[np.ndarray] | None = None,
) -> Path:
    """Draw one decision: the box and the pushing heading, attacking regions and points,
    the cones of feasible attacking directions, forbidden and comfortable circles, each
    fish's path, its situation ring and its role and situation as a label, and a legend.

    Args:
        decision: what the controller decided.
        fish: each fish's head pose, by index (None: not seen).
        config: the configuration (sizes, tank).
        path: the PNG to write.
        trails: where fish 0, fish 1 and the box have been, ``(N, 2)`` each [m].
    """
    return _save(_decision_figure(decision, fish, config, trails), path)


def decision_png(
    decision: Decision,
    fish: Sequence[Pose | None],
    config: Config,
    *,
    trails: Sequence[np.ndarray] | None = None,
) -> bytes:
    """:func:`plot_decision`'s picture as PNG bytes (the console's "Export top view")."""
    return _png(_decision_figure(decision, fish, config, trails))


def telemetry_png(
    speed: Sequence[np.ndarray],
    box: Sequence[np.ndarray],
    situation: Sequence[np.ndarray],
    situation_names: Sequence[str],
) -> bytes:
    """The console's three charts, drawn again as one PNG (its "Export plots").

    Args:
        speed: t [s]; commanded and actual speed of fish 0, then of fish 1 [mm/s].
        box: t [s]; the box's θ to the goal [deg] and its distance to it [m].
        situation: t [s]; the situation code of fish 0 and fish 1 (-1 none).
        situation_names: the name of each code, by code.
    """
    fig = _new_figure((8.0, 9.0), 100)
    ax_s, ax_b, ax_t = (fig.add_subplot(3, 1, k) for k in (1, 2, 3))
    t = np.asarray(speed[0])
    for i in (0, 1):
        ax_s.plot(t, speed[1 + 2 * i], color=_DARK[i], lw=1.5, ls=(0, (4, 3)), label=f"cmd {i}")
        ax_s.plot(t, speed[2 + 2 * i], color=_DARK[i], lw=2.0, label=f"act {i}")
    ax_s.set_title("Fish speed [mm/s]: commanded vs actual", fontsize=10)
    ax_s.set_ylabel("mm/s")
    ax_s.legend(fontsize=8, loc="upper right", ncols=4)
    ax_b.plot(box[0], box[1], color=_BOX_FACE, lw=2.0, label="θ [deg]")
    ax_b.set_ylabel("deg")
    ax_m = ax_b.twinx()
    ax_m.plot(box[0], box[2], color=_GOAL, lw=2.0, label="to goal [m]")
    ax_m.set_ylabel("m")
    ax_b.set_title("Box: θ to goal and distance", fontsize=10)
    lines = ax_b.get_lines() + ax_m.get_lines()
    ax_b.legend(lines, [str(x.get_label()) for x in lines], fontsize=8, loc="upper right")
    for i in (0, 1):
        code = np.asarray(situation[1 + i], dtype=float)
        shown = np.where(code < 0, np.nan, code)
        ax_t.step(situation[0], shown, where="post", color=_DARK[i], lw=3.0 - i,
                  ls="-" if i == 0 else (0, (6, 3)), label=f"fish {i}")  # fmt: skip
    ax_t.set_yticks(range(len(situation_names)), list(situation_names))
    ax_t.set_ylim(-0.5, len(situation_names) - 0.5)
    ax_t.set_title("Situation timeline", fontsize=10)
    ax_t.set_xlabel("t [s]")
    ax_t.legend(fontsize=8, loc="upper right", ncols=2)
    for ax in (ax_s, ax_b, ax_t):
        ax.grid(True, color=_GRID, lw=0.5)
    fig.tight_layout()
    return _png(fig)


def plot_trial(
    result_or_log: TrialResult | TrialLog | TrialTrace | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    outline_every_s: float = 5.0,
) -> Path:
    """Draw the top view of a run: the goal and its radius, the box's and the fish's
    trails, box outlines every ``outline_every_s`` seconds, the attacking regions at the
    final box pose, and a legend.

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
    _legend(ax, _TRIAL_LEGEND, situations=False)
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
    ax.plot([b.x for b in trace.box], [b.y for b in trace.box], color=_TRAIL_BOX, lw=2.0)
    # the attacking regions of the face pushed last, at the final pose
    end = trace.box[-1]
    pushed = Pose(end.x, end.y, end.heading + trace.face * math.pi / 2.0)
    depth = trace.box_size[1] if trace.face % 2 else trace.box_size[0]
    points = []
    for role, side in ((Role.LEFT, 1.0), (Role.RIGHT, -1.0)):
        px, py = pushed.to_world(-0.5 * depth, side * trace.attack_offset)
        points.append((role, Pose(px, py, pushed.heading), trace.attack_region_radius))
    _attack_regions(ax, points)
    n_fish = len(trace.fish[0]) if trace.fish else 0
    for i in range(n_fish):
        xs = [f[i].x for f in trace.fish]
        ys = [f[i].y for f in trace.fish]
        col = FISH_COLOURS[i % len(FISH_COLOURS)]
        ax.plot(xs, ys, color=_TRAIL[i % 2], lw=1.6)
        ax.plot([xs[0]], [ys[0]], marker="o", color=col)
        last = trace.fish[-1][i]
        ax.annotate(
            "",
            xy=(last.x, last.y),
            xytext=(last.x - 0.08 * math.cos(last.heading), last.y - 0.08 * math.sin(last.heading)),
            arrowprops={"arrowstyle": "->", "color": col, "lw": 2.0},
        )


def plot_validation(
    validation: Validation,
    tank: tuple[float, float],
    path: str | os.PathLike[str],
    *,
    max_windows: int = 12,
) -> Path:
    """The open-loop check of a fit (:func:`trials.fit.validate`, ``boxfish fit
    --png``): per fish, the recorded head paths of its replay windows (solid, the fish's
    colour), the simulator's with the fitted model (dashed) and with the starting model
    (dotted), each from the window's start (a dot), at most ``max_windows`` windows
    spread over the log.

    Raises:
        ValueError: no window to draw.
    """
    from matplotlib.lines import Line2D

    panels = [f for f in validation.fish if f.windows]
    if not panels:
        raise ValueError("plot_validation: nothing to draw (no replay windows)")
    fig = _new_figure((7.2 * len(panels), 5.6), 100)
    for k, fv in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        _tank(ax, tank)
        colour, dark = FISH_COLOURS[fv.index % 2], _DARK[fv.index % 2]
        step = max(1, -(-len(fv.windows) // max_windows))
        for w in fv.windows[::step]:
            ax.plot(w.recorded[:, 0], w.recorded[:, 1], color=colour, lw=2.0)
            ax.plot(w.fitted[:, 0], w.fitted[:, 1], color=dark, lw=1.2, ls="--")
            ax.plot(w.start_model[:, 0], w.start_model[:, 1], color="#666666", lw=1.0, ls=":")
            ax.plot(w.recorded[0, 0], w.recorded[0, 1], "o", color=dark, ms=3)
        ax.set_title(f"fish {fv.index}: recorded vs open-loop replay", fontsize=10)
        handles = [
            Line2D([], [], color=colour, lw=2.0, label="recorded"),
            Line2D([], [], color=dark, lw=1.2, ls="--", label="fitted model"),
            Line2D([], [], color="#666666", lw=1.0, ls=":", label="starting model"),
        ]
        ax.legend(handles=handles, loc="upper right", fontsize=8)
    return _save(fig, path)
