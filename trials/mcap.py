"""Trial logs as MCAP for Foxglove: the tank as a scene, and plots of what each fish did.

``boxfish trial --log out.mcap`` (the suffix chooses the format, :func:`trials.log.open_writer`),
``boxfish console --log out.mcap`` and ``boxfish convert IN.jsonl OUT.mcap``
(:func:`convert_log`) write the records of :mod:`trials.log` as MCAP messages with the
foxglove-sdk. Each message's log time is the record's world time [s] as nanoseconds, so
Foxglove's timeline is the run's clock (a header at the first record's time, a result at
the last). Topics:

=====================  ========================  ==========================================
topic                  schema                    one message
=====================  ========================  ==========================================
``/tank/scene``        ``foxglove.SceneUpdate``  per tick: the tank in frame ``tank`` (box,
                                                 fish with heading and situation ring,
                                                 planned paths, comfortable and forbidden
                                                 circles, attacking regions and points,
                                                 the goal, labels)
``/fish/0``, ...       ``boxfish.Fish``          per tick and fish: role, situation, W, its
                                                 fuzzy speed V (VL or VR), commanded and
                                                 actual speed, gears, pose
``/box``               ``boxfish.Box``           per tick: pose, theta, distance to goal
``/decision``          ``boxfish.Decision``      per tick: the logged decision, with the
                                                 fuzzy evaluations when the writer knows them
``/operator/actions``  ``boxfish.Action``        per operator action (console recordings)
``/trial/header``      ``boxfish.Header``        once: scenario, seed, time limit, config
``/trial/result``      ``boxfish.Result``        once, at the end: the trial JSON
=====================  ========================  ==========================================

Every scene message is complete (every entity, the empty ones too, replacing the last
tick's): Foxglove shows the last scene message before the playhead, so each frame of
the timeline stands on its own. The JSON messages hold numbers or null (never NaN).

The geometry a tick record does not hold (paths, circles, regions) comes from the
decision object: a live writer has it (:meth:`McapWriter.tick`); a writer handed only
records (:meth:`McapWriter.write`) draws the box, the fish, the goal and the labels,
and :func:`convert_log` makes the decisions again from the logged observations with
:func:`trials.redecide.redecide`, as the console's replay does. ``docs/foxglove.md``
tells how to open a file; ``docs/foxglove-layout.json`` is a layout for it.

Public names: :class:`McapWriter`, :class:`McapError`, :func:`convert_log`,
:class:`Conversion`, :data:`FRAME` and the topic names, and the messages of one tick
record (:func:`scene_update`, :func:`fish_messages`, :func:`box_message`,
:func:`decision_message`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import SceneUpdateChannel
from foxglove.mcap import MCAPWriteOptions

from core.config import Config
from core.decision import Decision, Role, Situation
from core.geometry import LEFT, Circle, Pose, rectangle_corners
from core.tomlfile import atomic_file
from core.world import ControllerFactory
from trials.log import RecordWriter, parse_log_lines, read_log
from trials.palette import FORBIDDEN_DASH, PALETTE, RGB, RING_CENTRE_FL, RING_RADIUS_FL, Palette
from trials.sampling import arc_points, circle_points, sample_path

__all__ = [
    "ACTIONS_TOPIC",
    "BOX_TOPIC",
    "DECISION_TOPIC",
    "FRAME",
    "HEADER_TOPIC",
    "RESULT_TOPIC",
    "SCENE_TOPIC",
    "Conversion",
    "McapError",
    "McapWriter",
    "box_message",
    "convert_log",
    "decision_message",
    "fish_messages",
    "fish_topic",
    "scene_update",
]

FRAME = "tank"
"""The frame of every scene entity: the tank frame (origin at the lower-left corner, z up)."""
SCENE_TOPIC = "/tank/scene"
BOX_TOPIC = "/box"
DECISION_TOPIC = "/decision"
ACTIONS_TOPIC = "/operator/actions"
HEADER_TOPIC = "/trial/header"
RESULT_TOPIC = "/trial/result"


def fish_topic(index: int) -> str:
    """The topic of fish ``index`` (``/fish/0``)."""
    return f"/fish/{index}"


class McapError(OSError):
    """An MCAP log that cannot be written there, or an output whose name does not end
    in ``.mcap``: ``{file}: {why}``.

    Attributes:
        why: what is wrong, without the file's name.
    """

    def __init__(self, path: str | os.PathLike[str], why: str) -> None:
        super().__init__(f"{os.fspath(path)}: {why}")
        self.why = why


# ------------------------------------------------------------------- JSON channels

_NUM = {"type": ["number", "null"]}
_STR = {"type": "string"}

_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "fish": (
        "boxfish.Fish",
        {
            "type": "object",
            "description": "One fish at one control tick (SI units: m, m/s, rad, rad/s).",
            "properties": {
                "t": {"type": "number", "description": "world time [s]"},
                "role": _STR,
                "situation": _STR,
                "behaviour": _STR,
                "manual": {"type": "boolean", "description": "steered by an operator"},
                "W": {**_NUM, "description": "its cost W of eq. (3) [m]"},
                "path_m": {**_NUM, "description": "planned path length [m]"},
                "V": {**_NUM, "description": "its fuzzy speed (VL or VR) [m/s]"},
                "fuzzy": {"type": ["string", "null"], "description": "sync or push"},
                "speed_cmd": {**_NUM, "description": "commanded speed [m/s]"},
                "turn_cmd": {**_NUM, "description": "commanded turn rate [rad/s]"},
                "speed": {**_NUM, "description": "actual speed [m/s]"},
                "gear_speed": {"type": ["integer", "null"]},
                "gear_direction": {"type": ["integer", "null"]},
                "gear_turn": {"type": ["integer", "null"]},
                "x": _NUM,
                "y": _NUM,
                "heading": _NUM,
            },
        },
    ),
    "box": (
        "boxfish.Box",
        {
            "type": "object",
            "description": "The box at one control tick.",
            "properties": {
                "t": {"type": "number"},
                "x": _NUM,
                "y": _NUM,
                "heading": _NUM,
                "theta": {**_NUM, "description": "box heading minus goal bearing [rad]"},
                "theta_deg": _NUM,
                "distance_m": {**_NUM, "description": "box centre to goal [m]"},
                "goal_x": _NUM,
                "goal_y": _NUM,
                "goal_reached": {"type": "boolean"},
                "face": {"type": "integer"},
            },
        },
    ),
    "decision": (
        "boxfish.Decision",
        {
            "type": "object",
            "description": "A tick's decision as logged (trials.log), with the fuzzy "
            "evaluations (inputs, outputs, rule strengths) when known.",
        },
    ),
    "action": ("boxfish.Action", {"type": "object", "description": "An operator's action."}),
    "header": ("boxfish.Header", {"type": "object", "description": "The trial log's header."}),
    "result": ("boxfish.Result", {"type": "object", "description": "The trial's result JSON."}),
}


def _finite(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _json_bytes(message: Mapping[str, Any]) -> bytes:
    try:
        text = json.dumps(message, separators=(",", ":"), allow_nan=False)
    except ValueError:  # a NaN or an infinity somewhere (a cost, theta): null instead
        text = json.dumps(_finite(message), separators=(",", ":"), allow_nan=False)
    return text.encode("utf-8")


# ------------------------------------------------------------------ reading a record


def _pose(value: Any) -> Pose | None:
    """A logged ``[x, y, heading, ...]`` (a pose or a tracked object) as a Pose."""
    if not isinstance(value, list | tuple) or len(value) < 3:
        return None
    return Pose(float(value[0]), float(value[1]), float(value[2]))


def _drawn(record: Mapping[str, Any]) -> tuple[Pose | None, list[Pose | None], list[float | None]]:
    """The box and fish as drawn (the truth where the log has it, else what the camera
    saw, as in the console) and each fish's actual speed [m/s]."""
    obs = record["obs"]
    truth = record.get("truth")
    n = len(obs["fish"])
    speeds: list[float | None]
    if truth is not None:
        box = _pose(truth["box"])
        fish = [_pose(p) for p in truth["fish"]]
        speeds = list(truth.get("speed") or [None] * n)
    else:
        box = _pose(obs["box"])
        fish = [_pose(f) for f in obs["fish"]]
        speeds = [math.hypot(f[4], f[5]) if f is not None else None for f in obs["fish"]]
    return box, fish, speeds


