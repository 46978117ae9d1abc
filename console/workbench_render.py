"""The Fuzzy tab's drawings, computed: pure functions from a tuning to images, data, HTML.

Compute, then draw (python-control's habit): :func:`compute_surface` returns a
:class:`Surface` (with its :class:`Heatmap` for a two-input controller);
:func:`membership_data` and :func:`curve_data` are uPlot data; :func:`rules_html`,
:func:`header_html` and :func:`results_html` are the rule viewer, the header and the
evaluation's table. :mod:`console.workbench` puts them into its widgets. Nothing here
touches viser, a lock or a thread. Values come in SI and are shown in each variable's
display unit (:func:`console.tuning.unit_of`).
"""

from __future__ import annotations

import html
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from console.scene import PALETTE
from console.status import css_hex
from console.tuning import (
    DEFUZZ_LABELS,
    Comparison,
    DisplayUnit,
    EvalStatus,
    Figures,
    Tuning,
    unit_of,
)
from core.decision import FuzzyTrace
from core.fuzzy import FuzzyController, Variable, surface
from core.fuzzy_spec import ControllerSpec, RuleSpec, paper_push_rules, paper_sync_rules

if TYPE_CHECKING:
    from PIL import ImageFont

__all__ = [
    "CURVE_GRID",
    "OUTPUT_COLOURS",
    "SURFACE_GRID",
    "Heatmap",
    "Surface",
    "colormap",
    "compute_surface",
    "curve_data",
    "header_html",
    "membership_data",
    "paper_rules",
    "render_heatmap",
    "results_html",
    "rgba",
    "rules_html",
    "set_colours",
]

SURFACE_GRID = 61
"""Grid points per input of the WL x WR heat map."""
CURVE_GRID = 181
"""Grid points of the theta curves."""

_SET_COLOURS_FEW = ("#2563eb", "#16a34a", "#dc2626", "#9333ea", "#ea580c")
_SET_COLOURS_MANY = ("#1e3a8a", "#2563eb", "#38bdf8", "#4b5563", "#f59e0b", "#ea580c", "#b91c1c")


def rgba(hex_colour: str, alpha: float) -> str:
    """CSS ``rgba()`` of a ``#rrggbb`` colour with opacity ``alpha`` (0-1)."""
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def set_colours(n: int) -> tuple[str, ...]:
    """Colours of ``n`` sets, left to right (a diverging scale for many)."""
    if n <= len(_SET_COLOURS_FEW):
        return _SET_COLOURS_FEW[:n]
    idx = np.linspace(0, len(_SET_COLOURS_MANY) - 1, n).round().astype(int)
    return tuple(_SET_COLOURS_MANY[i] for i in idx)


OUTPUT_COLOURS = {"VL": css_hex(PALETTE.left), "VR": css_hex(PALETTE.right)}
"""Line colours of the outputs: the left and the right role's."""


def membership_data(
    var: Variable, unit: DisplayUnit, marker: float | None = None, samples: int = 161
) -> tuple[np.ndarray, ...]:
    """uPlot data of a variable: x in the shown unit, each set's membership, and a
    vertical line at ``marker`` [SI] (NaN elsewhere; clamped into the universe).

    Breakpoints (a Gaussian's mean) are sampled exactly, with a point just either side,
    so corners and vertical edges are drawn as they are.
    """
    lo, hi = var.universe
    corners = [(mf.peak,) if mf.shape == "gaussian" else mf.points for mf in var.terms.values()]
    pts = np.array([p for c in corners for p in c], dtype=np.float64)
    eps = 1e-9 * (hi - lo)
    xs = np.unique(
        np.clip(np.concatenate([np.linspace(lo, hi, samples), pts, pts - eps, pts + eps]), lo, hi)
    )
    line = np.full(xs.shape[0] + 2, np.nan)
    if marker is not None and math.isfinite(marker):
        m = min(max(float(marker), lo), hi)
        k = int(np.searchsorted(xs, m))
        xs = np.insert(xs, k, [m, m])
        line[k], line[k + 1] = 0.0, 1.0
    else:
        line = np.full(xs.shape[0], np.nan)
    sets = [mf.sample(xs) for mf in var.terms.values()]
    return (xs * unit.scale, *sets, line)


