"""Replay a recorded trial in the console: ``boxfish console --replay out.jsonl``.

``boxfish trial --log out.jsonl`` writes a trial log (:mod:`trials.log`): a header
(scenario, seed, the whole config) and one JSON line per control tick. The scene needs
more than the log's summary of each decision (paths, circles, labels), so
:func:`load_replay` makes every decision again with :func:`trials.redecide.redecide` —
the same episode runner as every other run, over the logged observations — and keeps
each difference from the logged decision as a :class:`~trials.redecide.Mismatch`,
shown in the panel.

Compute, then draw: :func:`load_replay` returns a frozen :class:`ReplayLog`, and
:meth:`ReplayLog.snapshot` turns one tick into the :class:`~console.snapshot.Snapshot`
the scene and the panel already draw (poses, decision, telemetry and trails of the
minute before it).

:class:`Replayer` is the player: one thread that owns the position, play/pause and
speed, takes the frozen commands below (:class:`ReplayOpen`, :class:`ReplayPlay`,
:class:`ReplayPause`, :class:`ReplaySeek`, :class:`ReplayStep`, :class:`ReplaySpeed`,
:class:`ReplayLeave`) from a queue and publishes a frozen :class:`ReplayState`. Its
GUI is :mod:`console.replay_view`.

A log that is missing, malformed or not a trial log raises :class:`ReplayError`, whose
message names the file and the line. A half-written last line (a crashed run) is
skipped and reported; the ticks before it replay.
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from console.snapshot import (
    SITUATION_CODES,
    TELEMETRY_WINDOW_S,
    RunState,
    Snapshot,
    Speed,
    Telemetry,
    Trails,
)
from core.config import Config
from core.decision import Decision
from core.geometry import Pose
from core.world import STOP, ControllerFactory
from trials.log import LOG_VERSION, LogError, LoggedAction, LoggedTick, read_log
from trials.redecide import Mismatch, redecide

__all__ = [
    "LOG_VERSION",
    "REPLAY_SPEEDS",
    "ReplayCommand",
    "ReplayError",
    "ReplayEvent",
    "ReplayLeave",
    "ReplayLog",
    "ReplayOpen",
    "ReplayPause",
    "ReplayPlay",
    "ReplaySeek",
    "ReplaySpeed",
    "ReplayState",
    "ReplayStep",
    "Replayer",
    "load_replay",
]

logger = logging.getLogger(__name__)

REPLAY_SPEEDS = (Speed.X1, Speed.X2, Speed.X5, Speed.X10)
"""Replay speeds offered to operators (log seconds per wall second)."""


class ReplayError(ValueError):
    """A log that cannot be replayed; the message names the file and, where there is
    one, the line (``out.jsonl:7: not JSON (...)``)."""


# ----------------------------------------------------------------------- the log


@dataclass(frozen=True, slots=True)
class ReplayEvent:
    """A moment of a replay to jump to.

    Attributes:
        time_s: its log time [s].
        kind: ``"action"`` (an operator's) or ``"situation"`` (a fish's changed).
        text: one line for the list (starts with the time).
    """

    time_s: float
    kind: str
    text: str


@dataclass(frozen=True, eq=False)
class ReplayLog:
    """A trial log read back, its decisions recomputed and checked.

    Attributes:
        path: the file.
        config: the config the trial ran with (from the header).
        scenario: the scenario's name; ``seed`` the world's seed.
        ticks: every complete tick, in order (at least one).
        decisions: the recomputed decision of each tick (None where the controller
            raised; that is a mismatch).
        mismatches: every difference between recomputed and logged decisions.
        result: the log's result record, or None when the run did not finish.
        notes: what the reader skipped or could not find (an incomplete last line,
            no result line).
        actions: the operators' actions a console recording logged (none in a
            ``boxfish trial`` log).
        world: the world it was recorded on (``sim``, ``hil``, ``hw``), when the log
            says (console recordings do), else None.
    """

    path: str
    config: Config
    scenario: str
    seed: int
    ticks: tuple[LoggedTick, ...]
    decisions: tuple[Decision | None, ...]
    mismatches: tuple[Mismatch, ...]
    result: Mapping[str, Any] | None
    notes: tuple[str, ...] = ()
    actions: tuple[LoggedAction, ...] = ()
    world: str | None = None

    @property
    def events(self) -> tuple[ReplayEvent, ...]:
        """What a replay can jump to, in time order: every operator action and every
        change of a fish's situation (and of who steers it: MANUAL)."""
        out = [ReplayEvent(a.time_s, "action", a.describe()) for a in self.actions]
        before: tuple[str, ...] | None = None
        for tick in self.ticks:
            now = tuple("MANUAL" if f.manual else f.situation.value for f in tick.fish)
            if before is not None and now != before:
                changes = [
                    f"fish {i} {a} → {b}" for i, (a, b) in enumerate(zip(before, now)) if a != b
                ]
                out.append(
                    ReplayEvent(
                        tick.time_s, "situation", f"{tick.time_s:.1f} s  " + ", ".join(changes)
                    )
                )
            before = now
        out.sort(key=lambda e: e.time_s)
        return tuple(out)

    @property
    def name(self) -> str:
        """The file's name, for labels."""
        return Path(self.path).name

    @property
    def start_s(self) -> float:
        return self.ticks[0].time_s

    @property
    def end_s(self) -> float:
        return self.ticks[-1].time_s

    @property
    def period_s(self) -> float:
        """The control period the trial ran at [s]."""
        return 1.0 / self.config.control.rate_hz

    @property
    def matches(self) -> bool:
        """Every recomputed decision equals the logged one."""
        return not self.mismatches

    @property
    def mismatched_ticks(self) -> int:
        return len({m.tick for m in self.mismatches})

    def mismatches_at(self, index: int) -> tuple[Mismatch, ...]:
        return self._by_tick.get(index, ())

    @cached_property
    def _by_tick(self) -> dict[int, tuple[Mismatch, ...]]:
        out: dict[int, list[Mismatch]] = {}
        for m in self.mismatches:
            out.setdefault(m.tick, []).append(m)
        return {k: tuple(v) for k, v in out.items()}

    @property
    def check_text(self) -> str:
        """One line on the determinism check."""
        n = len(self.ticks)
        if self.matches:
            return (
                f"recomputed decisions match the log at all {n} ticks (situations, roles, commands)"
            )
        return (
            f"recomputed decisions differ from the log at {self.mismatched_ticks} of {n} "
            f"ticks; first: {self.mismatches[0]}"
        )

    @property
    def summary(self) -> str:
        """One line for the command line."""
        return (
            f"{self.path}: {self.scenario} (seed {self.seed}), {len(self.ticks)} ticks, "
            f"{self.start_s:.1f}-{self.end_s:.1f} s; {self.check_text}"
        )

    def index_at(self, time_s: float) -> int:
        """The last tick at or before ``time_s`` [s] (the first tick before the log)."""
        i = bisect.bisect_right(self._times, time_s + 1e-9) - 1
        return min(max(i, 0), len(self.ticks) - 1)

    @cached_property
    def _times(self) -> list[float]:
        return [t.time_s for t in self.ticks]

    @cached_property
    def _table(self) -> np.ndarray:
        """Per tick: t, cmd speed 0/1, actual speed 0/1, theta, distance, situation 0/1,
        then box, fish 0, fish 1 positions (read-only; snapshots hold views of it)."""
        rows = np.full((len(self.ticks), 15), math.nan)
        for k, tick in enumerate(self.ticks):
            obs = tick.observation
            row = rows[k]
            row[0] = tick.time_s
            for i, f in enumerate(tick.fish[:2]):
                row[1 + i] = f.command.speed
                row[7 + i] = float(SITUATION_CODES.get(f.situation, -1))
            if len(tick.fish) < 2:
                row[1 + len(tick.fish) : 3] = 0.0
                row[7 + len(tick.fish) : 9] = -1.0
            row[3:5] = tick.speeds
            row[5] = tick.theta
            if obs.box is not None:
                b = obs.box.pose
                row[6] = math.hypot(b.x - obs.goal[0], b.y - obs.goal[1])
            poses: Sequence[Pose | None]
            if tick.truth is not None:
                poses = tick.truth
            else:
                poses = [obs.box.pose if obs.box is not None else None] + [
                    f.pose if f is not None else None for f in obs.fish
                ]
            for j, p in enumerate(poses[:3]):
                if p is not None:
                    row[9 + 2 * j : 11 + 2 * j] = (p.x, p.y)
        rows.flags.writeable = False
        return rows

    @cached_property
    def _window_start(self) -> np.ndarray:
        t = self._table[:, 0]
        return np.searchsorted(t, t - TELEMETRY_WINDOW_S, side="left")

    def snapshot(
        self,
        index: int,
        *,
        seq: int,
        state: RunState,
        speed: Speed,
        message: str = "",
    ) -> Snapshot:
        """Tick ``index`` as the console draws it: the logged poses and commands, the
        recomputed decision, and the telemetry and trails of the minute up to it."""
        index = min(max(index, 0), len(self.ticks) - 1)
        tick = self.ticks[index]
        tab = self._table
        lo = int(self._window_start[index])
        w = tab[lo : index + 1]
        commands = tuple(f.command for f in tick.fish) or (STOP, STOP)
        # the gears of every fish, or None when the log lacks any
        gears = tuple(f.gears for f in tick.fish if f.gears is not None)
        success = None
        if index == len(self.ticks) - 1 and self.result is not None and self.result.get("success"):
            success = float(self.result.get("time_s", tick.time_s))
        return Snapshot(
            seq=seq,
            state=state,
            speed=speed,
            world_kind="sim",
            scenario=f"{self.scenario} (replay)",
            seed=self.seed,
            time_s=tick.time_s,
            goal=tick.observation.goal,
            observation=tick.observation,
            decision=self.decisions[index],
            truth=tick.truth,
            commands=commands,
            gears=gears if len(gears) == len(tick.fish) else None,
            actual_speed=tick.speeds,
            telemetry=Telemetry(
                t=w[:, 0],
                cmd_speed=(w[:, 1], w[:, 2]),
                act_speed=(w[:, 3], w[:, 4]),
                theta=w[:, 5],
                distance=w[:, 6],
                situation=(w[:, 7], w[:, 8]),
            ),
            trails=Trails(box=w[:, 9:11], fish=(w[:, 11:13], w[:, 13:15])),
            message=message,
            success_time_s=success,
            ticks=index,
        )