def _fuzzy_speed(decision: Decision | None, role: Role) -> tuple[float | None, str | None]:
    """A fish's fuzzy speed (VL for the Left fish, VR for the Right one): the pushing
    controller's when it ran this tick, else the synchronising one's."""
    if decision is None or not decision.fuzzy:
        return None, None
    traces = {f.controller: f for f in decision.fuzzy}
    trace = traces.get("push") or traces.get("sync")
    if trace is None:
        return None, None
    key = "VL" if role is Role.LEFT else "VR"
    return trace.outputs.get(key), trace.controller


def fish_messages(
    record: Mapping[str, Any], decision: Decision | None = None
) -> list[dict[str, Any]]:
    """The ``/fish/i`` message of each fish of a tick record."""
    t = record["t"]
    _, poses, speeds = _drawn(record)
    out = []
    for i, entry in enumerate(record["decision"]["fish"]):
        role = Role(entry["role"])
        v, which = _fuzzy_speed(decision, role)
        command = entry.get("command") or [None, None]
        gears = entry.get("gears") or [None, None, None]
        pose = poses[i] if i < len(poses) else None
        out.append(
            {
                "t": t,
                "role": entry["role"],
                "situation": entry["situation"],
                "behaviour": entry.get("behaviour", ""),
                "manual": bool(entry.get("manual", False)),
                "W": entry.get("cost"),
                "path_m": entry.get("path_m"),
                "V": v,
                "fuzzy": which,
                "speed_cmd": command[0],
                "turn_cmd": command[1],
                "speed": speeds[i] if i < len(speeds) else None,
                "gear_speed": gears[0],
                "gear_direction": gears[1],
                "gear_turn": gears[2],
                "x": pose.x if pose else None,
                "y": pose.y if pose else None,
                "heading": pose.heading if pose else None,
            }
        )
    return out