_VIRIDIS = np.array(
    [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ],
    dtype=np.float64,
)


def colormap(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGB uint8 of ``values`` on a viridis-like scale from ``lo`` to ``hi``."""
    t = np.clip((np.asarray(values, dtype=np.float64) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    pos = t * (len(_VIRIDIS) - 1)
    i = np.minimum(pos.astype(int), len(_VIRIDIS) - 2)
    f = (pos - i)[..., None]
    rgb = _VIRIDIS[i] * (1.0 - f) + _VIRIDIS[i + 1] * f
    return rgb.round().astype(np.uint8)


@dataclass(frozen=True)
class Heatmap:
    """A rendered control surface: the RGB image and where its panels are.

    Attributes:
        image: ``(H, W, 3)`` uint8.
        panels: per output, the panel's pixel box ``(left, top, size)``.
        x_range: the horizontal input's universe [SI]; ``y_range`` the vertical one's.
    """

    image: np.ndarray
    panels: dict[str, tuple[int, int, int]]
    x_range: tuple[float, float]
    y_range: tuple[float, float]

    def pixel(self, output: str, x: float, y: float) -> tuple[int, int]:
        """Pixel of input point ``(x, y)`` [SI] in ``output``'s panel (clamped)."""
        left, top, size = self.panels[output]
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        u = min(max((x - x0) / (x1 - x0), 0.0), 1.0)
        v = min(max((y - y0) / (y1 - y0), 0.0), 1.0)
        return (left + round(u * (size - 1)), top + round((1.0 - v) * (size - 1)))

    def with_marker(self, x: float | None, y: float | None) -> np.ndarray:
        """The image with a ring at input point ``(x, y)`` [SI] in every panel."""
        img = self.image
        if x is None or y is None or not (math.isfinite(x) and math.isfinite(y)):
            return img
        img = img.copy()
        h, w, _ = img.shape
        yy, xx = np.mgrid[-9:10, -9:10]
        r = np.hypot(xx, yy)
        for out in self.panels:
            px, py = self.pixel(out, x, y)
            for radius, colour in ((7.5, (255, 255, 255)), (5.5, (17, 24, 39))):
                ring = np.abs(r - radius) < 1.1
                ys, xs = yy[ring] + py, xx[ring] + px
                ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
                img[ys[ok], xs[ok]] = colour
        return img


def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the small bitmap font
        return ImageFont.load_default()


def render_heatmap(
    xs: np.ndarray,
    ys: np.ndarray,
    values: dict[str, np.ndarray],
    z_range: tuple[float, float],
    *,
    names: tuple[str, str],
    x_unit: DisplayUnit,
    y_unit: DisplayUnit,
    z_unit: DisplayUnit,
    step_z: float | None = None,
) -> Heatmap:
    """Draw each output over the (x, y) input plane side by side, with a colour bar.

    Args:
        xs, ys: the grids of the two inputs [SI].
        values: per output an array ``[i, j]`` at ``(xs[i], ys[j])`` [SI]
            (:func:`core.fuzzy.surface`'s layout).
        z_range: the outputs' universe [SI] (the colour scale, fixed so edits compare).
        names: the two inputs' names.
        x_unit, y_unit, z_unit: display units.
        step_z: iso-lines every ``step_z`` [SI] (None: 8 per range).

    Returns:
        The image (about 620 px wide: twice the panel's width, for sharp text).
    """
    from PIL import Image, ImageDraw

    size, left, top, gap, bar_w = 232, 64, 48, 56, 18
    outputs = list(values)
    width = left + len(outputs) * size + (len(outputs) - 1) * gap + 28 + bar_w + 60
    height = top + size + 70
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    zlo, zhi = z_range
    step = step_z if step_z is not None else (zhi - zlo) / 8.0
    pick = (np.arange(size) * len(xs) / size).astype(int)
    pick_y = (np.arange(size) * len(ys) / size).astype(int)
    panels: dict[str, tuple[int, int, int]] = {}
    for k, out in enumerate(outputs):
        z = np.asarray(values[out])[np.ix_(pick, pick_y)]  # [x, y]
        z = z.T[::-1]  # rows: y from top (high) to bottom (low)
        rgb = colormap(z, zlo, zhi)
        band = np.floor((z - zlo) / step)
        edge = np.zeros_like(band, dtype=bool)
        edge[:, 1:] |= band[:, 1:] != band[:, :-1]
        edge[1:, :] |= band[1:, :] != band[:-1, :]
        rgb[edge] = (rgb[edge] * 0.55).astype(np.uint8)  # iso-lines, darker
        x0 = left + k * (size + gap)
        img[top : top + size, x0 : x0 + size] = rgb
        panels[out] = (x0, top, size)
    bx = left + len(outputs) * size + (len(outputs) - 1) * gap + 28
    ramp = np.linspace(zhi, zlo, size)[:, None].repeat(bar_w, axis=1)
    img[top : top + size, bx : bx + bar_w] = colormap(ramp, zlo, zhi)

    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    font, small = _font(28), _font(24)
    ink, grey = (17, 24, 39), (92, 108, 128)
    xname, yname = names
    (xlo, xhi), (ylo, yhi) = (float(xs[0]), float(xs[-1])), (float(ys[0]), float(ys[-1]))
    for out, (x0, y0, s) in panels.items():
        draw.rectangle((x0 - 1, y0 - 1, x0 + s, y0 + s), outline=ink, width=1)
        draw.text((x0 + s / 2, y0 - 8), f"{out} [{z_unit.label}]", fill=ink, font=font, anchor="mb")
        for v in _ticks(xlo, xhi):
            px = x0 + (v - xlo) / (xhi - xlo) * (s - 1)
            draw.line((px, y0 + s, px, y0 + s + 5), fill=ink)
            draw.text((px, y0 + s + 7), _fmt(x_unit.show(v)), fill=grey, font=small, anchor="mt")
        draw.text(
            (x0 + s / 2, y0 + s + 36),
            f"{xname} [{x_unit.label}]",
            fill=ink,
            font=small,
            anchor="mt",
        )
        for v in _ticks(ylo, yhi):
            py = y0 + (1.0 - (v - ylo) / (yhi - ylo)) * (s - 1)
            draw.line((x0 - 6, py, x0 - 1, py), fill=ink)
            draw.text((x0 - 8, py), _fmt(y_unit.show(v)), fill=grey, font=small, anchor="rm")
        draw.text((x0 - 8, y0 - 8), yname, fill=ink, font=small, anchor="rb")
    draw.rectangle((bx - 1, top - 1, bx + bar_w, top + size), outline=ink, width=1)
    for v in _ticks(zlo, zhi):
        py = top + (1.0 - (v - zlo) / (zhi - zlo)) * (size - 1)
        draw.line((bx + bar_w, py, bx + bar_w + 5, py), fill=ink)
        draw.text((bx + bar_w + 7, py), _fmt(z_unit.show(v)), fill=grey, font=small, anchor="lm")
    return Heatmap(np.asarray(pil), panels, (xlo, xhi), (ylo, yhi))


def _ticks(lo: float, hi: float, n: int = 4) -> list[float]:
    """About ``n`` round tick values in [lo, hi]."""
    span = hi - lo
    raw = span / n
    mag = 10.0 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw), default=mag)
    first = math.ceil(lo / step - 1e-9) * step
    out, v = [], first
    while v <= hi + 1e-9 * span:
        out.append(round(v, 12))
        v += step
    return out


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 10 or float(v).is_integer() else f"{v:.1f}"


