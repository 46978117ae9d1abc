"""The built-in simulator: two fish and a floating box in a tank, seen by a simulated camera.

:class:`SimWorld` implements :class:`core.world.World`, so the session loop drives it
exactly as it drives the tank. pymunk is the rigid-body engine (contacts, friction,
inertia); the water and the fish are modelled here.

The fish
    A fish is a capsule of the configured length and width whose front point is its
    head, the pose the world reports and the point that pushes. A command goes through
    :func:`hw.gears.to_gears` (the same mapping the radio uses); the gears' steady speed
    and turn rate come from the configured tables, and the fish's targets approach them
    by first-order lags (``speed_tau_s``, ``turn_tau_s``). The drive is a velocity servo:
    thrust = ``fish_thrust_gain`` x (lagged target speed - actual forward speed) plus the
    feed-forward that holds the table speed against the fish's own drag, so a fish
    blocked by the box keeps pushing and the contact force comes from pymunk. The drive
    never pulls backwards: when the fish is faster than its target the thrust is off and
    it glides on against its own water drag (linear, ``mass / speed_tau_s``, so an
    unpowered fish slows with the configured lag). The head cannot slide sideways
    (``fish_lateral_drag``) and the water resists backward motion as strongly, so nothing
    swims backwards. Turning is a stiff yaw-rate servo, so the turning radius is
    speed / turn rate and grows with speed.

The water
    The box has its mass plus added mass, quadratic and linear drag and rotational drag.
    Optional (``SimConfig`` flags): the body wave of eqs. (1)-(2) (the head oscillates
    sideways at the tail-beat frequency, both scaling with speed), wakes (a swimming fish
    pushes nearby bodies, decaying with distance), and a seeded Ornstein-Uhlenbeck force
    on every body.

Why springs
    Every water force above is a pymunk ``DampedSpring`` (zero stiffness, pure damping)
    between a body and a kinematic "reference" body that moves at the velocity the water
    or the drive wants: Chipmunk applies such damping implicitly at every physics step,
    in C, inside the same solver as the contacts. Python only refreshes the references
    (the lags, the drag coefficients, the slow forces) at :data:`DRIVE_HZ`. That keeps a
    200 Hz physics step at a few microseconds (the 200x real-time goal) and the stiff
    lateral drag stable at any step. An extra force F is expressed as the reference
    velocity that makes the spring push with F.

The camera
    Frames at ``camera_hz`` with capture timestamps, gaussian pose noise, a latency of
    ``camera_latency_frames`` frames (``observe`` returns the frame captured that many
    frames ago) and dropped detections (the object keeps its last pose with confidence
    0, or is None if never seen). Velocities are finite differences over the last few
    detections.

Everything is deterministic for a seed: the world owns its ``numpy.random.Generator``,
seeded in :meth:`SimWorld.reset`, and the physics step is fixed (``physics_hz``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pymunk

# numpy imports its random module lazily, on first use: 13 ms inside the first trial's
# clock (reset) unless it is imported with this module
from numpy.random import default_rng
from pymunk.constraints import DampedRotarySpring, DampedSpring

from core.config import Config, FishConfig
from core.geometry import Pose, wrap_angle
from core.world import MotionCommand, Observation, Scenario, Tracked
from hw.gears import STOP_GEARS, Gears, steady_values, to_gears
from hw.sim import _chipmunk as cp

__all__ = ["DRIVE_HZ", "SLOW_HZ", "FishTruth", "SimWorld", "Truth"]

DRIVE_HZ = 50.0
"""How often the lags, the drive and the drag coefficients are refreshed [Hz]. The
damping itself acts at every physics step; this is only how often its targets move."""
SLOW_HZ = 10.0
"""How often the slow forces (disturbance, wakes) are refreshed [Hz]; they vary over
hundreds of milliseconds and are held in between."""

_TURN_SERVO_TAU_S = 0.05
"""Time constant of the yaw-rate servo that holds the lagged turn rate [s]."""
_FAR_M = 1000.0
"""Distance of the far anchor that gives a damping spring its direction [m]: the axis
stays within a few milliradians of the intended one while the bodies move metres."""
_WALL_M = 0.05
"""Thickness of the tank walls (static segments outside the water) [m]."""
_SLOP_M = 0.0005
"""Allowed contact overlap [m] (pymunk's default of 0.1 is for pixels)."""
_VEL_WINDOW = 5
"""Detections the camera's velocity estimate spans (finite difference, ~0.16 s)."""
_VEL_MAX_AGE_S = 0.5
"""Older detections are not used for velocity [s]."""
_RANDOM_CHUNK = 512

_WALL, _BOX, _FISH = 1, 2, 3

Target = Literal["box"] | int


@dataclass(frozen=True, slots=True)
class FishTruth:
    """One fish as it really is (not as the camera sees it).

    Attributes:
        pose: head point and heading.
        speed: forward speed along the heading [m/s].
        turn_rate: yaw rate [rad/s, positive left].
        velocity: head velocity in the tank frame [m/s].
        gears: the gears it is swimming with.
    """

    pose: Pose
    speed: float
    turn_rate: float
    velocity: tuple[float, float]
    gears: Gears


@dataclass(frozen=True, slots=True)
class Truth:
    """The true state of the simulated world at ``time_s`` [s]."""

    time_s: float
    box: Pose
    box_velocity: tuple[float, float]
    box_angular_velocity: float
    fish: tuple[FishTruth, ...]

    @property
    def fish_poses(self) -> tuple[Pose, ...]:
        return tuple(f.pose for f in self.fish)

    @property
    def fish_speeds(self) -> tuple[float, ...]:
        return tuple(f.speed for f in self.fish)


class _Fish:
    """Mutable per-fish simulation state (owned by one SimWorld)."""

    __slots__ = (
        "body",
        "ref",
        "yaw_ref",
        "forward",
        "lateral",
        "yaw",
        "gears",
        "v_goal",
        "w_goal",
        "v",
        "w",
        "phase",
        "speed",
        "cb",
        "cref",
        "cyaw_ref",
        "cforward",
        "model",
        "v_max",
        "a_v",
        "a_w",
        "own",
    )

    def __init__(
        self,
        body: pymunk.Body,
        ref: pymunk.Body,
        yaw_ref: pymunk.Body,
        model: FishConfig,
        drive_dt: float,
    ) -> None:
        self.body = body
        self.ref = ref
        self.yaw_ref = yaw_ref
        self.forward: DampedSpring
        self.lateral: DampedSpring
        self.yaw: DampedRotarySpring
        self.gears = STOP_GEARS
        self.v_goal = 0.0  # steady speed of the gears [m/s]
        self.w_goal = 0.0  # steady turn rate of the gears [rad/s]
        self.v = 0.0  # lagged target speed [m/s]
        self.w = 0.0  # lagged target turn rate [rad/s]
        self.phase = 0.0  # body-wave phase [rad]
        self.speed = 0.0  # forward speed at the last drive update [m/s]
        # the C objects behind body, ref, yaw_ref and forward (hw.sim._chipmunk)
        self.cb = cp.body(body)
        self.cref = cp.body(ref)
        self.cyaw_ref = cp.body(yaw_ref)
        self.cforward: cp.Handle = None
        # this fish's own swimming model (Config.fish_for) and the drive constants of it
        self.model = model
        self.v_max = max(model.speed_table_mm_s) / 1000.0  # its top speed [m/s]
        self.a_v = 1.0 - math.exp(-drive_dt / model.speed_tau_s)
        self.a_w = 1.0 - math.exp(-drive_dt / model.turn_tau_s)
        self.own = model.mass_kg / model.speed_tau_s
        """Its own linear water drag [N/(m/s)]: unpowered, it slows with speed_tau_s."""


class _Track:
    """The camera's memory of one object: its last detection and a velocity window.

    ``last`` is ``(x, y, heading, vx, vy, w)`` of the last detection, None if never seen.
    """

    __slots__ = ("last", "window")

    def __init__(self) -> None:
        self.last: tuple[float, float, float, float, float, float] | None = None
        self.window: deque[tuple[float, float, float, float]] = deque(maxlen=_VEL_WINDOW)


_Detection = tuple[float, float, float, float, float, float, float]
"""``(x, y, heading, vx, vy, w, confidence)`` of one object in one frame."""
_Frame = tuple[float, int, tuple["_Detection | None", ...]]
"""``(capture time, frame number, detections: box first, then the fish)``."""


class _Randoms:
    """Standard normals and uniforms drawn from one generator in fixed-size chunks
    (one numpy call per few hundred numbers instead of one per number)."""

    __slots__ = ("_rng", "_normals", "_uniforms", "_ni", "_ui")

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._normals: list[float] = []
        self._uniforms: list[float] = []
        self._ni = 0
        self._ui = 0

    def normal(self) -> float:
        if self._ni >= len(self._normals):
            self._normals = self._rng.standard_normal(_RANDOM_CHUNK).tolist()
            self._ni = 0
        x = self._normals[self._ni]
        self._ni += 1
        return x

    def normals(self, n: int) -> list[float]:
        """The next ``n`` standard normals (the same numbers as ``n`` calls of
        :meth:`normal`)."""
        i = self._ni
        if i + n <= len(self._normals):
            self._ni = i + n
            return self._normals[i : i + n]
        return [self.normal() for _ in range(n)]

    def uniform(self) -> float:
        if self._ui >= len(self._uniforms):
            self._uniforms = self._rng.random(_RANDOM_CHUNK).tolist()
            self._ui = 0
        x = self._uniforms[self._ui]
        self._ui += 1
        return x


class SimWorld:
    """The simulated tank (implements :class:`core.world.World`).

    Args:
        config: the configuration (tank, box, fish, sim sections are used).
        seed: default seed of :meth:`reset` when it is given none.

    Call :meth:`reset` before anything else. Sim-only extras for the console and the
    tests: :meth:`set_pose`, :meth:`truth`, :attr:`violations`, :attr:`wall_contacts`,
    :attr:`contacts`, :attr:`gears`.
    """

    def __init__(self, config: Config, *, seed: int | None = None) -> None:
        self.config = config
        self._seed = seed
        sim, fc = config.sim, config.fish
        self._h = 1.0 / sim.physics_hz
        self._n_drive = max(1, round(sim.physics_hz / DRIVE_HZ))
        self._drive_dt = self._n_drive * self._h
        self._n_slow = max(1, round(DRIVE_HZ / SLOW_HZ))
        self._slow_dt = self._n_slow * self._drive_dt
        # constants of the drive, derived once (each fish's own model: _Fish)
        self._d = 0.5 * fc.length_m
        moment = pymunk.moment_for_box(fc.mass_kg, (fc.length_m, fc.width_m))
        self._fish_moment = moment
        self._yaw_gain = (moment + fc.mass_kg * self._d**2) / _TURN_SERVO_TAU_S
        """Yaw servo damping [N m s]: inertia about the head over the servo time constant."""
        self._ou_decay = math.exp(-self._slow_dt / sim.ou_tau_s)

        self._rng: np.random.Generator | None = None
        self._rand: _Randoms | None = None
        self._space: pymunk.Space | None = None
        self._fish: list[_Fish] = []
        self._steps = 0
        self._target_steps = 0.0
        self._drives = 0
        self._goal: tuple[float, float] = (0.0, 0.0)
        self._scenario: Scenario | None = None
        self._contacts = {"box_wall": 0, "fish_wall": 0, "fish_box": 0, "fish_fish": 0}
        self._saturated = 0
        self._stop_reason = ""
        self._ou: list[float] = []
        self._fx: list[float] = []
        self._fy: list[float] = []
        self._torque = 0.0
        self._frame = 0
        self._next_frame_step = 0
        self._tracks: list[_Track] = []
        self._history: deque[_Frame] = deque(maxlen=sim.camera_latency_frames + 1)
        self._obs_cache: tuple[int, tuple[float, float], Observation] | None = None

    # ----------------------------------------------------------------- World API
    @property
    def time_s(self) -> float:
        """Simulated time since reset [s]."""
        return self._steps * self._h

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        """Rebuild the tank from ``scenario`` and return the first observation.

        ``seed`` reseeds the world's generator; None keeps the current one (or seeds it
        from the constructor's ``seed`` the first time).
        """
        if seed is not None:
            self._rng = default_rng(seed)
        elif self._rng is None:
            self._rng = default_rng(self._seed)
        rng = self._rng
        rand = _Randoms(rng)
        self._rand = rand
        self._scenario = scenario
        self._goal = (float(scenario.goal[0]), float(scenario.goal[1]))
        self._steps = 0
        self._target_steps = 0.0
        self._drives = 0
        self._contacts = dict.fromkeys(self._contacts, 0)
        self._saturated = 0
        self._stop_reason = ""
        sim = self.config.sim
        n = len(scenario.fish)
        # the disturbance starts in its stationary distribution
        self._ou = [sim.ou_sigma_n * rand.normal() for _ in range(3 + 2 * n)]
        self._fx = [0.0] * (n + 1)
        self._fy = [0.0] * (n + 1)
        self._torque = 0.0
        self._build(scenario)
        for f in self._fish:
            f.phase = float(rng.uniform(0.0, 2.0 * math.pi))
        self._frame = 0
        self._next_frame_step = 0
        self._tracks = [_Track() for _ in range(1 + n)]
        self._history.clear()
        self._obs_cache = None
        self._capture()
        return self.observe()

    def observe(self) -> Observation:
        """The frame captured ``camera_latency_frames`` frames ago (or the oldest kept)."""
        if not self._history:
            raise RuntimeError("SimWorld: call reset() first")
        t, frame, dets = self._history[0]
        cache = self._obs_cache
        if cache is not None and cache[0] == frame and cache[1] == self._goal:
            return cache[2]
        tracked = tuple(
            None
            if det is None
            else Tracked(Pose(det[0], det[1], det[2]), det[6], (det[3], det[4]), det[5])
            for det in dets
        )
        obs = Observation(time_s=t, frame=frame, box=tracked[0], fish=tracked[1:], goal=self._goal)
        self._obs_cache = (frame, self._goal, obs)
        return obs

    def act(self, commands: Sequence[MotionCommand]) -> None:
        """Send one command per fish (through :func:`hw.gears.to_gears`); they hold
        until the next call.

        Raises:
            ValueError: not one command per fish, or a command is not finite.
        """
        if len(commands) != len(self._fish):
            raise ValueError(f"need {len(self._fish)} commands, got {len(commands)}")
        for f, cmd in zip(self._fish, commands, strict=True):
            model = f.model
            # Robotarium-style: what a fish cannot do is clamped by the gears, and counted
            if (
                cmd.speed < 0.0
                or cmd.speed > f.v_max + 1e-9
                or abs(cmd.turn_rate) > model.max_turn_rate_rad_s + 1e-9
            ):
                self._saturated += 1
            self._set_gears(f, to_gears(cmd, model))

    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds at the fixed physics step (time is kept in whole
        steps, so many small calls add up exactly).

        Raises:
            ValueError: ``dt`` is negative or not finite.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
        self._require_space()
        self._target_steps += dt / self._h
        target = int(math.floor(self._target_steps + 1e-6))
        step = cp.step
        cspace = self._cspace
        h = self._h
        nd = self._n_drive
        steps = self._steps
        while steps < target:
            if steps % nd == 0:
                self._drive()
            # run plain physics steps up to the next drive update, frame or the target
            until = min(target, (steps // nd + 1) * nd, max(self._next_frame_step, steps + 1))
            for _ in range(until - steps):
                step(cspace, h)
            steps = until
            self._steps = steps
            if steps >= self._next_frame_step:
                self._capture()

    def set_goal(self, goal: tuple[float, float]) -> None:
        self._goal = (float(goal[0]), float(goal[1]))

    def stop_all(self, reason: str) -> None:
        """Every fish to gear 0 at once (they still glide)."""
        self._stop_reason = reason
        for f in self._fish:
            self._set_gears(f, STOP_GEARS)

    def close(self) -> None:
        self._space = None
        self._fish = []
        self._history.clear()
        self._obs_cache = None

    # ------------------------------------------------------------------ sim extras
    @property
    def goal(self) -> tuple[float, float]:
        return self._goal

    @property
    def scenario(self) -> Scenario | None:
        """The scenario of the last reset."""
        return self._scenario

    @property
    def stop_reason(self) -> str:
        """Why :meth:`stop_all` was last called ("" if never since reset)."""
        return self._stop_reason

    @property
    def gears(self) -> tuple[Gears, ...]:
        """The gears each fish swims with now."""
        return tuple(f.gears for f in self._fish)

    @property
    def contacts(self) -> dict[str, int]:
        """Contacts begun since reset, by pair: box_wall, fish_wall, fish_box, fish_fish."""
        return dict(self._contacts)

    @property
    def wall_contacts(self) -> int:
        """Contacts of the box or a fish with a tank wall begun since reset."""
        return self._contacts["box_wall"] + self._contacts["fish_wall"]

    @property
    def violations(self) -> dict[str, int]:
        """What the run violated (Robotarium style): wall contacts, fish collisions, and
        commands beyond what a fish can do (clamped by the gear mapping)."""
        return {
            "wall_contacts": self.wall_contacts,
            "fish_collisions": self._contacts["fish_fish"],
            "saturated_commands": self._saturated,
        }

    def set_pose(
        self, obj: Target, pose: Pose, *, speed: float = 0.0, turn_rate: float = 0.0
    ) -> None:
        """Put ``"box"`` or fish ``0``/``1`` (its head point) at ``pose``, at rest (the
        operator drags it while paused), or a fish swimming: its head at ``speed`` along
        the heading [m/s] and turning at ``turn_rate`` [rad/s], its lagged drive there
        too (an open-loop replay from the middle of a run, :mod:`trials.fit`). The
        camera's memory is cleared and a fresh frame is captured, so the next
        observation shows the new layout.

        Raises:
            ValueError: unknown object, a swimming box, or a speed that is not finite.
        """
        if not (math.isfinite(speed) and math.isfinite(turn_rate)):
            raise ValueError(f"set_pose: speed {speed!r} and turn rate {turn_rate!r}")
        if obj == "box" and (speed or turn_rate):
            raise ValueError("set_pose: only a fish can be placed swimming")
        space = self._require_space()
        if obj == "box":
            body = self._box
            body.position = (pose.x, pose.y)
            body.angle = pose.heading
        elif isinstance(obj, int) and not isinstance(obj, bool) and 0 <= obj < len(self._fish):
            f = self._fish[obj]
            body = f.body
            d = self._d
            c, s = math.cos(pose.heading), math.sin(pose.heading)
            body.position = (pose.x - d * c, pose.y - d * s)
            body.angle = pose.heading
            f.ref.position = pose.xy
            f.ref.angle = pose.heading
            f.v = f.speed = speed
            f.w = turn_rate
        else:
            raise ValueError(f'set_pose: unknown object {obj!r} ("box", 0 or 1)')
        # the head moves along the heading; the centre, d behind it, swings out
        c, s = math.cos(pose.heading), math.sin(pose.heading)
        d = self._d
        body.velocity = (speed * c + turn_rate * d * s, speed * s - turn_rate * d * c)
        body.angular_velocity = turn_rate
        space.reindex_shapes_for_body(body)
        self._tracks = [_Track() for _ in range(1 + len(self._fish))]
        self._history.clear()
        self._obs_cache = None
        self._capture()

    def truth(self) -> Truth:
        """The true poses and speeds now."""
        self._require_space()
        d = self._d
        fish: list[FishTruth] = []
        for f in self._fish:
            cb = f.cb
            px, py, a = cp.pose(cb)
            c, s = math.cos(a), math.sin(a)
            vel = cp.get_velocity(cb)
            vx, vy = vel.x, vel.y
            w = cp.get_angular_velocity(cb)
            # head velocity = centre velocity + w x r_head
            fish.append(
                FishTruth(
                    pose=Pose(px + d * c, py + d * s, wrap_angle(a)),
                    speed=vx * c + vy * s,
                    turn_rate=w,
                    velocity=(vx - w * d * s, vy + w * d * c),
                    gears=f.gears,
                )
            )
        cbox = self._cbox
        bx, by, ba = cp.pose(cbox)
        bv = cp.get_velocity(cbox)
        return Truth(
            time_s=self.time_s,
            box=Pose(bx, by, wrap_angle(ba)),
            box_velocity=(bv.x, bv.y),
            box_angular_velocity=cp.get_angular_velocity(cbox),
            fish=tuple(fish),
        )

    # --------------------------------------------------------------------- building
    def _require_space(self) -> pymunk.Space:
        if self._space is None:
            raise RuntimeError("SimWorld: call reset() first")
        return self._space

    def _build(self, scenario: Scenario) -> None:
        cfg = self.config
        sim, tank, bc, fc = cfg.sim, cfg.tank, cfg.box, cfg.fish
        space = pymunk.Space()
        space.collision_slop = _SLOP_M
        self._space = space
        self._cspace = cp.space(space)
        # Chipmunk multiplies the two shapes' coefficients: each gets the square root
        mu = math.sqrt(sim.friction)

        # walls: thick static segments just outside the water
        L, W, t = tank.length_m, tank.width_m, _WALL_M
        for a, b in (
            ((-t, -t), (L + t, -t)),
            ((L + t, -t), (L + t, W + t)),
            ((L + t, W + t), (-t, W + t)),
            ((-t, W + t), (-t, -t)),
        ):
            seg = pymunk.Segment(space.static_body, a, b, t)
            seg.friction = mu
            seg.collision_type = _WALL
            space.add(seg)

        # the box, with the water it carries along (added mass)
        mass = bc.mass_kg * (1.0 + sim.box_added_mass_factor)
        box = pymunk.Body(mass, pymunk.moment_for_box(mass, (bc.length_m, bc.width_m)))
        box.position = (scenario.box.x, scenario.box.y)
        box.angle = scenario.box.heading
        r = 0.002
        shape = pymunk.Poly.create_box(box, (bc.length_m - 2 * r, bc.width_m - 2 * r), r)
        shape.friction = mu
        shape.collision_type = _BOX
        space.add(box, shape)
        self._box = box
        # drag: two orthogonal damping springs to a kinematic "water" body, plus yaw
        water = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        water.position = box.position
        yaw_water = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        space.add(water, yaw_water)
        c0 = max(sim.box_linear_damping, 1e-3)
        self._box_water = water
        self._box_yaw_water = yaw_water
        self._box_dx = DampedSpring(water, box, (_FAR_M, 0.0), (0.0, 0.0), _FAR_M, 0.0, c0)
        self._box_dy = DampedSpring(water, box, (0.0, _FAR_M), (0.0, 0.0), _FAR_M, 0.0, c0)
        self._box_dw = DampedRotarySpring(yaw_water, box, 0.0, 0.0, sim.box_angular_drag)
        space.add(self._box_dx, self._box_dy, self._box_dw)
        self._cbox = cp.body(box)
        self._cbox_water = cp.body(water)
        self._cbox_yaw_water = cp.body(yaw_water)
        self._cbox_dx = cp.constraint(self._box_dx)
        self._cbox_dy = cp.constraint(self._box_dy)

        # the fish: capsules whose front point is the head, so the head is what pushes
        self._fish = []
        m = fc.mass_kg
        d = self._d
        rad = 0.5 * fc.width_m
        for i, pose in enumerate(scenario.fish):
            model = cfg.fish_for(i)
            body = pymunk.Body(m, self._fish_moment)
            c, s = math.cos(pose.heading), math.sin(pose.heading)
            body.position = (pose.x - d * c, pose.y - d * s)
            body.angle = pose.heading
            seg = pymunk.Segment(body, (-d + rad, 0.0), (d - rad, 0.0), rad)
            seg.friction = mu
            seg.collision_type = _FISH
            ref = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            ref.position = pose.xy
            ref.angle = pose.heading
            yaw_ref = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            space.add(body, seg, ref, yaw_ref)
            f = _Fish(body, ref, yaw_ref, model, self._drive_dt)
            f.forward = DampedSpring(ref, body, (_FAR_M, 0.0), (d, 0.0), _FAR_M, 0.0, 0.0)
            f.cforward = cp.constraint(f.forward)
            # the drive's authority: what it takes to hold full speed from standstill
            f.forward.max_force = (sim.fish_thrust_gain + f.own) * f.v_max
            f.lateral = DampedSpring(
                ref, body, (0.0, _FAR_M), (d, 0.0), _FAR_M, 0.0, sim.fish_lateral_drag
            )
            f.yaw = DampedRotarySpring(yaw_ref, body, 0.0, 0.0, self._yaw_gain)
            f.yaw.max_force = 2.0 * self._yaw_gain * model.max_turn_rate_rad_s
            space.add(f.forward, f.lateral, f.yaw)
            self._fish.append(f)

        contacts = self._contacts

        def counter(key: str):
            def begin(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
                contacts[key] += 1

            return begin

        space.on_collision(_BOX, _WALL, begin=counter("box_wall"))
        space.on_collision(_FISH, _WALL, begin=counter("fish_wall"))
        space.on_collision(_FISH, _BOX, begin=counter("fish_box"))
        space.on_collision(_FISH, _FISH, begin=counter("fish_fish"))

    def set_gears(self, index: int, gears: Gears) -> None:
        """Put fish ``index`` on these radio gears, as :meth:`act` does after the gear
        mapping (an open-loop replay of logged gears, :mod:`trials.fit`: a logged gear
        need not be what the mapping would pick for its steady values).

        Raises:
            ValueError: no such fish, or a gear out of range.
        """
        if not (0 <= index < len(self._fish)):
            raise ValueError(f"set_gears: no fish {index!r}")
        if not (
            0 <= gears.speed_gear <= 15
            and 0 <= gears.direction_gear <= 14
            and gears.turn_mode in (0, 1)
        ):
            raise ValueError(f"set_gears: gears out of range: {gears}")
        self._set_gears(self._fish[index], gears)

    def _set_gears(self, f: _Fish, g: Gears) -> None:
        f.gears = g
        f.v_goal, f.w_goal = steady_values(g, f.model)

    # ------------------------------------------------------------------ the physics
    def _slow(self) -> None:
        """Refresh the slow forces (disturbance and wakes) and re-centre the references.

        Runs every ``_n_slow`` drive updates; the forces are held in between.
        """
        cfg = self.config
        sim = cfg.sim
        fish = self._fish
        n = len(fish)
        fx = [0.0] * (n + 1)
        fy = [0.0] * (n + 1)
        torque = 0.0
        if sim.disturbance and self._rand is not None:
            ou = self._ou
            e = self._ou_decay
            q = sim.ou_sigma_n * math.sqrt(1.0 - e * e)
            for k, z in enumerate(self._rand.normals(len(ou))):
                ou[k] = ou[k] * e + q * z
            fx[0], fy[0] = ou[0], ou[1]
            # a turning push on the box: the force acting a quarter length off centre
            torque = ou[2] * 0.25 * cfg.box.length_m
            for i in range(n):
                fx[i + 1] = ou[3 + 2 * i]
                fy[i + 1] = ou[4 + 2 * i]

        bx, by, _ = cp.pose(self._cbox)
        # keep each kinematic reference near its body, so the far anchors keep their
        # direction however far a blocked fish's reference has run on
        cp.set_position(self._cbox_water, (bx, by))
        d = self._d
        centres = [(bx, by, 0.5 * min(cfg.box.length_m, cfg.box.width_m))]
        speeds = []
        half_fish = 0.5 * cfg.fish.width_m
        for f in fish:
            px, py, a = cp.pose(f.cb)
            cp.set_position(f.cref, (px + d * math.cos(a), py + d * math.sin(a)))
            centres.append((px, py, half_fish))
            speeds.append(f.speed)

        if sim.waves and sim.wave_range_m > 0.0:
            # A swimming fish's wake pushes bodies near it away from it, fading linearly
            # to nothing at wave_range_m from its surface (distances between centres
            # minus half widths: cheap, and the force is small).
            rng_m = sim.wave_range_m
            for i in range(n):
                strength = sim.wave_force_n * max(speeds[i], 0.0) / self._fish[i].v_max
                if strength <= 0.0:
                    continue
                ox, oy, _ = centres[i + 1]
                for j, (cx, cy, rj) in enumerate(centres):
                    if j == i + 1:
                        continue
                    dx, dy = cx - ox, cy - oy
                    dist = math.hypot(dx, dy)
                    gap = dist - rj - half_fish
                    if dist < 1e-9 or gap >= rng_m:
                        continue
                    kf = strength * (1.0 - max(gap, 0.0) / rng_m) / dist
                    fx[j] += kf * dx
                    fy[j] += kf * dy
        self._fx, self._fy, self._torque = fx, fy, torque

    def _drive(self) -> None:
        """Refresh the lags, the drive and the drag coefficients (every ``_n_drive``
        physics steps; the damping they set acts at every step)."""
        if self._drives % self._n_slow == 0:
            self._slow()
        self._drives += 1
        sim = self.config.sim
        fx, fy = self._fx, self._fy

        # the box: drag relative to the water; an extra force F becomes the water current
        # that makes the drag push with F
        get_velocity, get_angle = cp.get_velocity, cp.get_angle
        set_velocity, set_angle, set_damping = cp.set_velocity, cp.set_angle, cp.set_damping
        set_angular_velocity = cp.set_angular_velocity
        bv = get_velocity(self._cbox)
        # (conditional expressions below are max()/min() written out: the same value,
        # without a builtin call in a loop that runs 50 times a simulated second)
        c_lin = sim.box_linear_damping + sim.box_linear_drag * math.hypot(bv.x, bv.y)
        if 1e-3 > c_lin:
            c_lin = 1e-3
        set_damping(self._cbox_dx, c_lin)
        set_damping(self._cbox_dy, c_lin)
        set_velocity(self._cbox_water, (fx[0] / c_lin, fy[0] / c_lin))
        if sim.box_angular_drag > 0.0:
            set_angular_velocity(self._cbox_yaw_water, self._torque / sim.box_angular_drag)

        gain = sim.fish_thrust_gain
        lat = sim.fish_lateral_drag
        yaw_gain = self._yaw_gain
        md = self.config.fish.mass_kg * self._d
        wave = sim.body_wave
        amp = sim.head_amplitude_m
        wave_k = 2.0 * math.pi * self.config.fish.tail_beat_hz
        dt = self._drive_dt
        cos, sin = math.cos, math.sin
        for i, f in enumerate(self._fish):
            own = f.own
            thrust_above = 1.0 + own / gain if gain > 0.0 else 0.0
            cb = f.cb
            ang = get_angle(cb)
            vel = get_velocity(cb)
            c, s = cos(ang), sin(ang)
            speed = vel.x * c + vel.y * s
            f.speed = speed
            f.v += (f.v_goal - f.v) * f.a_v
            f.w += (f.w_goal - f.w) * f.a_w
            v, w = f.v, f.w
            # Drive: thrust = gain * (v + own*v/gain - speed) >= 0, the feed-forward term
            # holding the table speed against the fish's own drag. Thrust and drag make one
            # spring of damping gain + own toward v; without thrust only the drag is left.
            if gain > 0.0 and speed <= v * thrust_above:
                damp, ref = gain + own, v
            else:
                damp, ref = own, 0.0
            if speed < 0.0:
                # the water resists a fish moving tail first as it resists sideways motion
                if lat > damp:
                    damp = lat
            # turning about the head, the centre needs m*w^2*d toward the head
            ref += md * w * w / damp
            u = 0.0
            if wave and v > 0.0:
                # eqs. (1)-(2): the travelling wave's recoil swings the head sideways at
                # the tail-beat frequency; frequency and amplitude grow with speed
                ratio = v / f.v_max
                omega = wave_k * ratio
                f.phase += omega * dt
                u = amp * ratio * omega * cos(f.phase)
            ex, ey = fx[i + 1], fy[i + 1]
            if ex != 0.0 or ey != 0.0:
                ref += (ex * c + ey * s) / damp
                if lat > 0.0:
                    u += (ey * c - ex * s) / lat
            cref = f.cref
            set_angle(cref, ang)
            set_velocity(cref, (ref * c - u * s, ref * s + u * c))
            set_damping(f.cforward, damp)
            # The sideways water force that bends the path acts at the head, ahead of the
            # centre, and would tighten the turn by d*m*speed*w/yaw_gain; the servo aims
            # below w by as much, so the radius is speed / table turn rate.
            k = 1.0 - md * (0.0 if 0.0 > speed else speed) / yaw_gain
            set_angular_velocity(f.cyaw_ref, w * (0.0 if 0.0 > k else k))

    # ------------------------------------------------------------------ the camera
    def _capture(self) -> None:
        """Take one camera frame now and schedule the next."""
        sim = self.config.sim
        t = self.time_s
        rand = self._rand
        if rand is None:
            raise RuntimeError("SimWorld: call reset() first")
        sig_p = sim.position_noise_m
        sig_h = math.radians(sim.heading_noise_deg)
        drop = sim.drop_probability
        d = self._d

        poses = [cp.pose(self._cbox)]
        for f in self._fish:
            px, py, a = cp.pose(f.cb)
            poses.append((px + d * math.cos(a), py + d * math.sin(a), a))

        dets: list[_Detection | None] = []
        n_noise = (2 if sig_p > 0.0 else 0) + (1 if sig_h > 0.0 else 0)
        for track, (x, y, a) in zip(self._tracks, poses, strict=True):
            if drop > 0.0 and rand.uniform() < drop:
                last = track.last
                dets.append(None if last is None else (*last, 0.0))
                continue
            if n_noise:
                noise = rand.normals(n_noise)
                if sig_p > 0.0:
                    x += sig_p * noise[0]
                    y += sig_p * noise[1]
                if sig_h > 0.0:
                    a += sig_h * noise[-1]
            a = wrap_angle(a)
            win = track.window
            while win and t - win[0][0] > _VEL_MAX_AGE_S:
                win.popleft()
            vx = vy = w = 0.0
            if win:
                t0, x0, y0, a0 = win[0]
                span = t - t0
                if span > 1e-9:
                    vx, vy = (x - x0) / span, (y - y0) / span
                    w = wrap_angle(a - a0) / span
            win.append((t, x, y, a))
            track.last = (x, y, a, vx, vy, w)
            dets.append((x, y, a, vx, vy, w, 1.0))

        self._history.append((t, self._frame, tuple(dets)))
        self._frame += 1
        # next frame at the first physics step at or after frame / camera_hz
        self._next_frame_step = math.ceil(self._frame * sim.physics_hz / sim.camera_hz - 1e-6)