def box_message(record: Mapping[str, Any]) -> dict[str, Any]:
    """The ``/box`` message of a tick record."""
    box, _, _ = _drawn(record)
    d = record["decision"]
    gx, gy = record["obs"]["goal"]
    theta = d.get("theta")
    finite = isinstance(theta, int | float) and math.isfinite(theta)
    return {
        "t": record["t"],
        "x": box.x if box else None,
        "y": box.y if box else None,
        "heading": box.heading if box else None,
        "theta": theta,
        "theta_deg": math.degrees(theta) if finite else None,
        "distance_m": math.hypot(box.x - gx, box.y - gy) if box else None,
        "goal_x": gx,
        "goal_y": gy,
        "goal_reached": bool(d.get("goal_reached", False)),
        "face": int(d.get("face", 0)),
    }


def decision_message(record: Mapping[str, Any], decision: Decision | None = None) -> dict[str, Any]:
    """The ``/decision`` message: the logged decision, its tick's time and observation
    frame, and the fuzzy evaluations when the decision object is known."""
    out: dict[str, Any] = {
        "t": record["t"],
        "frame": record["obs"].get("frame"),
        **record["decision"],
    }
    if decision is not None:
        out["fuzzy"] = [
            {
                "controller": f.controller,
                "inputs": dict(f.inputs),
                "outputs": dict(f.outputs),
                "firing": list(f.firing),
            }
            for f in decision.fuzzy
        ]
    return out


# ----------------------------------------------------------------------- the scene

