"""A recorded run's decisions made again, by the same episode runner, and checked.

A trial log holds what the controller saw at every tick and what it decided. The
controller is deterministic — the same configuration and the same observations give
the same decisions — so :func:`redecide` drives a fresh controller through the log
with :class:`trials.episode.Episode`, over a :class:`LogWorld` that plays the logged
observations back (and the logged truth, where the log has it), and compares each
decision with the logged one. Success and the time limit are judged as in every other
run: an episode that ends before the log does is a mismatch too. A mismatch means the
control code or its configuration changed since the recording (or a float differs
between machines).

Headless: the console's replay (:mod:`console.replay`) draws what this returns.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from core.decision import Decision
from core.world import ControllerFactory, MotionCommand, Observation, Scenario
from trials.episode import Episode, default_controller
from trials.log import LoggedTick, LoggedTruth, TrialLog, read_log

__all__ = ["COMMAND_TOL", "LogWorld", "Mismatch", "Redecision", "log_world", "redecide"]

_log = logging.getLogger(__name__)

COMMAND_TOL = 1e-9
"""A recomputed command equals the logged one within this [m/s, rad/s]: the log keeps
every float exactly, so this only forgives the last bit of a different libm."""


@dataclass(frozen=True, slots=True)
class Mismatch:
    """A recomputed decision that differs from the logged one.

    Attributes:
        tick: index of the tick (0 = the first).
        line: its line in the file.
        time_s: its world time [s].
        fish: the fish, or None for the whole decision.
        what: ``"situation"``, ``"role"``, ``"command"``, ``"fish count"``,
            ``"goal reached"``, ``"episode over"`` (success or the time limit judged
            before the log ends) or ``"error"`` (the controller raised).
        logged: the logged value, as text.
        recomputed: the recomputed value, as text.
    """

    tick: int
    line: int
    time_s: float
    fish: int | None
    what: str
    logged: str
    recomputed: str

    def __str__(self) -> str:
        who = f"fish {self.fish} " if self.fish is not None else ""
        return (
            f"tick {self.tick + 1} (line {self.line}, {self.time_s:.1f} s): {who}{self.what}: "
            f"logged {self.logged}, recomputed {self.recomputed}"
        )


class LogWorld:
    """A recorded run played back as a :class:`core.world.World`.

    ``observe()`` gives the logged observation of the current tick, ``advance()``
    moves to the next tick, ``act()`` keeps the commands it was given (they change
    nothing). Worlds from a log with the true poses also know the truth
    (:func:`log_world` picks).
    """

    def __init__(self, ticks: Sequence[LoggedTick], period_s: float) -> None:
        if not ticks:
            raise ValueError("LogWorld: a log with no tick")
        self._ticks = tuple(ticks)
        self._period = period_s
        self._k = 0
        self.commands: tuple[MotionCommand, ...] = ()

    @property
    def index(self) -> int:
        """The tick being played (``len(ticks)`` once past the last)."""
        return self._k

    @property
    def time_s(self) -> float:
        k = self._k
        if k < len(self._ticks):
            return self._ticks[k].time_s
        return self._ticks[-1].time_s + (k - len(self._ticks) + 1) * self._period

    def _tick(self) -> LoggedTick:
        return self._ticks[min(self._k, len(self._ticks) - 1)]

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        self._k = 0
        return self.observe()

    def observe(self) -> Observation:
        return self._tick().observation

    def act(self, commands: Sequence[MotionCommand]) -> None:
        self.commands = tuple(commands)

    def advance(self, dt: float) -> None:
        self._k += 1

    def set_goal(self, goal: tuple[float, float]) -> None:
        pass

    def stop_all(self, reason: str) -> None:
        pass

    def close(self) -> None:
        pass


class _TruthLogWorld(LogWorld):
    """A :class:`LogWorld` of a log that recorded the true poses."""

    def truth(self) -> LoggedTruth:
        t = self._tick().ground_truth
        assert t is not None  # log_world() checked every tick
        return t


def log_world(log: TrialLog) -> LogWorld:
    """The world of a log: it knows the truth when every tick recorded it."""
    period = 1.0 / log.config.control.rate_hz
    if log.ticks and all(t.truth is not None for t in log.ticks):
        return _TruthLogWorld(log.ticks, period)
    return LogWorld(log.ticks, period)


@dataclass(frozen=True, eq=False)
class Redecision:
    """A log with its decisions made again.

    Attributes:
        log: the log as read.
        decisions: the recomputed decision of each tick (None where the controller
            raised or the episode was already over: each is a mismatch).
        mismatches: every difference between recomputed and logged decisions.
    """

    log: TrialLog
    decisions: tuple[Decision | None, ...]
    mismatches: tuple[Mismatch, ...]

    @property
    def matches(self) -> bool:
        return not self.mismatches


def _command_text(c: MotionCommand) -> str:
    return f"({c.speed * 1000:.3f} mm/s, {math.degrees(c.turn_rate):+.4f} deg/s)"


def _compare(k: int, tick: LoggedTick, d: Decision) -> list[Mismatch]:
    out: list[Mismatch] = []

    def miss(fish: int | None, what: str, logged: str, recomputed: str) -> None:
        out.append(Mismatch(k, tick.line, tick.time_s, fish, what, logged, recomputed))

    if len(d.fish) != len(tick.fish):
        miss(None, "fish count", str(len(tick.fish)), str(len(d.fish)))
    for i, (fd, lf) in enumerate(zip(d.fish, tick.fish)):
        if fd.situation is not lf.situation:
            miss(i, "situation", lf.situation.value, fd.situation.value)
        if fd.role is not lf.role:
            miss(i, "role", lf.role.value, fd.role.value)
        a, b = fd.command, lf.command
        if not (
            math.isclose(a.speed, b.speed, rel_tol=0.0, abs_tol=COMMAND_TOL)
            and math.isclose(a.turn_rate, b.turn_rate, rel_tol=0.0, abs_tol=COMMAND_TOL)
        ):
            miss(i, "command", _command_text(b), _command_text(a))
    if d.goal_reached != tick.goal_reached:
        miss(None, "goal reached", str(tick.goal_reached), str(d.goal_reached))
    return out


def _why(e: Exception) -> str:
    return str(e) or type(e).__name__


def redecide(
    log: TrialLog | str | os.PathLike[str],
    *,
    controller_factory: ControllerFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Redecision:
    """Make every decision of a log again and compare it with the logged one.

    Args:
        log: a log read by :func:`trials.log.read_log`, or its path.
        controller_factory: builds the controller from the log's config; default the
            paper's controller (what ``boxfish trial`` runs), or for an excitation's log
            (its header's ``excite``) the excitation's (:mod:`trials.excite`).
        progress: called with ``(ticks done, ticks)`` while re-deciding.

    Raises:
        trials.log.LogError: a log file that cannot be read.
        ValueError: a log with no complete tick.
    """
    if not isinstance(log, TrialLog):
        log = read_log(log)
    if not log.ticks:
        raise ValueError(f"{log.path}: no complete tick to re-decide")
    world = log_world(log)
    if controller_factory is None:  # an excitation's log: its own controller again
        from trials.excite import controller_for_log

        controller_factory = controller_for_log(log.header)
    controller = (controller_factory or default_controller)(log.config)
    episode = Episode(
        world, controller, log.config, time_limit_s=log.time_limit_s, record_trace=False
    )
    episode.reset(log.scenario, log.seed)
    decisions: list[Decision | None] = []
    mismatches: list[Mismatch] = []
    n = len(log.ticks)
    errors = 0
    for k, tick in enumerate(log.ticks):
        d: Decision | None = None
        # the fish an operator steered by hand got the logged command, as in the run
        episode.set_manual({i: lf.command for i, lf in enumerate(tick.fish) if lf.manual})
        try:
            d = episode.control()
            if d is None:
                outcome = episode.outcome
                mismatches.append(
                    Mismatch(
                        k,
                        tick.line,
                        tick.time_s,
                        None,
                        "episode over",
                        "a decision",
                        outcome.value if outcome is not None else "over",
                    )  # fmt: skip
                )
        except Exception as e:
            # A boundary: a controller bug must not hide the rest of the log. The mismatch
            # records the message, the logger the traceback: the first at warning level,
            # the rest at debug, so a bug that fails on every tick does not flood it.
            errors += 1
            _log.log(
                logging.WARNING if errors == 1 else logging.DEBUG,
                "re-deciding %s: tick %d (line %d) raised %s",
                log.path,
                k,
                tick.line,
                type(e).__name__,
                exc_info=True,
            )
            mismatches.append(
                Mismatch(k, tick.line, tick.time_s, None, "error", "a decision", _why(e))
            )
        decisions.append(d)
        if d is not None:
            mismatches.extend(_compare(k, tick, d))
        if episode.over:
            # the rest of the log cannot be re-decided: the episode judged itself over
            decisions.extend([None] * (n - k - 1))
            if progress is not None:
                progress(n, n)
            break
        episode.advance(episode.period_s)
        if progress is not None and (k % 25 == 24 or k == n - 1):
            progress(k + 1, n)
    return Redecision(log, tuple(decisions), tuple(mismatches))
