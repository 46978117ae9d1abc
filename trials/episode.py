"""The one episode runner: a controller against a world, from a scenario to an outcome.

Every run of the controller goes through :class:`Episode` — ``boxfish trial`` (and
``--hil``), ``boxfish batch``, the console's live session, the fuzzy workbench's
Evaluate and the replay's re-decision — so there is one definition of success and one
time limit::

    obs = world.reset(scenario, seed=seed)
    every control period (1 / control.rate_hz):
        judge:  success if the box's centre is within cca.goal_radius_m of the goal,
                over if the world's time has reached the time limit;
        decide: decision = controller.step(obs); world.act(decision.commands), or stop
                commands when the guard says the observation is too old to move on
        world.advance(period); obs = world.observe()

**The guard** (:class:`hw.guard.ObservationGuard`) holds every world to the watchdog's
promise: the fish are sent stop commands, not the decision's, from the last tick at
which the newest fresh frame or a fish's last sighting is still younger than
``radio.watchdog_s`` if by the next tick it would be older. On the simulator it never
fires in a run without faults (a fish is not missed for 0.4 s by chance); a tank world
also has its own watchdog in ``act``. Faults injected by :class:`hw.faults.FaultyWorld`
are reported in ``result().faults``.

**Success** is judged on the box's *true* centre where the world knows it
(:class:`core.world.KnowsTruth`: the simulator, hardware in the loop, a replayed
simulator log) and on the observed box on the real tank, against the goal of the latest
observation. It is judged at the start of every control period, before the controller
decides, so the time of success is on the control grid. The **time limit** is
``episode.time_limit_s`` (or the caller's), judged the same way: the episode ends at
the first period that starts at or after it (``t >= limit - 1e-9``).

:meth:`Episode.run` goes as fast as the machine allows; the console instead calls
:meth:`Episode.control` once per period and :meth:`Episode.advance` in as many pieces
as it draws frames, paced to the wall clock (the simulator adds small steps up
exactly, so the episode is the same either way).

Compute, then plot: the metrics come back as a :class:`trials.results.TrialResult`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
import time
from collections.abc import Callable, Sequence

from core.config import Config
from core.controller import box_theta
from core.decision import Decision, Situation
from core.geometry import Pose
from core.world import (
    STOP,
    Controller,
    ControllerFactory,
    CountsWallContacts,
    GroundTruth,
    KnowsTruth,
    MotionCommand,
    Observation,
    Scenario,
    World,
)
from hw.faults import Fault, FaultyWorld
from hw.guard import ObservationGuard
from trials.log import RecordWriter, open_writer
from trials.results import TrialResult, make_trace

__all__ = ["SITUATIONS", "Episode", "Outcome", "default_controller", "run_trial"]

SITUATIONS = tuple(s.value for s in Situation)
"""The situation names in the paper's order: SYN, NSYN, NFAD, FP, NFP."""
_IN_REGION = (Situation.SYN, Situation.NSYN)
"""In the attacking region with a feasible direction (criteria 1 and 2 hold)."""


class Outcome(enum.Enum):
    """How an episode ended."""

    SUCCESS = "success"
    """The box's centre came within the goal radius."""
    TIME_LIMIT = "time limit"
    """The time limit was reached first."""
    DONE = "done"
    """The controller's work was done first (:meth:`Episode.finish`: an excitation's
    plan, :mod:`trials.excite`)."""


def default_controller(config: Config) -> Controller:
    """The paper's controller (:class:`core.controller.Controller`)."""
    from core.controller import Controller as CCAController

    return CCAController(config)