@dataclass(frozen=True)
class Surface:
    """A controller's outputs over a grid of its inputs (compute), and its drawing.

    Attributes:
        grid: per input, its grid over the universe [SI].
        values: per output, :func:`core.fuzzy.surface` on that grid [SI].
        heatmap: the drawing, for a controller with two inputs (else None).
    """

    grid: dict[str, np.ndarray]
    values: dict[str, np.ndarray]
    heatmap: Heatmap | None = None


def compute_surface(
    ctrl: FuzzyController, *, grid2: int = SURFACE_GRID, grid1: int = CURVE_GRID
) -> Surface:
    """The control surface of ``ctrl``: a heat map over two inputs, curves over one."""
    names = ctrl.inputs
    n = grid2 if len(names) == 2 else grid1
    grid = {v: np.linspace(*ctrl.variable(v).universe, n) for v in names}
    values = surface(ctrl, grid) if len(names) <= 2 else {}
    heatmap = None
    if len(names) == 2:
        outs = list(ctrl.outputs)
        zlo = min(ctrl.variable(o).universe[0] for o in outs)
        zhi = max(ctrl.variable(o).universe[1] for o in outs)
        heatmap = render_heatmap(
            grid[names[0]],
            grid[names[1]],
            values,
            (zlo, zhi),
            names=(names[0], names[1]),
            x_unit=unit_of(names[0]),
            y_unit=unit_of(names[1]),
            z_unit=unit_of(outs[0]),
        )
    return Surface(grid, values, heatmap)