_Z_WATER = -0.006
_Z_GOAL = 0.001
_Z_REGION = 0.002
_Z_CIRCLE = 0.004
_Z_PATH = 0.006
_BOX_HEIGHT = 0.06
_Z_FISH = 0.05
_Z_LABEL = 0.12
_CIRCLE_SEGS = 36
_RING_SEGS = 20
_REGION_SEGS = 20
_PATH_SEGS = 64
"""Segments of a circle, a situation ring, a semicircular region and a path: fine
enough for a top view of the tank, few enough for small files."""
_QUANTUM = 1.0 / 4096.0
"""Line and triangle points are rounded to multiples of this [m] (0.24 mm, well below a
pixel of a top view): a power of two leaves the low bits of each double zero, which
halves the compressed file. The JSON channels keep every number as logged."""
_THIN = 1.5
_THICK = 3.0
"""Line widths [px] (scale-invariant: the same at every zoom)."""
_LABEL_PX = 14.0


def _colour(rgb: RGB, alpha: float = 1.0) -> fm.Color:
    return fm.Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=alpha)


def _at(x: float, y: float, z: float, heading: float = 0.0) -> fm.Pose:
    """A pose in the tank frame: a point and a rotation by ``heading`` [rad] about +z."""
    return fm.Pose(
        position=fm.Vector3(x=x, y=y, z=z),
        orientation=fm.Quaternion(
            x=0.0, y=0.0, z=math.sin(heading / 2.0), w=math.cos(heading / 2.0)
        ),
    )


_ORIGIN = _at(0.0, 0.0, 0.0)


def _points(xy: np.ndarray, z: float) -> list[fm.Point3]:
    q = np.round(np.asarray(xy, dtype=float) / _QUANTUM) * _QUANTUM
    return [fm.Point3(x=x, y=y, z=z) for x, y in q.tolist()]


def _line(
    xy: np.ndarray,
    z: float,
    rgb: RGB,
    *,
    width: float = _THIN,
    kind: fm.LinePrimitiveLineType = fm.LinePrimitiveLineType.LineStrip,
    alpha: float = 1.0,
) -> fm.LinePrimitive:
    return fm.LinePrimitive(
        type=kind,
        pose=_ORIGIN,
        thickness=width,
        scale_invariant=True,
        points=_points(xy, z),
        color=_colour(rgb, alpha),
    )


def _dashed(xy: np.ndarray, z: float, rgb: RGB) -> fm.LinePrimitive:
    """Every :data:`~trials.palette.FORBIDDEN_DASH`-th segment of a polyline."""
    starts = np.arange(0, xy.shape[0] - 1, FORBIDDEN_DASH)
    pairs = np.stack([xy[starts], xy[starts + 1]], axis=1).reshape(-1, 2)
    return _line(pairs, z, rgb, kind=fm.LinePrimitiveLineType.LineList)


def _text(x: float, y: float, text: str, rgb: RGB) -> fm.TextPrimitive:
    return fm.TextPrimitive(
        pose=_at(x, y, _Z_LABEL),
        billboard=True,
        font_size=_LABEL_PX,
        scale_invariant=True,
        color=_colour(rgb),
        text=text,
    )


def _entity(ts: fm.Timestamp, name: str, **primitives: Any) -> fm.SceneEntity:
    return fm.SceneEntity(timestamp=ts, frame_id=FRAME, id=name, **primitives)


