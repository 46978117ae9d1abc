"""The console's 3D scene: node names, the top-view camera, and drawing a snapshot.

The scene uses the tank frame on z = 0 (metres, +x along the tank, +y across it).
Node names are part of the console's interface (tests and scripts look them up), so
they are all defined here:

=========================  ==========================================================
``/tank``                  water, walls and grid (``/tank/water``, ``/tank/walls``,
                           ``/tank/grid``)
``/goal``                  the goal: a disc of the goal radius (draggable), with
                           ``/goal/radius`` (ring) and ``/goal/marker`` (centre)
``/box``                   the box (draggable in the simulator while paused), with
                           ``/box/outline`` and ``/box/heading`` (arrow)
``/fish/0``, ``/fish/1``   each fish's body (node origin = head point), with
                           ``/fish/i/head`` and ``/fish/i/situation`` (ring coloured
                           by situation)
``/cca/left/point``        attacking point; ``/cca/left/region`` its semicircular
                           region; ``/cca/left/forbidden`` its two forbidden circles;
                           ``/cca/left/fad`` the cone of feasible attacking directions
                           (likewise ``/cca/right/...``)
``/cca/fish0/comfortable`` the fish's two comfortable circles; ``/cca/fish0/path``
                           its planned path (likewise ``fish1``)
``/labels/fish0``          viser label: ``"Fish 0 · Left · FP"``; ``/labels/box``
``/trails/fish0``          trails of the fish and ``/trails/box``
``/shown``                 an invisible label that says which snapshot the scene
                           shows (:func:`shown_text`); see below
=========================  ==========================================================

Everything drawn comes from the :class:`~console.snapshot.Snapshot` (the decision,
the poses, the trails); this module only samples circles and arcs into line
segments. :meth:`TankScene.draw` updates the existing node handles in place inside
``server.atomic()`` (so drag bindings survive and a frame costs well under 1 ms).

``/shown`` is the scene's published state for scripts and tests: the last thing
:meth:`TankScene.draw` sends for a snapshot, inside the same ``server.atomic()``, is
this label's text, a JSON object ``{"seq": ..., "ticks": ..., "time_s": ...,
"state": ...}`` of the snapshot drawn. viser delivers a server's scene messages in
the order they were queued and a page applies them in that order (the poses in the
same frame as the props), so a page whose ``/shown`` text (read as
``window.__viserSceneTree.getState()['/shown'].message.props.text``) has ``seq`` N
already holds every node as drawn from snapshot N or later: wait for that instead of
for time. ``seq`` is :attr:`Snapshot.seq <console.snapshot.Snapshot.seq>` of the
session until a replay is first shown, then the console's own count
(:meth:`console.replay_view.ReplayControls.shown`). The label is never visible; nothing
changes for an operator.

Colours come from the one palette, :data:`trials.palette.PALETTE` (the PNGs of
``boxfish plan`` and ``boxfish trial --plot`` use it too), and so does the legend.

Layers are per browser: hiding a layer for one client adds an invisible
client-scoped frame under each of the layer's node names, which shadows the shared
node for that client only (viser's scope rule).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import viser
from viser import _messages as _viser_messages

from console.snapshot import Snapshot
from core.config import Config
from core.decision import AttackSide, Decision, FishDecision, Role, Situation
from core.geometry import Circle, Path, Pose
from trials.palette import (
    FAD_REACH_RADII,
    FORBIDDEN_DASH,
    PALETTE,
    RGB,
    RING_CENTRE_FL,
    RING_RADIUS_FL,
    Palette,
)
from trials.sampling import circle_points, unit_circle
from trials.sampling import sample_path as _sample_path

__all__ = [
    "BOX",
    "BOX_HEADING",
    "BOX_OUTLINE",
    "CCA",
    "FISH",
    "FISH_HEAD",
    "FISH_SITUATION",
    "GOAL",
    "GOAL_MARKER",
    "GOAL_RADIUS",
    "LABEL_BOX",
    "LABELS",
    "LAYERS",
    "LAYER_DEFAULTS_OPERATOR",
    "LAYER_DEFAULTS_VISITOR",
    "Palette",
    "PALETTE",
    "TANK",
    "TANK_GRID",
    "TANK_WALLS",
    "TANK_WATER",
    "TRAIL_BOX",
    "TRAILS",
    "SHOWN",
    "TankScene",
    "comfortable_node",
    "label_text",
    "path_node",
    "shown_text",
    "side_node",
    "top_view",
]

# ------------------------------------------------------------------------ node names

TANK = "/tank"
TANK_WATER = "/tank/water"
TANK_WALLS = "/tank/walls"
TANK_GRID = "/tank/grid"
GOAL = "/goal"
GOAL_RADIUS = "/goal/radius"
GOAL_MARKER = "/goal/marker"
BOX = "/box"
BOX_OUTLINE = "/box/outline"
BOX_HEADING = "/box/heading"
FISH = ("/fish/0", "/fish/1")
FISH_HEAD = ("/fish/0/head", "/fish/1/head")
FISH_SITUATION = ("/fish/0/situation", "/fish/1/situation")
CCA = "/cca"
LABELS = ("/labels/fish0", "/labels/fish1")
LABEL_BOX = "/labels/box"
TRAILS = ("/trails/fish0", "/trails/fish1")
TRAIL_BOX = "/trails/box"
SHOWN = "/shown"

_SIDE = {Role.LEFT: "left", Role.RIGHT: "right"}


def side_node(role: Role, part: str) -> str:
    """Node of an attacking side: ``part`` is point, region, forbidden or fad."""
    return f"{CCA}/{_SIDE[role]}/{part}"


def comfortable_node(fish: int) -> str:
    return f"{CCA}/fish{fish}/comfortable"


def path_node(fish: int) -> str:
    return f"{CCA}/fish{fish}/path"


LAYERS: dict[str, tuple[str, ...]] = {
    "regions": tuple(
        side_node(r, p) for r in (Role.LEFT, Role.RIGHT) for p in ("point", "region", "fad")
    ),
    "circles": (
        side_node(Role.LEFT, "forbidden"),
        side_node(Role.RIGHT, "forbidden"),
        comfortable_node(0),
        comfortable_node(1),
    ),
    "paths": (path_node(0), path_node(1)),
    "trails": (TRAILS[0], TRAILS[1], TRAIL_BOX),
    "labels": (LABELS[0], LABELS[1], LABEL_BOX, FISH_SITUATION[0], FISH_SITUATION[1]),
}
"""Layer name -> the nodes it shows (toggled per browser)."""

LAYER_DEFAULTS_OPERATOR: dict[str, bool] = {k: True for k in LAYERS}
LAYER_DEFAULTS_VISITOR: dict[str, bool] = {k: True for k in LAYERS}
"""A visitor comes to see the method: the circles, regions and paths are shown (with the
legend, :mod:`console.legend`) unless that browser hides them."""


_POSE_MESSAGES: dict[str, Any] = {
    "position": getattr(_viser_messages, "SetPositionMessage", None),
    "wxyz": getattr(_viser_messages, "SetOrientationMessage", None),
}

# z of each kind of thing above the water [m]: drawn bottom to top.
_Z_GRID = 0.002
_Z_TRAIL = 0.006
_Z_REGION = 0.010
_Z_CIRCLE = 0.012
_Z_PATH = 0.016
_Z_BOX = 0.020
_Z_FISH = 0.040
_Z_LABEL = 0.08

_CIRCLE_SEGS = 72
_PATH_SEGS = 160
_TRAIL_STRIDE = 2
"""Trails keep every second control-tick sample."""
_POSE_TOL_M = 0.001
"""Moves of a body smaller than this are not sent [m] (about half a pixel on a big screen)."""
_YAW_TOL = 0.004
"""Quaternion components closer than this are not sent (about 0.5 deg: a fish tail moves
2.6 mm)."""
_LEVEL_TOL = math.radians(0.25)
"""A locked top view is levelled again once the camera tilts more than this [rad]."""
_LABEL_OFFSET_M = 0.12
"""A fish's label is this far to the side of its body [m]."""
_LABEL_TOL_M = 0.008
"""Labels follow their fish to within this [m] (about a pixel at 800 px)."""
_UNIT = unit_circle(_CIRCLE_SEGS)


