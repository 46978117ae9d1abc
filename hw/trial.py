"""Headless trials: the session loop without a UI, its metrics, its log and its plot.

One loop for the command line, the console and (later) hardware in the loop::

    obs = world.reset(scenario, seed=seed)
    every 1 / control.rate_hz seconds:
        decision = controller.step(obs); world.act(decision.commands)
        world.advance(dt); obs = world.observe()

until the box centre is within ``cca.goal_radius_m`` of the goal or a time limit. The
success test uses the world's *true* box pose when the world can tell
(:meth:`hw.sim.world.SimWorld.truth`), the camera's otherwise.

Compute, then plot (python-control style): :func:`run_trial` returns a
:class:`TrialResult`; :func:`plot_trial` draws one; :func:`run_batch` runs many random
trials in worker processes and aggregates them into a :class:`BatchResult` equal to the
serial run's.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np

from core.config import Config, config_to_dict
from core.controller import box_theta
from core.decision import Decision, Situation
from core.geometry import Pose, rectangle_corners
from core.scenarios import resolve
from core.world import Observation, Scenario, Tracked, World
from hw.gears import to_gears

__all__ = [
    "BatchResult",
    "ControllerFactory",
    "TrialLog",
    "TrialResult",
    "TrialTrace",
    "plot_trial",
    "read_log",
    "run_batch",
    "run_trial",
    "summarize",
    "wilson_interval",
]

LOG_VERSION = 1
SITUATIONS = tuple(s.value for s in Situation)
"""The situation names in the paper's order: SYN, NSYN, NFAD, FP, NFP."""
_IN_REGION = (Situation.SYN, Situation.NSYN)
"""In the attacking region with a feasible direction (criteria 1 and 2 hold)."""


class _Controller(Protocol):
    def step(self, obs: Observation) -> Decision: ...


ControllerFactory = Callable[[Config], _Controller]
"""Builds a controller from the configuration (default: ``core.controller.Controller``).
For :func:`run_batch` it must be picklable (a module-level function or class)."""


def _default_controller(config: Config) -> _Controller:
    from core.controller import Controller

    return Controller(config)


# ----------------------------------------------------------------------- results


@dataclass(frozen=True)
class TrialTrace:
    """What a plot of one trial needs: the true poses at every control tick.

    Attributes:
        times: world time of each tick [s].
        box: box pose at each tick.
        fish: the fish's head poses at each tick.
        goal: the goal [m].
        goal_radius: success radius [m].
        tank: tank length and width [m].
        box_size: box length and width [m].
        attack_offset: lateral offset of the attacking points [m].
        attack_region_radius: radius of the attacking regions [m].
    """

    times: tuple[float, ...]
    box: tuple[Pose, ...]
    fish: tuple[tuple[Pose, ...], ...]
    goal: tuple[float, float]
    goal_radius: float
    tank: tuple[float, float]
    box_size: tuple[float, float]
    attack_offset: float
    attack_region_radius: float


