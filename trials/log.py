"""The trial log: one JSON object per line, written as the run goes and read back.

``boxfish trial --log out.jsonl`` (and every episode given a ``log_path``) writes:

- a **header**: ``{"type": "header", "version": 1, "scenario": {...}, "seed": S,
  "time_limit_s": T, "config": {...the whole config...}}``;
- one **tick** per control step: the world time ``t``; what the controller saw
  (``obs``: capture time, frame, box and fish as ``[x, y, heading, confidence, vx,
  vy]`` or null, goal); a summary of what it decided (``decision``: per fish its
  role, situation, behaviour, command, gears, W and path length; WL, WR, theta, goal
  reached, note); and, from a world that knows it, the ``truth`` (box and fish poses,
  fish speeds);
- in console recordings, an **action** for each operator action, between the ticks:
  ``{"type": "action", "t": T, "wall": UNIX_S, "who": "operator 127.0.0.1", "what":
  "goal", "detail": {...}}``; a fish an operator steered by hand at a tick has
  ``"manual": true`` in its decision entry (its command is the operator's);
- a **result** at the end: the trial JSON (:meth:`trials.results.TrialResult.to_json`).

:class:`RecordWriter` builds the records; :class:`LogWriter` writes them as JSON lines
and :class:`trials.mcap.McapWriter` as MCAP (:func:`open_writer` picks by suffix).

Every line is flushed when written, so a run that is killed leaves a log that reads
up to its last whole line; :func:`read_log` skips an incomplete last line (one with no
line end after it) and says so. Anything else that is not what the format says (a line
that is not JSON or not an object, a missing key or one of the wrong type, a tick not
strictly later than the one before, a record after the result) is a :class:`LogError`
whose message starts with ``file:line:``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from core.config import REMOVED_KEYS, Config, ConfigError, config_from_dict, config_to_dict
from core.decision import Decision, Role, Situation
from core.geometry import Pose
from core.world import GroundTruth, MotionCommand, Observation, Scenario, Tracked
from hw.gears import Gears, to_gears
from trials.results import TrialTrace, make_trace

__all__ = [
    "LOG_VERSION",
    "MAX_LOG_BYTES",
    "LogError",
    "LogWriter",
    "LoggedAction",
    "LoggedFish",
    "LoggedTick",
    "LoggedTruth",
    "RecordWriter",
    "TrialLog",
    "action_record",
    "open_writer",
    "parse_log_lines",
    "read_log",
    "tick_record",
]

LOG_VERSION = 1
MAX_LOG_BYTES = 512 * 1024 * 1024
"""Larger files are refused (a 180 s trial at 10 Hz is about 2 MB)."""


class LogError(ValueError):
    """A log that cannot be read; the message names the file and, where there is one,
    the line (``out.jsonl:7: not JSON (...)``)."""


# ------------------------------------------------------------------------ writing


def _pose(p: Pose) -> list[float]:
    return [p.x, p.y, p.heading]


def _tracked_json(t: Tracked | None) -> list[float] | None:
    if t is None:
        return None
    return [t.pose.x, t.pose.y, t.pose.heading, t.confidence, t.velocity[0], t.velocity[1]]


def _scenario_json(s: Scenario) -> dict[str, Any]:
    return {
        "name": s.name,
        "box": _pose(s.box),
        "goal": list(s.goal),
        "fish": [_pose(f) for f in s.fish],
    }


class RecordWriter:
    """Builds the log's records and hands each to :meth:`write`, as one plain dict.

    The one place the records are built: :class:`LogWriter` writes them as JSON lines,
    :class:`trials.mcap.McapWriter` as MCAP messages, and the console's recorder queues
    them for its writer thread. Subclasses implement :meth:`write` and :meth:`close`.

    Args:
        config: the configuration of the run (the header holds all of it; the gears of
            each command are mapped with its fish tables).
    """

    def __init__(self, config: Config) -> None:
        self._config = config

    def write(self, record: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def header(self, scenario: Scenario, seed: int, time_limit_s: float, **extra: Any) -> None:
        """The first record. ``extra`` keys (the console's ``world``, ``started``) are
        kept as written; readers ignore keys they do not know."""
        self.write(
            {
                "type": "header",
                "version": LOG_VERSION,
                "scenario": _scenario_json(scenario),
                "seed": seed,
                "time_limit_s": time_limit_s,
                "config": config_to_dict(self._config),
                **extra,
            }
        )

    def tick(
        self,
        t: float,
        obs: Observation,
        decision: Decision,
        truth: GroundTruth | None,
        manual: Sequence[int] = (),
    ) -> None:
        """One control tick. ``manual``: the fish an operator steered by hand this tick
        (their command is the operator's; the record says ``"manual": true``)."""
        self.write_tick(tick_record(self._config, t, obs, decision, truth, manual), decision)

    def write_tick(self, record: Mapping[str, Any], decision: Decision) -> None:
        """Write a tick record; ``decision`` is the live one it was built from, for a
        writer that draws more than the record holds (the MCAP scene's geometry)."""
        self.write(record)

    def action(self, t: float, who: str, what: str, detail: Mapping[str, Any]) -> None:
        """An operator's action at world time ``t`` (``what``: a short kind such as
        ``goal``, ``drag``, ``fuzzy``, ``manual``, ``stop``; ``detail``: JSON data)."""
        self.write(action_record(t, who, what, detail))

    def result(self, result_json: Mapping[str, Any]) -> None:
        self.write({"type": "result", **result_json})


def tick_record(
    config: Config,
    t: float,
    obs: Observation,
    decision: Decision,
    truth: GroundTruth | None,
    manual: Sequence[int] = (),
) -> dict[str, Any]:
    """The tick record of the format (module docstring) as a plain dict."""
    fish = []
    for fd in decision.fish:
        g = to_gears(fd.command, config.fish_for(fd.index))
        entry: dict[str, Any] = {
            "role": fd.role.value,
            "situation": fd.situation.value,
            "behaviour": fd.behaviour,
            "command": [fd.command.speed, fd.command.turn_rate],
            "gears": [g.speed_gear, g.direction_gear, g.turn_mode],
            "cost": fd.cost,
            "path_m": fd.path.length if fd.path is not None else None,
        }
        if fd.index in manual:
            entry["manual"] = True
        fish.append(entry)
    record: dict[str, Any] = {
        "type": "tick",
        "t": t,
        "obs": {
            "t": obs.time_s,
            "frame": obs.frame,
            "box": _tracked_json(obs.box),
            "fish": [_tracked_json(f) for f in obs.fish],
            "goal": list(obs.goal),
        },
        "decision": {
            "fish": fish,
            "WL": decision.WL,
            "WR": decision.WR,
            "theta": decision.theta,
            "goal_reached": decision.goal_reached,
            "note": decision.note,
            "face": decision.face,
        },
    }
    if truth is not None:
        record["truth"] = {
            "box": _pose(truth.box),
            "fish": [_pose(p) for p in truth.fish_poses],
            "speed": list(truth.fish_speeds),
        }
    return record


def action_record(t: float, who: str, what: str, detail: Mapping[str, Any]) -> dict[str, Any]:
    """The action record of the format as a plain dict (``wall``: the Unix time now)."""
    return {
        "type": "action",
        "t": t,
        "wall": time.time(),
        "who": who,
        "what": what,
        "detail": dict(detail),
    }


class LogWriter(RecordWriter):
    """Writes a trial log, one flushed JSON line per record.

    Args:
        path: the file (its folder is made; an existing file is replaced).
        config: the configuration of the run.
    """

    def __init__(self, path: str | os.PathLike[str], config: Config) -> None:
        super().__init__(config)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] = open(path, "w", encoding="utf-8")  # noqa: SIM115 (closed in close)

    def write(self, record: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def open_writer(path: str | os.PathLike[str], config: Config) -> RecordWriter:
    """The writer the file's suffix asks for: ``.mcap`` is MCAP for Foxglove
    (:class:`trials.mcap.McapWriter`), anything else the JSON-lines log."""
    if Path(path).suffix.lower() == ".mcap":
        from trials.mcap import McapWriter  # foxglove-sdk is loaded only when asked for

        return McapWriter(path, config)
    return LogWriter(path, config)


# ------------------------------------------------------------------------ reading


@dataclass(frozen=True, slots=True)
class LoggedFish:
    """What the log says one fish was told at one tick."""

    role: Role
    situation: Situation
    command: MotionCommand
    gears: Gears | None
    behaviour: str
    manual: bool = False
    """Steered by an operator's hand that tick (the command is the operator's)."""


@dataclass(frozen=True, slots=True)
class LoggedAction:
    """An operator's action as a console recording logged it.

    Attributes:
        line: its line in the file.
        time_s: world time [s] when it was applied.
        wall: Unix time [s] when it was applied.
        who: who made it (``operator 127.0.0.1``, ``console``).
        what: its kind (``goal``, ``drag``, ``fuzzy``, ``manual``, ``stop``, ...).
        detail: its data, as logged.
    """

    line: int
    time_s: float
    wall: float
    who: str
    what: str
    detail: Mapping[str, Any]

    def describe(self) -> str:
        """One line for a timeline: ``12.3 s  operator 127.0.0.1: goal (1.20, 0.80)``."""
        text = self.detail.get("text") if isinstance(self.detail, Mapping) else None
        tail = f" {text}" if isinstance(text, str) and text else ""
        return f"{self.time_s:.1f} s  {self.who}: {self.what}{tail}"


@dataclass(frozen=True, slots=True)
class LoggedTruth:
    """The true state a log recorded at one tick (a :class:`core.world.GroundTruth`)."""

    box: Pose
    fish_poses: tuple[Pose, ...]
    fish_speeds: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class LoggedTick:
    """One control tick as logged.

    Attributes:
        line: its line in the file (1 = the header).
        time_s: world time of the tick [s].
        observation: what the controller saw, rebuilt.
        truth: true poses ``(box, fish 0, fish 1)`` from a world that knew them, or None.
        speeds: actual speed of each fish [m/s]: the true one, else the tracker's.
        fish: the logged per-fish decisions, in fish-index order.
        theta: box heading minus goal bearing [rad] as logged.
        goal_reached: as logged.
        note: the decision's note as logged.
        face: the face pushed (``Decision.face``; 0 in logs from before it was logged).
    """

    line: int
    time_s: float
    observation: Observation
    truth: tuple[Pose, ...] | None
    speeds: tuple[float, float]
    fish: tuple[LoggedFish, ...]
    theta: float
    goal_reached: bool
    note: str
    face: int = 0

    @property
    def ground_truth(self) -> LoggedTruth | None:
        """The logged truth as a :class:`core.world.GroundTruth`, or None."""
        if self.truth is None:
            return None
        return LoggedTruth(self.truth[0], tuple(self.truth[1:]), tuple(self.speeds))


@dataclass(frozen=True)
class TrialLog:
    """A trial log read back.

    Attributes:
        path: the file.
        header: the header record as written.
        config: the configuration the run had (from the header).
        scenario: the starting layout (from the header).
        seed: the world's seed.
        time_limit_s: the run's time limit [s].
        ticks: every complete tick, in order (possibly none).
        result: the result record, or None when the run did not finish.
        actions: the operators' actions (console recordings), in order.
        notes: what the reader skipped or did not find (an incomplete last line, no
            result line).
    """

    path: str
    header: Mapping[str, Any]
    config: Config
    scenario: Scenario
    seed: int
    time_limit_s: float
    ticks: tuple[LoggedTick, ...]
    result: Mapping[str, Any] | None
    notes: tuple[str, ...] = ()
    actions: tuple[LoggedAction, ...] = ()

    def trace(self) -> TrialTrace:
        """The true poses (the camera's where the log has no truth) for plotting."""
        times, boxes, fish = [], [], []
        for tick in self.ticks:
            if tick.truth is not None:
                box, fp = tick.truth[0], tuple(tick.truth[1:])
            else:
                ob = tick.observation
                if ob.box is None or any(f is None for f in ob.fish):
                    continue
                box = ob.box.pose
                fp = tuple(f.pose for f in ob.fish if f is not None)
            times.append(tick.time_s)
            boxes.append(box)
            fish.append(fp)
        goal = self.ticks[-1].observation.goal if self.ticks else self.scenario.goal
        face = self.ticks[-1].face if self.ticks else 0
        goal_xy = (float(goal[0]), float(goal[1]))
        return make_trace(self.config, times, boxes, fish, goal_xy, face)


def parse_log_lines(
    lines: Sequence[bytes | str],
    where: str | os.PathLike[str],
    *,
    ends_with_newline: bool | None = None,
) -> tuple[list[tuple[int, Any]], int | None]:
    """The JSON records of a log with their line numbers, and the number of an
    incomplete last line that was skipped (a killed run dies mid-line).

    Args:
        lines: the file's lines, without their line ends.
        where: the file, for the messages.
        ends_with_newline: whether the file ends with a line end. A writer writes each
            line with its line end, so a killed one leaves a last line without one: only
            such a line is skipped when it is not JSON; a bad last line that was ended
            is an error like any other. None (not known): any bad last line is skipped.

    Raises:
        LogError: a line that is not UTF-8 or not JSON (but the incomplete last one),
            naming file:line.
    """
    records: list[tuple[int, Any]] = []
    last_i = len(lines) - 1
    while last_i >= 0 and not lines[last_i].strip():
        last_i -= 1  # blank lines after the last record
    cut_allowed = ends_with_newline is not True
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        last = i == last_i and cut_allowed
        try:
            text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
            records.append((i + 1, json.loads(text)))
        except UnicodeDecodeError:
            if last:
                return records, i + 1
            raise LogError(f"{where}:{i + 1}: not UTF-8 text") from None
        except json.JSONDecodeError as e:
            if last:
                return records, i + 1  # the run died while writing its last line
            raise LogError(f"{where}:{i + 1}: not JSON ({e.msg}, column {e.colno})") from None
        except RecursionError:  # [[[[... nested deeper than the parser goes
            raise LogError(f"{where}:{i + 1}: not a log record (nested too deep)") from None
    return records, None


def _lines(path: str) -> tuple[list[bytes], bool]:
    """The file's lines and whether it ends with a line end."""
    p = Path(path)
    try:
        if p.is_dir():
            raise LogError(f"{path}: a directory, not a trial log")
        size = p.stat().st_size
        if size > MAX_LOG_BYTES:
            raise LogError(
                f"{path}: {size / 1e6:.0f} MB, larger than a trial log can be "
                f"({MAX_LOG_BYTES / 1e6:.0f} MB)"
            )
        with p.open("rb") as fh:
            # at most one byte more than allowed: a device such as /dev/zero never ends
            data = fh.read(MAX_LOG_BYTES + 1)
        if len(data) > MAX_LOG_BYTES:
            raise LogError(f"{path}: larger than a trial log can be ({MAX_LOG_BYTES / 1e6:.0f} MB)")
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except PermissionError:
        raise LogError(f"{path}: permission denied") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read it ({e.strerror or e})") from None
    return data.splitlines(), data.endswith((b"\n", b"\r"))


def _why(e: Exception) -> str:
    if isinstance(e, KeyError):
        return f"no {e.args[0]!r}"
    return str(e) or type(e).__name__


# The checkers below raise KeyError (a missing key), ValueError or TypeError with what
# is wrong; read_log names the file, the line and the record around the message.


def _json_kind(value: Any) -> str:
    """What JSON calls the type of a parsed value."""
    if isinstance(value, bool):
        return "boolean"
    names = {list: "array", str: "string", int: "number", float: "number", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _num(value: Any, what: str, *, finite: bool = True) -> float:
    """A JSON number (not a boolean), finite unless ``finite`` is False."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{what} is not a number: {value!r:.40}")
    if finite and not math.isfinite(value):
        raise ValueError(f"{what} is not finite: {value!r}")
    return float(value)


def _opt_num(value: Any, what: str) -> float:
    """A number, NaN or inf (a logged cost, theta) or null (NaN)."""
    return math.nan if value is None else _num(value, what, finite=False)


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{what} is not a whole number: {value!r:.40}")
    return value


def _str(value: Any, what: str) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{what} is not a string: {value!r:.40}")
    return value


def _obj(value: Any, what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ValueError(f"{what!r} is not an object")
    return value


def _list(value: Any, what: str, n: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        raise ValueError(f"{what} is not a list")
    if n is not None and len(value) != n:
        raise ValueError(f"{what} has {len(value)} entries, not {n}")
    return value


def _floats(value: Any, n: int, what: str, *, finite: int | None = None) -> tuple[float, ...]:
    """Exactly ``n`` numbers; the first ``finite`` (default: all) must be finite."""
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ValueError(f"{what} needs {n} numbers, got {value!r:.60}")
    k = n if finite is None else finite
    return tuple(_num(v, f"{what}[{i}]", finite=i < k) for i, v in enumerate(value))


def _pose_of(value: Any, what: str) -> Pose:
    return Pose(*_floats(value, 3, what))


def _tracked(value: Any, what: str) -> Tracked | None:
    """``[x, y, heading, confidence, vx, vy]`` as :class:`LogWriter` writes it, or null
    (the pose and the confidence finite)."""
    if value is None:
        return None
    x, y, h, conf, vx, vy = _floats(value, 6, what, finite=4)
    return Tracked(Pose(x, y, h), conf, (vx, vy))


def _fish_record(value: Any, i: int) -> LoggedFish:
    if not isinstance(value, Mapping):
        raise ValueError(f"decision fish {i} is not an object")
    v, w = _floats(value["command"], 2, f"fish {i} command")
    g = value.get("gears")
    gears = None
    if g is not None:
        gears = Gears(*(_int(x, f"fish {i} gears") for x in _list(g, f"fish {i} gears", 3)))
    return LoggedFish(
        role=Role(_str(value["role"], f"fish {i} role")),
        situation=Situation(_str(value["situation"], f"fish {i} situation")),
        command=MotionCommand(v, w),
        gears=gears,
        behaviour=_str(value.get("behaviour", ""), f"fish {i} behaviour"),
        manual=_bool(value.get("manual", False), f"fish {i} manual"),
    )


def _bool(value: Any, what: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{what} is not true or false: {value!r:.40}")
    return value


def _action(rec: Mapping[str, Any], line: int) -> LoggedAction:
    t = _num(rec["t"], "t")
    if t < 0.0:
        raise ValueError(f"t is negative: {t!r}")
    return LoggedAction(
        line=line,
        time_s=t,
        wall=_num(rec["wall"], "wall"),
        who=_str(rec["who"], "who"),
        what=_str(rec["what"], "what"),
        detail=_obj(rec["detail"], "detail"),
    )


def _tick(rec: Mapping[str, Any], line: int, n_fish: int) -> LoggedTick:
    t = _num(rec["t"], "t")
    if t < 0.0:
        raise ValueError(f"t is negative: {t!r}")
    o = _obj(rec["obs"], "obs")
    gx, gy = _floats(o["goal"], 2, "obs goal")
    obs = Observation(
        time_s=_num(o["t"], "obs t"),
        frame=_int(o["frame"], "obs frame"),
        box=_tracked(o["box"], "obs box"),
        fish=tuple(
            _tracked(f, f"obs fish {i}") for i, f in enumerate(_list(o["fish"], "obs fish", n_fish))
        ),
        goal=(gx, gy),
    )
    d = _obj(rec["decision"], "decision")
    fish = tuple(
        _fish_record(f, i) for i, f in enumerate(_list(d["fish"], "decision fish", n_fish))
    )
    truth: tuple[Pose, ...] | None = None
    speeds: list[float] = [
        math.hypot(*f.velocity) if f is not None else math.nan for f in obs.fish[:2]
    ]
    tr = rec.get("truth")
    if tr is not None:
        tr = _obj(tr, "truth")
        truth = (_pose_of(tr["box"], "truth box"),) + tuple(
            _pose_of(p, f"truth fish {i}")
            for i, p in enumerate(_list(tr["fish"], "truth fish", n_fish))
        )
        if tr.get("speed") is not None:
            speeds = [
                _num(s, f"truth speed[{i}]", finite=False)
                for i, s in enumerate(_list(tr["speed"], "truth speed", n_fish))
            ][:2]
    while len(speeds) < 2:
        speeds.append(math.nan)
    for k in ("WL", "WR"):
        _opt_num(d.get(k), k)
    goal_reached = d.get("goal_reached", False)
    if not isinstance(goal_reached, bool):
        raise ValueError(f"goal_reached is not true or false: {goal_reached!r:.40}")
    return LoggedTick(
        line=line,
        time_s=t,
        observation=obs,
        truth=truth,
        speeds=(speeds[0], speeds[1]),
        fish=fish,
        theta=_opt_num(d.get("theta"), "theta"),
        goal_reached=goal_reached,
        note=_str(d.get("note", ""), "note"),
        face=_int(d.get("face", 0), "face"),
    )


def _scenario(value: Any) -> Scenario:
    value = _obj(value, "scenario")
    gx, gy = _floats(value["goal"], 2, "scenario goal")
    fish = _list(value["fish"], "scenario fish")
    if not fish:
        raise ValueError("scenario fish is empty")
    return Scenario(
        name=_str(value["name"], "scenario name"),
        box=_pose_of(value["box"], "scenario box"),
        goal=(gx, gy),
        fish=tuple(_pose_of(f, f"scenario fish {i}") for i, f in enumerate(fish)),
    )


def _result(rec: Mapping[str, Any]) -> dict[str, Any]:
    """The result record: what its readers (the replay, the plot) take from it checked."""
    if not isinstance(rec.get("success"), bool):
        raise ValueError(f"'success' is not true or false: {rec.get('success')!r:.40}")
    if _num(rec["time_s"], "time_s") < 0.0:
        raise ValueError(f"time_s is negative: {rec['time_s']!r}")
    return dict(rec)


def _migrated(config: Any) -> Any:
    """A logged config as this version reads it: logs written before the time limit
    moved to ``episode.time_limit_s`` hold it as ``sim.time_limit_s``, and keys since
    removed (``core.config.REMOVED_KEYS``) are dropped: the run is re-decided with the
    code as it is now, and any difference shows as a mismatch."""
    if not isinstance(config, Mapping):
        return config
    config = {
        name: (
            {k: v for k, v in section.items() if f"{name}.{k}" not in REMOVED_KEYS}
            if isinstance(section, Mapping)
            else section
        )
        for name, section in config.items()
    }
    sim = config.get("sim")
    if isinstance(sim, Mapping) and "time_limit_s" in sim:
        sim = dict(sim)
        episode = dict(config.get("episode") or {})
        episode.setdefault("time_limit_s", sim.pop("time_limit_s"))
        config = {**config, "sim": sim, "episode": episode}
    return config


def read_log(path: str | os.PathLike[str]) -> TrialLog:
    """Read a trial log, strictly: every line is checked.

    The first line is a header of this version; then ticks, strictly later in ``t``
    one after another (a duplicate or an earlier one is an error); then at most one
    result, the last record. Each record is a JSON object whose ``type`` is one of
    those, with the keys the format gives it, of the right types. The one thing
    recovered is a last line a killed writer left incomplete (no line end after it):
    it is skipped and a note says so.

    Raises:
        LogError: the file is missing, unreadable or too large, or a line is not what
            the format says; the message starts ``{file}:{line}:`` (``{file}:`` for the
            file as a whole).
    """
    where = os.fspath(path)
    lines, ended = _lines(where)
    records, skipped = parse_log_lines(lines, where, ends_with_newline=ended)
    if not records:
        if skipped is not None:
            raise LogError(f"{where}:{skipped}: not a boxfish trial log (not a JSON header)")
        raise LogError(f"{where}: empty, not a boxfish trial log")
    line0, header = records[0]
    if not isinstance(header, Mapping) or header.get("type") != "header":
        raise LogError(f"{where}:{line0}: not a boxfish trial log (no header line)")
    version = header.get("version")
    if version != LOG_VERSION or isinstance(version, bool):
        raise LogError(
            f"{where}:{line0}: log version {version!r}; this version of boxfish reads "
            f"version {LOG_VERSION}"
        )
    try:
        config = config_from_dict(_migrated(_obj(header["config"], "config")))
        scenario = _scenario(header["scenario"])
        seed = _int(header["seed"], "seed")
        limit = _num(header["time_limit_s"], "time_limit_s")
        if limit <= 0.0:
            raise ValueError(f"time_limit_s is not positive: {limit!r}")
    except ConfigError as e:
        raise LogError(f"{where}:{line0}: config: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{where}:{line0}: malformed header ({_why(e)})") from None

    n_fish = len(scenario.fish)
    ticks: list[LoggedTick] = []
    actions: list[LoggedAction] = []
    result: Mapping[str, Any] | None = None
    result_line = 0
    for line, rec in records[1:]:
        if not isinstance(rec, Mapping):
            raise LogError(
                f"{where}:{line}: not a log record (a JSON {_json_kind(rec)}, not an object)"
            )
        kind = rec.get("type")
        if result is not None:
            raise LogError(
                f"{where}:{line}: a record after the result (line {result_line}), which ends a log"
            )
        if kind == "tick":
            try:
                tick = _tick(rec, line, n_fish)
            except (KeyError, IndexError, TypeError, ValueError) as e:
                raise LogError(f"{where}:{line}: malformed tick ({_why(e)})") from None
            if ticks and tick.time_s <= ticks[-1].time_s:
                prev = ticks[-1]
                what = "a second tick at" if tick.time_s == prev.time_s else "time goes back:"
                raise LogError(
                    f"{where}:{line}: {what} {tick.time_s} s (line {prev.line}: "
                    f"{prev.time_s} s); ticks are strictly later one after another"
                )
            ticks.append(tick)
        elif kind == "action":
            try:
                act = _action(rec, line)
            except (KeyError, TypeError, ValueError) as e:
                raise LogError(f"{where}:{line}: malformed action ({_why(e)})") from None
            if actions and act.time_s < actions[-1].time_s:
                raise LogError(
                    f"{where}:{line}: time goes back: action at {act.time_s} s "
                    f"(line {actions[-1].line}: {actions[-1].time_s} s)"
                )
            actions.append(act)
        elif kind == "result":
            try:
                result = _result(rec)
            except (KeyError, TypeError, ValueError) as e:
                raise LogError(f"{where}:{line}: malformed result ({_why(e)})") from None
            result_line = line
        elif kind == "header":
            raise LogError(f"{where}:{line}: a second header (two logs in one file?)")
        elif kind is None:
            raise LogError(
                f"{where}:{line}: a record with no 'type' (header, tick, action or result)"
            )
        else:
            raise LogError(
                f"{where}:{line}: unknown record type {kind!r:.40} (header, tick, action or result)"
            )
    notes: list[str] = []
    if skipped is not None:
        notes.append(
            f"line {skipped} is incomplete (the run stopped while writing it): "
            f"read up to line {skipped - 1}"
        )
    if result is None:
        notes.append("no result line: the run did not finish")
    return TrialLog(
        path=where,
        header=header,
        config=config,
        scenario=scenario,
        seed=seed,
        time_limit_s=limit,
        ticks=tuple(ticks),
        result=result,
        notes=tuple(notes),
        actions=tuple(actions),
    )