# ---------------------------------------------------------------------------- helpers


def write_pose(handle: Any, prop: str, value: tuple[float, ...]) -> None:
    """Set a node's ``position`` or ``wxyz``, sending what viser's setter would send.

    viser's pose setters run ``np.allclose`` on every call (about 70 us of their
    80 us here); the console sends up to ten poses a frame and already skips
    unchanged ones, so it writes the pose and queues the same message itself. Falls
    back to the public setter if viser's internals are not as expected (viser is
    pinned; ``tests/console/test_scene.py`` checks that both paths agree).
    """
    impl = getattr(handle, "_impl", None)
    current = getattr(impl, prop, None)
    queue = getattr(getattr(impl, "api", None), "_queue_scene_message", None)
    message = _POSE_MESSAGES.get(prop)
    if impl is None or current is None or queue is None or message is None:
        setattr(handle, prop, value)
        return
    current[:] = value
    queue(message(impl.name, tuple(float(v) for v in value)))


def _yaw(heading: float) -> tuple[float, float, float, float]:
    """Quaternion (wxyz) of a rotation by ``heading`` [rad] about +z."""
    return (math.cos(heading / 2.0), 0.0, 0.0, math.sin(heading / 2.0))


def _polyline_segments(xy: np.ndarray, z: float) -> np.ndarray:
    """``(N, 2)`` points -> ``(N-1, 2, 3)`` line segments at height ``z``."""
    p = np.empty((xy.shape[0], 3), dtype=np.float32)
    p[:, :2] = xy
    p[:, 2] = z
    return np.stack([p[:-1], p[1:]], axis=1)