@dataclass(frozen=True)
class TrialResult:
    """The metrics of one trial (JSON keys of the ``trial`` command).

    Attributes:
        scenario: scenario name.
        seed: the world's seed.
        success: the true box centre came within the goal radius.
        time_s: simulated time at success, or at the time limit [s].
        final_distance_m: box centre to goal at the end [m].
        final_heading_error_deg: the pushing heading (the box heading turned to the face
            the controller pushed last, see ``cca.push_faces``) minus the bearing from the
            box to the goal at the end, wrapped, signed (positive: the box points left of
            the goal) [deg].
        sync_gap_s: difference between the two fish's first arrivals in their attacking
            regions with a feasible direction (SYN or NSYN) [s]; None if one never did.
        box_path_m: length of the box centre's path [m].
        efficiency: straight-line box displacement / box path (0 when it never moved).
        situation_counts: fish-ticks spent in each situation (both fish counted).
        role_changes: how often the role assignment changed.
        wall_contacts: contacts of the box or a fish with a wall (0 if the world cannot
            tell).
        realtime_factor: simulated seconds per wall-clock second (not compared).
        trace: the poses for :func:`plot_trial` (not part of the JSON, not compared).
        diagnostics: :meth:`hw.diagnose.Diagnostics.result` when the trial ran with
            ``diagnose=True`` (then the JSON's ``diagnostics`` key), else None.
    """

    scenario: str
    seed: int
    success: bool
    time_s: float
    final_distance_m: float
    final_heading_error_deg: float
    sync_gap_s: float | None
    box_path_m: float
    efficiency: float
    situation_counts: dict[str, int]
    role_changes: int
    wall_contacts: int
    realtime_factor: float = field(default=0.0, compare=False)
    trace: TrialTrace | None = field(default=None, compare=False, repr=False)
    diagnostics: dict[str, Any] | None = field(default=None, compare=False, repr=False)

    def to_json(self) -> dict[str, Any]:
        """The metrics as a JSON-ready dict (exactly the documented keys; ``diagnostics``
        only when there are some)."""
        out = {
            "scenario": self.scenario,
            "seed": self.seed,
            "success": self.success,
            "time_s": self.time_s,
            "final_distance_m": self.final_distance_m,
            "final_heading_error_deg": self.final_heading_error_deg,
            "sync_gap_s": self.sync_gap_s,
            "box_path_m": self.box_path_m,
            "efficiency": self.efficiency,
            "situation_counts": dict(self.situation_counts),
            "role_changes": self.role_changes,
            "wall_contacts": self.wall_contacts,
            "realtime_factor": self.realtime_factor,
        }
        if self.diagnostics is not None:
            out["diagnostics"] = self.diagnostics
        return out


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (default 95 %)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class BatchResult:
    """Many random trials, aggregated.

    Attributes:
        trials: number of trials.
        seed: trial ``i`` used scenario ``random`` seeded ``seed + i`` and world seed
            ``seed + i``.
        success_rate: fraction of successful trials.
        success_ci: 95 % Wilson interval of the success rate.
        median_time_s: median time to the goal over the *successful* trials [s] (None if
            none succeeded).
        p90_time_s: 90th percentile of the same times [s].
        results: the per-trial results, in trial order.
        wall_time_s: wall-clock time of the whole batch [s] (not compared).
    """

    trials: int
    seed: int
    success_rate: float
    success_ci: tuple[float, float]
    median_time_s: float | None
    p90_time_s: float | None
    results: tuple[TrialResult, ...]
    wall_time_s: float = field(default=0.0, compare=False)

    @staticmethod
    def aggregate(
        seed: int, results: Sequence[TrialResult], wall_time_s: float = 0.0
    ) -> BatchResult:
        n = len(results)
        wins = sum(1 for r in results if r.success)
        times = [r.time_s for r in results if r.success]
        return BatchResult(
            trials=n,
            seed=seed,
            success_rate=wins / n if n else 0.0,
            success_ci=wilson_interval(wins, n),
            median_time_s=float(np.median(times)) if times else None,
            p90_time_s=float(np.percentile(times, 90.0)) if times else None,
            results=tuple(results),
            wall_time_s=wall_time_s,
        )

    def diagnostics(self, goal_radius_m: float) -> dict[str, Any] | None:
        """:func:`hw.diagnose.aggregate` of the trials' diagnostics (None unless every
        trial ran with ``diagnose=True``)."""
        pairs = [(r.success, r.diagnostics) for r in self.results if r.diagnostics is not None]
        if not pairs or len(pairs) < len(self.results):
            return None
        from hw.diagnose import aggregate

        return aggregate(pairs, goal_radius_m)

    def to_json(self) -> dict[str, Any]:
        """Aggregate and per-trial metrics as a JSON-ready dict."""
        return {
            "trials": self.trials,
            "seed": self.seed,
            "success_rate": self.success_rate,
            "success_ci": list(self.success_ci),
            "median_time_s": self.median_time_s,
            "p90_time_s": self.p90_time_s,
            "time_stats_over": "successful trials",
            "wall_time_s": self.wall_time_s,
            "per_trial": [r.to_json() for r in self.results],
        }


# --------------------------------------------------------------------------- log


def _pose(p: Pose) -> list[float]:
    return [p.x, p.y, p.heading]


def _tracked(t: Tracked | None) -> list[float] | None:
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


