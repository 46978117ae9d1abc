"""The pictures of a tuning run: the search, and the best sets over the baseline's.

Like :mod:`trials.plot` (whose file writing it shares), these only draw what a search
already holds, with matplotlib's object API (no pyplot state, safe in threads).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from core.config import FuzzyConfig
from core.fuzzy_spec import VariableSpec, as_trapezoid
from trials.plot import _save

if TYPE_CHECKING:
    from trials.tune import Candidate

__all__ = ["plot_search", "plot_sets"]


def plot_search(
    candidates: Sequence[Candidate],
    path: str | os.PathLike[str],
    *,
    importances: Mapping[str, float] | None = None,
    generation: int | None = None,
    title: str = "",
) -> Path:
    """Score of every candidate and the best so far against evaluations, the baseline
    as a line; beside it, Optuna's parameter importances (the ten largest)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    imp = dict(sorted((importances or {}).items(), key=lambda kv: -kv[1])[:10])
    fig = Figure(figsize=(11.0 if imp else 7.5, 4.6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1) if imp else fig.add_subplot(1, 1, 1)
    base = next((c for c in candidates if c.baseline), None)
    others = [c for c in candidates if not c.baseline]
    xs = list(range(1, len(others) + 1))
    ax.scatter(xs, [c.score for c in others], s=16, color="#457b9d", label="candidate")
    best, run = [], float("-inf")
    for c in others:
        run = max(run, c.score)
        best.append(run)
    if others:
        ax.step(xs, best, where="post", color="#e76f51", lw=2, label="best so far")
    if base is not None:
        ax.axhline(base.score, color="#2a9d8f", ls="--", lw=1.5, label="baseline")
    if generation:
        for g in range(generation, len(others), generation):
            ax.axvline(g + 0.5, color="#cccccc", lw=0.6)
    ax.set_xlabel("candidates evaluated")
    ax.set_ylabel("score (successes + tie-break) / K")
    ax.set_title(title or "search")
    ax.grid(True, color="#e6e6e6", lw=0.5)
    ax.legend(loc="lower right", fontsize=8)
    if imp:
        ax2 = fig.add_subplot(1, 2, 2)
        names = list(imp)[::-1]
        ax2.barh(names, [imp[n] for n in names], color="#8ab17d")
        ax2.set_xlabel("importance (Optuna, PED-ANOVA)")
        ax2.tick_params(axis="y", labelsize=7)
        ax2.set_title("parameter importances")
    return _save(fig, path)


def _variables(fuzzy: FuzzyConfig) -> list[tuple[str, str, VariableSpec]]:
    out = []
    for ctl in ("sync", "push"):
        spec = getattr(fuzzy, ctl)
        seen: list[VariableSpec] = []
        for role in ("inputs", "outputs"):
            for name, var in getattr(spec, role).items():
                if var in seen:
                    continue
                seen.append(var)
                out.append((ctl, name, var))
    return out


def plot_sets(baseline: FuzzyConfig, best: FuzzyConfig, path: str | os.PathLike[str]) -> Path:
    """Every distinct variable of both controllers: the baseline's sets dashed grey,
    the best candidate's in colour."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    new = {(c, n): v for c, n, v in _variables(best)}
    old = _variables(baseline)
    fig = Figure(figsize=(10.0, 2.3 * len(old)), dpi=100)
    FigureCanvasAgg(fig)
    colours = ("#457b9d", "#e76f51", "#2a9d8f", "#f2c14e", "#9d4edd", "#8ab17d", "#6b4f2a")
    for i, (ctl, name, var) in enumerate(old):
        ax = fig.add_subplot(len(old), 1, i + 1)
        for k, (label, s) in enumerate(var.sets.items()):
            a, b, c, d = as_trapezoid(s.shape, s.points)
            ax.plot([a, b, c, d], [0, 1, 1, 0], color="#999999", ls="--", lw=1)
            t = new.get((ctl, name), var).sets.get(label)
            if t is not None:
                a, b, c, d = as_trapezoid(t.shape, t.points)
                col = colours[k % len(colours)]
                ax.plot([a, b, c, d], [0, 1, 1, 0], color=col, lw=2)
                ax.text((b + c) / 2, 1.04, label, ha="center", fontsize=8, color=col)
        ax.set_xlim(*var.universe)
        ax.set_ylim(0, 1.2)
        ax.set_ylabel(f"{ctl}.{name}", fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle("best candidate's sets (colour) over the baseline's (dashed)", fontsize=10)
    return _save(fig, path)
