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
- a **result** at the end: the trial JSON (:meth:`trials.results.TrialResult.to_json`).

Every line is flushed when written, so a run that is killed leaves a log that reads
up to its last whole line; :func:`read_log` skips an incomplete last line and says so.
A line before the last that is not JSON, or a record that is not what the format says,
is a :class:`LogError` naming the file and the line.
"""

from __future__ import annotations

import json
import math
import os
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
    "LoggedFish",
    "LoggedTick",
    "LoggedTruth",
    "TrialLog",
    "parse_log_lines",
    "read_log",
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


class LogWriter:
    """Writes a trial log, one flushed JSON line per record.

    Args:
        path: the file (its folder is made; an existing file is replaced).
        config: the configuration of the run (the header holds all of it; the gears of
            each command are mapped with its fish tables).
    """

    def __init__(self, path: str | os.PathLike[str], config: Config) -> None:
        self._config = config
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] = open(path, "w", encoding="utf-8")  # noqa: SIM115 (closed in close)

    def write(self, record: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def header(self, scenario: Scenario, seed: int, time_limit_s: float) -> None:
        self.write(
            {
                "type": "header",
                "version": LOG_VERSION,
                "scenario": _scenario_json(scenario),
                "seed": seed,
                "time_limit_s": time_limit_s,
                "config": config_to_dict(self._config),
            }
        )

    def tick(
        self, t: float, obs: Observation, decision: Decision, truth: GroundTruth | None
    ) -> None:
        fish_cfg = self._config.fish
        fish = []
        for fd in decision.fish:
            g = to_gears(fd.command, fish_cfg)
            fish.append(
                {
                    "role": fd.role.value,
                    "situation": fd.situation.value,
                    "behaviour": fd.behaviour,
                    "command": [fd.command.speed, fd.command.turn_rate],
                    "gears": [g.speed_gear, g.direction_gear, g.turn_mode],
                    "cost": fd.cost,
                    "path_m": fd.path.length if fd.path is not None else None,
                }
            )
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
        self.write(record)

    def result(self, result_json: Mapping[str, Any]) -> None:
        self.write({"type": "result", **result_json})

    def close(self) -> None:
        self._fh.close()


# ------------------------------------------------------------------------ reading


@dataclass(frozen=True, slots=True)
class LoggedFish:
    """What the log says one fish was told at one tick."""

    role: Role
    situation: Situation
    command: MotionCommand
    gears: Gears | None
    behaviour: str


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
    lines: Sequence[bytes | str], where: str | os.PathLike[str]
) -> tuple[list[tuple[int, Any]], int | None]:
    """The JSON records of a log with their line numbers, and the number of an
    incomplete last line that was skipped (a killed run dies mid-line).

    Raises:
        LogError: a line before the last is not UTF-8 or not JSON, naming file:line.
    """
    records: list[tuple[int, Any]] = []
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        last = i == len(lines) - 1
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
    return records, None


def _lines(path: str) -> list[bytes]:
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
        data = p.read_bytes()
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except PermissionError:
        raise LogError(f"{path}: permission denied") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read it ({e.strerror or e})") from None
    return data.splitlines()


def _why(e: Exception) -> str:
    if isinstance(e, KeyError):
        return f"no {e.args[0]!r}"
    return str(e) or type(e).__name__


def _floats(value: Any, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) < n:
        raise ValueError(f"{what} needs {n} numbers, got {value!r:.60}")
    return tuple(float(v) for v in value[:n])


def _pose_of(value: Any, what: str) -> Pose:
    return Pose(*_floats(value, 3, what))


def _tracked(value: Any, what: str) -> Tracked | None:
    """``[x, y, heading, confidence, vx, vy]`` as :class:`LogWriter` writes it, or null."""
    if value is None:
        return None
    x, y, h, conf, vx, vy = _floats(value, 6, what)
    return Tracked(Pose(x, y, h), conf, (vx, vy))


def _fish_record(value: Any, i: int) -> LoggedFish:
    if not isinstance(value, Mapping):
        raise ValueError(f"decision fish {i} is not an object")
    v, w = _floats(value["command"], 2, f"fish {i} command")
    g = value.get("gears")
    gears = Gears(*(int(x) for x in _floats(g, 3, f"fish {i} gears"))) if g is not None else None
    return LoggedFish(
        role=Role(value["role"]),
        situation=Situation(value["situation"]),
        command=MotionCommand(v, w),
        gears=gears,
        behaviour=str(value.get("behaviour", "")),
    )


def _tick(rec: Mapping[str, Any], line: int) -> LoggedTick:
    o = rec["obs"]
    if not isinstance(o, Mapping):
        raise ValueError("'obs' is not an object")
    if not isinstance(o["fish"], list):
        raise ValueError("obs 'fish' is not a list")
    gx, gy = _floats(o["goal"], 2, "obs goal")
    obs = Observation(
        time_s=float(o["t"]),
        frame=int(o["frame"]),
        box=_tracked(o["box"], "obs box"),
        fish=tuple(_tracked(f, f"obs fish {i}") for i, f in enumerate(o["fish"])),
        goal=(gx, gy),
    )
    d = rec["decision"]
    if not isinstance(d, Mapping) or not isinstance(d["fish"], list):
        raise ValueError("'decision' has no list of fish")
    fish = tuple(_fish_record(f, i) for i, f in enumerate(d["fish"]))
    truth: tuple[Pose, ...] | None = None
    speeds: list[float] = [
        math.hypot(*f.velocity) if f is not None else math.nan for f in obs.fish[:2]
    ]
    tr = rec.get("truth")
    if tr is not None:
        truth = (_pose_of(tr["box"], "truth box"),) + tuple(
            _pose_of(p, f"truth fish {i}") for i, p in enumerate(tr["fish"])
        )
        if tr.get("speed") is not None:
            speeds = [float(s) for s in tr["speed"][:2]]
    while len(speeds) < 2:
        speeds.append(math.nan)
    theta = d.get("theta")
    return LoggedTick(
        line=line,
        time_s=float(rec["t"]),
        observation=obs,
        truth=truth,
        speeds=(speeds[0], speeds[1]),
        fish=fish,
        theta=float(theta) if theta is not None else math.nan,
        goal_reached=bool(d.get("goal_reached", False)),
        note=str(d.get("note", "")),
        face=int(d.get("face", 0)),
    )


def _scenario(value: Any) -> Scenario:
    if not isinstance(value, Mapping):
        raise ValueError("'scenario' is not an object")
    gx, gy = _floats(value["goal"], 2, "scenario goal")
    return Scenario(
        name=str(value["name"]),
        box=_pose_of(value["box"], "scenario box"),
        goal=(gx, gy),
        fish=tuple(_pose_of(f, f"scenario fish {i}") for i, f in enumerate(value["fish"])),
    )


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
    """Read a trial log. An incomplete last line (a killed run) is skipped and noted.

    Raises:
        LogError: the file is missing, unreadable or too large, a line before the last
            is not JSON, the first record is not a header of this version, its config is
            not valid, or a tick is malformed; the message names the file and the line.
    """
    where = os.fspath(path)
    records, skipped = parse_log_lines(_lines(where), where)
    if not records:
        if skipped is not None:
            raise LogError(f"{where}:{skipped}: not a boxfish trial log (not a JSON header)")
        raise LogError(f"{where}: empty, not a boxfish trial log")
    line0, header = records[0]
    if not isinstance(header, Mapping) or header.get("type") != "header":
        raise LogError(f"{where}:{line0}: not a boxfish trial log (no header line)")
    version = header.get("version")
    if version != LOG_VERSION:
        raise LogError(
            f"{where}:{line0}: log version {version!r}; this version of boxfish reads "
            f"version {LOG_VERSION}"
        )
    try:
        config = config_from_dict(_migrated(header.get("config", {})))
        scenario = _scenario(header["scenario"])
        seed = int(header.get("seed", 0))
        limit = float(header.get("time_limit_s", config.episode.time_limit_s))
    except ConfigError as e:
        raise LogError(f"{where}:{line0}: config: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{where}:{line0}: malformed header ({_why(e)})") from None

    ticks: list[LoggedTick] = []
    result: Mapping[str, Any] | None = None
    for line, rec in records[1:]:
        if not isinstance(rec, Mapping):
            raise LogError(f"{where}:{line}: not a log record (a JSON object)")
        kind = rec.get("type")
        if kind == "tick":
            try:
                tick = _tick(rec, line)
            except (KeyError, IndexError, TypeError, ValueError) as e:
                raise LogError(f"{where}:{line}: malformed tick ({_why(e)})") from None
            if ticks and tick.time_s < ticks[-1].time_s:
                raise LogError(
                    f"{where}:{line}: time goes back ({tick.time_s} s after {ticks[-1].time_s} s)"
                )
            ticks.append(tick)
        elif kind == "result":
            result = dict(rec)
        elif kind == "header":
            raise LogError(f"{where}:{line}: a second header (two logs in one file?)")
        # other record types are for other readers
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
    )
