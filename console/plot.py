"""Static top-view pictures with matplotlib (compute, then plot: these only draw)."""

from __future__ import annotations

import math
import os

from core.config import Config
from core.decision import Decision, Situation
from core.geometry import Circle, Path, Pose, rectangle_corners

FISH_COLOURS = ("#f2c14e", "#f08a24")  # yellow and orange, like the paper's fish
SITUATION_COLOURS = {
    Situation.SYN: "#2a9d8f",
    Situation.NSYN: "#8ab17d",
    Situation.NFAD: "#e76f51",
    Situation.FP: "#457b9d",
    Situation.NFP: "#9d4edd",
}


def _figure(config: Config):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patches

    t = config.tank
    fig, ax = plt.subplots(figsize=(9.6, 6.6 + 0.4), dpi=110)
    ax.set_xlim(-0.05, t.length_m + 0.05)
    ax.set_ylim(-0.05, t.width_m + 0.05)
    ax.set_aspect("equal")
    ax.add_patch(
        patches.Rectangle(
            (0, 0), t.length_m, t.width_m, facecolor="#dcefff", edgecolor="#1d3557", lw=2
        )
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color="#b8d4ea", lw=0.5)
    return fig, ax, plt


def _circle(ax, c: Circle, **kw) -> None:
    from matplotlib import patches

    ax.add_patch(patches.Circle((c.cx, c.cy), c.radius, fill=False, **kw))


def _path(ax, p: Path, **kw) -> None:
    pts = p.sample(0.01)
    ax.plot([q[0] for q in pts], [q[1] for q in pts], **kw)


def _box(ax, box: Pose, config: Config, size: tuple[float, float] | None = None, **kw) -> None:
    from matplotlib import patches

    length, width = size if size is not None else (config.box.length_m, config.box.width_m)
    cs = rectangle_corners(box, length, width)
    ax.add_patch(patches.Polygon(cs, closed=True, **kw))


def _fish(ax, pose: Pose, config: Config, colour: str) -> None:
    length = config.fish.length_m
    tx = pose.x - length * math.cos(pose.heading)
    ty = pose.y - length * math.sin(pose.heading)
    ax.plot([tx, pose.x], [ty, pose.y], color=colour, lw=6, solid_capstyle="round")
    ax.plot([pose.x], [pose.y], "o", color="#333333", ms=4)


def plot_decision(
    decision: Decision, fish: tuple[Pose, ...], config: Config, path: str | os.PathLike[str]
) -> None:
    """Draw one decision: regions, forbidden and comfortable circles, paths, labels."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Wedge

    fig, ax, plt = _figure(config)
    g = decision.goal
    ax.add_patch(CirclePatch(g, config.cca.goal_radius_m, color="#1f77b4", alpha=0.25))
    ax.plot([g[0]], [g[1]], "*", color="#1f77b4", ms=14, label="goal")
    if decision.box is not None:
        _box(
            ax,
            decision.box,
            config,
            decision.box_size(config.box),
            facecolor="#c8a165",
            edgecolor="#6b4f2a",
            lw=1.5,
        )
        b = decision.box
        ax.arrow(
            b.x,
            b.y,
            0.25 * math.cos(b.heading),
            0.25 * math.sin(b.heading),
            width=0.008,
            color="#6b4f2a",
        )
    if decision.sides is not None:
        for side in decision.sides:
            p = side.point
            deg = math.degrees(p.heading)
            ax.add_patch(
                Wedge(p.xy, side.region_radius, deg + 90, deg + 270, color="#2a9d8f", alpha=0.35)
            )
            for c in side.forbidden:
                _circle(ax, c, color="#e63946", lw=1, ls="--")
            ax.plot([p.x], [p.y], "x", color="#e63946", ms=8)
    for fd, pose in zip(decision.fish, fish):
        colour = FISH_COLOURS[fd.index % 2]
        for c in fd.comfortable:
            _circle(ax, c, color=colour, lw=0.8, ls=":")
        if fd.path is not None:
            _path(ax, fd.path, color=SITUATION_COLOURS[fd.situation], lw=2)
        _fish(ax, pose, config, colour)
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
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
