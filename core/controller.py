"""The controller: one observation in, one decision out.

Per tick: task regions from the box; W for every (fish, role) with its CCA plan (eq.
3); the role assignment that minimises eq. (3), kept while a fish is engaged at its
point (``cca.keep_engaged_roles``); each fish's situation (the decision tree); the fuzzy
synchronisation of the approach speeds and, when both fish push, the fuzzy pushing
controller; each situation's behaviour turned into a motion command.

Between ticks the controller keeps only what the method needs: the roles, the path
each fish is following, which face of the box is pushed, and whether the goal was
reached. It has no clock: time comes with the observation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from core import behaviours
from core.config import Config, ControlConfig
from core.decision import (
    AttackSide,
    Decision,
    FishDecision,
    FuzzyTrace,
    Role,
    Situation,
    unplanned,
)
from core.fuzzy import FuzzyController, push_controller, sync_controller
from core.geometry import Path, Pose, comfortable_circles, paths_cross, wrap_angle
from core.paths import (
    Obstacles,
    Plan,
    is_free,
    obstacles_for,
    plan_path,
    shortest_length,
    via_poses,
)
from core.regions import TaskRegions, in_region, task_regions
from core.roles import Assignment, both_assignments, eq3
from core.situations import Classification, classify_in_region, in_fad
from core.world import STOP, MotionCommand, Observation, Tracked

__all__ = ["Controller", "goal_bearing", "box_theta", "swimming_speed"]


def goal_bearing(box: Pose, goal: tuple[float, float]) -> float:
    """Bearing from the box centre to the goal [rad]."""
    return math.atan2(goal[1] - box.y, goal[0] - box.x)


def box_theta(box: Pose, goal: tuple[float, float]) -> float:
    """theta of Section III-D-2: box heading minus goal bearing, wrapped [rad]."""
    return wrap_angle(box.heading - goal_bearing(box, goal))


def swimming_speed(seen: Tracked) -> float:
    """How fast a fish is seen to swim along its heading [m/s]: the tracker's velocity
    projected on the heading, 0 when it drifts sideways or backwards."""
    vx, vy = seen.velocity
    h = seen.pose.heading
    return max(0.0, vx * math.cos(h) + vy * math.sin(h))


def _ray_to_walls(x: float, y: float, heading: float, length: float, width: float) -> float:
    """Distance [m] from a point inside the tank along ``heading`` to the tank wall."""
    dx, dy = math.cos(heading), math.sin(heading)
    t = math.inf
    if dx > 1e-12:
        t = min(t, (length - x) / dx)
    elif dx < -1e-12:
        t = min(t, -x / dx)
    if dy > 1e-12:
        t = min(t, (width - y) / dy)
    elif dy < -1e-12:
        t = min(t, -y / dy)
    return max(t, 0.0)


_INTO_WALL = math.cos(math.radians(45.0))
"""A push points *into* a wall when it is nearer the wall's normal than along the wall
(within 45 deg of the normal): geometry, not a tuning constant."""


@dataclass(frozen=True, slots=True)
class _State:
    assignment: Assignment | None = None
    goal_reached: bool = False
    goal: tuple[float, float] | None = None
    role_changes: int = 0
    tracks: tuple[_Track | None, _Track | None] = (None, None)
    """The path each fish is following, kept between ticks."""
    face: int = 0
    """The face pushed, in quarter turns counter-clockwise from the rear face
    (``cca.push_faces``): the pushing heading is the observed heading + face * 90 deg."""
    held: tuple[Role | None, Role | None] = (None, None)
    """The role each fish was engaged at (SYN/NSYN) last tick, on ``face``."""
    progress: _Progress | None = None
    """The no-progress monitor (``control.stuck_s``)."""


@dataclass(frozen=True, slots=True)
class _Progress:
    """The no-progress monitor's memory: the best WL + WR since the last progress and
    when it was reached, and while the pair goes one at a time, which fish waits and
    since when."""

    best: float
    since: float
    waiting: int | None = None
    waiting_since: float = 0.0


@dataclass(frozen=True, slots=True)
class _Track:
    """A planned path a fish is following, and how far along it is."""

    role: Role
    path: Path
    s: float
    """Arc length reached [m]."""
    target: Pose
    """The attacking point the path was planned to."""
    free: bool
    """Whether it was a feasible (free) path when planned."""


class Controller:
    """The CCA + fuzzy controller for two fish.

    Args:
        config: the configuration (validated).
    """

    def __init__(self, config: Config) -> None:
        self.config = config
        # the box seen from a long side: the same rectangle with its axes swapped, so
        # every region and obstacle test works unchanged for any face
        b = config.box
        side_box = dataclasses.replace(b, length_m=b.width_m, width_m=b.length_m)
        side_cca = dataclasses.replace(
            config.cca,
            attack_region_factor=config.cca.attack_region_factor * b.length_m / b.width_m,
        )
        self._face_configs = (config, dataclasses.replace(config, box=side_box, cca=side_cca))
        self._faces = {1: (0,), 2: (0, 2), 4: (0, 1, 2, 3)}[config.cca.push_faces]
        self._sync: FuzzyController = sync_controller(config)
        self._push: FuzzyController = push_controller(config)
        self._state = _State()

    # --- tuning at run time (the fuzzy workbench) -------------------------------
    @property
    def sync(self) -> FuzzyController:
        return self._sync

    @property
    def push(self) -> FuzzyController:
        return self._push

    def set_fuzzy(
        self, sync: FuzzyController | None = None, push: FuzzyController | None = None
    ) -> None:
        """Replace either fuzzy controller; takes effect at the next step."""
        if sync is not None:
            self._sync = sync
        if push is not None:
            self._push = push

    def set_control(self, control: ControlConfig) -> None:
        """Replace the control gains (``[control]``, validated); from the next step."""
        control.validate("control")
        self.config = dataclasses.replace(self.config, control=control)
        front, side = self._face_configs
        self._face_configs = (
            dataclasses.replace(front, control=control),
            dataclasses.replace(side, control=control),
        )

    def reset(self) -> None:
        """Forget roles and the goal-reached latch (a new trial)."""
        self._state = _State()

    @property
    def role_changes(self) -> int:
        return self._state.role_changes

    @property
    def assignment(self) -> Assignment | None:
        return self._state.assignment

    # --- the step ------------------------------------------------------------------
    def preview(self, obs: Observation) -> Decision:
        """What :meth:`step` would decide from ``obs``, with the controller left as it
        was (the console shows the plan while the fish are stopped)."""
        st = self._state
        try:
            return self.step(obs)
        finally:
            self._state = st

    def step(self, obs: Observation) -> Decision:
        """Decide one tick from one observation."""
        st = self._state
        goal = obs.goal
        if st.goal is None or math.hypot(goal[0] - st.goal[0], goal[1] - st.goal[1]) > 1e-3:
            st = dataclasses.replace(st, goal_reached=False, goal=goal)

        if obs.box is None or len(obs.fish) != 2 or any(f is None for f in obs.fish):
            self._state = st
            return self._stopped(obs, "waiting for the camera to see the box and both fish")
        f0, f1 = obs.fish[0], obs.fish[1]
        assert f0 is not None and f1 is not None
        fish = (f0.pose, f1.pose)
        # the speed each fish is seen to swim, when it turns for it
        swimming = (
            (swimming_speed(f0), swimming_speed(f1))
            if self.config.control.turn_for_seen_speed
            else (0.0, 0.0)
        )
        face, regions = self._choose_face(obs.box.pose, fish, goal, st.face)
        if face != st.face:
            # another face: new attacking points, so the old paths no longer apply
            st = dataclasses.replace(st, face=face, tracks=(None, None), held=(None, None))
        cfg = self._face_configs[face % 2]
        box = regions.box
        theta = box_theta(box, goal)
        reached = st.goal_reached or (
            math.hypot(box.x - goal[0], box.y - goal[1]) <= cfg.cca.goal_radius_m
        )

        rc = cfg.comfortable_radius
        # built on first use: a tick where both fish push plans nothing
        obstacles_of: list[Obstacles | None] = [None, None]

        def obstacles(i: int) -> Obstacles:
            o = obstacles_of[i]
            if o is None:
                o = obstacles_of[i] = obstacles_for(fish[i], (fish[1 - i],), box, cfg)
            return o

        plans: dict[tuple[int, Role], Plan] = {}
        vias: list[tuple[Pose, ...]] = []  # built on the first plan that needs them

        def plan(i: int, role: Role) -> Plan:
            key = (i, role)
            if key not in plans:
                if not vias:
                    vias.append(via_poses(box, cfg) if cfg.cca.via_paths else ())
                plans[key] = plan_path(
                    fish[i],
                    regions.side(role),
                    obstacles(i),
                    rc,
                    vias[0],
                    prefer_clear=cfg.cca.prefer_clear_path,
                    slack=cfg.cca.arrival_slack,
                    slack_price=cfg.cca.C,
                )
            return plans[key]

        hold = cfg.cca.hold_region_factor

        def region_side(i: int, role: Role) -> AttackSide:
            """The attacking side as criterion 1 sees it for fish ``i``: its region
            grown by ``cca.hold_region_factor`` when the fish was engaged there."""
            side = regions.side(role)
            if hold > 1.0 and st.held[i] is role:
                return dataclasses.replace(side, region_radius=side.region_radius * hold)
            return side

        # criteria 1+2 for every (fish, point): used by eq. (3), roles and the tree; a
        # fish engaged at its point keeps FAD to ``cca.hold_angle_deg``: the box turning
        # under a pusher turns it off the box heading, and the paper's 45 deg ended the push
        held_angle = math.radians(max(cfg.cca.hold_angle_deg, cfg.cca.feasible_angle_deg))
        fadm: dict[tuple[int, Role], bool] = {
            (i, r): in_fad(
                fish[i], region_side(i, r), box, cfg, held_angle if st.held[i] is r else None
            )
            for i in (0, 1)
            for r in (Role.LEFT, Role.RIGHT)
        }
        approach: dict[tuple[int, Role], tuple[Classification, _Track | None]] = {}

        def niar(i: int, role: Role) -> tuple[Classification, _Track | None]:
            """Criterion 4 and the path fish ``i`` takes to ``role``'s point."""
            key = (i, role)
            if key not in approach:
                side = regions.side(role)
                prev = st.tracks[i]
                approach[key] = self._follow(
                    fish[i], side, lambda: plan(i, role), prev, obstacles(i)
                )
            return approach[key]

        # W of eq. (3) for a (fish, point): the rest of the path being followed (or the
        # fresh plan) + C when it is obstructed; straight distance once in FAD
        costs: dict[tuple[int, Role], float] = {}

        def cost(i: int, role: Role) -> float:
            key = (i, role)
            if key not in costs:
                side = regions.side(role)
                if fadm[key]:
                    costs[key] = fish[i].distance_to(side.point.x, side.point.y)
                elif in_region(fish[i], region_side(i, role), cfg):
                    pl = plan(i, role)
                    costs[key] = pl.length + (cfg.cca.C if pl.obstructed else 0.0)
                else:
                    c, _ = niar(i, role)
                    assert c.path is not None
                    obstructed = c.situation is Situation.NFP
                    costs[key] = c.path.length + (cfg.cca.C if obstructed else 0.0)
            return costs[key]

        k = cfg.cca.k
        cross_penalty = cfg.cca.C if cfg.cca.count_crossing else 0.0

        def approach_path(i: int, role: Role) -> Path | None:
            """The path fish ``i`` would swim to ``role``'s point (None once it is in the
            attacking region: it only closes in)."""
            if in_region(fish[i], region_side(i, role), cfg):
                return None
            return niar(i, role)[0].path

        def crossing(a: Assignment) -> float:
            """The crossing penalty of ``a``: its two approach paths cross."""
            if cross_penalty <= 0.0:
                return 0.0
            pl, pr = approach_path(a.left, Role.LEFT), approach_path(a.right, Role.RIGHT)
            if pl is None or pr is None or not paths_cross(pl, pr):
                return 0.0
            return cross_penalty

        current = st.assignment
        role_changes = st.role_changes
        if current is None:
            for i in (0, 1):
                for role in (Role.LEFT, Role.RIGHT):
                    cost(i, role)
            a, b = both_assignments(costs, k)
            chosen = a if a.cost + crossing(a) <= b.cost + crossing(b) else b
        else:
            wl = cost(current.left, Role.LEFT)
            wr = cost(current.right, Role.RIGHT)
            now = Assignment(current.left, current.right, wl, wr, eq3(wl, wr, k))
            # a fish at its point with a feasible direction is engaged: swapping would
            # send it away from where it is needed (eq. 3's |WL - WR| would otherwise
            # favour two long approaches over one short and one long)
            pushing = (
                cfg.cca.keep_engaged_roles
                and (
                    self._engaged(fish[now.left], regions.left, box, cfg)
                    or self._engaged(fish[now.right], regions.right, box, cfg)
                )
            ) or (st.progress is not None and st.progress.waiting is not None)
            chosen = now
            if not pushing:
                # plan the swap only if its estimate from the shortest words (numbers
                # only: a planned path is never shorter than its shortest word, and C
                # only adds) could be cheaper
                slack, price = cfg.cca.arrival_slack, cfg.cca.C
                swl_est = shortest_length(fish[now.right], regions.left, rc, slack, price)
                swr_est = shortest_length(fish[now.left], regions.right, rc, slack, price)
                bound = eq3(swl_est, swr_est, k)
                now_cost = now.cost
                if bound < now_cost + cross_penalty:
                    now_cost += crossing(now)
                if bound < now_cost:
                    swl = cost(now.right, Role.LEFT)
                    swr = cost(now.left, Role.RIGHT)
                    swapped = Assignment(now.right, now.left, swl, swr, eq3(swl, swr, k))
                    if swapped.cost + crossing(swapped) < now_cost:
                        chosen = swapped
                        role_changes += 1
        roles = (chosen.role_of(0), chosen.role_of(1))

        fad = (fadm[(0, roles[0])], fadm[(1, roles[1])])
        cls: list[Classification] = []
        tracks: list[_Track | None] = [None, None]
        for i in (0, 1):
            if in_region(fish[i], region_side(i, roles[i]), cfg):
                # criteria 2-3 (no planner in the attacking region); in the region, FAD
                # (criteria 1+2, known for every fish and point) is criterion 2 alone
                c = classify_in_region(fad[i], fad[1 - i])
            else:
                c, tracks[i] = niar(i, roles[i])  # criterion 4, with the kept path
            cls.append(c)

        progress = self._monitor(st.progress, chosen, cls, obs.time_s)
        traces: list[FuzzyTrace] = []
        sync = self._sync.evaluate_trace(WL=chosen.WL, WR=chosen.WR)
        traces.append(sync)
        push_out: dict[str, float] | None = None
        if all(c.situation is Situation.SYN for c in cls):
            push_trace = self._push.evaluate_trace(theta=theta)
            traces.append(push_trace)
            push_out = push_trace.outputs

        decisions: list[FishDecision] = []
        for i in (0, 1):
            role = roles[i]
            side = regions.side(role)
            c = cls[i]
            out_key = "VL" if role is Role.LEFT else "VR"
            cmd: MotionCommand
            if c.situation is Situation.SYN:
                v = (push_out or sync.outputs)[out_key]
                cmd = behaviours.push(fish[i], side, box, v, cfg, swimming[i], theta)
                what = f"push at {v * 1000:.0f} mm/s"
            elif c.situation is Situation.NSYN:
                cmd = behaviours.wait(fish[i], side, box, cfg, swimming[i])
                what = "wait for the other fish"
            elif c.situation is Situation.NFAD:
                cmd = behaviours.leave_region(fish[i], side, box, cfg)
                what = "leave the attacking region"
            elif progress is not None and progress.waiting == i:
                cmd = STOP
                what = "give way: the other fish goes to its point first"
            else:
                assert c.path is not None  # NIAR always has a semi-feasible path
                v = max(sync.outputs[out_key], cfg.control.approach_speed_min_m_s)
                cmd = behaviours.follow_path(fish[i], c.path, v, cfg, swimming[i])
                what = f"follow {c.path.kind} path ({c.path.length:.2f} m)"
                if c.situation is Situation.NFP:
                    ahead = c.path.point_at(min(cfg.control.lookahead_m * 2, c.path.length))
                    if (
                        cfg.control.make_room
                        and c.plan is not None
                        and c.plan.clear is None
                        and self._cornered(fish[i])
                    ):
                        # every path meets a wall and the fish is at one: it cannot
                        # swim its circles here, so head for open water behind the
                        # attacking point and let avoidance keep it off things
                        ahead = self._staging_point(side)
                        cmd = behaviours.head_to(fish[i], ahead, v, cfg)
                        what = "make room: head behind the box"
                    cmd = behaviours.avoid(fish[i], cmd, obstacles(i), cfg, toward=ahead)
                    what += " avoiding obstacles"
            decisions.append(
                FishDecision(
                    index=i,
                    role=role,
                    situation=c.situation,
                    path=c.path,
                    comfortable=comfortable_circles(fish[i], rc),
                    cost=costs[(i, role)],
                    command=cmd,
                    behaviour=what,
                )
            )
        note = ""
        if reached:
            # Goal reached: every fish stops; the geometry is still shown.
            decisions = [
                dataclasses.replace(d, path=None, command=STOP, behaviour="stop: goal reached")
                for d in decisions
            ]
            note = "goal reached"
        held = tuple(
            d.role if d.situation in (Situation.SYN, Situation.NSYN) else None for d in decisions
        )
        self._state = _State(
            chosen,
            reached,
            goal,
            role_changes,
            (tracks[0], tracks[1]),
            st.face,
            (held[0], held[1]),
            progress,
        )
        return Decision(
            time_s=obs.time_s,
            goal=goal,
            box=box,
            sides=(regions.left, regions.right),
            fish=tuple(decisions),
            WL=chosen.WL,
            WR=chosen.WR,
            assignment_cost=chosen.cost,
            theta=theta,
            fuzzy=tuple(traces),
            goal_reached=reached,
            note=note,
            face=face,
        )

    def _choose_face(
        self, seen: Pose, fish: tuple[Pose, Pose], goal: tuple[float, float], face: int
    ) -> tuple[int, TaskRegions]:
        """Which face of the box to push (see ``CCAConfig.push_faces``), and the task
        regions of the box pushed from that face.

        Another face is taken when its score (:meth:`_face_score`) beats the current
        one's by ``cca.face_switch_margin_deg`` — by twice that while a fish is engaged
        (in FAD at a point of the current face, or within ``cca.role_lock_m`` of one),
        unless the box is at a wall ahead.
        """
        faces = self._faces
        if face not in faces:
            face = 0

        def regions_of(f: int) -> TaskRegions:
            pose = Pose(seen.x, seen.y, wrap_angle(seen.heading + f * math.pi / 2.0))
            return task_regions(pose, self._face_configs[f % 2])

        current = regions_of(face)
        if len(faces) == 1:
            return face, current
        cfg = self._face_configs[face % 2]
        margin = math.radians(self.config.cca.face_switch_margin_deg)
        engaged = any(
            self._engaged(f, side, current.box, cfg)
            for f in fish
            for side in (current.left, current.right)
        )
        blocked = self._blocked(current.box, cfg)
        if engaged and blocked:
            engaged = False  # the box is at a wall: pushing on gets nowhere
        # an engaged fish is not sent to another face unless the box has turned so far
        # off the goal that the other face is better by twice the margin
        best, best_regions = face, current
        best_score = (
            self._face_score(current, face, goal, True, blocked)
            - (2.0 if engaged else 1.0) * margin
        )
        bearing = goal_bearing(seen, goal)
        for f in faces:
            if f == face:
                continue
            # |theta| is a lower bound of the score (the penalties only add): build the
            # face's regions only when it could win
            heading = seen.heading + f * math.pi / 2.0
            if abs(wrap_angle(heading - bearing)) >= best_score:
                continue
            r = regions_of(f)
            score = self._face_score(r, f, goal, False)
            if score < best_score:
                best, best_regions, best_score = f, r, score
        return best, best_regions

    def _monitor(
        self,
        prev: _Progress | None,
        chosen: Assignment,
        cls: list[Classification],
        t: float,
    ) -> _Progress | None:
        """The no-progress monitor (``control.stuck_s``; None while it is 0): progress
        is a fish at its point (SYN/NSYN) or WL + WR a tenth below its best; without
        progress for ``stuck_s`` the fish with the larger cost waits, until the other
        is at its point or for ``stuck_s`` more."""
        stuck_s = self.config.control.stuck_s
        if stuck_s <= 0.0:
            return None
        total = chosen.WL + chosen.WR
        engaged = any(c.situation in (Situation.SYN, Situation.NSYN) for c in cls)
        if prev is None or engaged or total < 0.9 * prev.best:
            return _Progress(total, t)
        if prev.waiting is not None:
            if t - prev.waiting_since >= stuck_s:
                return _Progress(total, t)  # it did not help: start over
            return prev
        if t - prev.since >= stuck_s:
            # the fish with the larger cost gives way
            waiting = chosen.right if chosen.WR > chosen.WL else chosen.left
            return _Progress(prev.best, prev.since, waiting, t)
        return prev

    @staticmethod
    def _engaged(fish: Pose, side: AttackSide, box: Pose, cfg: Config) -> bool:
        """A fish in FAD at ``side``'s point, or within ``cca.role_lock_m`` of it: its
        role and the face it is arriving at are kept."""
        p = side.point
        return fish.distance_to(p.x, p.y) < cfg.cca.role_lock_m or in_fad(fish, side, box, cfg)

    def _cornered(self, fish: Pose) -> bool:
        """Whether a comfortable circle of the fish would cross a wall (margin included)."""
        cfg = self.config
        reach = cfg.comfortable_radius + cfg.tank.wall_margin_m
        t = cfg.tank
        return min(fish.x, fish.y, t.length_m - fish.x, t.width_m - fish.y) < reach

    def _staging_point(self, side: AttackSide) -> tuple[float, float]:
        """A point two comfortable radii behind an attacking point, kept inside the
        tank by two comfortable radii where it fits [m]."""
        cfg = self.config
        d = 2.0 * cfg.comfortable_radius
        x, y = side.point.to_world(-d, 0.0)
        m = min(d, cfg.tank.length_m / 2.0, cfg.tank.width_m / 2.0)
        return (min(max(x, m), cfg.tank.length_m - m), min(max(y, m), cfg.tank.width_m - m))

    @staticmethod
    def _blocked(box: Pose, cfg: Config, factor: float = 1.0) -> bool:
        """Whether pushing along ``box.heading`` would drive the box into a wall: a front
        corner is within ``factor`` times ``cca.wall_block_m`` of a wall and the push
        points into that wall (:data:`_INTO_WALL`). A push more nearly along the wall
        slides the box along it, so it is not blocked: a corner-distance test along the
        push alone flipped with a few degrees of heading noise for a box lying against a
        wall, and the face flipped with it."""
        hl, hw = cfg.box.length_m / 2.0, cfg.box.width_m / 2.0
        t = cfg.tank
        gap = factor * cfg.cca.wall_block_m
        c, s = math.cos(box.heading), math.sin(box.heading)
        into = _INTO_WALL
        for v in (hw, -hw):
            x, y = box.to_world(hl, v)
            if (c > into and t.length_m - x < gap) or (-c > into and x < gap):
                return True
            if (s > into and t.width_m - y < gap) or (-s > into and y < gap):
                return True
        return False

    def _face_score(
        self,
        regions: TaskRegions,
        face: int,
        goal: tuple[float, float],
        current: bool,
        blocked: bool | None = None,
    ) -> float:
        """How good pushing along ``regions.box.heading`` is [rad]: |theta|, plus pi/2
        when there is no room behind the pushed face for a fish to turn onto its
        attacking point (two comfortable radii to the wall), plus pi when the push
        would drive the box into a wall. The tests are looser for the ``current`` face,
        so a box jittering at a threshold does not flip the face back and forth.
        ``blocked`` is that wall test when the caller has already made it."""
        cfg = self._face_configs[face % 2]
        box = regions.box
        rx, ry = box.to_world(-cfg.box.length_m / 2.0, 0.0)
        room = _ray_to_walls(rx, ry, box.heading + math.pi, cfg.tank.length_m, cfg.tank.width_m)
        needed = 2.0 * cfg.comfortable_radius * (0.9 if current else 1.0)
        score = abs(box_theta(box, goal))
        if room < needed:
            score += math.pi / 2.0
        if blocked is None:
            blocked = self._blocked(box, cfg, 1.0 if current else 2.0)
        if blocked:
            score += math.pi
        # a fish arrives along one of a point's forbidden circles: an end where some
        # point has neither circle inside the tank cannot be reached
        t, m = cfg.tank, (0.0 if current else cfg.tank.wall_margin_m)
        for side in (regions.left, regions.right):
            if not any(
                m <= c.cx - c.radius
                and c.cx + c.radius <= t.length_m - m
                and m <= c.cy - c.radius
                and c.cy + c.radius <= t.width_m - m
                for c in side.forbidden
            ):
                score += math.pi / 2.0
        return score

    def _follow(
        self,
        fish: Pose,
        side: AttackSide,
        plan: Callable[[], Plan],
        track: _Track | None,
        obs: Obstacles,
    ) -> tuple[Classification, _Track]:
        """Criterion 4 and B_FP/B_NFP's path, with the path kept between ticks.

        With ``control.keep_paths`` the fish keeps the path it follows while it stays
        near it (``control.replan_*``) and (for a feasible path) the rest of it is still
        free; otherwise it takes this tick's plan (shortest feasible, else shortest
        semi-feasible). With ``control.keep_factor`` it also keeps the rest, while no
        fresh plan costs less than the rest + C, when it has strayed up to that factor
        times the tolerances or when the rest (clear of walls and box) now meets the
        other fish. The
        situation is FP whenever a feasible path exists: the kept one or a fresh one.
        """
        cc = self.config.control
        c_obj = self.config.cca.C
        # without path keeping (the paper) the fish takes this tick's plan every tick
        near = self._near_track(fish, side, track) if cc.keep_paths else None
        if near is not None and track is not None:
            s_new, strict = near
            rest = track.path.remaining(s_new)
            if strict and track.free and is_free(rest, obs):
                c = Classification(Situation.FP, rest, None, False, False)
                return c, _Track(side.role, track.path, s_new, track.target, True)
            fresh = plan()
            # eq. (3)'s cost of the fresh plan against the rest, obstructed (+ C)
            best = fresh.path
            obstructed = fresh.feasible is None
            cost = math.inf if best is None else best.length + (c_obj if obstructed else 0.0)
            dearer = cc.keep_factor > 0.0 and cost > rest.length + c_obj
            if strict or dearer:
                if track.free and is_free(rest, obs):
                    c = Classification(Situation.FP, rest, fresh, False, False)
                    return c, _Track(side.role, track.path, s_new, track.target, True)
                if (not track.free and obstructed) or (
                    dearer and is_free(rest, obs, other_fish=False)
                ):
                    c = Classification(Situation.NFP, rest, fresh, False, False)
                    return c, _Track(side.role, track.path, s_new, track.target, False)
        else:
            fresh = plan()
        if fresh.feasible is not None:
            c = Classification(Situation.FP, fresh.feasible, fresh, False, False)
            return c, _Track(side.role, fresh.feasible, 0.0, side.point, True)
        path = fresh.path
        assert path is not None  # two semi-feasible paths always exist
        c = Classification(Situation.NFP, path, fresh, False, False)
        return c, _Track(side.role, path, 0.0, side.point, False)

    def _near_track(
        self, fish: Pose, side: AttackSide, track: _Track | None
    ) -> tuple[float, bool] | None:
        """Where the fish is along the path it follows (arc length), and whether it is
        within the replan tolerances (``strict``) or only within ``keep_factor`` times
        them; None when it is farther off, at the path's end, or the path was planned
        to another role's point."""
        if track is None or track.role is not side.role:
            return None
        cc = self.config.control
        f = max(cc.keep_factor, 1.0)
        moved = side.point.distance_to(track.target.x, track.target.y)
        turned = abs(wrap_angle(side.point.heading - track.target.heading))
        max_turn = math.radians(cc.replan_turn_deg)
        if moved > f * cc.replan_target_m or turned > f * max_turn:
            return None
        s_new, dist = track.path.project(fish.x, fish.y, track.s - 0.02, track.s + 0.5)
        if s_new >= track.path.length - 1e-3:
            return None
        herr = abs(wrap_angle(fish.heading - track.path.pose_at(s_new).heading))
        limit = math.radians(cc.replan_heading_deg)
        if dist > f * cc.replan_distance_m or herr > f * limit:
            return None
        strict = (
            moved <= cc.replan_target_m
            and turned <= max_turn
            and dist <= cc.replan_distance_m
            and herr <= limit
        )
        return s_new, strict

    def _stopped(self, obs: Observation, note: str) -> Decision:
        """Every fish stopped: the box or a fish is not seen, so nothing can be planned."""
        a = self._state.assignment
        n = len(obs.fish)
        roles = [
            a.role_of(i) if a is not None else (Role.LEFT if i == 0 else Role.RIGHT)
            for i in range(n)
        ]
        return unplanned(
            obs,
            self.config.comfortable_radius,
            [STOP] * n,
            ["stop: " + note] * n,
            roles=roles,
            note=note,
            WL=a.WL if a else 0.0,
            WR=a.WR if a else 0.0,
            assignment_cost=a.cost if a else 0.0,
        )