class _LogWriter:
    """One JSON object per line, flushed per line, so a crashed run leaves its log."""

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
        self,
        t: float,
        obs: Observation,
        decision: Decision,
        truth: tuple[Pose, tuple[Pose, ...], tuple[float, ...] | None] | None,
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
                "box": _tracked(obs.box),
                "fish": [_tracked(f) for f in obs.fish],
                "goal": list(obs.goal),
            },
            "decision": {
                "fish": fish,
                "WL": decision.WL,
                "WR": decision.WR,
                "theta": decision.theta,
                "goal_reached": decision.goal_reached,
                "note": decision.note,
            },
        }
        if truth is not None:
            box, fish_poses, speeds = truth
            record["truth"] = {
                "box": _pose(box),
                "fish": [_pose(p) for p in fish_poses],
                "speed": list(speeds) if speeds is not None else None,
            }
        self.write(record)

    def close(self) -> None:
        self._fh.close()


@dataclass(frozen=True)
class TrialLog:
    """A trial log read back: the header, every tick, and the result (None when the run
    did not finish)."""

    header: dict[str, Any]
    ticks: tuple[dict[str, Any], ...]
    result: dict[str, Any] | None

    @property
    def config(self) -> Config:
        from core.config import config_from_dict

        return config_from_dict(self.header.get("config", {}))

    def trace(self) -> TrialTrace:
        """The true poses (the camera's where the log has no truth) for plotting."""
        cfg = self.config
        times, boxes, fish = [], [], []
        for tick in self.ticks:
            truth = tick.get("truth")
            if truth is not None:
                box = Pose(*truth["box"])
                fp = tuple(Pose(*p) for p in truth["fish"])
            else:
                ob = tick["obs"]
                if ob["box"] is None or any(f is None for f in ob["fish"]):
                    continue
                box = Pose(*ob["box"][:3])
                fp = tuple(Pose(*f[:3]) for f in ob["fish"])
            times.append(float(tick["t"]))
            boxes.append(box)
            fish.append(fp)
        goal = self.header["scenario"]["goal"]
        if self.ticks:
            goal = self.ticks[-1]["obs"]["goal"]
        return _make_trace(cfg, times, boxes, fish, (float(goal[0]), float(goal[1])))


def parse_log_lines(
    lines: Sequence[bytes | str], where: str | os.PathLike[str]
) -> tuple[list[tuple[int, dict[str, Any]]], int | None]:
    """The JSON records of a ``--log`` file with their line numbers, and the number of
    an incomplete last line that was skipped (a crashed run dies mid-line).

    Raises:
        ValueError: a line before the last is not UTF-8 or not JSON, naming file:line.
    """
    records: list[tuple[int, dict[str, Any]]] = []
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
            raise ValueError(f"{where}:{i + 1}: not UTF-8 text") from None
        except json.JSONDecodeError as e:
            if last:
                return records, i + 1  # the run died while writing its last line
            raise ValueError(f"{where}:{i + 1}: not JSON ({e.msg}, column {e.colno})") from None
    return records, None


def read_log(path: str | os.PathLike[str]) -> TrialLog:
    """Read a ``--log`` file. A truncated last line (a crashed run) is ignored.

    Raises:
        ValueError: the file has no header or a line before the last is not JSON.
    """
    numbered, _skipped = parse_log_lines(Path(path).read_bytes().splitlines(), path)
    records = [r for _, r in numbered]
    if not records or records[0].get("type") != "header":
        raise ValueError(f"{path}: not a boxfish trial log (no header line)")
    ticks = tuple(r for r in records if r.get("type") == "tick")
    results = [r for r in records if r.get("type") == "result"]
    return TrialLog(records[0], ticks, results[-1] if results else None)


# ------------------------------------------------------------------------- trials


def _make_trace(
    cfg: Config,
    times: Sequence[float],
    boxes: Sequence[Pose],
    fish: Sequence[tuple[Pose, ...]],
    goal: tuple[float, float],
) -> TrialTrace:
    return TrialTrace(
        times=tuple(times),
        box=tuple(boxes),
        fish=tuple(fish),
        goal=goal,
        goal_radius=cfg.cca.goal_radius_m,
        tank=(cfg.tank.length_m, cfg.tank.width_m),
        box_size=(cfg.box.length_m, cfg.box.width_m),
        attack_offset=cfg.box.attack_offset,
        attack_region_radius=cfg.attack_region_radius,
    )