# ------------------------------------------------------------------ reading a log


def load_replay(
    path: str | os.PathLike[str],
    *,
    controller_factory: ControllerFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayLog:
    """Read a ``boxfish trial --log`` file, make its decisions again and check them.

    Args:
        path: the log.
        controller_factory: builds the controller that re-decides every tick from the
            header's config; default the paper's controller (what ``boxfish trial`` runs).
        progress: called with ``(ticks done, ticks)`` while re-deciding.

    Returns:
        The replay, with every mismatch between logged and recomputed decisions.

    Raises:
        ReplayError: the file is missing or unreadable, a line before the last is not
            JSON, the first line is not a trial-log header, a tick is malformed (the
            message names the line), or there is no complete tick.
    """
    where = os.fspath(path)
    try:
        log = read_log(where)
    except LogError as e:
        raise ReplayError(str(e)) from None
    if not log.ticks:
        skipped = [n for n in log.notes if n.startswith("line ")]
        last = f" ({' '.join(skipped[0].split()[:2])} is incomplete)" if skipped else ""
        raise ReplayError(f"{where}: no complete tick to replay{last}")
    run = redecide(log, controller_factory=controller_factory, progress=progress)
    replay = ReplayLog(
        path=where,
        config=log.config,
        scenario=log.scenario.name,
        seed=log.seed,
        ticks=log.ticks,
        decisions=run.decisions,
        mismatches=run.mismatches,
        result=log.result,
        notes=log.notes,
        actions=log.actions,
        world=log.header.get("world") if isinstance(log.header.get("world"), str) else None,
    )
    # the tables snapshots are cut from, built here rather than on the player's thread
    _ = (replay._times, replay._window_start, replay._by_tick)
    return replay


# ---------------------------------------------------------------------- commands


@dataclass(frozen=True, slots=True)
class ReplayOpen:
    """Read, re-decide and show the log at ``path`` (paused at its first tick).

    ``request`` lets the GUI tell the asking browser how it went."""

    path: str
    request: int = 0


@dataclass(frozen=True, slots=True)
class ReplayPlay:
    """Play from the current tick (from the start when at the end)."""


@dataclass(frozen=True, slots=True)
class ReplayPause:
    """Hold the current tick."""


@dataclass(frozen=True, slots=True)
class ReplaySeek:
    """Go to the last tick at or before ``time_s`` [s] (playing goes on from there)."""

    time_s: float


@dataclass(frozen=True, slots=True)
class ReplayStep:
    """Pause and move ``ticks`` ticks (negative: back)."""

    ticks: int


@dataclass(frozen=True, slots=True)
class ReplaySpeed:
    """Play at ``speed`` (one of :data:`REPLAY_SPEEDS`)."""

    speed: Speed


@dataclass(frozen=True, slots=True)
class ReplayLeave:
    """Back to live: stop showing the replay (only when the console started live)."""


ReplayCommand = (
    ReplayOpen | ReplayPlay | ReplayPause | ReplaySeek | ReplayStep | ReplaySpeed | ReplayLeave
)


# ------------------------------------------------------------------------ player


@dataclass(frozen=True, slots=True)
class ReplayState:
    """What the player shows, frozen at one instant.

    Attributes:
        seq: publication counter.
        log: the replay shown, or None (the live run is shown).
        index: the tick shown.
        playing: the ticks advance on the wall clock.
        speed: log seconds per wall second.
        snapshot: the tick as the console draws it (None when no replay is shown).
        live: the console has a live run to go back to.
        loading: what is being read, while a log is opened ("" otherwise).
        note: the outcome of the latest command that failed or finished something.
        answer: ``(request, ok, text)`` of the latest :class:`ReplayOpen`.
    """

    seq: int
    log: ReplayLog | None
    index: int = 0
    playing: bool = False
    speed: Speed = Speed.X1
    snapshot: Snapshot | None = None
    live: bool = True
    loading: str = ""
    note: str = ""
    answer: tuple[int, bool, str] | None = None

    @property
    def showing(self) -> bool:
        return self.log is not None

    @property
    def time_s(self) -> float:
        return self.log.ticks[self.index].time_s if self.log is not None else 0.0


class Replayer:
    """Plays a :class:`ReplayLog` on its own thread.

    Commands (:data:`ReplayCommand`) come through :meth:`submit`; the thread applies
    them, advances the tick on the wall clock while playing and publishes a
    :class:`ReplayState` (at most ``console.render_hz`` times a second).

    Args:
        config: the console's configuration (render rate).
        log: the replay to show from the start, or None (show the live run).
        live: the console has a live run (:class:`ReplayLeave` goes back to it).
        controller_factory: re-decides opened logs (default ``core.controller.Controller``).
        clock: the wall clock playing follows [s] (tests pass one they move by hand);
            :meth:`wait_for` times out on the real one.
    """

    def __init__(
        self,
        config: Config,
        *,
        log: ReplayLog | None = None,
        live: bool = True,
        controller_factory: ControllerFactory | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._clock = clock
        self._render_period = 1.0 / config.console.render_hz
        self._queue: queue.SimpleQueue[ReplayCommand] = queue.SimpleQueue()
        self._controller_factory = controller_factory
        self._cond = threading.Condition()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        # --- owned by the player thread after start() ---
        self._log = log
        self._live = live
        self._index = 0
        self._playing = False
        self._speed = Speed.X1
        self._anchor = (0.0, 0.0)
        """(wall clock, log time) when play last (re)started [s]."""
        self._loading = ""
        self._note = ""
        self._answer: tuple[int, bool, str] | None = None
        self._seq = 0
        self._latest = self._state()

    # --- any thread ------------------------------------------------------------------
    @property
    def latest(self) -> ReplayState:
        return self._latest

    def submit(self, command: ReplayCommand) -> None:
        """Queue a command for the player thread (never blocks)."""
        self._queue.put(command)

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="boxfish-replay", daemon=True)
            self._thread.start()

    def close(self, timeout: float = 2.0) -> None:
        self._closing.set()
        self._queue.put(ReplayPause())  # wake the loop
        if self._thread is not None:
            self._thread.join(timeout)

    def wait_for(
        self, predicate: Callable[[ReplayState], bool], timeout: float = 5.0
    ) -> ReplayState:
        """Block until a published state satisfies ``predicate`` [s of timeout].

        Raises:
            TimeoutError: it did not happen.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self._latest):
                left = deadline - time.monotonic()
                if left <= 0:
                    s = self._latest
                    raise TimeoutError(
                        f"replay: condition not met in {timeout} s (tick {s.index}, "
                        f"playing {s.playing}, {s.note or s.loading!r})"
                    )
                self._cond.wait(left)
            return self._latest

    # --- the player thread -----------------------------------------------------------
    def _run(self) -> None:
        while not self._closing.is_set():
            try:
                cmd: ReplayCommand | None = self._queue.get(timeout=self._wait_s())
            except queue.Empty:
                cmd = None
            changed = False
            while cmd is not None:
                try:
                    self._apply(cmd)
                except Exception as e:  # the player thread's boundary: outlive any command
                    logger.exception("replay: %s failed", type(cmd).__name__)
                    self._note = f"replay error: {e or type(e).__name__}"
                changed = True
                try:
                    cmd = self._queue.get_nowait()
                except queue.Empty:
                    cmd = None
            if self._closing.is_set():
                break
            if self._playing:
                changed = self._advance() or changed
            if changed:
                self._publish()

    def _wait_s(self) -> float:
        log = self._log
        if not self._playing or log is None or self._index >= len(log.ticks) - 1:
            return 0.5
        wall0, t0 = self._anchor
        due = wall0 + (log.ticks[self._index + 1].time_s - t0) / self._speed.factor
        return max(due - self._clock(), self._render_period)

    def _advance(self) -> bool:
        log = self._log
        if log is None:
            self._playing = False
            return True
        wall0, t0 = self._anchor
        target = t0 + (self._clock() - wall0) * self._speed.factor
        last = len(log.ticks) - 1
        index = log.index_at(target)
        if index >= last:
            index = last
            self._playing = False
        moved = index != self._index
        self._index = index
        return moved or not self._playing

    def _reanchor(self) -> None:
        if self._log is not None:
            self._anchor = (self._clock(), self._log.ticks[self._index].time_s)

    def _apply(self, cmd: ReplayCommand) -> None:
        log = self._log
        if isinstance(cmd, ReplayOpen):
            self._open(cmd)
            return
        if isinstance(cmd, ReplayLeave):
            if not self._live:
                self._note = "this console replays a log; there is no live run to go back to"
                return
            self._log = None
            self._playing = False
            self._note = ""
            return
        if isinstance(cmd, ReplaySpeed):
            if cmd.speed not in REPLAY_SPEEDS:
                self._note = f"refused: replay speed {cmd.speed.value}"
                return
            self._speed = cmd.speed
            self._reanchor()
            return
        if log is None:
            return  # nothing shown: play, pause, seek and step have nothing to act on
        last = len(log.ticks) - 1
        if isinstance(cmd, ReplayPlay):
            if self._index >= last:
                self._index = 0
            self._playing = True
            self._reanchor()
        elif isinstance(cmd, ReplayPause):
            self._playing = False
        elif isinstance(cmd, ReplaySeek):
            if math.isfinite(cmd.time_s):
                self._index = log.index_at(cmd.time_s)
                self._reanchor()
        elif isinstance(cmd, ReplayStep):
            self._playing = False
            self._index = min(max(self._index + int(cmd.ticks), 0), last)

    def _open(self, cmd: ReplayOpen) -> None:
        name = Path(cmd.path).name
        self._loading = f"reading {name}"
        self._publish()
        last_shown = [0.0]

        def progress(done: int, total: int) -> None:
            now = time.monotonic()
            if now - last_shown[0] >= 0.2 or done == total:
                last_shown[0] = now
                self._loading = f"re-deciding {name}: {done}/{total} ticks"
                self._publish()

        try:
            log = load_replay(
                cmd.path, controller_factory=self._controller_factory, progress=progress
            )
        except ReplayError as e:
            self._note = f"cannot replay {e}"
            self._answer = (cmd.request, False, self._note)
            return
        finally:
            self._loading = ""
        self._log = log
        self._index = 0
        self._playing = False
        self._note = ""
        self._answer = (cmd.request, True, f"{len(log.ticks)} ticks; {log.check_text}")

    def _state(self) -> ReplayState:
        log = self._log
        snap = None
        if log is not None:
            last = len(log.ticks) - 1
            if self._playing:
                state = RunState.RUNNING
            elif self._index == last and log.result is not None:
                state = RunState.SUCCESS if log.result.get("success") else RunState.TIMEOUT
            else:
                state = RunState.PAUSED
            here = log.mismatches_at(self._index)
            message = (
                f"replay of {log.name} · tick {self._index + 1}/{last + 1} · "
                f"{self._speed.value} · {'playing' if self._playing else 'paused'}"
            )
            if here:
                who = f" of fish {here[0].fish}" if here[0].fish is not None else ""
                message += f" · differs from the log: {here[0].what}{who}"
            snap = log.snapshot(
                self._index, seq=self._seq, state=state, speed=self._speed, message=message
            )
        return ReplayState(
            seq=self._seq,
            log=log,
            index=self._index,
            playing=self._playing,
            speed=self._speed,
            snapshot=snap,
            live=self._live,
            loading=self._loading,
            note=self._note,
            answer=self._answer,
        )

    def _publish(self) -> None:
        self._seq += 1
        state = self._state()
        with self._cond:
            self._latest = state
            self._cond.notify_all()