def _grid_segments(
    length: float, width: float, *, cell: float, section: float
) -> tuple[np.ndarray, np.ndarray]:
    """Grid lines over the tank: ``(cells, sections)``, each ``(N, 2, 2)`` end points [m]."""
    cells: list[tuple[tuple[float, float], tuple[float, float]]] = []
    sections: list[tuple[tuple[float, float], tuple[float, float]]] = []
    per = round(section / cell)
    for k in range(1, round(length / cell)):
        x = k * cell
        (sections if k % per == 0 else cells).append(((x, 0.0), (x, width)))
    for k in range(1, round(width / cell)):
        y = k * cell
        (sections if k % per == 0 else cells).append(((0.0, y), (length, y)))
    return np.array(cells), np.array(sections)


def _as_segments(ends: np.ndarray, z: float) -> np.ndarray:
    """``(N, 2, 2)`` end points -> ``(N, 2, 3)`` line segments at height ``z``."""
    out = np.empty((ends.shape[0], 2, 3), dtype=np.float32)
    out[:, :, :2] = ends
    out[:, :, 2] = z
    return out


def _circle_points(c: Circle) -> np.ndarray:
    return circle_points(c, _CIRCLE_SEGS)


def sample_path(path: Path, n: int = _PATH_SEGS) -> np.ndarray:
    """``n + 1`` points along ``path`` (:func:`trials.sampling.sample_path`): the count
    is fixed so the node's arrays keep their shape from tick to tick."""
    return _sample_path(path, n)


def _fan(
    outline: np.ndarray, centre: tuple[float, float], z: float
) -> tuple[np.ndarray, np.ndarray]:
    """Triangle fan of a closed outline around an interior point (mesh arrays)."""
    n = outline.shape[0]
    v = np.zeros((n + 1, 3), dtype=np.float32)
    v[0, :2] = centre
    v[1:, :2] = outline
    v[:, 2] = z
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], dtype=np.uint32)
    return v, faces


def _disc(radius: float, z: float, segs: int = 40) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0.0, 2.0 * np.pi, segs, endpoint=False)
    return _fan(np.stack([radius * np.cos(a), radius * np.sin(a)], 1), (0.0, 0.0), z)


def fish_outline(length: float, width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outline of a fish in its own frame (head point at the origin, +x forward) [m].

    Returns (body outline, tail fin outline, head outline), each ``(N, 2)``, CCW.
    """
    body_len = 0.80 * length
    t = np.linspace(0.0, 1.0, 25)
    prof = np.sqrt(t) * (1.0 - t) ** 0.8
    half = 0.5 * width * prof / prof.max()
    half[-1] = 0.12 * width  # the peduncle keeps some width
    x = -body_len * t
    right = np.stack([x, -half], 1)
    left = np.stack([x[::-1], half[::-1]], 1)
    body = np.concatenate([right, left[1:-1]])
    tx = -body_len
    tail = np.array(
        [
            [tx + 0.01 * length, 0.0],
            [-length, -0.75 * width],
            [-length + 0.06 * length, 0.0],
            [-length, 0.75 * width],
        ]
    )
    k = 6
    head_r = np.stack([x[:k], -half[:k]], 1)
    head_l = np.stack([x[:k][::-1], half[:k][::-1]], 1)
    head = np.concatenate([head_r, head_l[:-1]])
    return body, tail, head


def label_text(index: int, fish: FishDecision | None, manual: bool = False) -> str:
    """Text of a fish's label: its index, role and situation (MANUAL when an operator
    steers it by hand; EXCITE or HELD in an excitation, :mod:`trials.excite`)."""
    if manual:
        return f"Fish {index} · MANUAL"
    if fish is None:
        return f"Fish {index}"
    if fish.behaviour.startswith("excite: "):  # trials.excite: no role, no situation
        return f"Fish {index} · {'HELD' if fish.behaviour == 'excite: held stopped' else 'EXCITE'}"
    return f"Fish {index} · {fish.role.value} · {fish.situation.value}"


def shown_text(snap: Snapshot | None) -> str:
    """The ``/shown`` label's text: which snapshot the scene shows, as JSON."""
    if snap is None:
        return json.dumps({"seq": -1, "ticks": 0, "time_s": 0.0, "state": ""})
    return json.dumps(
        {"seq": snap.seq, "ticks": snap.ticks, "time_s": snap.time_s, "state": snap.state.value}
    )


def top_view(aspect: float, config: Config, *, fov_deg: float = 12.0, margin_m: float = 0.15):
    """Camera ``(position, look_at, fov [rad])`` that fits the tank in a canvas of ``aspect``.

    A narrow field of view from high above is nearly orthographic (viser has no
    orthographic camera; see NOTES.md).
    """
    t = config.tank
    half_h = 0.5 * t.width_m + margin_m
    half_w = 0.5 * t.length_m + margin_m
    aspect = aspect if math.isfinite(aspect) and aspect > 0.05 else 4.0 / 3.0
    tan = math.tan(math.radians(fov_deg) / 2.0)
    dist = max(half_h / tan, half_w / (aspect * tan))
    cx, cy = 0.5 * t.length_m, 0.5 * t.width_m
    return (cx, cy, dist), (cx, cy, 0.0), math.radians(fov_deg)