def scene_update(
    record: Mapping[str, Any],
    decision: Decision | None,
    config: Config,
    *,
    time_ns: int | None = None,
    palette: Palette = PALETTE,
) -> fm.SceneUpdate:
    """The ``/tank/scene`` message of a tick record: every entity, the empty ones too.

    Args:
        record: a tick record of :mod:`trials.log`.
        decision: the decision of that tick (the geometry it holds is drawn), or None.
        config: the run's configuration (tank, box and fish sizes, the goal radius).
        time_ns: the entities' timestamp [ns] (default: the record's ``t``).
    """
    p = palette
    t_ns = round(record["t"] * 1e9) if time_ns is None else time_ns
    ts = fm.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    box, fish_poses, _ = _drawn(record)
    logged = record["decision"]
    gx, gy = (float(v) for v in record["obs"]["goal"])
    tank = config.tank
    entities = []

    corners = np.array(
        [(0, 0), (tank.length_m, 0), (tank.length_m, tank.width_m), (0, tank.width_m)]
    )
    entities.append(
        _entity(
            ts,
            "tank",
            cubes=[
                fm.CubePrimitive(
                    pose=_at(0.5 * tank.length_m, 0.5 * tank.width_m, _Z_WATER - 0.005),
                    size=fm.Vector3(x=tank.length_m, y=tank.width_m, z=0.01),
                    color=_colour(p.water),
                )
            ],
            lines=[
                _line(corners, 0.0, p.wall, width=_THICK, kind=fm.LinePrimitiveLineType.LineLoop)
            ],
        )
    )
    r_goal = config.cca.goal_radius_m
    entities.append(
        _entity(
            ts,
            "goal",
            cylinders=[
                fm.CylinderPrimitive(
                    pose=_at(gx, gy, _Z_GOAL),
                    size=fm.Vector3(x=2 * r_goal, y=2 * r_goal, z=0.002),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=_colour(p.goal, 0.35),
                )
            ],
            spheres=[
                fm.SpherePrimitive(
                    pose=_at(gx, gy, _Z_GOAL),
                    size=fm.Vector3(x=0.04, y=0.04, z=0.04),
                    color=_colour(p.goal),
                )  # fmt: skip
            ],
        )
    )

    box_parts: dict[str, Any] = {}
    if box is not None:
        bc = config.box
        face = int(logged.get("face", 0))
        push = box.heading + face * math.pi / 2.0
        theta = logged.get("theta")
        dist = math.hypot(box.x - gx, box.y - gy)
        label = f"{dist:.2f} m to goal"
        if isinstance(theta, int | float) and math.isfinite(theta):
            label = f"θ {math.degrees(theta):+.0f}°  " + label
        lx, ly = box.to_world(0.5 * bc.length_m + 0.25, 0.0)
        box_parts = {
            "cubes": [
                fm.CubePrimitive(
                    pose=_at(box.x, box.y, 0.5 * _BOX_HEIGHT, box.heading),
                    size=fm.Vector3(x=bc.length_m, y=bc.width_m, z=_BOX_HEIGHT),
                    color=_colour(p.box),
                )
            ],
            "lines": [
                _line(
                    np.array(rectangle_corners(box, bc.length_m, bc.width_m)),
                    _BOX_HEIGHT + 0.001,
                    p.box_edge,
                    kind=fm.LinePrimitiveLineType.LineLoop,
                )
            ],
            "arrows": [
                fm.ArrowPrimitive(
                    pose=_at(box.x, box.y, _BOX_HEIGHT + 0.005, push),
                    shaft_length=0.14,
                    shaft_diameter=0.015,
                    head_length=0.06,
                    head_diameter=0.04,
                    color=_colour(p.box_arrow),
                )
            ],
            "texts": [_text(lx, ly, label, p.box_edge)],
        }
    entities.append(_entity(ts, "box", **box_parts))

    by_index = {f.index: f for f in decision.fish} if decision is not None else {}
    length, width = config.fish.length_m, config.fish.width_m
    for i, pose in enumerate(fish_poses):
        entry = logged["fish"][i] if i < len(logged["fish"]) else None
        dark = p.fish_dark[i % 2]
        body: dict[str, Any] = {}
        if pose is not None:
            tx, ty = pose.to_world(-length, 0.0)
            label = f"fish {i}"
            ring: list[fm.LinePrimitive] = []
            if entry is not None:
                role = Role(entry["role"])
                situation = Situation(entry["situation"])
                label += f" · {role.value} · {situation.value}"
                if entry.get("manual"):
                    label += " · manual"
                side = 1.0 if role is Role.LEFT else -1.0
                cx, cy = pose.to_world(RING_CENTRE_FL * length, 0.0)
                ring_c = Circle(cx, cy, RING_RADIUS_FL * length, LEFT)
                ring = [
                    _line(
                        circle_points(ring_c, _RING_SEGS)[:-1],
                        _Z_FISH,
                        p.of_situation(situation),
                        width=_THICK,
                        kind=fm.LinePrimitiveLineType.LineLoop,
                    )
                ]
            else:
                side = 1.0
            lx, ly = pose.to_world(-0.12, 0.12 * side)
            body = {
                "arrows": [
                    fm.ArrowPrimitive(
                        pose=_at(tx, ty, _Z_FISH, pose.heading),
                        shaft_length=0.7 * length,
                        shaft_diameter=width,
                        head_length=0.3 * length,
                        head_diameter=1.6 * width,
                        color=_colour(p.fish[i % 2]),
                    )
                ],
                "lines": ring,
                "texts": [_text(lx, ly, label, dark)],
            }
        entities.append(_entity(ts, f"fish/{i}", **body))
        plan: list[fm.LinePrimitive] = []
        fd = by_index.get(i)
        if fd is not None:
            plan += [
                _line(
                    circle_points(c, _CIRCLE_SEGS)[:-1],
                    _Z_CIRCLE,
                    dark,
                    kind=fm.LinePrimitiveLineType.LineLoop,
                )
                for c in fd.comfortable
            ]
            if fd.path is not None and fd.path.segments:
                plan.append(_line(sample_path(fd.path, _PATH_SEGS), _Z_PATH, dark, width=_THICK))
        entities.append(_entity(ts, f"plan/{i}", lines=plan))

    sides = {s.role: s for s in (decision.sides or ())} if decision is not None else {}
    for role in (Role.LEFT, Role.RIGHT):
        s = sides.get(role)
        parts: dict[str, Any] = {}
        if s is not None:
            rgb = p.side(role)
            pt = s.point
            # the semicircular region behind the attacking point
            rim = arc_points(
                Circle(pt.x, pt.y, s.region_radius, LEFT),
                pt.heading + math.pi / 2.0,
                math.pi,
                _REGION_SEGS,
            )
            fan = [(0, k, k + 1) for k in range(1, _REGION_SEGS + 1)]  # around the point
            parts = {
                "triangles": [
                    fm.TriangleListPrimitive(
                        pose=_ORIGIN,
                        points=_points(np.concatenate([[pt.xy], rim]), _Z_REGION),
                        color=_colour(rgb, 0.18),
                        indices=[k for tri in fan for k in tri],
                    )
                ],
                "lines": [
                    _line(rim, _Z_REGION, rgb, kind=fm.LinePrimitiveLineType.LineLoop),
                    *(_dashed(circle_points(c, _CIRCLE_SEGS), _Z_CIRCLE, rgb) for c in s.forbidden),
                ],
                "spheres": [
                    fm.SpherePrimitive(
                        pose=_at(pt.x, pt.y, _Z_PATH),
                        size=fm.Vector3(x=0.03, y=0.03, z=0.03),
                        color=_colour(rgb),
                    )  # fmt: skip
                ],
            }
        entities.append(_entity(ts, f"side/{role.value.lower()}", **parts))
    return fm.SceneUpdate(entities=entities)


