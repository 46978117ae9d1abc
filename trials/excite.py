"""Excitation: one fish driven through a planned sequence of gear steps, kept off the walls.

An excitation run is an ordinary episode (:class:`trials.episode.Episode`) whose
controller is :class:`ExciteController`: it records a normal trial log (poses and the
commanded gears of every tick, :mod:`trials.log`), with the watchdog's guard, STOP and
the time limit as every run has them. ``boxfish excite`` and the console's Model folder
run it; ``boxfish fit`` (:mod:`trials.fit`) identifies the fish's gear tables and time
constants from such logs.

**The plan** (:func:`excitation_plan`, seeded): steps of constant gears, each held
``hold_s``, in this order:

1. *speed up*: speed gears 1, 2, ..., 15 in turn, straight (direction gear 7), with a
   glide (speed gear 0) after gears 5, 10 and 15;
2. *speed jumps*: the same gears in a seeded random order (steps up and down of every
   size), a glide after every fifth;
3. *turns*: every direction gear 0-14 in a seeded order at each of three speed gears
   (one drawn from each of the bands 2-4, 5-7 and 8-9: faster arcs do not fit in
   the water a two-fish-length margin leaves in a 3.2 x 2.2 m tank);
4. *sharp turns*: every direction gear in sharp mode (turn mode 1) that a command can
   ask for (below), in a seeded order, at a speed gear drawn from 3-6; then a last glide.

A step is held ``max(min_hold_s, settle_taus x max(speed_tau_s, turn_tau_s))`` (a glide
``max(min_hold_s, glide_taus x speed_tau_s)``: the speed has decayed to e^-6, about 0),
both times ``hold_scale``, from the fish's own model (``config.fish_for(fish)``). With
the default model that is 3.0 s a step and 3.6 s a glide: 84 steps, 256 s of holds;
with the recover segments the simulator takes about 690 s for it (seed 1: 686 s).

**Commands are gears.** The world sends gears through :func:`hw.gears.to_gears`, so a
step's command is the steady values of its gears (:func:`hw.gears.steady_values`) and is
kept only when it maps back to exactly those gears. Gears no command can reach are left
out of the plan and listed in :attr:`ExcitePlan.unreachable`: with the default tables
speed gear 15 (its steady speed is gear 14's, and a tie goes to the lower gear) and the
sharp mode of every direction gear whose sharp rate is not beyond the strongest normal
gear on its side (``to_gears`` picks sharp mode only there): sharp 0, 1, 13 and 14 are
reachable, the other ten are not.

**Safety** (:class:`ExciteSafety`): the fish's head is kept ``margin_m`` from every wall
(default two fish lengths: the excited fish may be a model that is wrong by a wide
margin — that is why it is excited — and a fish that turns too late or glides too far
still has a body length of water before its head reaches a wall) and out of a disc
round the box and the other fish (``keep_out_m`` from the box's half-diagonal or the
fish's length). Every tick, on the *live* observed pose (the camera's, as on the tank),
the controller predicts with the fish's model — speeds times ``speed_factor``, the speed
lag times ``tau_factor``, the command held ``react_s`` before any correction takes hold
— the path of "this command, then stop and glide". Before a step starts, its whole hold
and the glide after it must fit, with room to turn round at the end (the *plan* bound);
during a step, the path of stopping now must. When it does not, the step is put off and
a **recover** segment begins: turn on the spot at a low speed toward the heading from
which the step fits, or, when it fits nowhere from here, turn toward, swim to and turn
at the nearest place from which it fits (a grid over the safe area); then the plan
resumes with that step. A step that fits nowhere in the safe area is held shorter, down
to three time constants (95 % of its step), and when it fits nowhere even so it is
skipped and listed (:attr:`ExciteProgress.skipped`). Recover segments are excluded
from nothing: they are recorded like the rest, just more data. A recover turn eases
off as the heading nears (the turn lags; the camera's turn rate tells when the fish lags
more than its model). Where even a slow turn has no room, the fish stops, and once still
turns with speed gear 0 (on the spot in the simulator; a real fish that cannot turn
without swimming waits there until the time limit, stopped). A fish that starts inside
the margin is brought out without getting closer to a wall than it started (less 1 cm).

**The decision of an excitation tick.** There is no box to push and no plan to it, so
every tick's :class:`core.decision.Decision` is built as the paper's controller builds
one when it plans nothing (``Controller._stopped``): ``box`` and ``sides`` None, each
fish's role by its index (fish 0 Left, fish 1 Right), situation ``NFP`` (outside the
attacking region, no path planned), its comfortable circles, no path, cost 0; the
excited fish's behaviour says ``excite: <step>`` (or ``excite: recover: ...``), the held
fish's ``excite: held stopped``, and the note says ``excitation of fish N: step k/n``.
The log reader and the console's scene take it as they take a stopped controller's.

**Ending.** :attr:`ExciteController.done` turns true when the plan is done; the
episode then ends at that tick with :meth:`trials.episode.Episode.finish` (outcome
``done``, the result record written). Public names:
:class:`ExciteStep`, :class:`ExcitePlan`, :func:`excitation_plan`,
:class:`ExciteSafety`, :class:`ExciteProgress`, :class:`ExciteController`,
:func:`excitation_scenario`, :class:`ExciteResult`,
:func:`run_excitation`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from core.config import Config, FishConfig
from core.decision import Decision, unplanned
from core.geometry import LEFT, RIGHT, Pose, wrap_angle
from core.world import (
    STOP,
    ControllerFactory,
    KnowsTruth,
    LatchesStop,
    MotionCommand,
    Observation,
    Scenario,
    World,
)
from hw.gears import STRAIGHT, Gears, steady_values, to_gears
from trials.log import open_writer

__all__ = [
    "ExcitePlan",
    "ExciteController",
    "ExciteProgress",
    "ExciteResult",
    "ExciteSafety",
    "ExciteStep",
    "controller_for_log",
    "excitation_plan",
    "excitation_scenario",
    "run_excitation",
]

StepKind = Literal["speed", "turn", "sharp", "glide"]

_PREDICT_DT_S = 0.05
"""Step of the safety predictions [s]."""
_HEADINGS = 36
"""Headings tried when looking for where a step fits (every 10 degrees)."""
_GRID_M = 0.1
"""Spacing of the positions tried when a step fits nowhere from here [m]."""
_TURN_TOL_RAD = math.radians(4.0)
"""A recover turn is done within this of its heading (and turning slower than
:data:`_TURN_SETTLED_RAD_S`): a step's path is long, a few degrees put it off by
centimetres."""
_TURN_SETTLED_RAD_S = 0.06
_LOST_HOLD_S = 0.3
"""A fish missed by the camera for up to this long keeps its command (the step goes
on; the episode's guard stops it when frames stop coming); longer, it is stopped and
its step is held again from the start once it is seen [s]."""
_ROOM_M = 0.10
"""Extra clearance asked of the place a recover segment aims for, so that the step
still fits from where the fish really ends up [m]."""
_ARRIVE_M = 0.06
"""A recover swim is done this close to its place [m] (or closer than 2.5 turning radii
of the slow gear, whichever is more)."""
_MAX_RETRIES = 4
"""A step put off (it stopped fitting while held) more often than this is skipped."""
_MAX_RECOVERS_PER_STEP = 6
"""A step that still does not fit after this many recover segments is skipped."""


def _command_for(g: Gears, model: FishConfig) -> MotionCommand | None:
    """The command whose gears are exactly ``g`` (its steady values), or None when the
    one gear mapping sends other gears for it."""
    if g.speed_gear == 0 and g.direction_gear == STRAIGHT and g.turn_mode == 0:
        return STOP
    v, w = steady_values(g, model)
    cmd = MotionCommand(v, w)
    return cmd if to_gears(cmd, model) == g else None


# ------------------------------------------------------------------------------- plan


@dataclass(frozen=True, slots=True)
class ExciteStep:
    """One step of the plan: constant gears held ``hold_s`` [s].

    Attributes:
        name: what it is, for people (``speed gear 5``, ``direction gear 3 at speed
            gear 7``, ``sharp 0 at speed gear 4``, ``glide from speed gear 10``).
        kind: ``speed``, ``turn``, ``sharp`` or ``glide``.
        gears: the gears.
        command: the command sent (maps back to exactly ``gears``).
        hold_s: how long it is held [s].
    """

    name: str
    kind: StepKind
    gears: Gears
    command: MotionCommand
    hold_s: float


@dataclass(frozen=True)
class ExcitePlan:
    """The seeded sequence of steps (module docstring).

    Attributes:
        steps: in order.
        seed: the seed that ordered them.
        unreachable: gears left out because no command maps to them (one line each).
        hold_scale: the holds' scale it was made with.
        window_of: ``(start, count)`` when it is a part of the plan (:meth:`window`).
    """

    steps: tuple[ExciteStep, ...]
    seed: int
    unreachable: tuple[str, ...] = ()
    hold_scale: float = 1.0
    window_of: tuple[int, int] | None = None

    @property
    def total_s(self) -> float:
        """The steps' hold times added up [s] (recoveries come on top)."""
        return sum(s.hold_s for s in self.steps)

    @property
    def speed_gears(self) -> frozenset[int]:
        return frozenset(s.gears.speed_gear for s in self.steps)

    @property
    def direction_gears(self) -> frozenset[tuple[int, int]]:
        """``(direction gear, turn mode)`` pairs of the steps."""
        return frozenset((s.gears.direction_gear, s.gears.turn_mode) for s in self.steps)

    def window(self, start: int, count: int) -> ExcitePlan:
        """``count`` steps from ``start`` (wrapping round): a truthful part of the plan."""
        n = len(self.steps)
        steps = tuple(self.steps[(start + i) % n] for i in range(min(count, n)))
        return dataclasses.replace(self, steps=steps, window_of=(start, count))


def excitation_plan(
    model: FishConfig,
    *,
    seed: int = 0,
    hold_scale: float = 1.0,
    min_hold_s: float = 2.0,
    settle_taus: float = 5.0,
    glide_taus: float = 6.0,
) -> ExcitePlan:
    """The excitation plan for a fish of ``model`` (module docstring).

    Args:
        model: the fish's model (``config.fish_for(fish)``): its tables decide which
            gears a command can reach, its time constants the hold times.
        seed: orders the steps and draws the turn speeds.
        hold_scale: every hold times this (tests shorten the plan with it; below 1 the
            steps no longer reach steady state).
        min_hold_s: the shortest hold [s].
        settle_taus: a step is held this many time constants.
        glide_taus: a glide is held this many speed time constants.

    Raises:
        ValueError: a scale or a hold that is not a positive finite number.
    """
    for name, value in (
        ("hold_scale", hold_scale),
        ("min_hold_s", min_hold_s),
        ("settle_taus", settle_taus),
        ("glide_taus", glide_taus),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"excitation plan: {name} must be a positive number, got {value!r}")
    rng = np.random.default_rng(seed)
    hold = max(min_hold_s, settle_taus * max(model.speed_tau_s, model.turn_tau_s)) * hold_scale
    glide = max(min_hold_s, glide_taus * model.speed_tau_s) * hold_scale
    steps: list[ExciteStep] = []
    unreachable: list[str] = []
    missing: set[tuple[int, int, int]] = set()

    def add(kind: StepKind, g: Gears, name: str, hold_s: float) -> None:
        cmd = _command_for(g, model)
        if cmd is None:
            key = (g.speed_gear, g.direction_gear, g.turn_mode)
            if key not in missing:
                missing.add(key)
                sent = to_gears(MotionCommand(*steady_values(g, model)), model)
                unreachable.append(
                    f"{name}: its command maps to speed gear {sent.speed_gear}, direction gear "
                    f"{sent.direction_gear}, turn mode {sent.turn_mode} (hw.gears.to_gears)"
                )
            return
        steps.append(ExciteStep(name, kind, g, cmd, hold_s))

    def glide_from(sg: int) -> None:
        add("glide", Gears(0, STRAIGHT, 0), f"glide from speed gear {sg}", glide)

    for sg in range(1, 16):  # 1. staircase up
        add("speed", Gears(sg, STRAIGHT, 0), f"speed gear {sg}", hold)
        if sg % 5 == 0:
            glide_from(sg)
    for i, sg in enumerate(rng.permutation(np.arange(1, 16)), start=1):  # 2. jumps
        add("speed", Gears(int(sg), STRAIGHT, 0), f"speed gear {int(sg)}", hold)
        if i % 5 == 0:
            glide_from(int(sg))
    bands = ((2, 4), (5, 7), (8, 9))
    for lo, hi in bands:  # 3. every direction gear at three speeds
        sg = int(rng.integers(lo, hi + 1))
        for dg in rng.permutation(np.arange(0, 15)):
            dg = int(dg)
            add("turn", Gears(sg, dg, 0), f"direction gear {dg} at speed gear {sg}", hold)
    sg = int(rng.integers(3, 7))  # 4. sharp turns
    for dg in rng.permutation([d for d in range(15) if d != STRAIGHT]):
        dg = int(dg)
        add("sharp", Gears(sg, dg, 1), f"sharp {dg} at speed gear {sg}", hold)
    glide_from(sg)
    return ExcitePlan(tuple(steps), seed, tuple(unreachable), hold_scale)


# ----------------------------------------------------------------------------- safety


@dataclass(frozen=True)
class ExciteSafety:
    """How the excitation keeps the fish off the walls (module docstring).

    Attributes:
        margin_m: the head is kept this far from every wall [m]; None = two fish
            lengths.
        keep_out_m: and this far outside the box's half-diagonal and the other fish's
            length, round their centres [m]; None = one fish length.
        slack_m: allowance for the camera's noise and the head's sway [m].
        speed_factor: predictions take the fish this much faster than its model.
        tau_factor: and its speed lag this much longer while it slows (the glide), the
            square root of it shorter while it speeds up.
        react_s: a command is assumed held this long before a correction takes hold
            (a control period, the camera's latency) [s].
    """

    margin_m: float | None = None
    keep_out_m: float | None = None
    slack_m: float = 0.04
    speed_factor: float = 1.2
    tau_factor: float = 1.5
    react_s: float = 0.25

    def margin(self, model: FishConfig) -> float:
        return 2.0 * model.length_m if self.margin_m is None else self.margin_m

    def keep_out(self, model: FishConfig) -> float:
        return model.length_m if self.keep_out_m is None else self.keep_out_m


def _rollout(
    v0: float,
    w0: float,
    segments: Sequence[tuple[float, float, float]],
    tau_up: float,
    tau_down: float,
    tau_w: float,
) -> np.ndarray:
    """Head positions ``(N, 2)`` of a fish starting at the origin heading +x with speed
    ``v0`` [m/s] and turn rate ``w0`` [rad/s], driven through ``segments`` of (steady
    speed, steady turn rate, duration [s]) by first-order lags (the simulator's model:
    ``tau_up`` while the speed rises, ``tau_down`` while it falls, ``tau_w`` for the
    turn rate), sampled every :data:`_PREDICT_DT_S`."""
    dt = _PREDICT_DT_S
    a_up = 1.0 - math.exp(-dt / tau_up)
    a_down = 1.0 - math.exp(-dt / tau_down)
    aw = 1.0 - math.exp(-dt / tau_w)
    x = y = h = 0.0
    v, w = v0, w0
    pts = [(0.0, 0.0)]
    for vt, wt, dur in segments:
        for _ in range(max(1, math.ceil(dur / dt - 1e-9))):
            v += (vt - v) * (a_up if vt > v else a_down)
            w += (wt - w) * aw
            h += w * dt
            x += v * math.cos(h) * dt
            y += v * math.sin(h) * dt
            pts.append((x, y))
    return np.asarray(pts)


@dataclass(frozen=True)
class _Area:
    """Where the head may be: the tank less the margin, less discs round obstacles."""

    lo: tuple[float, float]
    hi: tuple[float, float]
    discs: tuple[tuple[float, float, float], ...]

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        """The least clearance [m] of each path in ``pts`` (``(..., N, 2)``) to the
        area's edge (negative: outside)."""
        x, y = pts[..., 0], pts[..., 1]
        c = np.minimum(
            np.minimum(x - self.lo[0], self.hi[0] - x), np.minimum(y - self.lo[1], self.hi[1] - y)
        )
        for cx, cy, r in self.discs:
            c = np.minimum(c, np.hypot(x - cx, y - cy) - r)
        return c.min(axis=-1)


def _place(traj: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``traj`` (``(N, 2)``, local frame) put at each of ``poses`` (``(K, 3)``): ``(K, N, 2)``."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0][:, None] + c * traj[None, :, 0] - s * traj[None, :, 1]
    y = poses[:, 1][:, None] + s * traj[None, :, 0] + c * traj[None, :, 1]
    return np.stack([x, y], axis=-1)


# --------------------------------------------------------------------------- progress


@dataclass(frozen=True, slots=True)
class ExciteProgress:
    """Where the excitation is (what a CLI and the console show).

    Attributes:
        fish: the excited fish.
        steps_done: steps held to the end or skipped.
        total: steps in the plan.
        step: the current step's name ("" when done).
        segment: ``plan`` (a step is held), ``recover`` (turning or swimming to where
            the next step fits), ``waiting`` (the fish is not seen), ``done``.
        activity: what the fish does now, for people.
        recovers: recover segments so far.
        skipped: the steps skipped, with why.
        closest_wall_m: the closest the observed head came to a wall [m] (inf before
            any sighting).
        done: the plan is done.
    """

    fish: int
    steps_done: int
    total: int
    step: str
    segment: str
    activity: str
    recovers: int
    skipped: tuple[str, ...]
    closest_wall_m: float
    done: bool

    def line(self) -> str:
        """One line: ``step 12/89 (speed gear 12) · recover: turn to 90°``."""
        if self.done:
            return f"done: {self.steps_done}/{self.total} steps, {self.recovers} recover segments"
        head = f"step {min(self.steps_done + 1, self.total)}/{self.total} ({self.step})"
        return head if self.segment == "plan" else f"{head} · {self.activity}"


@dataclass
class _State:
    k: int = 0
    step_t0: float | None = None
    recover: list[tuple[str, float, float, float]] = field(default_factory=list)
    """Recover sub-goals: ("turn", heading, 0, 0) or ("swim", x, y, heading of the step
    to start there)."""
    retries: dict[int, int] = field(default_factory=dict)
    holds: dict[int, float] = field(default_factory=dict)
    """Steps held shorter than the plan says (they fit nowhere held so long) [s]."""
    recovers_for: dict[int, int] = field(default_factory=dict)
    recovers: int = 0
    skipped: list[str] = field(default_factory=list)
    held: list[int] = field(default_factory=list)
    """Indices of the steps held to the end."""
    last_t: float | None = None
    last_seen_t: float | None = None
    last_frame: int = -1
    same_frames: int = 0
    """Control ticks in a row that saw the same camera frame."""
    w_seen: float = 0.0
    """The fish's turn rate from the camera's headings [rad/s]."""
    last_heading: float = 0.0
    v_lag: float = 0.0
    w_lag: float = 0.0
    cmd: MotionCommand = STOP
    closest: float = math.inf
    activity: str = "starting"
    segment: str = "plan"


# ------------------------------------------------------------------------- controller


class ExciteController:
    """The excitation as a controller (:class:`core.world.Controller`): fish ``fish``
    through ``plan``, every other fish held stopped (module docstring).

    Args:
        config: the configuration (tank size, the fish's model by
            ``config.fish_for(fish)``, the comfortable radius for the decision).
        fish: the fish to excite.
        plan: the plan; default :func:`excitation_plan` of the fish's model and ``seed``.
        seed: the plan's seed when no plan is given.
        safety: the margins (:class:`ExciteSafety`).

    Raises:
        ValueError: a fish index below 0, a margin that leaves no water, or a plan
            with no steps.
    """

    def __init__(
        self,
        config: Config,
        fish: int,
        *,
        plan: ExcitePlan | None = None,
        seed: int = 0,
        safety: ExciteSafety | None = None,
    ) -> None:
        if fish < 0:
            raise ValueError(f"no fish {fish}")
        self.config = config
        self.fish = fish
        self.model = config.fish_for(fish)
        self.plan = plan if plan is not None else excitation_plan(self.model, seed=seed)
        if not self.plan.steps:
            raise ValueError("the excitation plan has no steps")
        self.safety = safety or ExciteSafety()
        m = self.model
        s = self.safety
        self.margin_m = s.margin(m)
        tank = config.tank
        if 2.0 * self.margin_m >= min(tank.length_m, tank.width_m):
            raise ValueError(
                f"a wall margin of {self.margin_m:.2f} m leaves no water in a "
                f"{tank.length_m:g} x {tank.width_m:g} m tank"
            )
        self._tau_v = m.speed_tau_s * s.tau_factor
        """The speed lag predictions take while the fish slows (a longer glide) [s]..."""
        self._tau_up = m.speed_tau_s / math.sqrt(s.tau_factor)
        """...and while it speeds up (it gets going sooner) [s]."""
        self._tau_w = m.turn_tau_s
        self._swim_gear = self._gear_near(0.10)
        self._slow_gear = self._gear_near(0.02)
        self._turn_gears = {side: self._strongest_turn(side) for side in (LEFT, RIGHT)}
        # the room a recover turn needs: a low-speed turning radius and the glide
        v_slow = steady_values(Gears(self._slow_gear, STRAIGHT), m)[0] * s.speed_factor
        self._v_slow = v_slow
        """The slow gear's speed as predictions take it [m/s]."""
        w_sharp = max(abs(steady_values(g, m)[1]) for g in self._turn_gears.values())
        self._arrive_m = max(_ARRIVE_M, 2.5 * v_slow / max(w_sharp, 1e-6))
        """A recover swim is done this close to its place: a fish that turns toward a
        place nearer than its turning circle circles round it [m]."""
        w_slow = min(abs(steady_values(g, m)[1]) for g in self._turn_gears.values())
        self.turn_room_m = v_slow / max(w_slow, 1e-6) + v_slow * self._tau_v
        """Room a recover turn needs [m]: the radius of the slow turning circle (a fish
        turning round from a wall comes that much nearer it, turning away from the
        nearest side wall) and the glide from the slow speed; a step must end this far
        inside the margin (and the slack)."""
        self._period_s = 1.0 / config.control.rate_hz
        self._st = _State()
        self._traj_cache: dict[tuple[int, float, float], np.ndarray] = {}
        hold_floor = 3.0 * max(m.speed_tau_s, m.turn_tau_s) * self.plan.hold_scale
        self._hold_floor_s = hold_floor
        """A step that fits nowhere with its hold is held shorter, down to this (three
        time constants: 95 % of the step) [s]."""

    # --- the Controller protocol ------------------------------------------------------
    def reset(self) -> None:
        self._st = _State()

    def step(self, obs: Observation) -> Decision:
        return self._decide(obs, self._st)

    def preview(self, obs: Observation) -> Decision:
        return self._decide(obs, copy.deepcopy(self._st))

    # --- progress ---------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self._st.k >= len(self.plan.steps)

    @property
    def progress(self) -> ExciteProgress:
        st, steps = self._st, self.plan.steps
        done = self.done
        return ExciteProgress(
            fish=self.fish,
            steps_done=min(st.k, len(steps)),
            total=len(steps),
            step="" if done else steps[st.k].name,
            segment="done" if done else st.segment,
            activity="done" if done else st.activity,
            recovers=st.recovers,
            skipped=tuple(st.skipped),
            closest_wall_m=st.closest,
            done=done,
        )

    def header(self) -> dict[str, object]:
        """What a log's header says of this excitation (``"excite"``): enough to make
        the controller again (:func:`controller_for_log`)."""
        p = self.plan
        return {
            "fish": self.fish,
            "seed": p.seed,
            "hold_scale": p.hold_scale,
            "window": list(p.window_of) if p.window_of is not None else None,
            "margin_m": self.safety.margin_m,
            "steps": len(p.steps),
        }

    @property
    def held_steps(self) -> tuple[ExciteStep, ...]:
        """The steps held to the end so far, in order."""
        return tuple(self.plan.steps[i] for i in self._st.held)

    # --- gears --------------------------------------------------------------------------
    def _gear_near(self, speed: float) -> int:
        """The lowest speed gear whose steady speed is at least ``speed`` [m/s] (else
        the fastest) whose command round-trips."""
        table = self.model.speed_table_mm_s
        ok = [g for g in range(1, len(table)) if _command_for(Gears(g, STRAIGHT), self.model)]
        for g in ok:
            if table[g] / 1000.0 >= speed:
                return g
        return ok[-1] if ok else 1

    def _strongest_turn(self, side: int) -> Gears:
        """The sharpest turn to ``side`` a command reaches at the slow speed gear (its
        direction gear and mode)."""
        best: tuple[float, int, int] = (0.0, STRAIGHT, 0)
        for dg in range(15):
            for mode in (0, 1):
                g = Gears(self._slow_gear, dg, mode)
                rate = steady_values(g, self.model)[1]
                if rate * side > best[0] * side and _command_for(g, self.model) is not None:
                    best = (rate, dg, mode)
        return Gears(0, best[1], best[2])

    def _turn_command(self, side: int, sweep: float, speed_gear: int) -> MotionCommand:
        """A turn to ``side`` at ``speed_gear``, easing off as ``sweep`` [rad] (what is
        left of the turn) shrinks: the nearest gear to a rate of 2.5 x sweep [rad/s],
        at most the sharpest and at least the gentlest on that side."""
        strongest = self._with_speed(self._turn_gears[side], speed_gear)
        want = min(abs(strongest.turn_rate), 2.5 * sweep)
        g = to_gears(MotionCommand(strongest.speed, side * want), self.model)
        if g.direction_gear == STRAIGHT:  # gentler than any gear: the gentlest
            g = Gears(speed_gear, STRAIGHT - side, 0)
        cmd = _command_for(Gears(speed_gear, g.direction_gear, g.turn_mode), self.model)
        return cmd if cmd is not None and cmd.turn_rate * side > 0 else strongest

    def _with_speed(self, g: Gears, speed_gear: int) -> MotionCommand:
        cmd = _command_for(Gears(speed_gear, g.direction_gear, g.turn_mode), self.model)
        return cmd if cmd is not None else STOP

    # --- prediction ----------------------------------------------------------------------
    def _area(self, obs: Observation) -> _Area:
        tank, m = self.config.tank, self.margin_m
        keep = self.safety.keep_out(self.model)
        discs = []
        if obs.box is not None:
            half_diag = 0.5 * math.hypot(self.config.box.length_m, self.config.box.width_m)
            discs.append((obs.box.pose.x, obs.box.pose.y, half_diag + keep))
        for i, f in enumerate(obs.fish):
            if i != self.fish and f is not None:
                # the disc round the other fish's body centre
                cx, cy = f.pose.to_world(-0.5 * self.model.length_m, 0.0)
                discs.append((cx, cy, 0.5 * self.model.length_m + keep))
        return _Area((m, m), (tank.length_m - m, tank.width_m - m), tuple(discs))

    def _glide_s(self) -> float:
        return 5.0 * self._tau_v

    def _then_stop(self, cmd: MotionCommand, hold_s: float) -> list[tuple[float, float, float]]:
        f = self.safety.speed_factor
        return [(cmd.speed * f, cmd.turn_rate, hold_s), (0.0, 0.0, self._glide_s())]

    def _clear(self, pose: Pose, v0: float, w0: float, segs, area: _Area) -> float:
        traj = _rollout(v0, w0, segs, self._tau_up, self._tau_v, self._tau_w)
        return float(area.clearance(_place(traj, np.array([[pose.x, pose.y, pose.heading]])))[0])

    def _step_traj(self, k: int, v0: float, hold_s: float) -> np.ndarray:
        key = (k, round(v0, 2), round(hold_s, 3))
        traj = self._traj_cache.get(key)
        if traj is None:
            s = self.plan.steps[k]
            segs = self._then_stop(s.command, hold_s)
            traj = _rollout(v0, 0.0, segs, self._tau_up, self._tau_v, self._tau_w)
            if len(self._traj_cache) > 512:
                self._traj_cache.clear()
            self._traj_cache[key] = traj
        return traj

    @property
    def _plan_need(self) -> float:
        """Clearance a step must keep, beyond the margin: slack and room to turn round."""
        return self.safety.slack_m + self.turn_room_m

    # --- one tick -------------------------------------------------------------------------
    def _decide(self, obs: Observation, st: _State) -> Decision:
        t = obs.time_s
        if st.last_t is not None and t > st.last_t:
            dt = t - st.last_t
            st.v_lag += (st.cmd.speed - st.v_lag) * (1.0 - math.exp(-dt / self.model.speed_tau_s))
            st.w_lag += (st.cmd.turn_rate - st.w_lag) * (
                1.0 - math.exp(-dt / self.model.turn_tau_s)
            )
        st.last_t = t
        # a camera that sends no new frame (frozen, gone): after most of the watchdog's
        # time the fish counts as not seen, so the log says stop as the guard does
        if obs.frame == st.last_frame:
            st.same_frames += 1
        else:
            st.last_frame, st.same_frames = obs.frame, 0
        stale = st.same_frames * self._period_s >= 0.8 * self.config.radio.watchdog_s
        seen = obs.fish[self.fish] if self.fish < len(obs.fish) else None
        if st.k >= len(self.plan.steps):
            cmd, what = STOP, "done"
            st.segment = "done"
        elif (
            seen is None
            or stale
            or (seen.lost and (st.last_seen_t is None or t - st.last_seen_t > _LOST_HOLD_S))
        ):
            st.step_t0 = None  # the step is held again from the start
            st.recover = []
            cmd, what = STOP, f"fish {self.fish} not seen: stopped"
            if stale:
                cmd, what = STOP, "no new camera frame: stopped"
            st.segment = "waiting"
        elif seen.lost:  # a dropped frame or two: go on as told
            cmd, what = st.cmd, st.activity
        else:
            # the turn rate from the observed headings (smoothed): what the log keeps, so
            # a recorded run decides the same again (trials.redecide)
            if st.last_seen_t is not None and t - st.last_seen_t > 1e-6:
                w_fd = wrap_angle(seen.pose.heading - st.last_heading) / (t - st.last_seen_t)
                st.w_seen += 0.5 * (w_fd - st.w_seen)
            st.last_seen_t = t
            st.last_heading = seen.pose.heading
            pose = seen.pose
            tank = self.config.tank
            wall = min(pose.x, tank.length_m - pose.x, pose.y, tank.width_m - pose.y)
            st.closest = min(st.closest, wall)
            c, s_ = math.cos(pose.heading), math.sin(pose.heading)
            v_seen = seen.velocity[0] * c + seen.velocity[1] * s_
            v0 = max(st.v_lag, v_seen, 0.0) * self.safety.speed_factor
            cmd, what = self._tick(st, t, pose, v0, st.w_lag, self._area(obs))
        st.cmd = cmd
        st.activity = what
        return self._decision(obs, cmd, what, st)

    def _tick(
        self, st: _State, t: float, pose: Pose, v0: float, w0: float, area: _Area
    ) -> tuple[MotionCommand, str]:
        steps = self.plan.steps
        slack = self.safety.slack_m
        for _ in range(len(steps) + 8):  # transitions within one tick
            if st.k >= len(steps):
                st.segment = "done"
                return STOP, "done"
            step = steps[st.k]
            hold = self._hold(st, st.k)
            name = step.name if hold >= step.hold_s else f"{step.name} (held {hold:.1f} s)"
            if st.recover:
                st.segment = "recover"
                out = self._recover_tick(st, pose, v0, w0, area)
                if out is not None:
                    return out
                continue  # this sub-goal is reached
            st.segment = "plan"
            if st.step_t0 is None:
                segs = self._then_stop(step.command, hold)
                if self._clear(pose, v0, w0, segs, area) >= self._plan_need + slack:
                    st.step_t0 = t
                    return step.command, name
                self._begin_recover(st, pose, area)
                continue
            if t - st.step_t0 >= hold - 1e-9:
                st.held.append(st.k)
                st.k += 1
                st.step_t0 = None
                continue
            segs = self._then_stop(step.command, self.safety.react_s)
            if self._clear(pose, v0, w0, segs, area) >= self._plan_need:
                return step.command, name
            # it no longer fits (a disturbance, a model that is off): put it off
            st.step_t0 = None
            n = st.retries.get(st.k, 0) + 1
            st.retries[st.k] = n
            if n > _MAX_RETRIES:
                self._skip(st, f"{step.name}: stopped fitting {n} times while held")
                continue
            self._begin_recover(st, pose, area)
        return STOP, "stopped"

    def _skip(self, st: _State, why: str) -> None:
        st.skipped.append(why)
        st.k += 1
        st.step_t0 = None
        st.recover = []

    def _hold(self, st: _State, k: int) -> float:
        """Step ``k``'s hold [s]: the plan's, or shorter where it fits nowhere."""
        return st.holds.get(k, self.plan.steps[k].hold_s)

    def _start_need(self, k: int, hold_s: float) -> tuple[np.ndarray, float]:
        """Step ``k``'s path from a slow start, and the clearance a place to start it
        must have: what the step needs to start (the check in :meth:`_tick`) and what a
        recover segment ends off by (its heading tolerance swings the far end sideways)."""
        v_start = steady_values(Gears(self._slow_gear, STRAIGHT), self.model)[0]
        traj = self._step_traj(k, round(v_start * self.safety.speed_factor, 3), hold_s)
        reach = float(np.hypot(traj[:, 0], traj[:, 1]).max())
        return traj, self._plan_need + 2.0 * self.safety.slack_m + reach * math.sin(_TURN_TOL_RAD)

    def _fits_from(self, k: int, x: float, y: float, h: float, area: _Area, hold_s: float) -> bool:
        """Whether step ``k`` held ``hold_s`` fits started at ``(x, y)`` heading ``h``."""
        traj, need = self._start_need(k, hold_s)
        return float(area.clearance(_place(traj, np.array([[x, y, h]])))[0]) >= need

    def _begin_recover(self, st: _State, pose: Pose, area: _Area) -> None:
        """Plan a recover segment for the pending step: a turn toward where it fits from
        here, else turn, swim and turn to the nearest place it fits; else skip it."""
        k = st.k
        step = self.plan.steps[k]
        n = st.recovers_for.get(k, 0) + 1
        st.recovers_for[k] = n
        if n > _MAX_RECOVERS_PER_STEP:
            self._skip(st, f"{step.name}: did not fit after {n - 1} recover segments")
            return
        while True:
            hold = self._hold(st, k)
            plan = self._find_start(pose, area, k, hold)
            if plan is not None:
                st.recover = plan
                st.recovers += 1
                return
            if hold <= self._hold_floor_s + 1e-9:
                self._skip(st, f"{step.name}: fits nowhere in the safe area")
                return
            # fits nowhere held this long: held shorter (down to three time constants)
            st.holds[k] = max(self._hold_floor_s, 0.8 * hold)

    def _find_start(
        self, pose: Pose, area: _Area, k: int, hold_s: float
    ) -> list[tuple[str, float, float, float]] | None:
        """Recover sub-goals to where step ``k`` held ``hold_s`` fits: a turn where it
        fits from here, else turn, swim and turn to the nearest place it fits; None
        when it fits nowhere."""
        traj, need = self._start_need(k, hold_s)
        heads = np.linspace(-math.pi, math.pi, _HEADINGS, endpoint=False)
        here = np.stack([np.full_like(heads, pose.x), np.full_like(heads, pose.y), heads], 1)
        clear = area.clearance(_place(traj, here))
        if clear.max() >= need:
            # the roomiest heading, a little in favour of the shorter turns, with room to
            # spare where there is
            turn = np.abs((heads - pose.heading + math.pi) % (2.0 * math.pi) - math.pi)
            bar = need + _ROOM_M if clear.max() >= need + _ROOM_M else need
            score = np.where(clear >= bar, clear - 0.05 * turn, -np.inf)
            h = float(heads[int(np.argmax(score))])
            return [("turn", h, 0.0, 0.0)]
        lo = np.array(area.lo) + self._plan_need
        hi = np.array(area.hi) - self._plan_need
        if np.any(hi < lo):
            return None
        xs = np.arange(lo[0], hi[0] + 1e-9, _GRID_M)
        ys = np.arange(lo[1], hi[1] + 1e-9, _GRID_M)
        gx, gy, gh = np.meshgrid(xs, ys, heads, indexing="ij")
        cands = np.stack([gx.ravel(), gy.ravel(), gh.ravel()], 1)
        # the places themselves must be in the area with room to turn
        spot = area.clearance(cands[:, None, :2])
        clear = np.where(spot >= self._plan_need, area.clearance(_place(traj, cands)), -np.inf)
        if clear.max() < need:
            return None
        # the roomiest place, a little in favour of the nearer ones
        dist = np.hypot(cands[:, 0] - pose.x, cands[:, 1] - pose.y)
        bar = need + _ROOM_M if clear.max() >= need + _ROOM_M else need
        score = np.where(clear >= bar, clear - 0.15 * dist, -np.inf)
        best = cands[int(np.argmax(score))]
        x, y, h = float(best[0]), float(best[1]), float(best[2])
        bearing = math.atan2(y - pose.y, x - pose.x)
        return [("turn", bearing, 0.0, 0.0), ("swim", x, y, h), ("turn", h, 0.0, 0.0)]

    def _recover_tick(
        self, st: _State, pose: Pose, v0: float, w0: float, area: _Area
    ) -> tuple[MotionCommand, str] | None:
        """One tick of the recover segment's first sub-goal; None when it is reached."""
        kind, a, b, c = st.recover[0]
        # a fish in the margin already (it started there) may move as long as it gets
        # no closer to a wall than it is
        here = float(area.clearance(np.array([[pose.x, pose.y]])))
        slack = min(self.safety.slack_m, here - 0.01)
        if kind == "turn":
            err = wrap_angle(a - pose.heading)
            what = f"recover: turn to {math.degrees(a):.0f}°"
            # the turn rate: the camera's where it is faster than the model's (a fish
            # that lags more than its model); the lag still turns it rate x tau
            w_turn = st.w_seen if abs(st.w_seen) > abs(w0) else w0
            coast = w_turn * self._tau_w * self.safety.tau_factor
            # settled: by the model's lag, and no clear turn in the camera's (noisy) rate
            settled = abs(w0) < _TURN_SETTLED_RAD_S and abs(st.w_seen) < 2.5 * _TURN_SETTLED_RAD_S
            easing = err * coast > 0.0 and abs(coast) >= abs(err) - _TURN_TOL_RAD
            if abs(err) <= _TURN_TOL_RAD or easing:
                # done once it turns no more and is as slow as the search for where the
                # step fits assumed (a fast fish runs on further)
                if abs(err) <= _TURN_TOL_RAD and settled and v0 <= 1.5 * self._v_slow:
                    st.recover.pop(0)
                    return None
                slow = _command_for(Gears(self._slow_gear, STRAIGHT), self.model) or STOP
                if self._clear(pose, v0, w0, self._then_stop(slow, self.safety.react_s), area) >= (
                    slack
                ):
                    return slow, what + " (easing)"
                return STOP, what + " (easing)"
            # the turn to the heading at the slow gear, then a glide, must stay inside;
            # near the heading the turn eases off (the turn lags: no overshoot)
            for side in (LEFT, RIGHT) if err >= 0 else (RIGHT, LEFT):
                sweep = abs(err) if side * err >= 0 else 2.0 * math.pi - abs(err)
                cmd = self._turn_command(side, max(sweep - side * coast, 0.0), self._slow_gear)
                dur = sweep / abs(cmd.turn_rate)
                if self._clear(pose, v0, w0, self._then_stop(cmd, dur), area) >= slack:
                    return cmd, what
            # no room to swim round: once (nearly) still, turn on the spot (speed gear 0:
            # the head stays where it is); until then stop and glide
            spot = self._turn_command(LEFT if err > 0 else RIGHT, abs(err), 0)
            if spot.turn_rate != 0.0 and v0 < 0.02:
                return spot, what + " (on the spot)"
            return STOP, "recover: paused (no room to turn)"
        # swim to (a, b), to start the step heading c: done where it fits from, at the
        # place, or when the place is passed within a turning circle (no circling round)
        dist = math.hypot(a - pose.x, b - pose.y)
        bearing = math.atan2(b - pose.y, a - pose.x)
        err = wrap_angle(bearing - pose.heading)
        if (
            dist <= _ARRIVE_M
            or (dist <= self._arrive_m and abs(err) > math.pi / 2)
            or self._fits_from(st.k, pose.x, pose.y, c, area, self._hold(st, st.k))
        ):
            st.recover.pop(0)
            return None
        if abs(err) > math.radians(30.0):
            st.recover.insert(0, ("turn", bearing, 0.0, 0.0))
            return None
        speed = steady_values(Gears(self._swim_gear, STRAIGHT), self.model)[0]
        if dist < 0.25:
            speed = steady_values(Gears(self._slow_gear, STRAIGHT), self.model)[0]
        want = MotionCommand(speed, max(-0.3, min(0.3, 1.5 * err)))
        cmd = to_gears(want, self.model)
        exact = _command_for(cmd, self.model) or STOP
        what = f"recover: swim to ({a:.2f}, {b:.2f}) m"
        if self._clear(pose, v0, w0, self._then_stop(exact, self.safety.react_s), area) >= slack:
            return exact, what
        st.recover.insert(0, ("turn", bearing, 0.0, 0.0))
        return STOP, "recover: paused (re-aiming)"

    # --- the decision ----------------------------------------------------------------------
    def _decision(self, obs: Observation, cmd: MotionCommand, what: str, st: _State) -> Decision:
        n = len(self.plan.steps)
        mine = [i == self.fish for i in range(len(obs.fish))]
        return unplanned(
            obs,
            self.config.comfortable_radius,
            [cmd if m else STOP for m in mine],
            [f"excite: {what}" if m else "excite: held stopped" for m in mine],
            note=f"excitation of fish {self.fish}: step {min(st.k + 1, n)}/{n}",
        )


# ------------------------------------------------------------------------------ running


def controller_for_log(header: Mapping[str, Any]) -> ControllerFactory | None:
    """The excitation controller a log was recorded with (its header's ``"excite"``,
    :meth:`ExciteController.header`), as a factory for :func:`trials.redecide.redecide`;
    None for a log that is no excitation (or one it cannot make again)."""
    ex = header.get("excite")
    if not isinstance(ex, Mapping):
        return None
    try:
        fish, seed = int(ex["fish"]), int(ex["seed"])
        scale = float(ex.get("hold_scale", 1.0))
        window = ex.get("window")
        margin = ex.get("margin_m")
        margin_m = None if margin is None else float(margin)
        win = None if window is None else (int(window[0]), int(window[1]))
    except (KeyError, TypeError, ValueError, IndexError):
        return None

    def factory(config: Config) -> ExciteController:
        plan = excitation_plan(config.fish_for(fish), seed=seed, hold_scale=scale)
        if win is not None:
            plan = plan.window(*win)
        return ExciteController(config, fish, plan=plan, safety=ExciteSafety(margin_m=margin_m))

    return factory


def excitation_scenario(config: Config, fish: int, start: Pose | None = None) -> Scenario:
    """The simulator's layout for an excitation of fish ``fish`` (of two): the box and
    the other fish parked in corners, out of the way, as a lab clears the tank; the
    excited fish at ``start`` (default the tank's centre, heading +x); the goal at the
    centre, far from the box (a box at the goal would end the episode).

    Raises:
        ValueError: a fish index other than 0 or 1.
    """
    if fish not in (0, 1):
        raise ValueError(f"no fish {fish} (0 or 1)")
    t, b = config.tank, config.box
    bx = 0.5 * b.length_m + 0.08
    by = 0.5 * b.width_m + 0.08
    box = Pose(bx, by, 0.0)
    other_len = config.fish_for(1 - fish).length_m
    other = Pose(t.length_m - 0.12, other_len + 0.1, math.pi / 2.0)  # its tail 0.1 m off
    me = start if start is not None else Pose(0.5 * t.length_m, 0.5 * t.width_m, 0.0)
    poses = (me, other) if fish == 0 else (other, me)
    return Scenario(
        name=f"excite-fish{fish}", box=box, goal=(0.5 * t.length_m, 0.5 * t.width_m), fish=poses
    )


@dataclass(frozen=True)
class ExciteResult:
    """What an excitation run did.

    Attributes:
        outcome: ``done`` (the plan), ``stopped`` (STOP, Ctrl-C) or ``time limit``.
        duration_s: world time of the run [s].
        progress: the controller's progress at the end.
        speed_gears: the speed gears of the steps held to the end.
        direction_gears: ``(direction gear, turn mode)`` of those steps.
        closest_wall_m: the closest the excited fish's head came to a wall [m] (its
            true pose where the world knows it, else the observed one).
        unreachable: the plan's gears no command reaches.
        log_path: the trial log, or None.
    """

    outcome: str
    duration_s: float
    progress: ExciteProgress
    speed_gears: tuple[int, ...]
    direction_gears: tuple[tuple[int, int], ...]
    closest_wall_m: float
    unreachable: tuple[str, ...]
    log_path: str | None

    def to_json(self) -> dict[str, object]:
        p = self.progress
        return {
            "outcome": self.outcome,
            "fish": p.fish,
            "duration_s": self.duration_s,
            "steps_done": p.steps_done,
            "steps": p.total,
            "recovers": p.recovers,
            "skipped": list(p.skipped),
            "speed_gears": list(self.speed_gears),
            "direction_gears": [list(d) for d in self.direction_gears],
            "unreachable": list(self.unreachable),
            "closest_wall_m": self.closest_wall_m,
            "log": self.log_path,
        }


def run_excitation(
    world: World,
    config: Config,
    fish: int,
    *,
    plan: ExcitePlan | None = None,
    seed: int = 0,
    scenario: Scenario | None = None,
    safety: ExciteSafety | None = None,
    log_path: str | os.PathLike[str] | None = None,
    time_limit_s: float | None = None,
    on_tick: Callable[[ExciteController, float, float], bool] | None = None,
) -> ExciteResult:
    """Excite fish ``fish`` on ``world`` as one episode, as fast as the world goes.

    Args:
        world: the world (left open).
        config: the configuration.
        fish: the fish to excite.
        plan: the plan; default :func:`excitation_plan` of the fish's model and ``seed``.
        seed: the world's seed and the plan's.
        scenario: the layout to reset to; default :func:`excitation_scenario`.
        safety: the margins.
        log_path: write the trial log here.
        time_limit_s: the episode's time limit [s]; default five times the plan's
            hold times plus two minutes (the recover segments about double the
            plan's time: 686 s for the default plan of 256 s on the simulator, seed 1).
        on_tick: called after every control tick with the controller, the world time
            [s] and the excited fish's true wall clearance [m] (inf where unknown);
            returning False stops the run (the fish are stopped).
    """
    from trials.episode import Episode  # the one runner (imported here: no cycle)

    controller = ExciteController(config, fish, plan=plan, seed=seed, safety=safety)
    limit = time_limit_s if time_limit_s is not None else 5.0 * controller.plan.total_s + 120.0
    episode = Episode(world, controller, config, time_limit_s=limit, record_trace=False)
    scen = scenario if scenario is not None else excitation_scenario(config, fish)
    closest = math.inf
    outcome = "stopped"
    tank = config.tank
    truth_world = world if isinstance(world, KnowsTruth) else None
    try:
        episode.reset(scen, seed)
        if isinstance(world, LatchesStop):  # a stop latched before (the tank's): released
            world.resume()
        if log_path is not None:  # the header says how to make the controller again
            episode.attach_log(open_writer(log_path, config), excite=controller.header())
        while True:
            if truth_world is not None:
                p = truth_world.truth().fish_poses[fish]
                wall = min(p.x, tank.length_m - p.x, p.y, tank.width_m - p.y)
            else:
                obs = episode.observation
                seen = obs.fish[fish] if obs is not None else None
                wall = math.inf
                if seen is not None and not seen.lost:
                    p = seen.pose
                    wall = min(p.x, tank.length_m - p.x, p.y, tank.width_m - p.y)
            closest = min(closest, wall)
            if controller.done:
                episode.finish()
                outcome = "done"
                break
            if episode.control() is None:
                outcome = "time limit"
                break
            if on_tick is not None and not on_tick(controller, episode.time_s, wall):
                world.stop_all("excitation stopped")
                outcome = "stopped"
                break
            episode.advance(episode.period_s)
    except BaseException:
        world.stop_all("excitation interrupted")
        raise
    finally:
        episode.close()
    world.stop_all(f"excitation {outcome}")
    held = controller.held_steps
    return ExciteResult(
        outcome=outcome,
        duration_s=episode.time_s,
        progress=controller.progress,
        speed_gears=tuple(sorted({s.gears.speed_gear for s in held})),
        direction_gears=tuple(sorted({(s.gears.direction_gear, s.gears.turn_mode) for s in held})),
        closest_wall_m=closest,
        unreachable=controller.plan.unreachable,
        log_path=os.fspath(log_path) if log_path is not None else None,
    )