# ----------------------------------------------------------------------------- scene


class TankScene:
    """The shared scene of one console server.

    Args:
        server: the viser server.
        config: the configuration (tank, box and fish sizes, feasible angle).
        palette: colours.
    """

    def __init__(self, server: viser.ViserServer, config: Config, *, palette: Palette = PALETTE):
        self.server = server
        self.config = config
        self.palette = palette
        self._lock = threading.Lock()
        self._shadows: dict[int, dict[str, viser.FrameHandle]] = {}
        self._last_seq = -1
        self._last_decision: Decision | None = None
        self._last_manual: frozenset[int] = frozenset()
        self._last_trail_key: tuple[int, float] = (-1, 0.0)
        self._last_trail_time = 0.0
        self._props: dict[tuple[int, str], Any] = {}
        self._fitted_aspect: dict[int, float] = {}
        self._unlocked: set[int] = set()
        self._levelled: dict[int, int] = {}
        self._build()

    # --- static scene and handles --------------------------------------------------
    def _build(self) -> None:
        cfg, pal, sc = self.config, self.palette, self.server.scene
        L, W = cfg.tank.length_m, cfg.tank.width_m
        # Flat 2D colours and no shadow maps: the canvas appears in a fraction of the
        # time in software WebGL, and a top view needs neither.
        sc.configure_environment_map(hdri=None)
        sc.configure_default_lights(enabled=True, cast_shadow=False)
        sc.set_up_direction("+z")
        sc.add_frame(TANK, show_axes=False)
        water_v = np.array([[0, 0, 0], [L, 0, 0], [L, W, 0], [0, W, 0]], dtype=np.float32)
        # a handle, so the live camera image (console.hwview) can take the water's place
        self.water = sc.add_mesh_simple(
            TANK_WATER,
            vertices=water_v,
            faces=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=pal.water,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        # The grid as plain line segments: one line shader for the whole scene (a
        # separate grid shader costs a noticeable compile in software WebGL).
        cells, sections = _grid_segments(L, W, cell=0.1, section=0.5)
        sc.add_line_segments(
            TANK_GRID,
            points=_as_segments(cells, _Z_GRID),
            colors=pal.grid_cell,
            thickness=1.0,
            thickness_units="screen",
        )
        sc.add_line_segments(
            TANK_GRID + "/sections",
            points=_as_segments(sections, 0.0005),
            colors=pal.grid_section,
            thickness=1.5,
            thickness_units="screen",
        )
        rim = np.array([[0, 0], [L, 0], [L, W], [0, W], [0, 0]], dtype=np.float64)
        sc.add_line_segments(
            TANK_WALLS,
            points=_polyline_segments(rim, _Z_GRID + 0.001),
            colors=pal.wall,
            thickness=4.0,
            thickness_units="screen",
        )

        # goal
        r_goal = cfg.cca.goal_radius_m
        v, f = _disc(r_goal, 0.0)
        g0 = (0.0, 0.0)
        self.goal = sc.add_mesh_simple(
            GOAL,
            vertices=v,
            faces=f,
            color=pal.goal,
            opacity=0.22,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
            position=(*g0, _Z_REGION - 0.004),
        )
        sc.add_line_segments(
            GOAL_RADIUS,
            points=_polyline_segments(r_goal * _UNIT, 0.002),
            colors=pal.goal,
            thickness=2.0,
            thickness_units="screen",
        )
        cross = 0.035
        sc.add_line_segments(
            GOAL_MARKER,
            points=np.array(
                [[[-cross, 0, 0.003], [cross, 0, 0.003]], [[0, -cross, 0.003], [0, cross, 0.003]]],
                dtype=np.float32,
            ),
            colors=pal.goal,
            thickness=3.0,
            thickness_units="screen",
        )

        # box
        bl, bw = cfg.box.length_m, cfg.box.width_m
        self.box = sc.add_box(
            BOX,
            color=pal.box,
            dimensions=(bl, bw, 0.02),
            cast_shadow=False,
            receive_shadow=False,
            position=(0.0, 0.0, _Z_BOX),
            visible=False,
        )
        edge = np.array(
            [
                [-bl / 2, -bw / 2],
                [bl / 2, -bw / 2],
                [bl / 2, bw / 2],
                [-bl / 2, bw / 2],
                [-bl / 2, -bw / 2],
            ]
        )
        sc.add_line_segments(
            BOX_OUTLINE,
            points=_polyline_segments(edge, 0.011),
            colors=pal.box_edge,
            thickness=2.0,
            thickness_units="screen",
        )
        a = 0.32 * bl
        head = 0.09 * bl
        self.box_heading = sc.add_line_segments(
            BOX_HEADING,
            points=np.array(
                [
                    [[-a, 0, 0.012], [a, 0, 0.012]],
                    [[a, 0, 0.012], [a - head, head * 0.8, 0.012]],
                    [[a, 0, 0.012], [a - head, -head * 0.8, 0.012]],
                ],
                dtype=np.float32,
            ),
            colors=pal.box_arrow,
            thickness=3.0,
            thickness_units="screen",
        )

        # fish
        fl, fw = cfg.fish.length_m, cfg.fish.width_m
        body, tail, head_o = fish_outline(fl, fw)
        self.fish: list[viser.MeshHandle] = []
        for i in (0, 1):
            bv, bf = _fan(body, (-0.35 * fl, 0.0), 0.0)
            tv, tf = _fan(tail, (-0.9 * fl, 0.0), 0.0)
            verts = np.concatenate([bv, tv])
            faces = np.concatenate([bf, tf + bv.shape[0]])
            self.fish.append(
                sc.add_mesh_simple(
                    FISH[i],
                    vertices=verts,
                    faces=faces,
                    color=pal.fish[i],
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                    position=(0.0, 0.0, _Z_FISH),
                    visible=False,
                )
            )
            hv, hf = _fan(head_o, (-0.04 * fl, 0.0), 0.002)
            sc.add_mesh_simple(
                FISH_HEAD[i],
                vertices=hv,
                faces=hf,
                color=pal.fish_head[i],
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        self._fish_ring = [
            sc.add_line_segments(
                FISH_SITUATION[i],
                points=_polyline_segments(
                    RING_RADIUS_FL * fl * _UNIT[::2] + np.array([RING_CENTRE_FL * fl, 0.0]),
                    -0.01,
                ),
                colors=pal.fish[i],
                thickness=3.5,
                thickness_units="screen",
            )
            for i in (0, 1)
        ]

        # CCA overlays: created once with placeholder geometry, hidden until data.
        self._point = {}
        self._region = {}
        self._fad = {}
        self._forbidden = {}
        half = np.linspace(0.5 * np.pi, 1.5 * np.pi, 33)
        region_local = np.stack([np.cos(half), np.sin(half)], 1)
        region_local = np.concatenate([region_local, region_local[:1]])  # close on the face
        alpha = cfg.cca.feasible_angle
        reach = FAD_REACH_RADII
        cone_arc = np.linspace(math.pi - alpha, math.pi + alpha, 17)
        cone = np.concatenate(
            [
                [[0.0, 0.0]],
                np.stack([reach * np.cos(cone_arc), reach * np.sin(cone_arc)], 1),
                [[0.0, 0.0]],
            ]
        )
        pv, pf = _disc(0.018, 0.0, 24)
        self._side_frame = {}
        for role in (Role.LEFT, Role.RIGHT):
            col = pal.side(role)
            # The side's frame sits on the attacking point, heading along the box:
            # in it, the region, cone and forbidden circles hold still while the box
            # moves, so a moving box costs one pose update per side.
            self._side_frame[role] = sc.add_frame(
                f"{CCA}/{_SIDE[role]}", show_axes=False, visible=False
            )
            self._region[role] = sc.add_line_segments(
                side_node(role, "region"),
                points=_polyline_segments(region_local, 0.0),
                colors=col,
                thickness=2.5,
                thickness_units="screen",
                position=(0.0, 0.0, _Z_REGION),
            )
            self._fad[role] = sc.add_line_segments(
                side_node(role, "fad"),
                points=_polyline_segments(cone, 0.0),
                colors=pal.fad(role),
                thickness=1.2,
                thickness_units="screen",
                position=(0.0, 0.0, _Z_REGION - 0.001),
            )
            self._point[role] = sc.add_mesh_simple(
                side_node(role, "point"),
                vertices=pv,
                faces=pf,
                color=col,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
                position=(0.0, 0.0, _Z_PATH + 0.002),
            )
            self._forbidden[role] = self._circle_pair(side_node(role, "forbidden"), col)
        self._comfortable = []
        self._path = []
        self._label = []
        self._trail = []
        window = int(math.ceil(60.0 * cfg.control.rate_hz / _TRAIL_STRIDE)) + 1
        self._trail_points = window
        for i in (0, 1):
            self._comfortable.append(
                sc.add_line_segments(
                    comfortable_node(i),
                    points=np.zeros((2 * _CIRCLE_SEGS, 2, 3), dtype=np.float32),
                    colors=pal.fish_dark[i],
                    thickness=1.3,
                    thickness_units="screen",
                    visible=False,
                )
            )
            self._path.append(
                sc.add_line_segments(
                    path_node(i),
                    points=np.zeros((_PATH_SEGS, 2, 3), dtype=np.float32),
                    colors=pal.fish_dark[i],
                    thickness=3.5,
                    thickness_units="screen",
                    visible=False,
                )
            )
            self._label.append(
                sc.add_label(
                    LABELS[i],
                    label_text(i, None),
                    position=(0.0, 0.0, _Z_LABEL),
                    anchor="center-center",
                    font_screen_scale=1.1,
                    visible=False,
                )
            )
            self._trail.append(
                sc.add_line_segments(
                    TRAILS[i],
                    points=np.zeros((window - 1, 2, 3), dtype=np.float32),
                    colors=pal.trail(i),
                    thickness=1.6,
                    thickness_units="screen",
                    visible=False,
                )
            )
        self._trail_box = sc.add_line_segments(
            TRAIL_BOX,
            points=np.zeros((window - 1, 2, 3), dtype=np.float32),
            colors=pal.trail(None),
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self._label_box = sc.add_label(
            LABEL_BOX,
            "",
            position=(0.0, 0.0, _Z_LABEL),
            anchor="center-center",
            font_screen_scale=1.0,
            visible=False,
        )

        # the published state (module docstring): never shown
        self._shown = sc.add_label(SHOWN, shown_text(None), visible=False)

        # New clients start with the top view already.
        pos, look, fov = top_view(4.0 / 3.0, cfg)
        ic = self.server.initial_camera
        ic.up = (0.0, 1.0, 0.0)
        ic.fov = fov
        ic.position = pos
        ic.look_at = look

    def _circle_pair(self, name: str, colour: RGB) -> tuple[viser.LineSegmentsHandle, ...]:
        """A frame ``name`` with two unit circles ``name/0``, ``name/1`` placed by position
        and scale (in the parent's frame), dashed (:data:`~trials.palette.FORBIDDEN_DASH`):
        the forbidden circles share their side's colour with its region."""
        sc = self.server.scene
        sc.add_frame(name, show_axes=False)
        unit = _polyline_segments(_UNIT, 0.0)[::FORBIDDEN_DASH]
        return tuple(
            sc.add_line_segments(
                f"{name}/{k}",
                points=unit,
                colors=colour,
                thickness=1.8,
                thickness_units="screen",
                position=(0.0, 0.0, _Z_CIRCLE),
            )
            for k in (0, 1)
        )

    # --- drawing ----------------------------------------------------------------------
    def _set(self, handle: viser.SceneNodeHandle, prop: str, value: Any) -> None:
        """Assign a node property only when it changed (viser's own check is slower)."""
        key = (id(handle), prop)
        if self._props.get(key) == value:
            return
        self._props[key] = value
        if prop in _POSE_MESSAGES:
            write_pose(handle, prop, value)
        else:
            setattr(handle, prop, value)

    def _set_near(
        self, handle: viser.SceneNodeHandle, prop: str, value: tuple[float, ...], tol: float
    ) -> None:
        """Like :meth:`_set`, but ignore changes smaller than ``tol`` in every component."""
        key = (id(handle), prop)
        old = self._props.get(key)
        if old is not None and all(abs(a - b) <= tol for a, b in zip(old, value, strict=True)):
            return
        self._props[key] = value
        write_pose(handle, prop, value)

    def _set_array(self, handle: viser.SceneNodeHandle, prop: str, value: np.ndarray) -> None:
        self._props.pop((id(handle), prop), None)
        setattr(handle, prop, value)

    def draw(self, snap: Snapshot) -> bool:
        """Show ``snap``; returns False when it was already shown (nothing sent)."""
        with self._lock:
            if snap.seq == self._last_seq:
                return False
            self._last_seq = snap.seq
            with self.server.atomic():
                self._draw_world(snap)
                manual = frozenset(m.fish for m in snap.manual)
                if snap.decision is not self._last_decision or manual != self._last_manual:
                    self._draw_decision(snap.decision, manual)
                    self._last_decision = snap.decision
                    self._last_manual = manual
                self._draw_labels(snap)
                self._draw_trails(snap)
                self._shown.text = shown_text(snap)  # last: see the module docstring
            return True

    def _draw_world(self, snap: Snapshot) -> None:
        gx, gy = snap.goal
        self._set(self.goal, "position", (gx, gy, _Z_REGION - 0.004))
        box = snap.box_pose
        if box is not None:
            self._set_near(self.box, "position", (box.x, box.y, _Z_BOX), _POSE_TOL_M)
            self._set_near(self.box, "wxyz", _yaw(box.heading), _YAW_TOL)
        self._set(self.box, "visible", box is not None)
        for i, pose in enumerate(snap.fish_poses[:2]):
            h = self.fish[i]
            if pose is not None:
                self._set_near(h, "position", (pose.x, pose.y, _Z_FISH), _POSE_TOL_M)
                self._set_near(h, "wxyz", _yaw(pose.heading), _YAW_TOL)
            self._set(h, "visible", pose is not None)

    def _draw_decision(self, d: Decision | None, manual: frozenset[int] = frozenset()) -> None:
        pal = self.palette
        # the arrow shows the pushing heading: the box's own, turned to the face pushed
        # (cca.push_faces)
        if d is not None and d.box is not None:
            self._set(self.box_heading, "wxyz", _yaw(d.face * math.pi / 2.0))
        sides = {s.role: s for s in (d.sides or ())} if d is not None else {}
        for role in (Role.LEFT, Role.RIGHT):
            s: AttackSide | None = sides.get(role)
            frame = self._side_frame[role]
            if s is not None:
                p = s.point
                self._set(frame, "position", (p.x, p.y, 0.0))
                self._set(frame, "wxyz", _yaw(p.heading))
                self._set(self._region[role], "scale", s.region_radius)
                self._set(self._fad[role], "scale", s.region_radius)
                for h, c in zip(self._forbidden[role], s.forbidden, strict=False):
                    u, v = p.to_local(c.cx, c.cy)
                    self._set(h, "position", (round(u, 6), round(v, 6), _Z_CIRCLE))
                    self._set(h, "scale", c.radius)
            self._set(frame, "visible", s is not None)

        by_index = {f.index: f for f in d.fish} if d is not None else {}
        for i in (0, 1):
            f = by_index.get(i)
            comf = self._comfortable[i]
            if f is not None and f.comfortable:
                self._set_array(
                    comf,
                    "points",
                    np.concatenate(
                        [_polyline_segments(_circle_points(c), _Z_CIRCLE) for c in f.comfortable]
                    ),
                )
            self._set(comf, "visible", f is not None and bool(f.comfortable))
            ring = self._fish_ring[i]
            if f is not None:
                rgb = pal.of_situation(f.situation)
                if self._props.get((id(ring), "rgb")) != rgb:
                    self._props[(id(ring), "rgb")] = rgb
                    self._set_array(
                        ring,
                        "colors",
                        np.broadcast_to(np.array(rgb, dtype=np.uint8), ring.colors.shape),
                    )
            self._set(ring, "visible", f is not None)
            ph = self._path[i]
            # a hand-steered fish follows no plan: its path would only mislead
            has_path = (
                f is not None and f.path is not None and bool(f.path.segments) and i not in manual
            )
            if has_path:
                assert f is not None and f.path is not None
                self._set_array(ph, "points", _polyline_segments(sample_path(f.path), _Z_PATH))
            self._set(ph, "visible", has_path)
            self._set(self._label[i], "text", label_text(i, f, i in manual))
        box = d.box if d is not None else None
        if d is not None and box is not None:
            dist = math.hypot(box.x - d.goal[0], box.y - d.goal[1])
            self._set(
                self._label_box, "text", f"θ {math.degrees(d.theta):+.0f}°  {dist:.2f} m to goal"
            )
        else:
            self._set(self._label_box, "text", "")

    def _draw_labels(self, snap: Snapshot) -> None:
        # Each fish's label sits beside it on its role's side (Left: on the fish's
        # left), so the two labels part when the fish push side by side; the box's
        # label goes ahead of the box.
        d = snap.decision
        roles = {f.index: f.role for f in d.fish} if d is not None else {}
        for i, pose in enumerate(snap.fish_poses[:2]):
            lab = self._label[i]
            if pose is not None:
                role = roles.get(i)
                side = 0.0 if role is None else (1.0 if role is Role.LEFT else -1.0)
                u, v = (-0.12, _LABEL_OFFSET_M * side) if side else (-0.12, 0.0)
                x, y = pose.to_world(u, v)
                if not side:
                    y += _LABEL_OFFSET_M
                self._set_near(lab, "position", (x, y, _Z_LABEL), _LABEL_TOL_M)
            self._set(lab, "visible", pose is not None)
        box = snap.box_pose
        if box is not None:
            x, y = box.to_world(0.5 * self.config.box.length_m + 0.25, 0.0)
            self._set_near(self._label_box, "position", (x, y, _Z_LABEL), _LABEL_TOL_M)
        self._set(self._label_box, "visible", box is not None and bool(self._label_box.text))

    def _draw_trails(self, snap: Snapshot) -> None:
        tr = snap.trails
        # Trails grow by one sample per control tick; refresh them at most 5 times a
        # second (they are the largest arrays in the scene).
        key = (tr.box.shape[0], float(tr.box[-1, 0]) if tr.box.shape[0] else 0.0)
        now = time.monotonic()
        if key == self._last_trail_key or now - self._last_trail_time < 0.2:
            return
        self._last_trail_key = key
        self._last_trail_time = now
        n = self._trail_points
        for handle, xy, z in (
            (self._trail_box, tr.box, _Z_TRAIL),
            (self._trail[0], tr.fish[0], _Z_TRAIL + 0.001),
            (self._trail[1], tr.fish[1], _Z_TRAIL + 0.001),
        ):
            xy = xy[np.isfinite(xy).all(axis=1)][::-_TRAIL_STRIDE][::-1]  # newest kept
            if xy.shape[0] < 2:
                self._set(handle, "visible", False)
                continue
            xy = xy[-n:]
            if xy.shape[0] < n:  # fixed shape: pad at the start with the oldest point
                xy = np.concatenate([np.repeat(xy[:1], n - xy.shape[0], axis=0), xy])
            self._set_array(handle, "points", _polyline_segments(xy, z))
            self._set(handle, "visible", True)

    # --- per-client view --------------------------------------------------------------
    def fit_camera(self, client: viser.ClientHandle, *, force: bool = True) -> None:
        """Point ``client``'s camera straight down at the tank, fitted to its canvas.

        With ``force=False`` (on each camera update from the browser) it refits only when
        the canvas changed shape, and otherwise, while the browser's top view is locked
        (:meth:`lock_top_view`), levels a camera that a drag has tilted.
        """
        try:
            aspect = client.camera.aspect
        except (AssertionError, ZeroDivisionError):
            aspect = 4.0 / 3.0
        if not force and abs(self._fitted_aspect.get(client.client_id, -1.0) - aspect) < 1e-3:
            if self.top_view_locked(client.client_id):
                self.level_camera(client)
            return
        self._fitted_aspect[client.client_id] = aspect
        pos, look, fov = top_view(aspect, self.config)
        with client.atomic():
            cam = client.camera
            cam.fov = fov
            cam.near = 0.5
            cam.far = pos[2] + 20.0
            cam.up_direction = (0.0, 1.0, 0.0)
            cam.position = pos
            cam.look_at = look

    def lock_top_view(self, client: viser.ClientHandle, locked: bool) -> None:
        """Keep ``client``'s camera straight above the tank (the default), or let it orbit.

        viser 1.1.1 cannot switch off its orbit controls from the server, so a locked
        view is kept by levelling the camera again on every camera update that tilts it
        (:meth:`level_camera`); panning and zooming stay free.
        """
        with self._lock:
            if locked:
                self._unlocked.discard(client.client_id)
            else:
                self._unlocked.add(client.client_id)
        if locked:
            self.level_camera(client)

    def top_view_locked(self, client_id: int) -> bool:
        with self._lock:
            return client_id not in self._unlocked

    def levelled(self, client_id: int) -> int:
        """How often the lock has levelled this browser's camera (published for tests)."""
        with self._lock:
            return self._levelled.get(client_id, 0)

    def level_camera(self, client: viser.ClientHandle) -> bool:
        """Put a tilted camera straight above the point it looks at, at the same distance
        (so a pan or a zoom is kept), with +y up the screen; returns whether it moved."""
        cam = client.camera
        try:
            p = np.asarray(cam.position, dtype=float)
            look = np.asarray(cam.look_at, dtype=float)
            up = np.asarray(cam.up_direction, dtype=float)
        except AssertionError:  # no camera message from the browser yet
            return False
        d = p - look
        dist = float(np.linalg.norm(d))
        if not (math.isfinite(dist) and dist > 1e-6):
            self.fit_camera(client)
            return True
        tilt = math.atan2(math.hypot(d[0], d[1]), d[2])
        if tilt <= _LEVEL_TOL and float(np.abs(up - (0.0, 1.0, 0.0)).max()) < 1e-3:
            return False
        with client.atomic():
            cam.up_direction = (0.0, 1.0, 0.0)
            cam.position = (float(look[0]), float(look[1]), float(look[2]) + dist)
            cam.look_at = (float(look[0]), float(look[1]), float(look[2]))
        with self._lock:
            self._levelled[client.client_id] = self._levelled.get(client.client_id, 0) + 1
        return True

    def set_layers(self, client: viser.ClientHandle, visible: Mapping[str, bool]) -> None:
        """Show or hide layers for one browser (see :data:`LAYERS`)."""
        with self._lock:
            shadows = self._shadows.setdefault(client.client_id, {})
            for layer, on in visible.items():
                names = LAYERS.get(layer)
                if names is None:
                    raise KeyError(f"unknown layer {layer!r} (known: {', '.join(LAYERS)})")
                for name in names:
                    if on and name in shadows:
                        shadows.pop(name).remove()
                    elif not on and name not in shadows:
                        shadows[name] = client.scene.add_frame(name, show_axes=False, visible=False)

    def hidden_nodes(self, client_id: int) -> frozenset[str]:
        """Node names hidden for one browser."""
        with self._lock:
            return frozenset(self._shadows.get(client_id, {}))

    def forget_client(self, client_id: int) -> None:
        with self._lock:
            self._shadows.pop(client_id, None)
            self._fitted_aspect.pop(client_id, None)
            self._unlocked.discard(client_id)
            self._levelled.pop(client_id, None)

    @staticmethod
    def layer_nodes(layers: Iterable[str]) -> tuple[str, ...]:
        return tuple(n for layer in layers for n in LAYERS[layer])


def situation_rgb(s: Situation) -> tuple[int, int, int]:
    """Colour of a situation (labels, timeline)."""
    return PALETTE.of_situation(s)


def pose_of(p: Pose) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Scene position and orientation of a planar pose (for scripts)."""
    return (p.x, p.y, 0.0), _yaw(p.heading)