class Episode:
    """One episode of ``controller`` against ``world`` (see the module docstring).

    Args:
        world: the world to drive; the episode neither builds nor closes it.
        controller: what decides each tick (reset at :meth:`reset`).
        config: the configuration (its control rate, goal radius and time limit).
        time_limit_s: the time limit [s of world time]; default
            ``config.episode.time_limit_s``.
        log_path: write the trial log here (:mod:`trials.log`).
        record_trace: keep every tick's poses for a plot (``result().trace``).
        diagnose: count where the time went (:class:`trials.diagnose.Diagnostics`).
        clock: the wall clock the real-time factor is measured with [s].

    Raises:
        ValueError: a time limit that is not a positive finite number.
    """

    def __init__(
        self,
        world: World,
        controller: Controller,
        config: Config,
        *,
        time_limit_s: float | None = None,
        log_path: str | os.PathLike[str] | None = None,
        record_trace: bool = True,
        diagnose: bool = False,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        limit = config.episode.time_limit_s if time_limit_s is None else float(time_limit_s)
        if not (math.isfinite(limit) and limit > 0.0):
            raise ValueError(f"time limit must be a positive number of seconds, got {limit!r}")
        self.world = world
        self.controller = controller
        self.config = config
        self.time_limit_s = limit
        self.period_s = 1.0 / config.control.rate_hz
        self._log_path = log_path
        self._record_trace = record_trace
        self._diagnose = diagnose
        self._clock = clock
        self._truth_world: KnowsTruth | None = world if isinstance(world, KnowsTruth) else None
        self._guard = ObservationGuard(config.radio.watchdog_s, self.period_s)
        self._guard_stops = 0
        self._log: RecordWriter | None = None
        self._manual: dict[int, MotionCommand] = {}
        self._diag = None
        self._scenario: Scenario | None = None
        self._seed = 0
        self._obs: Observation | None = None
        self._decision: Decision | None = None
        self._outcome: Outcome | None = None
        self._started = False
        self._reset_metrics()

    def _reset_metrics(self) -> None:
        self._counts = dict.fromkeys(SITUATIONS, 0)
        self._first_in_region: list[float | None] = []
        self._roles_before: tuple[str, ...] | None = None
        self._role_changes = 0
        self._times: list[float] = []
        self._boxes: list[Pose] = []
        self._fish_trace: list[tuple[Pose, ...]] = []
        self._path = 0.0
        self._start: Pose | None = None
        self._last: Pose | None = None
        self._face = 0
        """The face pushed in the last decision (``Decision.face``)."""
        self._end_time: float | None = None
        self._wall0 = 0.0
        self._wall_end: float | None = None

    # --- state ---------------------------------------------------------------------
    @property
    def outcome(self) -> Outcome | None:
        """How the episode ended, or None while it goes on."""
        return self._outcome

    @property
    def over(self) -> bool:
        return self._outcome is not None

    @property
    def observation(self) -> Observation | None:
        """The observation the next :meth:`control` decides on (None before reset)."""
        return self._obs

    @property
    def decision(self) -> Decision | None:
        """The last decision made (None before the first)."""
        return self._decision

    @property
    def scenario(self) -> Scenario | None:
        return self._scenario

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def time_s(self) -> float:
        return self.world.time_s

    @property
    def guard_reason(self) -> str:
        """Why the guard stopped the fish at the last tick ("" when it did not)."""
        return self._guard.reason

    # --- running -------------------------------------------------------------------
    def reset(self, scenario: Scenario, seed: int = 0) -> Observation:
        """Start over: the world from ``scenario`` with ``seed``, the controller
        forgetting the last episode, the metrics from zero, a new log."""
        self.close()
        self._reset_metrics()
        self._wall0 = self._clock()
        self._scenario = scenario
        self._seed = seed
        self._outcome = None
        self._decision = None
        self._manual = {}
        if self._log_path is not None:
            self._log = open_writer(self._log_path, self.config)
            self._log.header(scenario, seed, self.time_limit_s)
        if self._diagnose:
            from trials.diagnose import Diagnostics

            self._diag = Diagnostics(self.config)
        self.controller.reset()
        obs = self.world.reset(scenario, seed=seed)
        self._obs = obs
        self._guard.reset(obs)
        self._guard_stops = 0
        self._first_in_region = [None] * len(obs.fish)
        self._started = True
        return obs

    def attach_log(self, writer: RecordWriter, **header: object) -> None:
        """Log the rest of this episode to ``writer`` (the console starts a recording
        when a run starts, after the reset): its header now, with ``header``'s extra
        keys, then every tick and the result; :meth:`close` closes it.

        Raises:
            RuntimeError: before :meth:`reset`, or when the episode already logs.
        """
        if not self._started or self._scenario is None:
            raise RuntimeError("Episode: call reset() first")
        if self._log is not None:
            raise RuntimeError("Episode: already logging")
        writer.header(self._scenario, self._seed, self.time_limit_s, **header)
        self._log = writer

    @property
    def log(self) -> RecordWriter | None:
        """The writer this episode logs to, or None."""
        return self._log

    def set_manual(self, manual: dict[int, MotionCommand]) -> None:
        """Fish steered by an operator's hand, and what each is told.

        From the next :meth:`control` on, fish ``i`` gets ``manual[i]`` instead of the
        controller's command; the decision says so (behaviour ``manual: ...``) and the
        log marks it. The controller still decides for it every tick, so the other
        fish plans around where it really is (it is an obstacle of that fish's plan)
        and it is picked up from its current pose when it is handed back. The guard's
        stop still overrides it.
        """
        self._manual = dict(manual)

    def observe(self) -> Observation:
        """Observe the world again (after an operator moved the goal, the box or a
        fish); the next :meth:`control` decides on this observation."""
        self._obs = self.world.observe()
        return self._obs

    def truth(self) -> GroundTruth | None:
        """The world's true state now, or None when it does not know it (the tank)."""
        w = self._truth_world
        return w.truth() if w is not None else None

    def control(self) -> Decision | None:
        """Begin one control period: judge the episode, then decide and act.

        Returns:
            The decision, or None when the episode is over (now or before); then the
            fish are left as they are (the caller stops them).

        Raises:
            RuntimeError: before :meth:`reset`.
        """
        if not self._started:
            raise RuntimeError("Episode: call reset() first")
        if self._outcome is not None:
            return None
        obs = self._obs if self._obs is not None else self.observe()
        world = self.world
        t = world.time_s
        truth = self.truth()
        box: Pose | None
        fish_poses: tuple[Pose, ...] | None
        if truth is not None:
            box, fish_poses = truth.box, truth.fish_poses
        else:
            box = obs.box.pose if obs.box is not None else None
            fish_poses = (
                tuple(f.pose for f in obs.fish if f is not None)
                if all(f is not None for f in obs.fish)
                else None
            )
        if box is not None:
            if self._start is None:
                self._start = box
            last = self._last
            if last is not None:
                self._path += math.hypot(box.x - last.x, box.y - last.y)
            self._last = box
            if self._record_trace and fish_poses is not None:
                self._times.append(t)
                self._boxes.append(box)
                self._fish_trace.append(fish_poses)
            goal = obs.goal
            if math.hypot(box.x - goal[0], box.y - goal[1]) <= self.config.cca.goal_radius_m:
                self._finish(Outcome.SUCCESS)
                return None
        if t >= self.time_limit_s - 1e-9:
            self._finish(Outcome.TIME_LIMIT)
            return None
        decision = self.controller.step(obs)
        if self._manual:
            decision = _with_manual(decision, self._manual)
        stop = self._guard.check(t, obs)
        if stop:
            self._guard_stops += 1
            note = getattr(world, "note_guard", None)
            if note is not None:
                note(t, stop)
            world.act([STOP] * len(decision.commands))
        else:
            world.act(decision.commands)
        self._decision = decision
        if self._diag is not None:
            self._diag.tick(t, obs, decision, box, fish_poses)
        if decision.box is not None:
            self._face = decision.face
        roles = tuple(f.role.value for f in decision.fish)
        if self._roles_before is not None and roles != self._roles_before:
            self._role_changes += 1
        self._roles_before = roles
        first = self._first_in_region
        for i, fd in enumerate(decision.fish):
            self._counts[fd.situation.value] += 1
            if fd.situation in _IN_REGION and i < len(first) and first[i] is None:
                first[i] = t
        if self._log is not None:
            self._log.tick(t, obs, decision, truth, tuple(self._manual))
        return decision

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds of world time pass (a whole control period, or a piece of
        one); the next :meth:`control` observes the world anew."""
        self.world.advance(dt)
        self._obs = None

    def run(self) -> TrialResult:
        """Run to the end as fast as the machine allows; the episode's metrics."""
        period = self.period_s
        while self.control() is not None:
            self.advance(period)
        return self.result()

    def finish(self) -> None:
        """End the episode now, its result recorded: the controller's work is done
        (:attr:`Outcome.DONE`; the fish are left as they are, the caller stops them).
        Nothing happens to an episode already over."""
        if not self._started:
            raise RuntimeError("Episode: call reset() first")
        if self._outcome is None:
            self._finish(Outcome.DONE)

    def _finish(self, outcome: Outcome) -> None:
        self._outcome = outcome
        self._end_time = self.world.time_s
        self._wall_end = self._clock()
        if self._log is not None:
            self._log.result(self.result().to_json())
            self._log.close()
            self._log = None

    def close(self) -> None:
        """Close the log of an episode that did not finish (the rest stays readable)."""
        if self._log is not None:
            self._log.close()
            self._log = None

    # --- metrics -------------------------------------------------------------------
    def result(self) -> TrialResult:
        """The metrics: of the whole episode once it is over, of the part so far
        (``success`` False) while it goes on."""
        if not self._started or self._scenario is None:
            raise RuntimeError("Episode: call reset() first")
        cfg = self.config
        t_end = self._end_time if self._end_time is not None else self.world.time_s
        wall_end = self._wall_end if self._wall_end is not None else self._clock()
        elapsed = wall_end - self._wall0
        obs = self._obs if self._obs is not None else self.observe()
        goal = obs.goal
        last, start = self._last, self._start
        if last is not None:
            dist = math.hypot(last.x - goal[0], last.y - goal[1])
            pushed = Pose(last.x, last.y, last.heading + self._face * math.pi / 2.0)
            heading_err = math.degrees(box_theta(pushed, goal))
        else:
            dist, heading_err = math.inf, 0.0
        straight = (
            math.hypot(last.x - start.x, last.y - start.y)
            if last is not None and start is not None
            else 0.0
        )
        first = self._first_in_region
        arrivals = [a for a in first if a is not None]
        sync_gap = (
            max(arrivals) - min(arrivals)
            if len(arrivals) == len(first) and len(arrivals) >= 2
            else None
        )
        world = self.world
        return TrialResult(
            scenario=self._scenario.name,
            seed=self._seed,
            success=self._outcome is Outcome.SUCCESS,
            time_s=t_end,
            final_distance_m=dist,
            final_heading_error_deg=heading_err,
            sync_gap_s=sync_gap,
            box_path_m=self._path,
            efficiency=straight / self._path if self._path > 1e-9 else 0.0,
            situation_counts=dict(self._counts),
            role_changes=self._role_changes,
            wall_contacts=world.wall_contacts if isinstance(world, CountsWallContacts) else 0,
            realtime_factor=t_end / elapsed if elapsed > 0.0 else math.inf,
            trace=(
                make_trace(cfg, self._times, self._boxes, self._fish_trace, goal, self._face)
                if self._record_trace
                else None
            ),
            diagnostics=(
                self._diag.result(self._outcome is Outcome.SUCCESS, t_end)
                if self._diag is not None
                else None
            ),
            faults=tuple(world.report(t_end)) if isinstance(world, FaultyWorld) else (),
        )


def _with_manual(decision: Decision, manual: dict[int, MotionCommand]) -> Decision:
    """``decision`` with the hand-steered fish's commands put in."""
    fish = tuple(
        dataclasses.replace(
            f,
            command=manual[f.index],
            behaviour=f"manual: {manual[f.index].speed * 1000:.0f} mm/s, "
            f"{math.degrees(manual[f.index].turn_rate):+.1f} deg/s",
        )
        if f.index in manual
        else f
        for f in decision.fish
    )
    return dataclasses.replace(decision, fish=fish)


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
    faults: Sequence[Fault] = (),
) -> TrialResult:
    """One episode in simulated time, as fast as the machine allows.

    Args:
        config: the configuration.
        scenario: the starting layout.
        seed: the world's seed (``reset(scenario, seed=seed)``).
        world: the world to drive; default a new :class:`hw.sim.world.SimWorld`, closed
            at the end (a world given here is left open).
        time_limit_s: the time limit [s]; default ``config.episode.time_limit_s``.
        log_path: write the trial log here (:mod:`trials.log`).
        controller_factory: builds the controller; default :func:`default_controller`.
        record_trace: keep the poses for :func:`trials.plot.plot_trial`.
        diagnose: count where the time went into ``result.diagnostics``.
        faults: inject these (:class:`hw.faults.FaultyWorld` around the world); what
            became of each is ``result.faults``.
    """
    own_world = world is None
    if world is None:
        from hw.sim.world import SimWorld

        world = SimWorld(config, seed=seed)
    if faults:
        world = FaultyWorld(world, faults, watchdog_s=config.radio.watchdog_s, own=own_world)
    controller = (controller_factory or default_controller)(config)
    episode = Episode(
        world,
        controller,
        config,
        time_limit_s=time_limit_s,
        log_path=log_path,
        record_trace=record_trace,
        diagnose=diagnose,
    )
    try:
        episode.reset(scenario, seed)
        return episode.run()
    finally:
        episode.close()
        if own_world:
            world.close()
