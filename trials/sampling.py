"""Points along the geometry of :mod:`core.geometry`, for drawing it: circles, arcs and
paths sampled into polylines with numpy (no control logic, no I/O).

The MCAP scene (:mod:`trials.mcap`) draws with these; they are the console scene's
samplers (``console.scene.sample_path``) moved where :mod:`trials` and :mod:`console`
alike can import them. A polyline is an ``(N, 2)`` array of tank-frame points [m].
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from core.geometry import Arc, Circle, Line, Path

__all__ = ["arc_points", "circle_points", "sample_path", "segment_counts", "unit_circle"]


def unit_circle(n: int) -> np.ndarray:
    """``n + 1`` points around the unit circle, counter-clockwise from +x; the last is
    the first again (a closed polyline of ``n`` segments)."""
    return _unit(n).copy()


@lru_cache(maxsize=16)
def _unit(n: int) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    out = np.stack([np.cos(a), np.sin(a)], axis=1)
    out.flags.writeable = False  # shared by every caller
    return out


def circle_points(c: Circle, n: int) -> np.ndarray:
    """``n + 1`` points around ``c`` (closed: the last is the first) [m]."""
    return np.array([c.cx, c.cy]) + c.radius * _unit(n)


def arc_points(c: Circle, start_angle: float, sweep: float, n: int) -> np.ndarray:
    """``n + 1`` points along the arc of ``c`` from polar angle ``start_angle`` [rad],
    sweeping ``sweep`` [rad] in the circle's direction (:class:`core.geometry.Arc`)."""
    a = start_angle + c.turn * sweep * np.linspace(0.0, 1.0, n + 1)
    return np.stack([c.cx + c.radius * np.cos(a), c.cy + c.radius * np.sin(a)], axis=1)


def segment_counts(lengths: list[float], total: int) -> list[int]:
    """Split ``total`` samples over segments in proportion to their length (>= 1 each)."""
    s = sum(lengths) or 1.0
    counts = [max(1, int(round(total * v / s))) for v in lengths]
    diff = total - sum(counts)
    i = int(np.argmax(counts))
    counts[i] = max(1, counts[i] + diff)
    return counts


def sample_path(path: Path, n: int = 160) -> np.ndarray:
    """``n + 1`` points along ``path`` (start to end, arcs sampled finely) [m].

    The count is fixed so a drawing's arrays keep their shape from tick to tick.
    """
    segs = list(path.segments)
    if not segs:
        return np.repeat(np.array([path.start.xy]), n + 1, axis=0)
    counts = segment_counts([seg.length for seg in segs], n)
    out = [np.array([path.start.xy])]
    for seg, k in zip(segs, counts, strict=True):
        f = np.arange(1, k + 1) / k
        if isinstance(seg, Arc):
            c = seg.circle
            a = seg.start_angle + c.turn * seg.sweep * f
            out.append(np.stack([c.cx + c.radius * np.cos(a), c.cy + c.radius * np.sin(a)], 1))
        elif isinstance(seg, Line):
            (x0, y0), (x1, y1) = seg.start, seg.end
            out.append(np.stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0)], 1))
    pts = np.concatenate(out)
    if pts.shape[0] < n + 1:  # a segment type we do not know: pad with the end
        pts = np.concatenate([pts, np.repeat(pts[-1:], n + 1 - pts.shape[0], axis=0)])
    return pts[: n + 1]
