"""The one palette: the colours and marks of the console's scene and of both PNGs.

The console (:mod:`console.scene`, its status, plots and legend), ``boxfish plan --png``
and ``boxfish trial --plot`` (:mod:`trials.plot`) all take their colours from
:data:`PALETTE`, and their legends from :func:`legend_entries`, so a mark looks and is
named the same everywhere. No colour means two things:

- fish 0 yellow, fish 1 orange (the paper's photographs); each fish's comfortable
  circles, planned path and trail in its darker shade, told apart by line (thin, thick,
  faded);
- the Left role navy, the Right role magenta: each side's attacking region and point
  (solid), its forbidden circles (dashed) and its cone of feasible attacking directions
  (faint);
- the goal green;
- the situation rings, one colour per situation, none of them one of the above.

This module is for :mod:`trials` and :mod:`console` alike, so it imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from core.decision import Role, Situation

__all__ = [
    "FAD_REACH_RADII",
    "FORBIDDEN_DASH",
    "PALETTE",
    "RGB",
    "RING_CENTRE_FL",
    "RING_RADIUS_FL",
    "LegendEntry",
    "Mark",
    "Palette",
    "css_hex",
    "legend_entries",
    "mix",
]

RGB = tuple[int, int, int]
"""An sRGB colour, 0-255 per channel."""

RING_RADIUS_FL = 0.55
"""A situation ring's radius, in fish lengths."""
RING_CENTRE_FL = -0.45
"""A situation ring's centre, in fish lengths ahead of the head point (behind it: the
ring goes round the body)."""
FORBIDDEN_DASH = 2
"""Forbidden circles are dashed: every second of their segments is drawn."""
FAD_REACH_RADII = 2.2
"""The cone of feasible attacking directions reaches this many region radii behind
its attacking point."""


def css_hex(rgb: RGB) -> str:
    """``#rrggbb`` of an sRGB 0-255 colour."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def mix(a: RGB, b: RGB, f: float) -> RGB:
    """``f`` of colour ``a`` and ``1 - f`` of colour ``b``."""
    return (
        int(f * a[0] + (1 - f) * b[0]),
        int(f * a[1] + (1 - f) * b[1]),
        int(f * a[2] + (1 - f) * b[2]),
    )


@dataclass(frozen=True)
class Palette:
    """Colours of the scene and the pictures (sRGB 0-255)."""

    water: RGB = (130, 195, 235)
    """Chosen for how it comes out: viser's tone mapping turns it into a light water blue."""
    wall: RGB = (40, 52, 70)
    grid_cell: RGB = (108, 168, 208)
    grid_section: RGB = (84, 144, 190)
    goal: RGB = (22, 140, 72)
    box: RGB = (92, 104, 124)
    box_edge: RGB = (30, 38, 52)
    box_arrow: RGB = (250, 250, 250)
    fish: tuple[RGB, RGB] = ((255, 210, 0), (255, 120, 0))
    """Fish 0 yellow, fish 1 orange, as in the paper's photographs."""
    fish_head: tuple[RGB, RGB] = ((170, 120, 0), (170, 60, 0))
    fish_dark: tuple[RGB, RGB] = ((150, 110, 0), (190, 70, 0))
    """Comfortable circles, paths and trails of each fish."""
    left: RGB = (0, 60, 150)
    """The Left role: its attacking region and point, forbidden circles and cone."""
    right: RGB = (175, 30, 125)
    """The Right role, likewise."""
    situation: tuple[tuple[Situation, RGB], ...] = (
        (Situation.SYN, (0, 150, 170)),
        (Situation.NSYN, (125, 80, 225)),
        (Situation.NFAD, (240, 110, 190)),
        (Situation.FP, (25, 25, 25)),
        (Situation.NFP, (225, 35, 35)),
    )
    """The situation rings: teal, violet, pink, black, red (not the goal's green nor
    a role's or a fish's colour)."""
    trail_fade: float = 0.6
    """A trail is this much of its colour on the water."""
    fad_fade: float = 0.5
    """The cone of feasible attacking directions is this much of its side's colour."""

    def side(self, role: Role) -> RGB:
        return self.left if role is Role.LEFT else self.right

    def of_situation(self, s: Situation) -> RGB:
        return dict(self.situation)[s]

    def situation_hex(self, s: Situation) -> str:
        return css_hex(self.of_situation(s))

    def trail(self, fish: int | None) -> RGB:
        """A trail's colour: fish ``fish``'s, or the box's (None)."""
        base = self.box if fish is None else self.fish_dark[fish]
        return mix(base, self.water, self.trail_fade)

    def fad(self, role: Role) -> RGB:
        return mix(self.side(role), self.water, self.fad_fade)


PALETTE = Palette()

Mark = Literal["body", "box", "disc", "line", "thick", "dashed", "faint", "faded", "ring", "dot"]
"""How a legend swatch is drawn: a fish body, the box, a filled disc (the goal), a thin line
(comfortable circles), a thick line (paths), a dashed line (forbidden circles), a faint
line (feasible directions), a faded line (trails), a ring (situations), a dot (attacking
points)."""


@dataclass(frozen=True, slots=True)
class LegendEntry:
    """One line of a legend: a mark in one or more colours, and what it means."""

    label: str
    colours: tuple[RGB, ...]
    mark: Mark
    note: str = ""
    """A few words more (the console shows them; the PNGs do not)."""
    group: str = ""
    """Entries with the same group are listed together under it."""


def legend_entries(palette: Palette = PALETTE) -> tuple[LegendEntry, ...]:
    """Every mark the scene and the pictures draw, in the order a legend lists them."""
    p = palette
    fish = (p.fish[0], p.fish[1])
    dark = (p.fish_dark[0], p.fish_dark[1])
    sides = (p.left, p.right)
    notes = {
        Situation.SYN: "in its region, pushing with the other",
        Situation.NSYN: "in its region, waiting for the other",
        Situation.NFAD: "in its region, facing the wrong way",
        Situation.FP: "on its way, a free path",
        Situation.NFP: "on its way, no free path",
    }
    rings = tuple(
        LegendEntry(s.value, (p.of_situation(s),), "ring", notes[s], group="Situation rings")
        for s, _rgb in p.situation
    )
    return (
        LegendEntry("Fish 0 / fish 1", fish, "body", "yellow, orange", group="Marks"),
        LegendEntry("Box", (p.box,), "box", "its arrow: the way it is pushed", group="Marks"),
        LegendEntry("Goal", (p.goal,), "disc", "where the box is to go", group="Marks"),
        LegendEntry(
            "Comfortable circles", dark, "line", "each fish's turning circles", group="Marks"
        ),
        LegendEntry("Planned paths", dark, "thick", "each fish's path", group="Marks"),
        LegendEntry(
            "Trails",
            (p.trail(0), p.trail(1), p.trail(None)),
            "faded",
            "fish 0, fish 1, box",
            group="Marks",
        ),
        LegendEntry("Attacking regions", sides, "line", "Left navy, Right magenta", group="Roles"),
        LegendEntry("Attacking points", sides, "dot", "on the box's rear face", group="Roles"),
        LegendEntry("Forbidden circles", sides, "dashed", "no approach inside", group="Roles"),
        LegendEntry(
            "Feasible directions",
            (p.fad(Role.LEFT), p.fad(Role.RIGHT)),
            "faint",
            "the cone a fish may attack from",
            group="Roles",
        ),
        *rings,
    )
