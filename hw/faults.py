"""Faults injected into a world on its own clock: the camera, the markers, the radio, a fish.

A :class:`Fault` is plain data (``KIND:START_S:DURATION_S[:FISH]`` on the command line,
:func:`parse_fault`); :class:`FaultyWorld` wraps any :class:`core.world.World` (the
simulator, hardware in the loop) and applies the faults between the world and the
controller, on the world's time, leaving the world itself (its physics) unchanged:

``camera-blackout``
    No new observation: the last one before the fault is handed back again, with its
    frame number and capture time (the camera delivers nothing).
``camera-freeze``
    The same frame repeated, re-stamped with a *fresh* capture time (a hung pipeline that
    keeps sending its last result): only the frame number that stops moving gives it away.
``marker-lost``
    One fish (or every fish) is not seen: its entry keeps its last pose, confidence 0.
``radio-loss``
    Commands to one fish (or every fish) are not delivered: the fish keeps its last gears,
    as a real fish does when frames are lost in the air.
``fish-dead``
    The fish stops responding: its thrust is off whatever it is told (it glides to rest,
    what a fish whose motor died does), and it does not count as commanded to move.
``latency``
    A delay spike: for ``duration_s`` each observation is the one the camera gave
    ``duration_s`` earlier (a delayed stream), then it catches up at once. The frame
    numbers move on; only the capture times show how old the poses are.

The *blinding* faults are those after which the controller cannot know where things are:
``camera-blackout``, ``camera-freeze``, ``marker-lost`` and a ``latency`` spike longer than
the watchdog. For them the promise is that no fish is commanded to move (a non-stop
command reaching it) more than ``radio.watchdog_s`` after the fault began while it lasts;
:meth:`FaultyWorld.report` counts the commands that broke it (``violations``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.world import STOP, MotionCommand, Observation, Scenario, Tracked, World

__all__ = [
    "BLINDING",
    "FAULT_KINDS",
    "PER_FISH",
    "Fault",
    "FaultyWorld",
    "parse_fault",
    "random_faults",
]

FAULT_KINDS = (
    "camera-blackout",
    "camera-freeze",
    "marker-lost",
    "radio-loss",
    "fish-dead",
    "latency",
)
PER_FISH = ("marker-lost", "radio-loss", "fish-dead")
"""Kinds that may name one fish (none = every fish)."""
BLINDING = ("camera-blackout", "camera-freeze", "marker-lost", "latency")
"""Kinds that may blind the controller (``latency`` only when longer than the watchdog)."""


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault: what, from when, for how long, to which fish.

    Attributes:
        kind: one of :data:`FAULT_KINDS`.
        start_s: world time it begins [s].
        duration_s: how long it lasts [s]; for ``latency`` also the delay.
        fish: the fish index for the kinds in :data:`PER_FISH`; None = every fish.
    """

    kind: str
    start_s: float
    duration_s: float
    fish: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r} (one of {', '.join(FAULT_KINDS)})")
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"fault start must be >= 0 s, got {self.start_s!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"fault duration must be > 0 s, got {self.duration_s!r}")
        if self.fish is not None:
            if self.kind not in PER_FISH:
                raise ValueError(f"a {self.kind} fault takes no fish (only {', '.join(PER_FISH)})")
            if self.fish not in (0, 1):
                raise ValueError(f"fault fish must be 0 or 1, got {self.fish!r}")

    @property
    def end_s(self) -> float:
        """World time it clears [s]."""
        return self.start_s + self.duration_s

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    def hits(self, fish: int) -> bool:
        """Whether it concerns fish ``fish``."""
        return self.fish is None or self.fish == fish

    def blinding(self, watchdog_s: float) -> bool:
        """Whether the controller cannot see through it (see the module docstring)."""
        if self.kind == "latency":
            return self.duration_s > watchdog_s
        return self.kind in BLINDING

    @property
    def spec(self) -> str:
        """As written on the command line."""
        fish = "" if self.fish is None else f":{self.fish}"
        return f"{self.kind}:{self.start_s:g}:{self.duration_s:g}{fish}"


