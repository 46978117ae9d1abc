"""The scene's legend as the Run tab shows it: HTML text with a colour swatch per mark.

The entries, their colours and their order are the palette's
(:func:`trials.palette.legend_entries`), the same the PNGs of ``boxfish plan`` and
``boxfish trial --plot`` list; this module only draws each swatch in CSS. Every swatch
is a ``<span class="bf-swatch" data-mark=... data-colour=...>``, so a script can check
which colours the page shows.
"""

from __future__ import annotations

import html

from trials.palette import PALETTE, RGB, LegendEntry, Mark, Palette, css_hex, legend_entries

__all__ = ["legend_html", "swatch_html"]

_W = 22
"""Width of a line swatch [px]."""


def swatch_html(mark: Mark, rgb: RGB) -> str:
    """One swatch drawn like the mark (:data:`trials.palette.Mark`)."""
    c = css_hex(rgb)
    edge = css_hex(PALETTE.box_edge)
    box = "display:inline-block;vertical-align:middle;margin-right:3px;"
    styles: dict[str, str] = {
        "body": f"width:{_W}px;height:7px;border-radius:4px;background:{c}",
        "box": f"width:16px;height:11px;background:{c};border:1px solid {edge}",
        "disc": f"width:12px;height:12px;border-radius:50%;background:{c};opacity:0.7",
        "line": f"width:{_W}px;border-top:1.5px solid {c}",
        "thick": f"width:{_W}px;border-top:4px solid {c}",
        "dashed": f"width:{_W}px;border-top:2px dashed {c}",
        "faint": f"width:{_W}px;border-top:1px solid {c}",
        "faded": f"width:{_W}px;border-top:2.5px solid {c}",
        "ring": f"width:9px;height:9px;border-radius:50%;border:3px solid {c}",
        "dot": f"width:8px;height:8px;border-radius:50%;background:{c}",
    }
    return (
        f'<span class="bf-swatch" data-mark="{mark}" data-colour="{c}" '
        f'style="{box}{styles[mark]}"></span>'
    )


def _row(e: LegendEntry) -> str:
    swatches = "".join(swatch_html(e.mark, rgb) for rgb in e.colours)
    note = f' <span style="color:#5c6c80">{html.escape(e.note)}</span>' if e.note else ""
    return (
        f'<div class="bf-legend-row" data-label="{html.escape(e.label)}">'
        f'<span style="display:inline-block;min-width:80px">{swatches}</span>'
        f"<b>{html.escape(e.label)}</b>{note}</div>"
    )


def legend_html(palette: Palette = PALETTE) -> str:
    """The legend of every mark the scene draws, grouped (marks, roles, situation rings)."""
    parts: list[str] = ['<div class="bf-legend" style="font-size:0.85em;line-height:1.5">']
    group = None
    for e in legend_entries(palette):
        if e.group != group:
            group = e.group
            parts.append(
                f'<div style="margin-top:3px;color:#5c6c80;font-weight:600">'
                f"{html.escape(group)}</div>"
            )
        parts.append(_row(e))
    parts.append("</div>")
    return "".join(parts)