def world_truth(world: object) -> tuple[Pose, tuple[Pose, ...], tuple[float, ...]] | None:
    """The true box pose, fish poses and fish forward speeds [m/s] of a world that
    knows them (the simulator and the HIL world: ``truth()``); None for the tank."""
    fn = getattr(world, "truth", None)
    if fn is None:
        return None
    t = fn()
    return t.box, tuple(f.pose for f in t.fish), tuple(f.speed for f in t.fish)


def run_trial(
    config: Config,
    scenario: Scenario,
    *,
    seed: int = 0,
    world: World | None = None,
    time_limit_s: float | None = None,
    log_path: str | os.PathLike[str] | None = None,
    controller_factory: ControllerFactory | None = None,
    record_trace: bool = True,
    diagnose: bool = False,
) -> TrialResult:
    """Run one trial in simulated time as fast as the machine allows.

    Args:
        config: the configuration.
        scenario: the starting layout.
        seed: the world's seed (``reset(scenario, seed=seed)``).
        world: the world to drive; default a new :class:`hw.sim.world.SimWorld`. It is
            closed at the end only when created here.
        time_limit_s: simulated time limit [s]; default ``config.sim.time_limit_s``.
        log_path: write every tick as a JSON line here (see :func:`read_log`).
        controller_factory: builds the controller; default ``core.controller.Controller``.
        record_trace: keep the poses for :func:`plot_trial` in ``result.trace``.
        diagnose: count where the time went (:class:`hw.diagnose.Diagnostics`) into
            ``result.diagnostics``.

    Returns:
        The trial's metrics.
    """
    limit = config.sim.time_limit_s if time_limit_s is None else float(time_limit_s)
    dt = 1.0 / config.control.rate_hz
    own_world = world is None
    if world is None:
        from hw.sim.world import SimWorld

        world = SimWorld(config, seed=seed)
    controller = (controller_factory or _default_controller)(config)
    log = _LogWriter(log_path, config) if log_path is not None else None
    radius = config.cca.goal_radius_m
    diag = None
    if diagnose:
        from hw.diagnose import Diagnostics

        diag = Diagnostics(config)

    counts = dict.fromkeys(SITUATIONS, 0)
    first_in_region: list[float | None] = []
    roles_before: tuple[str, ...] | None = None
    role_changes = 0
    times: list[float] = []
    boxes: list[Pose] = []
    fish_trace: list[tuple[Pose, ...]] = []
    path = 0.0
    start: Pose | None = None
    last: Pose | None = None
    face_offset = 0.0
    """The pushed face's heading minus the box's own, from the last decision [rad]."""
    success = False
    wall0 = time.perf_counter()
    try:
        if log is not None:
            log.header(scenario, seed, limit)
        obs = world.reset(scenario, seed=seed)
        first_in_region = [None] * len(obs.fish)
        while True:
            t = world.time_s
            truth = world_truth(world)
            if truth is not None:
                box: Pose | None = truth[0]
                fish_poses: tuple[Pose, ...] | None = truth[1]
            else:
                box = obs.box.pose if obs.box is not None else None
                fish_poses = (
                    tuple(f.pose for f in obs.fish if f is not None)
                    if all(f is not None for f in obs.fish)
                    else None
                )
            if box is not None:
                if start is None:
                    start = box
                if last is not None:
                    path += math.hypot(box.x - last.x, box.y - last.y)
                last = box
                if record_trace and fish_poses is not None:
                    times.append(t)
                    boxes.append(box)
                    fish_trace.append(fish_poses)
                goal = obs.goal
                if math.hypot(box.x - goal[0], box.y - goal[1]) <= radius:
                    success = True
                    break
            if t >= limit - 1e-9:
                break
            decision = controller.step(obs)
            world.act(decision.commands)
            if diag is not None:
                diag.tick(t, obs, decision, box, fish_poses)
            if decision.box is not None:
                face_offset = decision.face * math.pi / 2.0
            roles = tuple(f.role.value for f in decision.fish)
            if roles_before is not None and roles != roles_before:
                role_changes += 1
            roles_before = roles
            for i, fd in enumerate(decision.fish):
                counts[fd.situation.value] += 1
                if fd.situation in _IN_REGION and i < len(first_in_region):
                    if first_in_region[i] is None:
                        first_in_region[i] = t
            if log is not None:
                log.tick(t, obs, decision, truth)
            world.advance(dt)
            obs = world.observe()

        elapsed = time.perf_counter() - wall0
        t_end = world.time_s
        goal = obs.goal
        if last is not None:
            dist = math.hypot(last.x - goal[0], last.y - goal[1])
            pushed = Pose(last.x, last.y, last.heading + face_offset)
            heading_err = math.degrees(box_theta(pushed, goal))
        else:
            dist, heading_err = math.inf, 0.0
        straight = (
            math.hypot(last.x - start.x, last.y - start.y)
            if last is not None and start is not None
            else 0.0
        )
        arrivals = [a for a in first_in_region if a is not None]
        sync_gap = (
            max(arrivals) - min(arrivals)
            if len(arrivals) == len(first_in_region) and len(arrivals) >= 2
            else None
        )
        result = TrialResult(
            scenario=scenario.name,
            seed=seed,
            success=success,
            time_s=t_end,
            final_distance_m=dist,
            final_heading_error_deg=heading_err,
            sync_gap_s=sync_gap,
            box_path_m=path,
            efficiency=straight / path if path > 1e-9 else 0.0,
            situation_counts=counts,
            role_changes=role_changes,
            wall_contacts=int(getattr(world, "wall_contacts", 0)),
            realtime_factor=t_end / elapsed if elapsed > 0.0 else math.inf,
            trace=_make_trace(config, times, boxes, fish_trace, obs.goal) if record_trace else None,
            diagnostics=diag.result() if diag is not None else None,
        )
        if log is not None:
            log.write({"type": "result", **result.to_json()})
        return result
    finally:
        if log is not None:
            log.close()
        if own_world:
            world.close()


