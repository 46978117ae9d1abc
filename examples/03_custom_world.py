"""03 — a world of your own, driven by the paper's controller.

Anything that implements the :class:`core.world.World` protocol can be driven by
:class:`trials.episode.Episode` — the simulator, the real tank, or this: a tiny
kinematic world with no physics. Each fish swims exactly at its commanded speed and
turn rate (no glide, no lag, no water), and the box moves only when a fish's head
would enter it: the box is shoved out of the way, as far as the head went in, and
turned by that shove about its centre. Nothing else touches: fish pass through each
other and through the walls. The camera adds a little seeded noise.

What only some worlds can do is a capability protocol of its own, tested with
``isinstance``. :class:`KinematicWorld` is the bare ``World``: like the real tank,
it offers only what its (noisy) camera sees, and an episode judges success on the
observed box. :class:`KinematicWorldWithTruth` adds ``truth()``, so it is also a
:class:`core.world.KnowsTruth` and the episode judges success on the true box
centre instead (as it does on the simulator). Neither counts wall contacts
(:class:`core.world.CountsWallContacts`), so ``wall_contacts`` is reported as 0.

Run (from the repository root)::

    python examples/03_custom_world.py [OUT_DIR]

OUT_DIR (default: a new temporary directory) receives ``03_custom_world.png``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.config import Config
from core.controller import Controller
from core.geometry import Pose, wrap_angle
from core.scenarios import paper
from core.world import (
    STOP,
    CountsWallContacts,
    KnowsTruth,
    MotionCommand,
    Observation,
    Scenario,
    Tracked,
    World,
)
from trials.episode import Episode
from trials.plot import plot_trial

SUBSTEP_S = 0.02
"""Integration step [s]: a fish at 0.3 m/s moves 6 mm per step, well under the box."""


@dataclass(frozen=True)
class Truth:
    """The true state (the :class:`core.world.GroundTruth` shape)."""

    box: Pose
    fish_poses: tuple[Pose, ...]
    fish_speeds: tuple[float, ...]


class KinematicWorld:
    """A world without physics; implements ``World`` (and no capability)."""

    def __init__(self, config: Config, noise_m: float = 0.002) -> None:
        self.config = config
        self.noise_m = noise_m
        self._rng = np.random.default_rng(0)  # each world owns its generator
        self._t = 0.0
        self._frame = 0
        self._goal = (0.0, 0.0)
        self._box = Pose(0.0, 0.0, 0.0)
        self._fish: list[Pose] = []
        self._commands: list[MotionCommand] = []

    # --- the World protocol ------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._t

    def reset(self, scenario: Scenario, *, seed: int | None = None) -> Observation:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._t = 0.0
        self._frame = 0
        self._goal = scenario.goal
        self._box = scenario.box
        self._fish = list(scenario.fish)
        self._commands = [STOP] * len(self._fish)
        return self.observe()

    def observe(self) -> Observation:
        def seen(pose: Pose, speed: float = 0.0) -> Tracked:
            dx, dy = self._rng.normal(0.0, self.noise_m, 2)
            noisy = Pose(pose.x + dx, pose.y + dy, pose.heading)
            velocity = (speed * math.cos(pose.heading), speed * math.sin(pose.heading))
            return Tracked(noisy, velocity=velocity)

        fish = tuple(seen(p, c.speed) for p, c in zip(self._fish, self._commands))
        return Observation(self._t, self._frame, seen(self._box), fish, self._goal)

    def act(self, commands: Sequence[MotionCommand]) -> None:
        # a fish cannot swim backwards: clamp, as the real gears would
        self._commands = [MotionCommand(max(c.speed, 0.0), c.turn_rate) for c in commands]

    def advance(self, dt: float) -> None:
        steps = max(1, round(dt / SUBSTEP_S))
        for _ in range(steps):
            for i, (pose, cmd) in enumerate(zip(self._fish, self._commands)):
                h = wrap_angle(pose.heading + cmd.turn_rate * dt / steps)
                step = cmd.speed * dt / steps
                self._fish[i] = Pose(pose.x + step * math.cos(h), pose.y + step * math.sin(h), h)
                self._shove_box(self._fish[i])
            self._t += dt / steps
        self._frame += 1  # one camera frame per advance

    def set_goal(self, goal: tuple[float, float]) -> None:
        self._goal = goal

    def stop_all(self, reason: str) -> None:
        self._commands = [STOP] * len(self._fish)

    def close(self) -> None:
        pass

    # --- the "physics" -----------------------------------------------------------
    def _shove_box(self, head: Pose) -> None:
        """A head inside the box pushes it out through the nearest face: the box
        translates and turns about its centre as a free rigid body would, so that the
        head ends on the face (no friction, no momentum: it stops when not pushed)."""
        b = self.config.box
        box = self._box
        u, v = box.to_local(head.x, head.y)  # the head in the box frame
        du, dv = b.length_m / 2 - abs(u), b.width_m / 2 - abs(v)
        if du <= 0.0 or dv <= 0.0:
            return  # not touching
        # depth and inward normal (box frame) of the nearest face
        if du < dv:
            depth, nu, nv = du, -math.copysign(1.0, u), 0.0
        else:
            depth, nu, nv = dv, 0.0, -math.copysign(1.0, v)
        k2 = (b.length_m**2 + b.width_m**2) / 12.0  # radius of gyration^2 [m^2]
        lever = u * nv - v * nu  # (contact point - centre) x normal [m]
        share = depth / (1.0 + lever * lever / k2)  # translation vs rotation
        c, s = math.cos(box.heading), math.sin(box.heading)
        dx, dy = share * (c * nu - s * nv), share * (s * nu + c * nv)
        turn = share * lever / k2
        self._box = Pose(box.x + dx, box.y + dy, wrap_angle(box.heading + turn))


class KinematicWorldWithTruth(KinematicWorld):
    """The same world, also telling the true poses behind its camera (``KnowsTruth``)."""

    def truth(self) -> Truth:
        speeds = tuple(c.speed for c in self._commands)
        return Truth(self._box, tuple(self._fish), speeds)


def main() -> None:
    parser = argparse.ArgumentParser(
        description="A world of your own, driven by the paper's controller."
    )
    parser.add_argument("out_dir", nargs="?", help="where to write the PNG (default: a temp dir)")
    out = Path(parser.parse_args().out_dir or tempfile.mkdtemp(prefix="boxfish-03-"))

    config = Config.default()
    world = KinematicWorldWithTruth(config)
    for w in (KinematicWorld(config), world):
        print(
            f"{type(w).__name__}: World {isinstance(w, World)}, "
            f"KnowsTruth {isinstance(w, KnowsTruth)}, "
            f"CountsWallContacts {isinstance(w, CountsWallContacts)}"
        )

    # The episode neither builds nor closes the world; it resets the controller and
    # the world, then observe -> step -> act -> advance every control period
    # (control.rate_hz), up to 60 s of this world's time (a few seconds of ours).
    episode = Episode(world, Controller(config), config, time_limit_s=60.0)
    episode.reset(paper(), seed=1)
    result = episode.run()
    world.close()

    print(
        f"after {result.time_s:.1f} s: {'success' if result.success else 'no success'}, "
        f"box {result.final_distance_m:.2f} m from the goal, moved {result.box_path_m:.2f} m"
    )
    print(f"fish-ticks per situation: {result.situation_counts}")
    png = plot_trial(result, out / "03_custom_world.png")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
