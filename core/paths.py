"""Semi-feasible and feasible paths (Section III-C-1, Fig. 7).

A semi-feasible path takes a fish from its pose to an attacking point, arriving with
the box heading: an arc of one of the fish's comfortable circles, the directed common
tangent, and an arc of one of the point's forbidden circles — four combinations
(LSL, LSR, RSL, RSR). A feasible path is a semi-feasible path that is free: it keeps
clear of the box (grown by the fish's half width), of the other fish (a capsule from
its head to its tail) and of the tank walls (with a margin).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from core.config import Config
from core.decision import AttackSide, Role
from core.geometry import (
    LEFT,
    RIGHT,
    Arc,
    Line,
    Path,
    Pose,
    Segment,
    Turn,
    ccw_sweep,
    comfortable_circle,
    comfortable_circles,
    point_segment_distance,
    segment_bounds,
    segment_distance,
    segment_within,
    wrap_angle,
)
from core.regions import box_corners, in_box

__all__ = [
    "Word",
    "word_lengths",
    "build_path",
    "Obstacles",
    "Plan",
    "semi_feasible_paths",
    "arrival_targets",
    "shortest_length",
    "turned_words",
    "clearance",
    "is_free",
    "plan_path",
    "obstacles_for",
    "truncate",
    "nearest_obstacle",
    "via_path",
    "via_poses",
]

_KINDS: tuple[tuple[Turn, Turn, str], ...] = (
    (LEFT, LEFT, "LSL"),
    (LEFT, RIGHT, "LSR"),
    (RIGHT, LEFT, "RSL"),
    (RIGHT, RIGHT, "RSR"),
)


@dataclass(frozen=True, slots=True)
class Word:
    """One semi-feasible path, described by numbers: its length and how to build it.

    ``t1``/``t2`` are the turns of the fish's circle and of the forbidden circle,
    ``tangent_heading`` the direction of the tangent, ``sweep1``/``sweep2`` the arcs'
    angles [rad] and ``tangent_length`` the straight part [m].
    """

    length: float
    t1: Turn
    t2: Turn
    kind: str
    tangent_heading: float
    tangent_length: float
    sweep1: float
    sweep2: float


def word_lengths(fish: Pose, side: AttackSide, radius: float) -> list[Word]:
    """The semi-feasible paths that exist, as :class:`Word`, shortest first.

    For a word (first turn t1, second turn t2) the tangent heading is
    ``atan2(D) - atan2(delta, L)`` (see :func:`core.geometry.tangent`); the arcs sweep
    from the fish heading to it and from it to the box heading, in each circle's
    direction. The same numbers as :func:`core.geometry.csc_path` (a test keeps them
    equal) without building any path.
    """
    h = fish.heading
    ch, sh = math.cos(h), math.sin(h)
    h_end = side.point.heading
    out: list[Word] = []
    for t1, t2, kind in _KINDS:
        c1x = fish.x - t1 * radius * sh
        c1y = fish.y + t1 * radius * ch
        circ = side.forbidden[0] if t2 == LEFT else side.forbidden[1]
        dx, dy = circ.cx - c1x, circ.cy - c1y
        d2 = dx * dx + dy * dy
        delta = t2 * circ.radius - t1 * radius
        if d2 < 1e-18:
            if t1 != t2 or abs(circ.radius - radius) > 1e-9:
                continue
            sweep = ccw_sweep(h, h_end) if t1 > 0 else ccw_sweep(h_end, h)
            out.append(Word(radius * sweep, t1, t2, kind, h_end, 0.0, sweep, 0.0))
            continue
        l2 = d2 - delta * delta
        if l2 < -1e-12:
            continue
        length = math.sqrt(l2) if l2 > 0.0 else 0.0
        th = math.atan2(dy, dx) - math.atan2(delta, length)
        s1 = ccw_sweep(h, th) if t1 > 0 else ccw_sweep(th, h)
        s2 = ccw_sweep(th, h_end) if t2 > 0 else ccw_sweep(h_end, th)
        total = radius * s1 + length + circ.radius * s2
        out.append(Word(total, t1, t2, kind, th, length, s1, s2))
    out.sort(key=lambda w: w.length)
    return out


def build_path(fish: Pose, side: AttackSide, radius: float, word: Word) -> Path:
    """The path of one word: arc on the fish's circle, tangent, arc on the forbidden circle.

    Polar angle on a circle = travel heading - turn * pi/2, so no angle is recomputed.
    """
    first = comfortable_circle(fish, radius, word.t1)
    second = side.forbidden[0] if word.t2 == LEFT else side.forbidden[1]
    half = math.pi / 2.0
    segs: list[Segment] = []
    if word.sweep1 * radius > 1e-12:
        segs.append(Arc(first, fish.heading - word.t1 * half, word.sweep1))
    if word.tangent_length > 1e-12:
        a1 = word.tangent_heading - word.t1 * half
        a2 = word.tangent_heading - word.t2 * half
        segs.append(Line(first.point(a1), second.point(a2)))
    if word.sweep2 * second.radius > 1e-12:
        segs.append(Arc(second, word.tangent_heading - word.t2 * half, word.sweep2))
    return Path(tuple(segs), fish, side.point, word.kind)


def _turned(side: AttackSide, delta: float, radius: float) -> AttackSide:
    """``side`` with its point's heading turned by ``delta`` [rad] and the forbidden
    circles through the point tangent to that heading."""
    p = Pose(side.point.x, side.point.y, side.point.heading + delta)
    return AttackSide(side.role, p, side.region_radius, comfortable_circles(p, radius))


def arrival_targets(side: AttackSide, radius: float, slack: float) -> tuple[AttackSide, ...]:
    """The point with the box heading and, with ``cca.arrival_slack_deg`` (``slack``
    [rad] > 0), with the headings that far to either side: the decision tree takes a
    fish at its point with any feasible heading, so a path may end with one."""
    if slack <= 0.0:
        return (side,)
    return (side, _turned(side, slack, radius), _turned(side, -slack, radius))


def turned_words(
    fish: Pose, side: AttackSide, radius: float, slack: float, price: float, shortest: float
) -> list[tuple[Word, AttackSide]]:
    """The semi-feasible paths to the turned :func:`arrival_targets` that are shorter by
    more than ``price`` [m] than ``shortest``, the shortest one to ``side`` itself: an
    arrival off the box heading only where it saves a loop."""
    worth = shortest - price
    if worth <= fish.distance_to(side.point.x, side.point.y):
        return []  # no path is shorter than the straight line: nothing to build
    return [
        (w, t)
        for t in arrival_targets(side, radius, slack)[1:]
        for w in word_lengths(fish, t, radius)
        if w.length < worth
    ]


def shortest_length(
    fish: Pose, side: AttackSide, radius: float, slack: float = 0.0, price: float = 0.0
) -> float:
    """The length of the shortest path :func:`plan_path` may plan to ``side`` (numbers
    only: a lower bound of every planned path) [m]."""
    words = word_lengths(fish, side, radius)
    if not words:
        return math.inf
    best = words[0].length
    if slack > 0.0:
        best = min(
            [best] + [w.length for w, _ in turned_words(fish, side, radius, slack, price, best)]
        )
    return best


def semi_feasible_paths(fish: Pose, side: AttackSide, radius: float) -> list[Path]:
    """All semi-feasible paths from ``fish`` to ``side.point``, shortest first.

    Args:
        fish: the fish's head pose.
        side: the target attacking point with its forbidden circles (left, right).
        radius: comfortable radius of the fish's own circles [m].
    """
    return [build_path(fish, side, radius, w) for w in word_lengths(fish, side, radius)]


@dataclass(frozen=True, slots=True)
class Obstacles:
    """What a path must keep clear of, already grown by the needed clearances.

    Attributes:
        box_corners: corners of the box grown by the fish's half width + margin.
        box: the box pose (for the inside test) and ``box_inflate`` its growth [m].
        capsules: other fish as (head, tail, radius) [m].
        bounds: (xmin, ymin, xmax, ymax) the path must stay within [m].
        trim_end: the last metres of a path (inside the attacking region) are not
            tested against the box: the path ends on its rear face by definition.
    """

    box: Pose
    box_length: float
    box_width: float
    box_inflate: float
    box_corners: tuple[tuple[float, float], ...]
    capsules: tuple[tuple[tuple[float, float], tuple[float, float], float], ...]
    bounds: tuple[float, float, float, float]
    trim_end: float
    box_bounds: tuple[float, float, float, float]
    """Axis-aligned bounds of the grown box [m]."""
    first_bounds: tuple[float, float, float, float] | None = None
    """Bounds of a path's first segment (the turn on the fish's own circle): the tank
    less the fish's half width, without the margin, so a fish close to a wall may turn
    away from it along a circle that grazes the margin [m]. None = ``bounds``."""


def obstacles_for(fish: Pose, others: Sequence[Pose], box: Pose, config: Config) -> Obstacles:
    """The obstacles for ``fish``: the box, the other fish, the walls."""
    margin = config.cca.obstacle_margin_m
    half_w = config.fish.width_m / 2.0
    inflate = half_w + margin
    caps = []
    for o in others:
        tail = (
            o.x - config.fish.length_m * math.cos(o.heading),
            o.y - config.fish.length_m * math.sin(o.heading),
        )
        caps.append(((o.x, o.y), tail, config.fish.width_m + config.cca.fish_clearance_m))
    wm = config.tank.wall_margin_m
    t = config.tank
    # a fish already closer to a wall than the margin may still leave it
    bounds = (
        min(wm, fish.x),
        min(wm, fish.y),
        max(t.length_m - wm, fish.x),
        max(t.width_m - wm, fish.y),
    )
    first_bounds = (
        min(half_w, fish.x),
        min(half_w, fish.y),
        max(t.length_m - half_w, fish.x),
        max(t.width_m - half_w, fish.y),
    )
    corners = tuple(box_corners(box, config, inflate))
    xs = [c[0] for c in corners]
    ys = [c[1] for c in corners]
    return Obstacles(
        box=box,
        box_length=config.box.length_m,
        box_width=config.box.width_m,
        box_inflate=inflate,
        box_corners=corners,
        capsules=tuple(caps),
        bounds=bounds,
        trim_end=config.attack_region_radius,
        box_bounds=(min(xs), min(ys), max(xs), max(ys)),
        first_bounds=first_bounds,
    )


def truncate(path: Path, s_end: float) -> list[Segment]:
    """The segments of ``path`` up to arc length ``s_end`` [m]."""
    out: list[Segment] = []
    remaining = s_end
    for seg in path.segments:
        if remaining <= 1e-12:
            break
        if seg.length <= remaining:
            out.append(seg)
            remaining -= seg.length
            continue
        if isinstance(seg, Arc):
            out.append(Arc(seg.circle, seg.start_angle, remaining / seg.circle.radius))
        else:
            end = seg.pose_at(remaining)
            out.append(Line(seg.start, end.xy))
        break
    return out


def _hits_box(
    segs: Sequence[Segment], bounds: Sequence[tuple[float, float, float, float]], obs: Obstacles
) -> bool:
    cs = obs.box_corners
    bx0, by0, bx1, by1 = obs.box_bounds
    hl = obs.box_length / 2 + obs.box_inflate
    hw = obs.box_width / 2 + obs.box_inflate
    edges = None
    for seg, (x0, y0, x1, y1) in zip(segs, bounds):
        if x1 < bx0 or x0 > bx1 or y1 < by0 or y0 > by1:
            continue
        u, v = obs.box.to_local(*seg.start)
        if abs(u) <= hl and abs(v) <= hw:
            return True
        if edges is None:
            edges = _edge_boxes(cs)
        for a, b, ex0, ey0, ex1, ey1 in edges:
            if x1 < ex0 or x0 > ex1 or y1 < ey0 or y0 > ey1:
                continue
            if segment_within(seg, a, b, 0.0):
                return True
    return False


def _edge_boxes(
    corners: Sequence[tuple[float, float]],
) -> list[tuple[tuple[float, float], tuple[float, float], float, float, float, float]]:
    """Each edge of a polygon as ``(a, b, xmin, ymin, xmax, ymax)``: its ends and its
    bounding box grown by 1e-9 m (far above the rounding of an arc's bounds), so a
    segment whose bounds miss that box cannot touch the edge."""
    out = []
    for a, b in zip(corners, (*corners[1:], corners[0])):
        (ax, ay), (bx, by) = a, b
        lo_x, lo_y, hi_x, hi_y = min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)
        out.append((a, b, lo_x - 1e-9, lo_y - 1e-9, hi_x + 1e-9, hi_y + 1e-9))
    return out


def _loose_bounds(seg: Segment) -> tuple[float, float, float, float]:
    """A bounding box of a segment: exact for a line, the whole circle's for an arc."""
    if isinstance(seg, Line):
        (x0, y0), (x1, y1) = seg.start, seg.end
        return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    c = seg.circle
    r = c.radius
    return (c.cx - r, c.cy - r, c.cx + r, c.cy + r)


def clearance(path: Path, obs: Obstacles) -> tuple[bool, bool]:
    """``(clear, free)``: whether ``path`` keeps clear of the walls and the box, and
    whether it is also clear of the other fish (the paper's free path)."""
    segs = path.segments
    # a whole circle's box is a cheap, conservative bound of its arc; the exact arc
    # bounds are computed only where the cheap one is not enough
    for n, seg in enumerate(segs):
        if n == 0 and obs.first_bounds is not None:
            xmin, ymin, xmax, ymax = obs.first_bounds
        else:
            xmin, ymin, xmax, ymax = obs.bounds
        x0, y0, x1, y1 = _loose_bounds(seg)
        if x0 < xmin or y0 < ymin or x1 > xmax or y1 > ymax:
            x0, y0, x1, y1 = segment_bounds(seg)
            if x0 < xmin or y0 < ymin or x1 > xmax or y1 > ymax:
                return False, False
    # exact bounds reject most segments far from the box or the other fish cheaply
    bounds = [segment_bounds(seg) for seg in segs]
    trimmed = truncate(path, path.length - obs.trim_end)
    # truncation keeps whole segments as they are: reuse their bounds
    trimmed_bounds = [
        bounds[i] if seg is segs[i] else segment_bounds(seg) for i, seg in enumerate(trimmed)
    ]
    if _hits_box(trimmed, trimmed_bounds, obs):
        return False, False
    for head, tail, radius in obs.capsules:
        cx0 = min(head[0], tail[0]) - radius
        cx1 = max(head[0], tail[0]) + radius
        cy0 = min(head[1], tail[1]) - radius
        cy1 = max(head[1], tail[1]) + radius
        for seg, (x0, y0, x1, y1) in zip(segs, bounds):
            if x1 < cx0 or x0 > cx1 or y1 < cy0 or y0 > cy1:
                continue  # bounding boxes apart: cannot be within ``radius``
            if segment_distance(seg, head, tail) < radius:
                return True, False
    return True, True


def is_free(path: Path, obs: Obstacles, *, other_fish: bool = True) -> bool:
    """Whether ``path`` keeps clear of every obstacle in ``obs``.

    With ``other_fish=False`` only the static obstacles count (walls and box).
    """
    clear, free = clearance(path, obs)
    return free if other_fish else clear


@dataclass(frozen=True, slots=True)
class Plan:
    """The CCA plan from one fish to one attacking point.

    ``feasible`` is the shortest free path (None if none is free); ``semi`` the
    shortest semi-feasible path; ``clear`` the shortest semi-feasible path that keeps
    clear of the walls and the box, obstructed only by the other fish (None if every
    one meets a wall or the box); ``path`` what the fish follows: feasible, else
    (with ``prefer_clear``) clear, else semi. The paper's B_NFP follows "the shortest
    semi-feasible path"; with ``cca.prefer_clear_path`` a path blocked only by the other
    fish (which moves) is followed before one through a wall or the box.
    """

    fish: Pose
    side: AttackSide
    radius: float
    words: tuple[Word, ...]
    feasible: Path | None
    semi: Path | None
    clear: Path | None = None
    prefer_clear: bool = True

    @property
    def paths(self) -> tuple[Path, ...]:
        """Every semi-feasible path, shortest first (built on demand)."""
        return tuple(build_path(self.fish, self.side, self.radius, w) for w in self.words)

    @property
    def path(self) -> Path | None:
        if self.feasible is not None:
            return self.feasible
        if self.prefer_clear and self.clear is not None:
            return self.clear
        return self.semi

    @property
    def obstructed(self) -> bool:
        """N_obj of eq. (3): the planned path meets an obstacle."""
        return self.feasible is None

    @property
    def length(self) -> float:
        p = self.path
        return p.length if p is not None else math.inf


def plan_path(
    fish: Pose,
    side: AttackSide,
    obs: Obstacles,
    radius: float,
    vias: Sequence[Pose] = (),
    *,
    prefer_clear: bool = True,
    slack: float = 0.0,
    slack_price: float = 0.0,
) -> Plan:
    """Shortest feasible and shortest semi-feasible path from ``fish`` to ``side``.

    Paths are built and tested for freedom shortest first, so usually only one is.
    When every one meets the box or a wall and ``vias`` are given, the shortest free
    chain of two semi-feasible paths through one of the via poses (see
    :func:`via_path`) is the feasible path. ``prefer_clear``: see :class:`Plan`.
    ``slack`` [rad]: paths may also end with the point's heading turned that far either
    way (:func:`arrival_targets`) where one is shorter by more than ``slack_price`` [m]
    (eq. (3)'s C: it saves a loop, not a few centimetres) than the shortest path that
    ends along it; such a path is then tested in its place in the order, its length +
    the price.
    """
    words = word_lengths(fish, side, radius)
    cands = [(w, side) for w in words]
    if slack > 0.0 and words:
        extra = turned_words(fish, side, radius, slack, slack_price, words[0].length)
        if extra:
            cands += extra
            cands.sort(key=lambda wt: wt[0].length + (0.0 if wt[1] is side else slack_price))
    semi: Path | None = None
    feasible: Path | None = None
    clear: Path | None = None
    for i, (word, target) in enumerate(cands):
        p = build_path(fish, target, radius, word)
        if i == 0:
            semi = p
        c_ok, f_ok = clearance(p, obs)
        if c_ok and clear is None:
            clear = p
        if f_ok:
            feasible = p
            break
    if clear is None and vias:
        # every direct path meets the box or a wall (not just the other fish, which
        # moves on): go round
        feasible = via_path(fish, side, obs, radius, vias)
    return Plan(fish, side, radius, tuple(words), feasible, semi, clear, prefer_clear)


def _as_target(pose: Pose, radius: float) -> AttackSide:
    """A pose as the target of a semi-feasible path (its two circles)."""
    return AttackSide(
        role=Role.LEFT, point=pose, region_radius=0.0, forbidden=comfortable_circles(pose, radius)
    )


def via_path(
    fish: Pose, side: AttackSide, obs: Obstacles, radius: float, vias: Sequence[Pose]
) -> Path | None:
    """The shortest free chain fish -> via -> attacking point of two semi-feasible paths.

    Where the box (or a wall, or the other fish) stands in the way of every direct
    path, the fish goes round it: first to a via pose beside the box, then on to the
    point. Candidates are ordered by their exact lengths (numbers only) and built
    and tested shortest first; each leg is built and tested once.
    """
    first_obs = dataclasses.replace(obs, trim_end=0.0)
    # the second leg starts at the via, not at the fish: no wall allowance there
    second_obs = dataclasses.replace(obs, first_bounds=None)
    combos: list[tuple[float, int, Word, Word]] = []
    for k, via in enumerate(vias):
        w2s = word_lengths(via, side, radius)
        if not w2s:
            continue
        for w1 in word_lengths(fish, _as_target(via, radius), radius):
            for w2 in w2s:
                combos.append((w1.length + w2.length, k, w1, w2))
    combos.sort(key=lambda c: c[0])
    legs: dict[tuple[int, int, str], Path | None] = {}

    def leg(n: int, k: int, word: Word) -> Path | None:
        key = (n, k, word.kind)
        if key not in legs:
            via = vias[k]
            if n == 1:
                p = build_path(fish, _as_target(via, radius), radius, word)
                free = clearance(p, first_obs)[1]
            else:
                p = build_path(via, side, radius, word)
                free = clearance(p, second_obs)[1]
            legs[key] = p if free else None
        return legs[key]

    for _total, k, w1, w2 in combos[:_VIA_TRIES]:
        p2 = leg(2, k, w2)
        if p2 is None:
            continue
        p1 = leg(1, k, w1)
        if p1 is None:
            continue
        return Path(p1.segments + p2.segments, fish, side.point, f"{w1.kind}+{w2.kind}")
    return None


_VIA_TRIES = 48
"""At most this many via chains are tested per plan (shortest first)."""


def via_poses(box: Pose, config: Config) -> tuple[Pose, ...]:
    """Via poses on a ring round the box: every 45 deg at the box's half-diagonal plus
    a comfortable radius from its centre, heading round the box either way, kept
    inside the tank's margins."""
    rc = config.comfortable_radius
    r = 0.5 * math.hypot(config.box.length_m, config.box.width_m) + rc
    t = config.tank
    m = t.wall_margin_m + rc
    out: list[Pose] = []
    for j in range(8):
        a = box.heading + j * math.pi / 4.0
        x, y = box.x + r * math.cos(a), box.y + r * math.sin(a)
        if not (m <= x <= t.length_m - m and m <= y <= t.width_m - m):
            continue
        out.append(Pose(x, y, wrap_angle(a + math.pi / 2.0)))
        out.append(Pose(x, y, wrap_angle(a - math.pi / 2.0)))
    return tuple(out)


def nearest_obstacle(
    fish: Pose, obs: Obstacles, config: Config
) -> tuple[float, tuple[float, float]]:
    """Distance [m] from the fish's head to the nearest obstacle surface, and that
    surface point. Walls count (the tank edge itself, not the margin)."""
    best = math.inf
    best_pt = (fish.x, fish.y)
    # box (its real outline)
    if in_box(fish.x, fish.y, obs.box, config):
        return 0.0, obs.box.xy
    cs = box_corners(obs.box, config)
    for i in range(4):
        a, b = cs[i], cs[(i + 1) % 4]
        d = point_segment_distance(fish.x, fish.y, a[0], a[1], b[0], b[1])
        if d < best:
            best = d
            best_pt = _closest_on_segment(fish.x, fish.y, a, b)
    for head, tail, _r in obs.capsules:
        d = point_segment_distance(fish.x, fish.y, head[0], head[1], tail[0], tail[1])
        d -= config.fish.width_m / 2
        if d < best:
            best = d
            best_pt = _closest_on_segment(fish.x, fish.y, head, tail)
    t = config.tank
    for d, pt in (
        (fish.x, (0.0, fish.y)),
        (t.length_m - fish.x, (t.length_m, fish.y)),
        (fish.y, (fish.x, 0.0)),
        (t.width_m - fish.y, (fish.x, t.width_m)),
    ):
        if d < best:
            best, best_pt = d, pt
    return max(best, 0.0), best_pt


def _closest_on_segment(
    px: float, py: float, a: tuple[float, float], b: tuple[float, float]
) -> tuple[float, float]:
    vx, vy = b[0] - a[0], b[1] - a[1]
    l2 = vx * vx + vy * vy
    if l2 < 1e-18:
        return a
    t = max(0.0, min(1.0, ((px - a[0]) * vx + (py - a[1]) * vy) / l2))
    return (a[0] + t * vx, a[1] + t * vy)