# ---------------------------------------------------------------------- rule viewer


def rules_html(
    name: str,
    spec: ControllerSpec,
    paper: Sequence[RuleSpec],
    trace: FuzzyTrace | None,
    *,
    note: str = "",
    seq: int | None = None,
    fresh: Collection[int] = (),
    probe: bool = False,
) -> str:
    """The rule table with each rule's firing strength as a bar.

    Args:
        name: the controller (``sync`` or ``push``), for the table's data attribute.
        spec: the controller's spec in force (antecedents and consequents).
        paper: the paper's rules (consequents that differ are marked as edited).
        trace: the latest evaluation (inputs, outputs, firing), None before any.
        note: shown after the inputs and outputs (e.g. "preview").
        seq: the :attr:`~console.snapshot.Snapshot.seq` of the snapshot ``trace`` came
            from, as the table's ``data-seq`` (the page's published state: a test
            waits for the table of a snapshot, then checks its firing against it).
        fresh: indices of rules added or changed by adding or removing a set and not
            edited since: marked new (``data-new="1"``) for the operator to review.
        probe: ``trace`` comes from inputs set by hand, not the trial (``data-probe``).
    """
    inputs, outputs = list(spec.inputs), list(spec.outputs)
    firing = trace.firing if trace is not None and len(trace.firing) == len(spec.rules) else None
    top = max(firing) if firing else 0.0
    weighed = any(r.weight != 1.0 for r in spec.rules)
    head = "".join(f"<th>{html.escape(n)}</th>" for n in inputs)
    head += "".join(
        f"<th>{'→ ' if i == 0 else ''}{html.escape(n)}</th>" for i, n in enumerate(outputs)
    )
    rows = []
    for k, rule in enumerate(spec.rules):
        w = firing[k] if firing is not None else 0.0
        cells = "".join(f"<td>{html.escape(rule.when.get(n, '·'))}</td>" for n in inputs)
        for o in outputs:
            label = rule.then.get(o, "?")
            edited = k < len(paper) and paper[k].when == rule.when and paper[k].then.get(o) != label
            style = f' class="ed" title="edited (paper: {paper[k].then.get(o)})"' if edited else ""
            cells += f"<td{style}>{html.escape(label)}</td>"
        if weighed:
            cells += f"<td>{rule.weight:g}</td>"
        hot = " hot" if firing is not None and w > 0 and w == top else ""
        new = k in fresh
        badge = ' <span class="wbnew">new</span>' if new else ""
        mark = ' data-new="1"' if new else ""
        rows.append(
            f'<tr class="wbr{hot}{" new" if new else ""}" data-rule="{k}" '
            f'data-firing="{w:.4f}"{mark}><td>{k + 1}{badge}</td>'
            f'{cells}<td class="wbf"><div class="wbb"><div style="width:{100.0 * w:.1f}%">'
            f"</div></div><span>{w:.2f}</span></td></tr>"
        )
    if trace is not None:
        ins = " · ".join(f"{n} {_shown(n, v)}" for n, v in trace.inputs.items())
        outs = " · ".join(f"{n} {_shown(n, v)}" for n, v in trace.outputs.items())
        io = (
            f'<div class="wbio" data-controller="{html.escape(trace.controller)}">'
            f"{ins} → <b>{outs}</b></div>"
        )
    else:
        io = '<div class="wbio">not evaluated yet</div>'
    extra = f'<div class="wbn">{html.escape(note)}</div>' if note else ""
    seq_attr = "" if seq is None else f' data-seq="{int(seq)}"'
    if probe:
        seq_attr += ' data-probe="1"'
    if spec.and_method != "min":
        extra += f'<div class="wbn">AND = {html.escape(spec.and_method)}</div>'
    weight_head = "<th>weight</th>" if weighed else ""
    return (
        "<style>.wbt{width:100%;border-collapse:collapse;font-size:0.8em}"
        ".wbt th{color:#5c6c80;font-weight:600;text-align:left;padding:0 3px}"
        ".wbt td{padding:0 3px;line-height:1.35}.wbt .ed{color:#c2410c;font-weight:700}"
        ".wbt .hot td{background:#ecfdf5}.wbf{width:44%;white-space:nowrap}"
        ".wbb{display:inline-block;width:70%;height:8px;background:#e5e7eb;border-radius:2px;"
        "vertical-align:middle;margin-right:4px}.wbb div{height:8px;background:#16a34a;"
        "border-radius:2px}.wbio{font-size:0.82em;margin-top:3px}"
        ".wbn{font-size:0.78em;color:#5c6c80}.wbt .new td{background:#fef9c3}"
        ".wbnew{font-size:0.75em;color:#a16207;font-weight:700}</style>"
        f'<table class="wbt" data-controller="{html.escape(name)}"{seq_attr}>'
        f"<tr><th>#</th>{head}{weight_head}<th>firing</th></tr>{''.join(rows)}</table>"
        f"{io}{extra}"
    )