# ---------------------------------------------------------------------- the writer


class McapWriter(RecordWriter):
    """Writes a trial log as MCAP for Foxglove (the topics of the module docstring).

    One :class:`foxglove.Context` per file, so two writers never share a channel. The
    messages are compressed in chunks of about 1 MB; :meth:`close` writes the last one
    and the summary (a writer that is killed leaves a file without them, which readers
    refuse at the cut: keep the JSON-lines log of a run that may be killed, and
    convert it). A write that fails (a full disk) is raised by the next
    :meth:`write` or by :meth:`close` as a :class:`McapError`.

    Args:
        path: the file (its folder is made; an existing file is replaced).
        config: the configuration of the run.

    Raises:
        McapError: the file cannot be written there (the message names it).
    """

    def __init__(self, path: str | os.PathLike[str], config: Config) -> None:
        super().__init__(config)
        self.path = Path(path)
        self._context = foxglove.Context()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._sink = _Sink(self.path)
        except OSError as e:
            raise McapError(path, f"cannot write an MCAP log there ({_why(e)})") from None
        # compression on this thread: a writer must not start threads of its own
        options = MCAPWriteOptions(compression_threads=0)
        self._file = foxglove.open_mcap(self._sink, context=self._context, writer_options=options)
        self._scene = SceneUpdateChannel(SCENE_TOPIC, context=self._context)
        self._channels: dict[str, foxglove.Channel] = {}
        self._header: Mapping[str, Any] | None = None
        self._last_ns: int | None = None
        self._live: Decision | None = None
        self._closed = False

    # --- the RecordWriter side ---------------------------------------------------------
    def write_tick(self, record: Mapping[str, Any], decision: Decision) -> None:
        """One control tick, drawn with the live decision's geometry."""
        self.write(record, decision=decision)

    def write(self, record: Mapping[str, Any], *, decision: Decision | None = None) -> None:
        """Write one record of :mod:`trials.log` as messages.

        Args:
            record: a header, tick, action or result record.
            decision: the tick's decision object, whose geometry the scene draws
                (:meth:`tick` passes the live one); without it the scene has the box,
                the fish, the goal and the labels only.

        Raises:
            ValueError: a record of another type, or one written after :meth:`close`.
        """
        if self._closed:
            raise ValueError(f"{self.path}: the MCAP log is closed")
        kind = record.get("type")
        if kind == "header":
            # held until the first record with a time, so the timeline starts there
            self._header = dict(record)
            return
        if kind not in ("tick", "action", "result"):
            raise ValueError(f"McapWriter: unknown record type {kind!r:.40}")
        # a result has no "t": it is stamped with the episode's time at its end
        ns = self._stamp(record.get("t", record.get("time_s")))
        self._write_header(ns)
        if kind == "tick":
            d = decision if decision is not None else self._live
            self._scene.log(scene_update(record, d, self._config, time_ns=ns), log_time=ns)
            for i, message in enumerate(fish_messages(record, d)):
                self._log(fish_topic(i), "fish", message, ns)
            self._log(BOX_TOPIC, "box", box_message(record), ns)
            self._log(DECISION_TOPIC, "decision", decision_message(record, d), ns)
        elif kind == "action":
            self._log(ACTIONS_TOPIC, "action", record, ns)
        else:
            self._log(RESULT_TOPIC, "result", record, ns)
        self._check()

    def close(self) -> None:
        """Write what is held and the file's summary; a second call does nothing.

        Raises:
            McapError: the file could not be written (a full disk); it is incomplete.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._write_header(self._last_ns or 0)
            for channel in self._channels.values():
                channel.close()
            self._scene.close()
            try:
                self._file.close()
            except RuntimeError as e:  # foxglove's error for a write that failed
                if self._sink.error is None:
                    raise McapError(self.path, f"writing the MCAP log failed ({e})") from None
            self._check()
        finally:
            self._sink.close()

    def _check(self) -> None:
        """Raise the first write error of the file (foxglove only logs it)."""
        e = self._sink.error
        if e is not None:
            raise McapError(self.path, f"writing the MCAP log failed ({_why(e)})")

    # --- inside ------------------------------------------------------------------------
    def _stamp(self, t: Any) -> int:
        """The log time [ns] of a record at world time ``t`` [s]: never earlier than the
        last one (an action logged between two ticks keeps the order of the file)."""
        last = self._last_ns or 0
        if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t):
            ns = max(round(t * 1e9), last)
        else:
            ns = last
        self._last_ns = ns
        return ns

    def _write_header(self, ns: int) -> None:
        if self._header is not None:
            self._log(HEADER_TOPIC, "header", self._header, ns)
            self._header = None

    def _log(self, topic: str, schema: str, message: Mapping[str, Any], ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            name, body = _SCHEMAS[schema]
            channel = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=name, encoding="jsonschema", data=json.dumps(body).encode("utf-8")
                ),
                message_encoding="json",
                context=self._context,
            )
            self._channels[topic] = channel
        channel.log(_json_bytes(message), log_time=ns)


def _why(e: OSError) -> str:
    return e.strerror or str(e) or type(e).__name__


class _Sink:
    """The file foxglove writes an MCAP into: a binary file that keeps the first error
    (foxglove logs a failed write as a warning and goes on; :meth:`McapWriter.write`
    raises it)."""

    def __init__(self, path: Path) -> None:
        self._fh = open(path, "wb")  # noqa: SIM115 (closed in close)
        self.error: OSError | None = None

    def write(self, data: bytes | bytearray) -> int:
        try:
            return self._fh.write(data)
        except OSError as e:
            self.error = self.error or e
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._fh.seek(offset, whence)

    def flush(self) -> None:
        try:
            self._fh.flush()
        except OSError as e:
            self.error = self.error or e
            raise

    def close(self) -> None:
        try:
            self._fh.close()
        except OSError as e:
            self.error = self.error or e


# --------------------------------------------------------------------- converting


@dataclass(frozen=True, slots=True)
class Conversion:
    """What :func:`convert_log` wrote.

    Attributes:
        source: the JSON-lines log read.
        path: the MCAP file written.
        ticks: ticks written (one scene message each).
        actions: operator actions written.
        redecided: ticks whose geometry was made again (the others have none: the
            controller raised, or the episode was over before the log ended).
        mismatches: ticks re-decided differently from the log (their scene shows the
            recomputed geometry; the per-fish channels are as logged).
        notes: what the reader skipped or did not find (:attr:`trials.log.TrialLog.notes`).
    """

    source: str
    path: str
    ticks: int
    actions: int
    redecided: int
    mismatches: int
    notes: tuple[str, ...]


def convert_log(
    source: str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    controller_factory: ControllerFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Conversion:
    """Convert a JSON-lines trial log to MCAP (``boxfish convert IN.jsonl OUT.mcap``).

    The log is read strictly (:func:`trials.log.read_log`), its decisions are made
    again from the logged observations (:func:`trials.redecide.redecide`) for the
    scene's geometry, and every record is written in order by a :class:`McapWriter`
    to a temporary file beside ``path``, renamed over it when complete: ``path`` is
    never left half written (a file it replaces keeps its mode).

    Args:
        source: the ``.jsonl`` log.
        path: the ``.mcap`` file to write (its folder is made).
        controller_factory: the controller that re-decides; default the paper's.
        progress: called with ``(ticks re-decided, ticks)``.

    Raises:
        trials.log.LogError: ``source`` cannot be read or is not a trial log (the
            message names the file and the line).
        McapError: ``path`` does not end in ``.mcap`` or cannot be written.
    """
    from trials.redecide import redecide

    out = Path(path)
    if out.suffix.lower() != ".mcap":
        raise McapError(path, "the output must end in .mcap (the suffix chooses the format)")
    where = os.fspath(source)
    log = read_log(where)
    decisions: dict[int, Decision | None] = {}
    mismatched: set[int] = set()
    if log.ticks:
        run = redecide(log, controller_factory=controller_factory, progress=progress)
        decisions = {tick.line: d for tick, d in zip(log.ticks, run.decisions)}
        mismatched = {log.ticks[m.tick].line for m in run.mismatches}
    # the records as written, by line (read_log has checked every one of them)
    data = Path(where).read_bytes()
    records, _ = parse_log_lines(
        data.splitlines(), where, ends_with_newline=data.endswith((b"\n", b"\r"))
    )
    ticks = actions = 0
    try:
        with atomic_file(out) as tmp:  # the one atomic writer: nothing half written stays
            writer = McapWriter(tmp, log.config)
            try:
                for line, record in records:
                    if record.get("type") == "tick":
                        if line not in decisions:
                            continue  # past the ticks read_log kept
                        writer.write(record, decision=decisions[line])
                        ticks += 1
                    else:
                        writer.write(record)
                        actions += record.get("type") == "action"
            finally:
                writer.close()
    except McapError as e:
        raise McapError(path, e.why) from None  # the output's name, not the temporary's
    except OSError as e:  # OUT is a folder, or its folder is read-only
        raise McapError(path, f"cannot write an MCAP log there ({_why(e)})") from None
    return Conversion(
        source=where,
        path=os.fspath(out),
        ticks=ticks,
        actions=actions,
        redecided=sum(d is not None for d in decisions.values()),
        mismatches=len(mismatched),
        notes=log.notes,
    )