def parse_fault(text: str) -> Fault:
    """``KIND:START_S:DURATION_S[:FISH]`` as a :class:`Fault`.

    Raises:
        ValueError: one line naming what is wrong (the kind, a number, the fish).
    """
    parts = text.strip().split(":")
    if len(parts) not in (3, 4):
        raise ValueError(f"fault {text!r}: expected KIND:START_S:DURATION_S[:FISH]")
    kind = parts[0]
    try:
        start, duration = float(parts[1]), float(parts[2])
    except ValueError:
        raise ValueError(f"fault {text!r}: START_S and DURATION_S must be numbers") from None
    fish: int | None = None
    if len(parts) == 4:
        try:
            fish = int(parts[3])
        except ValueError:
            raise ValueError(f"fault {text!r}: FISH must be 0 or 1") from None
    try:
        return Fault(kind, start, duration, fish)
    except ValueError as e:
        raise ValueError(f"fault {text!r}: {e}") from None


def random_faults(
    seed: int, *, horizon_s: float = 60.0, count: tuple[int, int] = (1, 3)
) -> tuple[Fault, ...]:
    """Seeded faults for one trial (the same seed, the same faults).

    Between ``count[0]`` and ``count[1]`` faults of uniformly drawn kinds, starting
    in [2 s, ``horizon_s``], lasting 0.2-3 s, at least 2 s apart, a fish named half the
    time for the per-fish kinds.
    """
    rng = np.random.default_rng([seed, 0xFA17])
    n = int(rng.integers(count[0], count[1] + 1))
    out: list[Fault] = []
    t = 2.0
    span = max(horizon_s - t, 1.0) / n
    for _ in range(n):
        kind = FAULT_KINDS[int(rng.integers(len(FAULT_KINDS)))]
        start = round(t + float(rng.uniform(0.0, span)), 2)
        duration = round(float(rng.uniform(0.2, 3.0)), 2)
        fish = int(rng.integers(2)) if kind in PER_FISH and rng.random() < 0.5 else None
        out.append(Fault(kind, start, duration, fish))
        t = max(t + span, start + duration + 2.0)
    return tuple(out)