def _shown(variable: str, si: float) -> str:
    u = unit_of(variable)
    v = u.show(si)
    digits = 2 if u.label == "m" else 0 if u.label == "mm/s" else 1
    return f"{v:.{digits}f} {u.label}".strip()


def curve_data(result: Surface, x: float | None) -> tuple[np.ndarray, ...]:
    """uPlot data of a one-input controller's curves, with a vertical line at input
    ``x`` [SI] (clamped into the grid; none for None or NaN).

    Returns:
        The input in its display unit, each output's curve and the line in the
        outputs' display unit (the line spans 0 to the curves' top).
    """
    ((x_name, xs),) = result.grid.items()
    curves = result.values
    unit_x = unit_of(x_name)
    ou = unit_of(next(iter(curves))) if curves else unit_x
    top = max((float(np.max(c)) for c in curves.values()), default=1.0)
    xx, ys = xs, dict(curves)
    line = np.full(xs.shape[0], np.nan)
    if x is not None and math.isfinite(x):
        m = min(max(x, float(xs[0])), float(xs[-1]))
        k = int(np.searchsorted(xs, m))
        xx = np.insert(xs, k, [m, m])
        ys = {o: np.insert(c, k, [np.interp(m, xs, c)] * 2) for o, c in curves.items()}
        line = np.full(xx.shape[0], np.nan)
        line[k], line[k + 1] = 0.0, top
    return (xx * unit_x.scale, *(c * ou.scale for c in ys.values()), line * ou.scale)


def paper_rules(name: str) -> tuple[RuleSpec, ...]:
    """The paper's rules of controller ``name`` (``sync`` or ``push``)."""
    return paper_sync_rules() if name == "sync" else paper_push_rules()