# -------------------------------------------------------------------------- batch


def _batch_trial(
    config: Config,
    seed: int,
    time_limit_s: float | None,
    controller_factory: ControllerFactory | None,
    diagnose: bool = False,
) -> TrialResult:
    """One batch trial (module level so worker processes can run it)."""
    scenario = resolve("random", config, seed)
    return run_trial(
        config,
        scenario,
        seed=seed,
        time_limit_s=time_limit_s,
        controller_factory=controller_factory,
        record_trace=False,
        diagnose=diagnose,
    )


def run_batch(
    config: Config,
    trials: int,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int, TrialResult], None] | None = None,
    *,
    time_limit_s: float | None = None,
    controller_factory: ControllerFactory | None = None,
    diagnose: bool = False,
) -> BatchResult:
    """Run ``trials`` random trials, in parallel processes, and aggregate them.

    Trial ``i`` uses the ``random`` scenario seeded ``seed + i`` and the world seeded
    ``seed + i``, so the result does not depend on ``workers`` (only ``wall_time_s`` and
    the real-time factors do).

    Args:
        config: the configuration.
        trials: number of trials (>= 1).
        seed: first seed.
        workers: worker processes; None = one per CPU; 1 or less runs serially here.
        progress: called after each finished trial with ``(done, total, result)``.
        time_limit_s: per-trial simulated time limit [s]; default from config.
        controller_factory: as in :func:`run_trial`; must be picklable.
        diagnose: as in :func:`run_trial` (each result's ``diagnostics``).

    Raises:
        ValueError: ``trials`` < 1.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    wall0 = time.perf_counter()
    seeds = [seed + i for i in range(trials)]
    results: list[TrialResult | None] = [None] * trials
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if n_workers <= 1:
        for i, s in enumerate(seeds):
            r = _batch_trial(config, s, time_limit_s, controller_factory, diagnose)
            results[i] = r
            if progress is not None:
                progress(i + 1, trials, r)
    else:
        with ProcessPoolExecutor(max_workers=min(n_workers, trials)) as pool:
            pending: dict[Future[TrialResult], int] = {
                pool.submit(_batch_trial, config, s, time_limit_s, controller_factory, diagnose): i
                for i, s in enumerate(seeds)
            }
            done = 0
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = pending.pop(fut)
                    r = fut.result()
                    results[i] = r
                    done += 1
                    if progress is not None:
                        progress(done, trials, r)
    final = [r for r in results if r is not None]
    return BatchResult.aggregate(seed, final, time.perf_counter() - wall0)


# --------------------------------------------------------------------------- plot


def plot_trial(
    result_or_log: TrialResult | TrialLog | TrialTrace | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    outline_every_s: float = 5.0,
) -> Path:
    """Draw the top view of a trial to a PNG: tank, goal and its radius, the box's and
    the fish's paths, box outlines every ``outline_every_s`` seconds, the attacking
    regions at the final box pose.

    Args:
        result_or_log: a result with a trace, a trace, a log read by :func:`read_log`,
            or the path of a log file.
        path: the PNG to write.

    Raises:
        ValueError: a result without a trace, or nothing to draw.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon, Rectangle, Wedge

    title = ""
    if isinstance(result_or_log, TrialResult):
        if result_or_log.trace is None:
            raise ValueError("plot_trial: the result has no trace (record_trace=False)")
        trace = result_or_log.trace
        r = result_or_log
        title = (
            f"{r.scenario} seed {r.seed}: {'success' if r.success else 'no success'} "
            f"in {r.time_s:.1f} s, {r.final_distance_m:.2f} m from goal"
        )
    elif isinstance(result_or_log, TrialTrace):
        trace = result_or_log
    else:
        log = result_or_log if isinstance(result_or_log, TrialLog) else read_log(result_or_log)
        trace = log.trace()
        name = log.header["scenario"]["name"]
        if log.result is not None:
            title = f"{name}: {'success' if log.result['success'] else 'no success'} in " + (
                f"{log.result['time_s']:.1f} s"
            )
        else:
            title = f"{name}: unfinished log ({len(log.ticks)} ticks)"
    if not trace.box:
        raise ValueError("plot_trial: nothing to draw (no poses)")

    fig = Figure(figsize=(9.0, 6.6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    tl, tw = trace.tank
    ax.add_patch(Rectangle((0.0, 0.0), tl, tw, fill=False, lw=2.0, ec="0.2"))
    gx, gy = trace.goal
    ax.add_patch(CirclePatch((gx, gy), trace.goal_radius, fc="#ffd70055", ec="#b8860b"))
    ax.plot([gx], [gy], marker="*", ms=14, color="#b8860b", label="goal")

    bl, bw = trace.box_size
    next_outline = 0.0
    for t, box in zip(trace.times, trace.box, strict=True):
        if t + 1e-9 >= next_outline:
            corners = rectangle_corners(box, bl, bw)
            ax.add_patch(Polygon(corners, closed=True, fill=False, ec="#8b5a2b", lw=0.7, alpha=0.6))
            next_outline += outline_every_s
    for box, style in ((trace.box[0], "--"), (trace.box[-1], "-")):
        corners = rectangle_corners(box, bl, bw)
        ax.add_patch(Polygon(corners, closed=True, fill=False, ec="#8b5a2b", lw=2.0, ls=style))
    ax.plot(
        [b.x for b in trace.box], [b.y for b in trace.box], color="#8b5a2b", lw=2.0, label="box"
    )
    # attacking regions at the final pose: semicircles behind the two attacking points
    end = trace.box[-1]
    deg = math.degrees(end.heading)
    for side in (1.0, -1.0):
        px, py = end.to_world(-0.5 * bl, side * trace.attack_offset)
        ax.add_patch(
            Wedge((px, py), trace.attack_region_radius, deg + 90.0, deg + 270.0, fc="#4682b433")
        )

    colours = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd")
    n_fish = len(trace.fish[0]) if trace.fish else 0
    for i in range(n_fish):
        xs = [f[i].x for f in trace.fish]
        ys = [f[i].y for f in trace.fish]
        col = colours[i % len(colours)]
        ax.plot(xs, ys, color=col, lw=1.0, label=f"fish {i}")
        ax.plot([xs[0]], [ys[0]], marker="o", color=col)
        last = trace.fish[-1][i]
        ax.annotate(
            "",
            xy=(last.x, last.y),
            xytext=(last.x - 0.08 * math.cos(last.heading), last.y - 0.08 * math.sin(last.heading)),
            arrowprops={"arrowstyle": "->", "color": col, "lw": 2.0},
        )
    ax.set_xlim(-0.05, tl + 0.05)
    ax.set_ylim(-0.05, tw + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def summarize(results: Iterable[TrialResult]) -> str:
    """One line per trial, for humans."""
    lines = []
    for r in results:
        lines.append(
            f"{r.scenario:>12} seed {r.seed:<5} {'ok  ' if r.success else 'FAIL'} "
            f"{r.time_s:6.1f} s  {r.final_distance_m:5.2f} m  rt {r.realtime_factor:5.0f}x"
        )
    return "\n".join(lines)