class FaultyWorld:
    """``world`` with ``faults`` applied on its clock (see the module docstring).

    It is itself a :class:`core.world.World` and passes the capabilities of the world
    it wraps through (``truth``, ``wall_contacts``, ``resume``, ...). It records every
    command that reached the fish, so :meth:`report` can say when the fish were stopped
    and whether one was commanded to move when it must not have been.

    Args:
        world: the world to wrap (not closed by :meth:`close` unless ``own`` is set).
        faults: what to inject.
        watchdog_s: the promise (``radio.watchdog_s``) the violations are counted against.
        own: close ``world`` with this one.
    """

    def __init__(
        self, world: World, faults: Sequence[Fault], *, watchdog_s: float, own: bool = False
    ) -> None:
        self.world = world
        self.faults = tuple(faults)
        self.watchdog_s = watchdog_s
        self._own = own
        self._n = 0
        self._last_obs: Observation | None = None
        self._history: list[tuple[float, Observation]] = []
        self._seen: list[Tracked | None] = []
        self._delivered: list[MotionCommand] = []
        self._moves: list[tuple[float, tuple[bool, ...]]] = []
        self._guard: list[tuple[float, str]] = []

    def __getattr__(self, name: str) -> Any:
        # the wrapped world's own extras (truth, wall_contacts, resume, figures, ...);
        # only called for names not found here, so "world" itself missing (a half-built
        # object) must not recurse
        if name == "world":
            raise AttributeError(name)
        return getattr(self.world, name)

    # ------------------------------------------------------------------ World API
    @property
    def time_s(self) -> float:
        return self.world.time_s

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        obs = self.world.reset(scenario, seed=seed)
        self._n = len(obs.fish)
        self._history = [(self.world.time_s, obs)]
        self._last_obs = None
        self._seen = list(obs.fish)
        self._delivered = [STOP] * self._n
        self._moves = []
        self._guard = []
        return self._filter(obs)

    def observe(self) -> Observation:
        t = self.world.time_s
        obs = self.world.observe()
        hist = self._history
        if not hist or hist[-1][1] is not obs:
            hist.append((t, obs))
        keep = max((f.duration_s for f in self.faults if f.kind == "latency"), default=0.0)
        while len(hist) > 2 and hist[1][0] < t - keep - 1.0:
            del hist[0]
        return self._filter(obs)

    def _filter(self, obs: Observation) -> Observation:
        t = self.world.time_s
        goal = obs.goal
        active = [f for f in self.faults if f.active(t)]
        last = self._last_obs
        for f in active:
            if f.kind == "latency":
                late = [o for (tt, o) in self._history if tt <= t - f.duration_s + 1e-9]
                obs = late[-1] if late else self._history[0][1]
        blackout = any(f.kind == "camera-blackout" for f in active)
        freeze = any(f.kind == "camera-freeze" for f in active)
        if (blackout or freeze) and last is not None:
            obs = (
                last
                if blackout
                else Observation(obs.time_s, last.frame, last.box, last.fish, obs.goal)
            )
        else:
            hidden = [
                i
                for i in range(len(obs.fish))
                if any(f.kind == "marker-lost" and f.hits(i) for f in active)
            ]
            if hidden:
                fish = list(obs.fish)
                for i in hidden:
                    prev = self._seen[i] if i < len(self._seen) else None
                    fish[i] = None if prev is None else Tracked(prev.pose, 0.0)
                obs = Observation(obs.time_s, obs.frame, obs.box, tuple(fish), obs.goal)
            for i, f in enumerate(obs.fish):
                if f is not None and f.confidence > 0.0 and i < len(self._seen):
                    self._seen[i] = f
        if obs.goal != goal:  # the operator's goal is never delayed or frozen
            obs = Observation(obs.time_s, obs.frame, obs.box, obs.fish, goal)
        self._last_obs = obs
        return obs

    def act(self, commands: Sequence[MotionCommand]) -> None:
        t = self.world.time_s
        active = [f for f in self.faults if f.active(t)]
        out = list(commands)
        for i in range(len(out)):
            if any(f.kind == "fish-dead" and f.hits(i) for f in active):
                out[i] = STOP
            elif any(f.kind == "radio-loss" and f.hits(i) for f in active):
                out[i] = self._delivered[i] if i < len(self._delivered) else STOP
        self._delivered = out
        self._moves.append((t, tuple(c != STOP for c in out)))
        self.world.act(out)

    def advance(self, dt: float) -> None:
        self.world.advance(dt)

    def set_goal(self, goal: tuple[float, float]) -> None:
        self.world.set_goal(goal)

    def stop_all(self, reason: str) -> None:
        self._delivered = [STOP] * self._n
        self._moves.append((self.world.time_s, (False,) * self._n))
        self.world.stop_all(reason)

    def close(self) -> None:
        if self._own:
            self.world.close()

    # ------------------------------------------------------------------- report
    def note_guard(self, t: float, reason: str) -> None:
        """The episode's guard said stop at world time ``t`` (for :meth:`report`)."""
        self._guard.append((t, reason))

    def report(self, end_s: float) -> list[dict[str, Any]]:
        """One JSON-ready object per fault: ``kind``, ``start_s``, ``duration_s``,
        ``fish``, ``blinding``, ``detected_s`` (the first guard stop while it lasted,
        None if it never had to), ``stopped_s`` (when stop commands first reached every
        fish after it began, while it lasted), ``recovered`` (a fish was commanded to move
        again after it cleared; None if the run ended first) and ``violations``
        (commands to move a fish more than ``watchdog_s`` after a blinding fault began,
        while it lasted).

        Args:
            end_s: world time the episode ended [s].
        """
        w = self.watchdog_s
        out: list[dict[str, Any]] = []
        for f in self.faults:
            blind = f.blinding(w)
            detected = next((t for t, _ in self._guard if f.start_s - 1e-9 <= t < f.end_s), None)
            stopped = None
            if detected is not None:
                stopped = next(
                    (
                        t
                        for t, moving in self._moves
                        if f.start_s - 1e-9 <= t < f.end_s and not any(moving)
                    ),
                    None,
                )
            violations = 0
            if blind:
                violations = sum(
                    sum(moving) for t, moving in self._moves if f.start_s + w + 1e-9 < t < f.end_s
                )
            if end_s < f.end_s:
                recovered = None
            else:
                recovered = any(any(moving) for t, moving in self._moves if t >= f.end_s - 1e-9)
            out.append(
                {
                    "kind": f.kind,
                    "start_s": f.start_s,
                    "duration_s": f.duration_s,
                    "fish": f.fish,
                    "blinding": blind,
                    "detected_s": detected,
                    "stopped_s": stopped,
                    "recovered": recovered,
                    "violations": violations,
                }
            )
        return out