def header_html(t: Tuning) -> str:
    """The tab's header: the preset in force, unsaved changes, defuzzification, revision."""
    dirty = (
        ' <span data-dirty="1" style="color:#c2410c;font-weight:600">+ unsaved changes ●</span>'
        if t.dirty
        else ' · <span data-dirty="0" style="color:#15803d">saved</span>'
    )
    return (
        '<div style="font-size:0.9em;line-height:1.4">'
        f'<div>In force: <b data-preset="{html.escape(t.preset or "")}">'
        f"{html.escape(t.baseline_label)}</b>{dirty}</div>"
        f'<div style="color:#5c6c80">defuzzification: '
        f"{html.escape(DEFUZZ_LABELS[t.fuzzy.defuzz])} · revision {t.revision}</div></div>"
    )


def results_html(s: EvalStatus) -> str:
    """The evaluation's state and, once there is one, its comparison table."""
    c = s.comparison
    state = ""
    if s.running:
        state = f"running: {s.done}/{s.total} trials · {s.wall_s:.0f} s"
    elif s.message:
        state = s.message
    status = f'<div class="wbs" style="color:#5c6c80;font-size:0.82em">{html.escape(state)}</div>'
    if c is None:
        if not state:
            return (
                '<div style="font-size:0.82em;color:#5c6c80">Evaluate runs N seeded random '
                "trials with the tuning in force and with the last saved preset (or the "
                "paper defaults) on the same seeds.</div>"
            )
        return status
    return _comparison_table(c) + status


def _comparison_table(c: Comparison) -> str:
    """This tuning against its baseline on the same seeds: success, time, sync gap."""

    def pct(f: Figures) -> str:
        lo, hi = f.success_ci
        return (
            f"<b>{100 * f.success_rate:.0f}%</b> <small>({f.successes}/{f.trials}; "
            f"{100 * lo:.0f}–{100 * hi:.0f}%)</small>"
        )

    def sec(v: float | None) -> str:
        return "—" if v is None else f"{v:.1f} s"

    def better(a: float | None, b: float | None, *, higher: bool) -> tuple[str, str]:
        if a is None or b is None or a == b or c.same:
            return "", ""
        good = ' style="color:#15803d;font-weight:600"'
        win_a = a > b if higher else a < b
        return (good, "") if win_a else ("", good)

    cur, base = c.current, c.baseline
    s1, s2 = better(cur.success_rate, base.success_rate, higher=True)
    t1, t2 = better(cur.median_time_s, base.median_time_s, higher=False)
    g1, g2 = better(cur.median_sync_gap_s, base.median_sync_gap_s, higher=False)
    last = c.first_seed + cur.trials - 1
    paired = (
        "the tuning in force is the baseline"
        if c.same
        else f"{c.only_current} won only by this tuning, {c.only_baseline} only by the baseline"
    )
    return (
        '<table class="wbe" style="width:100%;font-size:0.82em;border-collapse:collapse">'
        '<tr style="color:#5c6c80"><th></th>'
        f'<th style="text-align:left">{html.escape(c.current_label)}</th>'
        f'<th style="text-align:left">{html.escape(c.baseline_label)}</th></tr>'
        f'<tr data-row="success"><td>success</td><td{s1}>{pct(cur)}</td>'
        f"<td{s2}>{pct(base)}</td></tr>"
        f'<tr data-row="time"><td>median time to goal</td><td{t1}>{sec(cur.median_time_s)}</td>'
        f"<td{t2}>{sec(base.median_time_s)}</td></tr>"
        f'<tr data-row="gap"><td>median sync gap</td><td{g1}>{sec(cur.median_sync_gap_s)}</td>'
        f"<td{g2}>{sec(base.median_sync_gap_s)}</td></tr></table>"
        f'<div style="font-size:0.8em;color:#5c6c80">paired on seeds {c.first_seed}–{last}: '
        f"{paired}</div>"
    )
