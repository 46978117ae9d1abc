"""The simulator: physical sanity with numbers, determinism, camera, World contract.

The physics tests drive the fish with constant commands (no controller) in a "quiet"
world (no body wave, wakes, disturbance or camera noise) unless they test those.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import behaviours
from core.config import Config, FishModels
from core.geometry import Pose, wrap_angle
from core.regions import task_regions
from core.scenarios import paper
from core.world import STOP, MotionCommand, Observation, Scenario, Tracked, World
from hw.gears import STOP_GEARS, Gears, steady_values
from hw.sim.world import SimWorld

CFG = Config.default()
QUIET = CFG.replace(
    sim=dataclasses.replace(
        CFG.sim,
        body_wave=False,
        waves=False,
        disturbance=False,
        position_noise_m=0.0,
        heading_noise_deg=0.0,
        drop_probability=0.0,
    )
)
V_MAX = max(CFG.fish.speed_table_mm_s) / 1000.0
REAR = -0.5 * CFG.box.length_m
OFFSET = CFG.box.attack_offset
PARK = Pose(0.4, 0.5, math.pi / 2)
"""A fish parked in a corner, out of the way."""


def open_water(fish: Pose, other: Pose = PARK) -> Scenario:
    """The box in the far corner, out of the way."""
    return Scenario("open", Pose(2.9, 1.95, 0.0), (0.3, 1.9), (fish, other))


def world(config: Config = QUIET, seed: int = 1) -> SimWorld:
    return SimWorld(config, seed=seed)


def run(w: SimWorld, commands: list[MotionCommand], seconds: float, dt: float = 0.05):
    """Hold ``commands`` for ``seconds``; the truth every ``dt``."""
    w.act(commands)
    out = []
    for _ in range(round(seconds / dt)):
        w.advance(dt)
        out.append(w.truth())
    return out


# ------------------------------------------------------------------------ the fish


def glide(config: Config) -> tuple[float, float]:
    """Glide distance [m] and time to below 1 cm/s [s] after a stop from full speed."""
    w = world(config)
    w.reset(open_water(Pose(0.4, 0.9, 0.0)))
    run(w, [MotionCommand(V_MAX, 0.0), STOP], 7.0)
    before = w.truth()
    assert before.fish[0].speed == pytest.approx(V_MAX, rel=0.01)
    trail = run(w, [STOP, STOP], 9.0, dt=0.01)
    speeds = [t.fish[0].speed for t in trail]
    # it decelerates and never turns round
    assert all(b <= a + 1e-6 for a, b in zip(speeds, speeds[1:], strict=False))
    assert min(speeds) >= 0.0
    stop_time = next(t.time_s for t in trail if t.fish[0].speed < 0.01) - before.time_s
    distance = trail[-1].fish[0].pose.x - before.fish[0].pose.x
    assert trail[-1].fish[0].speed < 1e-3
    return distance, stop_time


def test_glide_after_stop_from_full_speed() -> None:
    # Unpowered, a fish slows with speed_tau_s (0.6 s) behind the drive's own lag
    # (~0.09 s): glide ~ v_max * (0.6 + 0.09) = 0.21 m, below 1 cm/s after ~2.1 s.
    distance, stop_time = glide(QUIET)
    assert 0.17 <= distance <= 0.25, distance
    assert 1.7 <= stop_time <= 2.6, stop_time


def test_glide_grows_with_the_speed_lag() -> None:
    slow = CFG.replace(
        sim=QUIET.sim, fish=dataclasses.replace(CFG.fish, speed_tau_s=1.2, turn_tau_s=0.4)
    )
    d1, t1 = glide(QUIET)
    d2, t2 = glide(slow)
    assert d2 / d1 == pytest.approx(1.9, rel=0.1)
    assert t2 > 1.7 * t1


def test_each_fish_swims_its_own_model() -> None:
    """A [fish.1] table: fish 1 swims its own speed table and glides by its own lag under
    the same gears, fish 0 is unchanged (and both are as without the table)."""
    slow = tuple(0.8 * v for v in CFG.fish.speed_table_mm_s)
    own = QUIET.replace(
        fish=dataclasses.replace(
            CFG.fish,
            per_fish=FishModels(((1, (("speed_table_mm_s", slow), ("speed_tau_s", 1.2))),)),
        )
    )
    starts = (Pose(0.4, 0.9, 0.0), Pose(0.4, 1.5, 0.0))

    def swim(config: Config) -> list:
        w = world(config)
        w.reset(Scenario("open", Pose(2.9, 0.3, 0.0), (0.3, 1.9), starts))
        # speed gear 10 for both: each fish's own steady speed of it
        gear10 = [MotionCommand(*steady_values(Gears(10, 7), config.fish_for(i))) for i in (0, 1)]
        run(w, gear10, 9.0)
        assert [g.speed_gear for g in w.gears] == [10, 10]
        steady = w.truth()
        run(w, [STOP, STOP], 1.2)
        glided = w.truth()
        return [steady, glided]

    (steady, glided), (ref, ref_glided) = swim(own), swim(QUIET)
    assert steady.fish[0] == ref.fish[0] and glided.fish[0] == ref_glided.fish[0]
    assert steady.fish[0].speed == pytest.approx(CFG.fish.speed_table_mm_s[10] / 1000, rel=0.01)
    assert steady.fish[1].speed == pytest.approx(slow[10] / 1000, rel=0.01)
    # after 1.2 s unpowered: exp(-1.2 / 0.6) of its speed left for fish 0, exp(-1) for 1
    left = [glided.fish[i].speed / steady.fish[i].speed for i in (0, 1)]
    assert left[1] / left[0] == pytest.approx(math.exp(-1.0 + 2.0), rel=0.15)


def circle_radius(points: np.ndarray) -> float:
    """Least-squares circle fit (Kasa) [m]."""
    a = np.c_[2.0 * points, np.ones(len(points))]
    b = (points**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    return float(math.sqrt(c + cx * cx + cy * cy))


@pytest.mark.parametrize(
    ("speed_gear", "direction_gear", "sharp"),
    [(3, 0, False), (6, 0, False), (10, 0, False), (14, 0, False), (6, 0, True), (6, 14, False)],
)
def test_steady_turning_radius_matches_the_tables(
    speed_gear: int, direction_gear: int, sharp: bool
) -> None:
    fc = CFG.fish
    v = fc.speed_table_mm_s[speed_gear] / 1000.0
    w_rate = fc.turn_table_rad_s[direction_gear] * (fc.sharp_turn_factor if sharp else 1.0)
    expected = v / abs(w_rate)
    # start on a circle centred in the tank, so it fits
    left = w_rate > 0
    start = Pose(1.6, 1.1 - expected if left else 1.1 + expected, 0.0)
    w = world()
    w.reset(open_water(start))
    cmd = MotionCommand(v, w_rate)
    run(w, [cmd, STOP], 3.0)
    assert w.gears[0].turn_mode == int(sharp)
    lap = 2.0 * math.pi / abs(w_rate)
    trail = run(w, [cmd, STOP], lap, dt=0.05)
    pts = np.array([t.fish[0].pose.xy for t in trail])
    radius = circle_radius(pts)
    assert radius == pytest.approx(expected, rel=0.04), (radius, expected)
    assert trail[-1].fish[0].turn_rate == pytest.approx(w_rate, rel=0.03)
    assert w.wall_contacts == 0


def test_turning_radius_grows_with_speed() -> None:
    radii = []
    for gear in (3, 6, 10):
        v = CFG.fish.speed_table_mm_s[gear] / 1000.0
        w = world()
        w.reset(open_water(Pose(1.6, 0.5, 0.0)))
        trail = run(w, [MotionCommand(v, 0.3552), STOP], 12.0)
        radii.append(circle_radius(np.array([t.fish[0].pose.xy for t in trail[60:]])))
    assert radii[0] < radii[1] < radii[2]


commands = st.lists(
    st.tuples(
        st.floats(-0.1, 0.35),
        st.floats(-0.8, 0.8),
        st.floats(0.1, 0.6),
    ),
    min_size=1,
    max_size=6,
)


@settings(max_examples=12, deadline=None)
@given(commands, st.floats(-math.pi, math.pi), st.integers(0, 2**16))
def test_a_fish_never_moves_backwards(
    seq: list[tuple[float, float, float]], heading: float, seed: int
) -> None:
    # full model (body wave, wakes, disturbance), open water, random commands
    w = world(CFG, seed)
    w.reset(open_water(Pose(1.6, 1.1, heading)))
    prev = w.truth().fish[0]
    budget = 2.5  # seconds: stays clear of the walls from the centre
    for speed, rate, hold in seq:
        hold = min(hold, budget)
        budget -= hold
        w.act([MotionCommand(speed, rate), STOP])
        for _ in range(round(hold / 0.02)):
            w.advance(0.02)
            now = w.truth().fish[0]
            if w.wall_contacts:
                return
            # forward speed and displacement along the heading are never negative
            # (2 mm/s: the water's give while the fish spins on the spot)
            assert now.speed >= -0.002
            step = (now.pose.x - prev.pose.x) * math.cos(prev.pose.heading) + (
                now.pose.y - prev.pose.y
            ) * math.sin(prev.pose.heading)
            assert step >= -5e-5
            prev = now
        if budget <= 0.0:
            break


def test_body_wave_wiggles_the_head() -> None:
    def lateral_range(config: Config) -> float:
        w = world(config)
        w.reset(open_water(Pose(0.4, 1.1, 0.0)))
        trail = run(w, [MotionCommand(V_MAX, 0.0), STOP], 6.0, dt=0.02)
        ys = np.array([t.fish[0].pose.y for t in trail[100:]])
        return float(ys.max() - ys.min())

    waving = CFG.replace(sim=dataclasses.replace(QUIET.sim, body_wave=True))
    # head amplitude 8 mm at full speed: peak to peak ~16 mm, not a straight line
    assert 0.008 <= lateral_range(waving) <= 0.03
    assert lateral_range(QUIET) < 1e-4


# --------------------------------------------------------------------- the box


def push(scenario_fish: tuple[Pose, Pose], cmds: list[MotionCommand], seconds: float):
    w = world()
    w.reset(Scenario("push", Pose(1.0, 1.1, 0.0), (3.0, 1.1), scenario_fish))
    return w, run(w, cmds, seconds)


def test_equal_pushing_moves_the_box_straight() -> None:
    fish = (
        Pose(1.0 + REAR - 0.002, 1.1 + OFFSET, 0.0),
        Pose(1.0 + REAR - 0.002, 1.1 - OFFSET, 0.0),
    )
    w, trail = push(fish, [MotionCommand(0.11, 0.0)] * 2, 10.0)
    box = trail[-1].box
    assert box.x - 1.0 > 0.9  # ~0.1 m/s for 10 s
    assert abs(box.y - 1.1) < 0.005
    assert abs(math.degrees(box.heading)) < 1.0
    assert w.contacts["fish_box"] >= 2


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_one_sided_pushing_turns_the_box_away_from_the_pushing_side(side: float) -> None:
    # side +1: the fish pushes the rear-left attacking point -> the box turns clockwise
    fish = (Pose(1.0 + REAR - 0.002, 1.1 + side * OFFSET, 0.0), PARK)
    _, trail = push(fish, [MotionCommand(0.11, 0.0), STOP], 3.0)
    box = trail[-1].box
    assert box.x > 1.1
    turned = math.degrees(box.heading)
    assert -side * turned > 5.0, turned


def _turn_pushed_by_b_syn(gain: float, theta: float, seconds: float = 6.0) -> float:
    """Degrees the box turns while one fish runs B_SYN at the rear-left point (the
    other parked), told the goal is ``theta`` to the right and ``control.push_angle_gain``
    is ``gain``."""
    cfg = QUIET.replace(control=dataclasses.replace(QUIET.control, push_angle_gain=gain))
    w = world(cfg)
    w.reset(
        Scenario(
            "tug",
            Pose(1.0, 1.1, 0.0),
            (3.0, 1.1),
            (Pose(1.0 + REAR - 0.002, 1.1 + OFFSET, 0.0), PARK),
        )
    )
    for _ in range(round(seconds / 0.1)):
        truth = w.truth()
        side = task_regions(truth.box, cfg).left
        cmd = behaviours.push(truth.fish_poses[0], side, truth.box, 0.14, cfg, theta=theta)
        w.act([cmd, STOP])
        w.advance(0.1)
    return math.degrees(w.truth().box.heading)


def test_b_syn_aimed_away_from_the_turn_turns_the_box_on_a_tighter_radius() -> None:
    # one pusher off centre turns the box clockwise; aimed 14 deg to the left of the
    # box heading (theta 0.5 rad, gain 0.5) it also swings the stern: 56 deg against
    # 35 deg in 6 s for the same push
    along = _turn_pushed_by_b_syn(0.0, 0.5)
    aimed = _turn_pushed_by_b_syn(0.5, 0.5)
    assert along < -10.0
    assert aimed < 1.3 * along, (along, aimed)


def test_the_box_floats_on_and_the_water_stops_it() -> None:
    w = world()
    w.reset(open_water(Pose(1.0, 0.5, 0.0)))
    w.set_pose("box", Pose(1.6, 1.1, 0.0))
    w._box.velocity = (0.2, 0.0)  # a push, then nothing
    trail = run(w, [STOP, STOP], 8.0)
    moved = trail[-1].box.x - 1.6
    # quadratic + linear drag on mass + added mass: it coasts ~0.2 m, then rests
    assert 0.1 < moved < 0.4
    assert abs(trail[-1].box_velocity[0]) < 0.01


def test_wakes_and_disturbance_move_a_resting_box_only_when_on() -> None:
    def box_drift(waves: bool, disturbance: bool) -> float:
        cfg = CFG.replace(sim=dataclasses.replace(QUIET.sim, waves=waves, disturbance=disturbance))
        w = world(cfg)
        # fish 0 swims past the box's side 4 cm away
        w.reset(
            Scenario(
                "wake", Pose(1.6, 1.1, 0.0), (3.0, 0.3), (Pose(1.0, 1.1 - 0.13 - 0.065, 0.0), PARK)
            )
        )
        trail = run(w, [MotionCommand(V_MAX, 0.0), STOP], 4.0)
        b = trail[-1].box
        return math.hypot(b.x - 1.6, b.y - 1.1)

    assert box_drift(False, False) == 0.0
    assert box_drift(True, False) > 0.002
    assert box_drift(False, True) > 0.0005


# ------------------------------------------------------------ determinism, camera


def trajectory(seed: int, config: Config = CFG) -> list[tuple[float, ...]]:
    w = world(config, seed)
    w.reset(paper(), seed=seed)
    out = []
    for k in range(80):
        w.act([MotionCommand(0.2, 0.3 * math.sin(k / 7)), MotionCommand(0.12, -0.2)])
        w.advance(0.1)
        t, o = w.truth(), w.observe()
        out.append(
            (t.box.x, t.box.y, t.box.heading, *t.fish[0].pose.xy, *t.fish[1].pose.xy)
            + tuple(x.pose.x if x is not None else math.nan for x in (o.box, *o.fish))
        )
    return out


def test_same_seed_same_trajectory_different_seed_different() -> None:
    a, b, c = trajectory(7), trajectory(7), trajectory(8)
    assert a == b
    assert a != c
    # the quiet world is deterministic whatever the seed
    assert trajectory(7, QUIET) == trajectory(8, QUIET)


def test_reset_without_seed_continues_the_generator() -> None:
    w = world(CFG, seed=3)
    first = w.reset(paper()).box
    second = w.reset(paper()).box
    again = SimWorld(CFG, seed=3).reset(paper()).box
    assert first == again
    assert first != second


def test_world_contract_types_and_clock() -> None:
    w = SimWorld(CFG, seed=0)
    assert isinstance(w, World)
    with pytest.raises(RuntimeError):
        w.observe()
    obs = w.reset(paper(), seed=0)
    assert isinstance(obs, Observation)
    assert isinstance(obs.box, Tracked) and len(obs.fish) == 2
    assert all(isinstance(f, Tracked) for f in obs.fish)
    assert obs.goal == paper().goal and obs.frame == 0 and obs.time_s == 0.0
    assert w.time_s == 0.0
    w.advance(0.0)
    assert w.time_s == 0.0
    for _ in range(10):
        w.act([MotionCommand(0.1, 0.0), MotionCommand(0.1, 0.1)])
        w.advance(0.1)
    assert w.time_s == pytest.approx(1.0, abs=1e-12)
    obs = w.observe()
    # 25 Hz camera, one frame of latency: at t = 1.0 s the newest frame is #25 (1.00 s)
    # and the controller sees #24, captured at 0.96 s
    assert (obs.frame, obs.time_s) == (24, pytest.approx(0.96))
    with pytest.raises(ValueError):
        w.act([STOP])
    with pytest.raises(ValueError):
        w.advance(-1.0)
    w.set_goal((1.0, 1.0))
    assert w.observe().goal == (1.0, 1.0)
    w.stop_all("test")
    assert w.gears == (STOP_GEARS, STOP_GEARS) and w.stop_reason == "test"
    w.close()


def test_camera_noise_and_latency_have_the_configured_size() -> None:
    w = world(CFG.replace(sim=dataclasses.replace(CFG.sim, drop_probability=0.0)), seed=5)
    w.reset(open_water(Pose(1.0, 1.0, 0.3)))
    errs, herrs = [], []
    for _ in range(200):
        before = w.truth()  # what the camera captured one frame ago: all at rest
        w.advance(0.04)
        o = w.observe()
        assert o.box is not None
        errs.append(o.box.pose.x - before.box.x)
        herrs.append(wrap_angle(o.box.pose.heading - before.box.heading))
    assert np.std(errs) == pytest.approx(CFG.sim.position_noise_m, rel=0.25)
    assert math.degrees(float(np.std(herrs))) == pytest.approx(CFG.sim.heading_noise_deg, rel=0.25)


def test_dropped_detections_keep_the_last_pose_with_zero_confidence() -> None:
    cfg = CFG.replace(sim=dataclasses.replace(QUIET.sim, drop_probability=0.5))
    w = world(cfg, seed=2)
    w.reset(open_water(Pose(1.0, 1.0, 0.0)))
    w.act([MotionCommand(0.2, 0.0), STOP])
    lost = seen = 0
    last_seen_x = None
    for _ in range(100):
        w.advance(0.04)
        f = w.observe().fish[0]
        if f is None:
            continue
        if f.lost:
            lost += 1
            assert f.confidence == 0.0
            assert last_seen_x is not None and f.pose.x == last_seen_x
        else:
            seen += 1
            last_seen_x = f.pose.x
    assert lost > 20 and seen > 20
    never = CFG.replace(sim=dataclasses.replace(QUIET.sim, drop_probability=0.999))
    obs = SimWorld(never, seed=1).reset(paper())
    assert obs.box is None and obs.fish == (None, None)


def test_velocity_estimate_follows_the_fish() -> None:
    w = world(QUIET)
    w.reset(open_water(Pose(0.5, 1.0, 0.0)))
    run(w, [MotionCommand(V_MAX, 0.0), STOP], 3.0)
    f = w.observe().fish[0]
    assert f is not None
    assert f.velocity[0] == pytest.approx(V_MAX, rel=0.03)
    assert abs(f.velocity[1]) < 0.005


def test_set_pose_moves_objects_and_the_camera_sees_it_at_once() -> None:
    w = world(QUIET)
    w.reset(paper())
    w.set_pose("box", Pose(1.5, 1.2, 0.5))
    w.set_pose(1, Pose(2.5, 0.4, -1.0))
    t = w.truth()
    assert t.box == Pose(1.5, 1.2, 0.5)
    assert t.fish[1].pose.x == pytest.approx(2.5) and t.fish[1].pose.heading == pytest.approx(-1.0)
    o = w.observe()
    assert o.box is not None and o.box.pose.xy == pytest.approx((1.5, 1.2))
    assert o.fish[1] is not None and o.fish[1].velocity == (0.0, 0.0)
    with pytest.raises(ValueError):
        w.set_pose(2, Pose(0, 0, 0))


def test_walls_stop_and_count() -> None:
    w = world(QUIET)
    w.reset(open_water(Pose(2.6, 1.0, 0.0)))
    trail = run(w, [MotionCommand(V_MAX, 0.0), STOP], 4.0)
    assert w.wall_contacts >= 1 and w.violations["wall_contacts"] == w.wall_contacts
    assert trail[-1].fish[0].pose.x <= CFG.tank.length_m + 1e-3


def test_commands_beyond_the_fish_are_counted() -> None:
    w = world(QUIET)
    w.reset(paper())
    w.act([MotionCommand(1.0, 0.0), MotionCommand(0.1, 5.0)])
    assert w.violations["saturated_commands"] == 2


@pytest.mark.parametrize("turn", [0.53, -0.53])
def test_a_fish_nosed_into_a_wall_turns_off_it_only_when_told(turn: float) -> None:
    start = Pose(0.01, 1.1, math.pi)  # head against the left wall
    w = world()
    w.reset(open_water(start))
    trail = run(w, [MotionCommand(0.17, turn), STOP], 5.0)
    f = trail[-1].fish[0]
    # it pivots on its head, then swims along the wall: from heading 180 deg a left
    # (CCW) turn points it down the wall (-y), a right turn up it
    assert f.speed > 0.1
    assert (f.pose.y - 1.1) * turn < -0.1
    assert abs(abs(f.pose.heading) - math.pi / 2) < 0.3
    w.reset(open_water(start))
    pinned = run(w, [MotionCommand(0.17, 0.0), STOP], 5.0)[-1].fish[0]
    assert pinned.speed < 0.01 and pinned.pose.distance_to(*start.xy) < 0.02


def test_drawing_normals_in_runs_gives_the_numbers_one_at_a_time_would() -> None:
    """The camera and the disturbance draw their normals a few at a time; across a
    chunk refill the sequence must be the one single draws give (same seed, same run)."""
    from hw.sim.world import _Randoms

    one = _Randoms(np.random.default_rng(7))
    runs = _Randoms(np.random.default_rng(7))
    singles = [one.normal() for _ in range(3 * 700)]
    drawn: list[float] = []
    for _ in range(700):
        drawn += runs.normals(3)
    assert drawn == singles


def test_a_fish_placed_swimming_swims_on_and_gears_set_directly_hold() -> None:
    """set_pose(speed=, turn_rate=) starts a fish mid-run (an open-loop replay), and
    set_gears puts it on logged gears as they are."""
    w = world()
    w.reset(open_water(Pose(0.6, 0.9, 0.0)))
    g = Gears(10, 7)
    v10 = CFG.fish.speed_table_mm_s[10] / 1000.0
    w.set_gears(0, g)
    w.set_pose(0, Pose(0.6, 0.9, 0.0), speed=v10)
    assert w.gears[0] == g
    w.advance(0.2)
    t = w.truth()
    # at speed at once: 0.2 s of it, no spin-up from rest
    assert t.fish[0].speed == pytest.approx(v10, rel=0.03)
    assert t.fish[0].pose.x - 0.6 == pytest.approx(0.2 * v10, rel=0.05)
    with pytest.raises(ValueError, match="gears out of range"):
        w.set_gears(0, Gears(16, 7))
    with pytest.raises(ValueError, match="no fish 2"):
        w.set_gears(2, g)
    with pytest.raises(ValueError, match="only a fish"):
        w.set_pose("box", Pose(2.0, 1.0, 0.0), speed=0.1)
