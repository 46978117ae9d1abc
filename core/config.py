"""The one configuration schema of boxfish: frozen dataclasses with the paper's defaults.

``Config.default()`` is the built-in configuration; ``core/default.toml`` is the same
values written out (a test keeps them equal). ``load_config(path)`` reads a TOML file
whose tables override the defaults key by key; unknown keys, wrong types and bad values
raise :class:`ConfigError` naming the dotted key. Every number has a declared sane range
(:data:`RANGES`), so no value that passes can make a run's work unbounded.
``save_config`` writes atomically.
The fuzzy controllers' sets and rules (``[fuzzy.sync]``, ``[fuzzy.push]``) are
:mod:`core.fuzzy_spec` data, checked by its validator; files go through
:mod:`core.tomlfile`.

Units are SI unless the name says otherwise (``*_deg``, ``*_mm_s``, ``*_px``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from core.errors import ConfigError
from core.fuzzy_spec import (
    ControllerSpec,
    RuleSpec,
    SetSpec,
    VariableSpec,
    default_push_spec,
    default_sync_spec,
    paper_push_rules,
    paper_sync_rules,
    validate_spec,
)
from core.tomlfile import in_file, read_toml, write_toml_atomic

__all__ = [
    "BoxConfig",
    "CCAConfig",
    "CameraConfig",
    "Config",
    "ControlConfig",
    "EpisodeConfig",
    "Extension",
    "METHODS",
    "NOT_IN_PAPER",
    "FISH_INDICES",
    "FISH_MODEL_KEYS",
    "FishConfig",
    "FishModels",
    "FuzzyConfig",
    "RadioConfig",
    "SimConfig",
    "TankConfig",
    "VisionConfig",
    "config_from_dict",
    "config_to_dict",
    "FUZZY_LIMIT",
    "RANGES",
    "check_ranges",
    "extension",
    "extensions",
    "finite_number",
    "load_config",
    "method_config",
    "paper_value",
    "save_config",
    "tune_range",
    "with_key",
    "with_paper_method",
    # re-exported: ConfigError from core.errors, the fuzzy specs of the schema's [fuzzy]
    # from core.fuzzy_spec, write_toml_atomic from core.tomlfile (console and its tests
    # import these names from here)
    "ConfigError",
    "ControllerSpec",
    "RuleSpec",
    "SetSpec",
    "VariableSpec",
    "paper_push_rules",
    "paper_sync_rules",
    "write_toml_atomic",
]


# ------------------------------------------------------------------ provenance


class _NotInPaper:
    """The marker of a key the paper has no value for (see :func:`paper_value`)."""

    def __repr__(self) -> str:
        return "not in the paper"


NOT_IN_PAPER: Any = _NotInPaper()
"""The paper value of a key the paper leaves open (a gain, a margin, a speed it does
not give), or of a key that only tunes another extension (its ``requires``)."""


def extension(
    default: Any,
    *,
    paper: Any,
    why: str,
    requires: str | None = None,
    tune: tuple[float, float] | None = None,
    judged: str | None = None,
) -> Any:
    """A configuration key that goes beyond Section III of the paper.

    Args:
        default: the project's value.
        paper: the value that gives the paper's own method (:meth:`Config.paper` uses
            it), or :data:`NOT_IN_PAPER` when the paper gives none.
        why: one line: why the project differs (``docs/deviations.md`` lists it).
        requires: the key whose extension this one tunes (it does nothing while that
            one is at its paper value).
        tune: the range ``boxfish tune`` may search the key in (its ``control`` space,
            :mod:`trials.space`); None = not tunable. Every value in it is valid.
        judged: the experiment record (relative to ``docs/``) where the key was judged
            with and without on seeds nobody chose on, for a key the ablation record
            predates (``docs/deviations.md`` links it).
    """
    return field(
        default=default,
        metadata={
            "paper": paper,
            "why": why,
            "requires": requires,
            "tune": tune,
            "judged": judged,
        },
    )


def tune_range(section: type, name: str) -> tuple[float, float] | None:
    """The range ``boxfish tune`` may search ``section.name`` in, or None."""
    for f in dataclasses.fields(section):
        if f.name == name:
            return f.metadata.get("tune")
    raise KeyError(name)


def paper_value(section: type, name: str) -> Any:
    """The paper value of ``section.name``: the field's ``paper``, :data:`NOT_IN_PAPER`,
    or KeyError for a key that is not an extension."""
    for f in dataclasses.fields(section):
        if f.name == name:
            return f.metadata["paper"]
    raise KeyError(name)


# ------------------------------------------------------------------- physical world


@dataclass(frozen=True)
class TankConfig:
    length_m: float = 3.2
    width_m: float = 2.2
    wall_margin_m: float = extension(
        0.06,
        paper=NOT_IN_PAPER,
        why="a path must keep a fish's body off the wall; the paper gives no clearance",
    )
    """Paths closer than this to a wall are not free [m]."""

    def validate(self, key: str) -> None:
        _positive(key, "length_m", self.length_m)
        _positive(key, "width_m", self.width_m)
        _nonneg(key, "wall_margin_m", self.wall_margin_m)


@dataclass(frozen=True)
class BoxConfig:
    length_m: float = 0.365
    width_m: float = 0.26
    mass_kg: float = 1.2
    attack_offset_m: float | None = None
    """Lateral offset of each attacking point from the centre line [m]; None = width/4."""

    @property
    def attack_offset(self) -> float:
        return self.width_m / 4.0 if self.attack_offset_m is None else self.attack_offset_m

    def validate(self, key: str) -> None:
        _positive(key, "length_m", self.length_m)
        _positive(key, "width_m", self.width_m)
        _positive(key, "mass_kg", self.mass_kg)
        if self.attack_offset_m is not None and not 0.0 <= self.attack_offset_m < self.width_m / 2:
            raise ConfigError(f"{key}.attack_offset_m", "must be in [0, width_m/2)")


# The competition-simulator tables from NOTES.md. Speed gear 15 repeats gear 14.
DEFAULT_SPEED_TABLE_MM_S: tuple[float, ...] = (
    0.0,
    9.0,
    31.6,
    60.4,
    88.3,
    110.7,
    132.8,
    152.2,
    172.9,
    204.6,
    268.5,
    289.3,
    295.7,
    294.0,
    303.7,
    303.7,
)
# Direction gear 0..14, positive = turning left (CCW) in the tank frame: gears below 7
# turn left, as the radio protocol says. Magnitudes are the NOTES.md table.
DEFAULT_TURN_TABLE_RAD_S: tuple[float, ...] = (
    0.3552,
    0.2921,
    0.2200,
    0.1731,
    0.1235,
    0.0784,
    0.0469,
    0.0,
    -0.0469,
    -0.0784,
    -0.1235,
    -0.1731,
    -0.2200,
    -0.2921,
    -0.3438,
)


FISH_MODEL_KEYS: tuple[str, ...] = (
    "speed_table_mm_s",
    "turn_table_rad_s",
    "sharp_turn_factor",
    "speed_tau_s",
    "turn_tau_s",
)
"""The keys a ``[fish.0]`` or ``[fish.1]`` table may set for that fish alone: its swimming
model, what ``boxfish fit`` identifies from recorded runs (the body and the limits the
controller plans with stay shared)."""
FISH_INDICES: tuple[int, ...] = (0, 1)
"""The fish a per-fish table may name."""


@dataclass(frozen=True)
class FishModels:
    """The per-fish tables of ``[fish]``: ``(index, ((key, value), ...))`` pairs, sorted,
    each key one of :data:`FISH_MODEL_KEYS` (read them with :meth:`Config.fish_for`)."""

    tables: tuple[tuple[int, tuple[tuple[str, Any], ...]], ...] = ()

    def get(self, index: int) -> tuple[tuple[str, Any], ...]:
        for i, items in self.tables:
            if i == index:
                return items
        return ()


@dataclass(frozen=True)
class FishConfig:
    length_m: float = 0.30
    width_m: float = 0.05
    mass_kg: float = 0.8
    min_turn_radius_m: float = 0.22
    """Smallest radius the controller may ask for [m]; comfortable radius = 1.2x this."""
    max_speed_m_s: float = 0.30
    speed_table_mm_s: tuple[float, ...] = DEFAULT_SPEED_TABLE_MM_S
    turn_table_rad_s: tuple[float, ...] = DEFAULT_TURN_TABLE_RAD_S
    sharp_turn_factor: float = 1.5
    """Turn mode 1 (sharp) multiplies the direction gear's turn rate by this."""
    speed_tau_s: float = 0.6
    """Time constant of the speed lag after a gear change [s] (sets the glide)."""
    turn_tau_s: float = 0.3
    tail_beat_hz: float = 1.5
    """Tail-beat frequency at full speed [Hz]; scales with speed."""
    per_fish: FishModels = field(default_factory=FishModels)
    """One fish's own swimming model over these values: the TOML tables ``[fish.0]`` and
    ``[fish.1]``, each setting any of :data:`FISH_MODEL_KEYS` for that fish (``boxfish fit
    --out`` writes them where the fish differ). Read a fish's model with
    :meth:`Config.fish_for`; the controller plans with the shared values."""

    def model_of(self, index: int) -> FishConfig:
        """Fish ``index``'s model: these values with its ``[fish.N]`` table over them."""
        return self._models.get(index, self)

    @functools.cached_property
    def _models(self) -> dict[int, FishConfig]:
        return {
            i: dataclasses.replace(self, **dict(items), per_fish=FishModels())
            for i, items in self.per_fish.tables
        }

    @functools.cached_property
    def max_turn_rate_rad_s(self) -> float:
        """The sharpest turn the fish can make [rad/s] (derived; cached because the
        controller asks for it dozens of times a tick)."""
        return max(abs(v) for v in self.turn_table_rad_s) * self.sharp_turn_factor

    def validate(self, key: str) -> None:
        _positive(key, "length_m", self.length_m)
        _positive(key, "width_m", self.width_m)
        _positive(key, "mass_kg", self.mass_kg)
        _positive(key, "min_turn_radius_m", self.min_turn_radius_m)
        _positive(key, "max_speed_m_s", self.max_speed_m_s)
        if len(self.speed_table_mm_s) != 16:
            raise ConfigError(f"{key}.speed_table_mm_s", "needs 16 entries (gears 0-15)")
        if len(self.turn_table_rad_s) != 15:
            raise ConfigError(f"{key}.turn_table_rad_s", "needs 15 entries (gears 0-14)")
        if self.speed_table_mm_s[0] != 0.0 or any(v < 0 for v in self.speed_table_mm_s):
            raise ConfigError(f"{key}.speed_table_mm_s", "gear 0 must be 0 and none negative")
        if self.turn_table_rad_s[7] != 0.0:
            raise ConfigError(f"{key}.turn_table_rad_s", "gear 7 (straight) must be 0")
        if any(v < 0 for v in self.turn_table_rad_s[:7]) or any(
            v > 0 for v in self.turn_table_rad_s[8:]
        ):
            raise ConfigError(
                f"{key}.turn_table_rad_s", "gears 0-6 must turn left (>=0), 8-14 right (<=0)"
            )
        if self.sharp_turn_factor < 1.0:
            raise ConfigError(f"{key}.sharp_turn_factor", "must be >= 1")
        _positive(key, "speed_tau_s", self.speed_tau_s)
        _positive(key, "turn_tau_s", self.turn_tau_s)
        _nonneg(key, "tail_beat_hz", self.tail_beat_hz)
        for i, _ in self.per_fish.tables:
            if i not in FISH_INDICES:
                raise ConfigError(f"{key}.{i}", "there are two fish, 0 and 1")
            model = self.model_of(i)
            model.validate(f"{key}.{i}")
            check_ranges(model, f"{key}.{i}")


# ------------------------------------------------------------------------- method


@dataclass(frozen=True)
class CCAConfig:
    """Parameters of the Comfortable Circle Approach and of role assignment (eq. 3)."""

    comfortable_factor: float = 1.2
    """Comfortable radius / minimum turn radius (the paper: 1.2)."""
    attack_region_factor: float = 0.25
    """Attacking-region radius as a fraction of the box length (the paper: 1/4)."""
    face_tolerance_m: float = extension(
        0.03,
        paper=0.0,
        why="a pushing head is at the face; camera noise and the head's sway put it beyond",
    )
    """A head this far in front of the rear face still counts as in the attacking region
    [m]."""
    feasible_angle_deg: float = 45.0
    """FAD: fish heading within this of the box heading (criterion 2; the paper: 45)."""
    via_paths: bool = extension(
        True,
        paper=False,
        why="when every semi-feasible path meets the box or a wall, go round through a via pose",
    )
    """The shortest free chain of two semi-feasible paths through a via pose on a ring
    round the box is the feasible path (the paper follows the blocked path and avoids
    obstacles as they come)."""
    prefer_clear_path: bool = extension(
        True,
        paper=False,
        why="in NFP follow a path only the other fish (which moves on) blocks before one "
        "through a wall or the box",
    )
    """B_NFP follows the shortest semi-feasible path that keeps clear of the walls and
    the box, when there is one (the paper: the shortest semi-feasible path)."""
    obstacle_near_m: float = extension(
        0.30, paper=NOT_IN_PAPER, why="the paper's r: B_NFP avoids obstacles nearer than r"
    )
    """B_NFP avoids an obstacle closer than this [m]."""
    obstacle_margin_m: float = extension(
        0.05, paper=NOT_IN_PAPER, why="clearance of a free path from the box, beyond a half fish"
    )
    """Extra clearance added to every inflated obstacle in the free-path test [m]."""
    fish_clearance_m: float = extension(
        0.02, paper=NOT_IN_PAPER, why="clearance of a free path from the other fish's body"
    )
    """Clearance kept from the other fish's body in the free test [m] (beyond a fish
    width between the two centre lines)."""
    k: float = extension(0.2, paper=NOT_IN_PAPER, why="eq. (3)'s positive constant k")
    """Weight of the total approach cost in eq. (3)."""
    C: float = extension(1.0, paper=NOT_IN_PAPER, why="eq. (3)'s positive constant C")
    """Penalty of an obstructed planned path in eq. (3) [m]."""
    count_crossing: bool = extension(
        True,
        paper=False,
        why="two fish whose paths cross meet on the way and lose their paths avoiding "
        "each other (judged: docs/experiments/2026-12-22-crossing.md)",
    )
    """Eq. (3) counts two approach paths that cross as one more obstructed path (+ C):
    of two assignments near in cost, the fish take the one where they do not meet."""
    arrival_slack_deg: float = extension(
        20.0,
        paper=0.0,
        why="a fish near its point that strays off its path gets a 2 m loop to arrive along "
        "the box heading; 20 deg off it is feasible too",
        judged="experiments/2026-12-22-approach-floor.md",
    )
    """A planned path may end at the attacking point with a heading up to this far off
    the box heading (the decision tree takes any feasible heading there) [deg]; 0 = the
    paper's paths, which end along it."""
    keep_engaged_roles: bool = extension(
        True,
        paper=False,
        why="swapping roles sends a fish that is nearly in place round the box again",
    )
    """Roles are kept while a fish is engaged: in FAD at its point, or within
    ``role_lock_m`` of it (the paper assigns by eq. (3) at every tick)."""
    role_lock_m: float = extension(
        0.8,
        paper=NOT_IN_PAPER,
        why="how near its point a fish counts as engaged",
        requires="cca.keep_engaged_roles",
    )
    """Straight distance to its attacking point within which a fish is engaged [m]; 0 =
    only in FAD."""
    goal_radius_m: float = extension(
        0.15, paper=NOT_IN_PAPER, why="the task's success radius; the paper gives none"
    )
    """The box has reached the goal when its centre is within this of it [m]."""
    push_faces: int = extension(
        4,
        paper=1,
        why="the box is a rectangle: any face can be pushed, so a push is within 45 deg of "
        "the goal",
    )
    """Which faces of the box may be pushed: 1 = the rear face only (the paper: always
    along the observed heading); 2 = either end (|theta| <= 90 deg); 4 = any face."""
    face_switch_margin_deg: float = extension(
        20.0,
        paper=NOT_IN_PAPER,
        why="a box jittering between two faces' scores must not flip the face",
        requires="cca.push_faces",
    )
    """Another face is taken only when it scores better by this much [deg] (|theta|
    plus penalties for no room behind it or a wall ahead), by twice this while a fish
    is engaged (in FAD, or within ``role_lock_m`` of its point)."""
    wall_block_m: float = extension(
        0.04,
        paper=NOT_IN_PAPER,
        why="a push into a wall gets nowhere: the face score avoids it",
        requires="cca.push_faces",
    )
    """A push is blocked when a front corner of the box is this close to a wall and the
    push points into that wall (nearer its normal than along it) [m]."""
    hold_region_factor: float = extension(
        2.0,
        paper=1.0,
        why="a fish engaged at its point that drifts a few cm out of the region swam a "
        "loop of metres back to it",
        judged="experiments/2026-12-21-failure-modes.md",
    )
    """A fish that was in FAD at its point (SYN or NSYN) keeps counting as in its
    attacking region while its head stays within this many region radii of the point
    (same role, same face); 1 = the paper's region always."""
    hold_angle_deg: float = extension(
        60.0,
        paper=0.0,
        why="the box turning under an engaged pusher takes the pusher's heading past the "
        "feasible angle",
        judged="experiments/2026-12-22-face-and-hold.md",
    )
    """A fish that was in FAD at its point (SYN or NSYN) keeps a feasible direction
    while its heading is within this angle of the box heading (same role, same face)
    [deg]; 0 = the feasible angle always (the paper)."""

    @property
    def feasible_angle(self) -> float:
        return math.radians(self.feasible_angle_deg)

    @property
    def arrival_slack(self) -> float:
        """``arrival_slack_deg`` [rad]."""
        return math.radians(self.arrival_slack_deg)

    def validate(self, key: str) -> None:
        if self.comfortable_factor < 1.0:
            raise ConfigError(f"{key}.comfortable_factor", "must be >= 1")
        _positive(key, "attack_region_factor", self.attack_region_factor)
        _nonneg(key, "face_tolerance_m", self.face_tolerance_m)
        if not 0.0 < self.feasible_angle_deg < 180.0:
            raise ConfigError(f"{key}.feasible_angle_deg", "must be in (0, 180)")
        _nonneg(key, "obstacle_near_m", self.obstacle_near_m)
        _nonneg(key, "obstacle_margin_m", self.obstacle_margin_m)
        _nonneg(key, "fish_clearance_m", self.fish_clearance_m)
        _positive(key, "k", self.k)
        _positive(key, "C", self.C)
        _nonneg(key, "role_lock_m", self.role_lock_m)
        _positive(key, "goal_radius_m", self.goal_radius_m)
        if self.push_faces not in (1, 2, 4):
            raise ConfigError(f"{key}.push_faces", "must be 1, 2 or 4")
        _nonneg(key, "face_switch_margin_deg", self.face_switch_margin_deg)
        _nonneg(key, "wall_block_m", self.wall_block_m)
        if not 1.0 <= self.hold_region_factor <= 4.0:
            raise ConfigError(f"{key}.hold_region_factor", "must be in [1, 4]")
        if not 0.0 <= self.hold_angle_deg < 90.0:
            raise ConfigError(f"{key}.hold_angle_deg", "must be in [0, 90)")


@dataclass(frozen=True)
class FuzzyConfig:
    defuzz: Literal["centre_average", "centroid"] = "centre_average"
    """``centre_average`` is the paper's eq. (4); ``centroid`` is Mamdani (skfuzzy.defuzz)."""
    centroid_resolution: int = 201
    """Grid points over each output universe in centroid mode."""
    sync: ControllerSpec = field(default_factory=default_sync_spec)
    push: ControllerSpec = field(default_factory=default_push_spec)

    def validate(self, key: str) -> None:
        if self.centroid_resolution < 11:
            raise ConfigError(f"{key}.centroid_resolution", "must be >= 11")
        # the numbers first: huge breakpoints would overflow the shape checks' arithmetic
        check_ranges(self, key)
        # shapes, coverage and rule labels: the one validator, naming the variable and set
        validate_spec(self.sync, f"{key}.sync")
        validate_spec(self.push, f"{key}.push")


@dataclass(frozen=True)
class ControlConfig:
    rate_hz: float = extension(
        10.0,
        paper=NOT_IN_PAPER,
        why="the 100 ms cycle of the competition platform (URWPGSim2D); the paper gives none",
    )
    """Control ticks per second."""
    lookahead_m: float = extension(
        0.10,
        paper=NOT_IN_PAPER,
        why="the paper does not say how a path is tracked",
        tune=(0.05, 0.25),
    )
    """Pure-pursuit look-ahead distance along the planned path [m]."""
    heading_gain: float = extension(
        1.5,
        paper=NOT_IN_PAPER,
        why="B_SYN adjusts the heads toward the box orientation",
        tune=(0.5, 4.0),
    )
    """B_SYN heading correction: turn rate per rad of heading error [1/s]."""
    approach_speed_min_m_s: float = extension(
        0.10,
        paper=0.0,
        why="an approaching fish must keep moving; one slowed to the sync controller's S "
        "set crawls in the other's way",
        tune=(0.04, 0.14),
        judged="experiments/2026-12-22-approach-floor.md",
    )
    """Slowest speed a fish approaching its point is commanded [m/s]."""
    nfad_speed_m_s: float = extension(
        0.08,
        paper=NOT_IN_PAPER,
        why="B_NFAD swims out of the region at some speed",
        tune=(0.04, 0.15),
    )
    """Speed of B_NFAD while leaving the attacking region [m/s]."""
    turn_for_seen_speed: bool = extension(
        True,
        paper=False,
        why="a fish slowed by the sync controller glides on and swims a wider circle than its arc",
    )
    """A fish turns for the speed it is seen to swim (the tracker's velocity along its
    heading) when that is more than its command: path following, the turn-rate cap."""
    push_angle_gain: float = extension(
        0.5,
        paper=0.0,
        why="for a turn, pushers aim away from it, like a tug swinging a stern",
        tune=(0.0, 1.5),
    )
    """B_SYN: both pushing fish aim this many rad per rad of theta off the box heading,
    to the side away from the turn, up to ``push_angle_max_deg``; 0 = along the box
    heading."""
    push_angle_max_deg: float = extension(
        20.0,
        paper=NOT_IN_PAPER,
        why="friction at the face holds a head up to about atan(friction) off its normal",
        requires="control.push_angle_gain",
        tune=(5.0, 40.0),
    )
    """The most a pushing fish aims off the box heading for the turn [deg]."""
    push_line_gain: float = extension(
        4.0,
        paper=0.0,
        why="a head that slides along the face to the centre pushes through the box's "
        "centre and no longer turns it",
        tune=(0.0, 10.0),
    )
    """B_SYN: a pushing head aims this many rad per metre it is off its attacking
    point's line back toward it (at most ``push_line_max_deg``) [rad/m]; 0 = no
    correction."""
    push_line_max_deg: float = extension(
        40.0,
        paper=NOT_IN_PAPER,
        why="the most a head turns off the box heading to regain its line",
        requires="control.push_line_gain",
        tune=(10.0, 80.0),
    )
    """B_SYN aims at most this far off the box heading to get back onto the line [deg]."""
    contact_gain: float = extension(
        1.0,
        paper=0.0,
        why="the slower pusher falls behind the face while the box turns; it catches up",
        tune=(0.0, 3.0),
    )
    """B_SYN: extra speed per metre a pushing head has fallen behind the rear face
    [1/s]; 0 = none."""
    keep_paths: bool = extension(
        True,
        paper=False,
        why="replanning from a noisy pose every tick flips between near-equal paths and "
        "turns a small overshoot into a loop",
    )
    """A fish follows the path it planned while it stays near it (the ``replan_*``
    tolerances) instead of replanning at every tick (the paper)."""
    replan_distance_m: float = extension(
        0.06, paper=NOT_IN_PAPER, why="path-keeping tolerance", requires="control.keep_paths"
    )
    """A fish keeps following its planned path until it strays this far from it [m]..."""
    replan_heading_deg: float = extension(
        35.0, paper=NOT_IN_PAPER, why="path-keeping tolerance", requires="control.keep_paths"
    )
    """... or its heading differs from the path's by more than this [deg]..."""
    replan_target_m: float = extension(
        0.08, paper=NOT_IN_PAPER, why="path-keeping tolerance", requires="control.keep_paths"
    )
    """... or its attacking point has moved by more than this [m] (the box moved)..."""
    replan_turn_deg: float = extension(
        10.0, paper=NOT_IN_PAPER, why="path-keeping tolerance", requires="control.keep_paths"
    )
    """... or turned by more than this [deg] (the box turned)."""
    keep_factor: float = extension(
        2.0,
        paper=0.0,
        why="a plan from where a fish strayed to can be a loop metres long where the rest "
        "of its path is decimetres",
    )
    """Path hysteresis by eq. (3)'s cost: a fish that has strayed up to this many times
    the ``replan_*`` tolerances, or whose path now meets the other fish, keeps the rest
    while every fresh plan costs more than the rest + ``cca.C``; 0 = off (needs
    ``keep_paths``)."""
    make_room: bool = extension(
        True,
        paper=False,
        why="a fish at a wall whose every path meets a wall cannot swim its circles there",
    )
    """B_NFP: such a fish heads for open water behind its attacking point first."""
    avoid_angle_deg: float = extension(
        60.0,
        paper=NOT_IN_PAPER,
        why="the paper's B_NFP avoids near obstacles without saying how",
    )
    """B_NFP turns toward this angle off straight away from the nearest obstacle: along
    its surface, drifting into open water [deg]."""
    stuck_s: float = extension(
        15.0,
        paper=0.0,
        why="two fish that chase each other's loops repeat the same plan for minutes",
        tune=(5.0, 40.0),
        judged="experiments/2026-12-21-failure-modes.md",
    )
    """The no-progress monitor: when neither fish has been at its point and the sum of
    their costs (WL + WR) has not fallen by a tenth for this long, the pair goes one at
    a time: the fish with the larger cost stops (the other plans around it) and the
    roles are kept until the first one is at its point, or for as long again [s];
    0 = off (the paper)."""
    hold_station: bool = extension(
        True,
        paper=False,
        why="a waiting fish that stops glides and drifts behind its point",
        judged="experiments/2026-12-21-failure-modes.md",
    )
    """B_NSYN: a waiting fish that has fallen behind the face creeps back to it (the
    push's ``contact_gain``, steering onto its point's line) instead of stopping."""

    def validate(self, key: str) -> None:
        _positive(key, "rate_hz", self.rate_hz)
        _positive(key, "lookahead_m", self.lookahead_m)
        _nonneg(key, "heading_gain", self.heading_gain)
        _nonneg(key, "approach_speed_min_m_s", self.approach_speed_min_m_s)
        _positive(key, "nfad_speed_m_s", self.nfad_speed_m_s)
        _nonneg(key, "contact_gain", self.contact_gain)
        _nonneg(key, "push_line_gain", self.push_line_gain)
        if not 0.0 <= self.push_line_max_deg <= 90.0:
            raise ConfigError(f"{key}.push_line_max_deg", "must be in [0, 90]")
        _nonneg(key, "push_angle_gain", self.push_angle_gain)
        if not 0.0 <= self.push_angle_max_deg < 90.0:
            raise ConfigError(f"{key}.push_angle_max_deg", "must be in [0, 90)")
        _positive(key, "replan_distance_m", self.replan_distance_m)
        _positive(key, "replan_heading_deg", self.replan_heading_deg)
        _positive(key, "replan_target_m", self.replan_target_m)
        _positive(key, "replan_turn_deg", self.replan_turn_deg)
        _nonneg(key, "keep_factor", self.keep_factor)
        if 0.0 < self.keep_factor < 1.0:
            raise ConfigError(f"{key}.keep_factor", "must be 0 (off) or >= 1")
        _nonneg(key, "stuck_s", self.stuck_s)
        if not 0.0 <= self.avoid_angle_deg <= 90.0:
            raise ConfigError(f"{key}.avoid_angle_deg", "must be in [0, 90]")


# ---------------------------------------------------------------------- simulator


@dataclass(frozen=True)
class SimConfig:
    physics_hz: float = 200.0
    # box in water
    box_linear_drag: float = 6.0
    """Quadratic drag coefficient of the box [N/(m/s)^2]: F = -c |v| v."""
    box_linear_damping: float = 0.4
    """Linear (viscous) drag of the box [N/(m/s)], keeps slow motion from creeping."""
    box_angular_drag: float = 0.02
    """Rotational drag [N m s]."""
    box_added_mass_factor: float = 0.5
    """Added mass as a fraction of the box mass (water moved with it)."""
    # fish in water
    fish_lateral_drag: float = 40.0
    """Lateral (sideways) drag of a fish [N/(m/s)]: fish cannot slide sideways."""
    fish_thrust_gain: float = 8.0
    """Thrust per unit of speed shortfall [N/(m/s)] when pushing against a load."""
    friction: float = 0.4
    # body wave, waves and disturbance (each can be switched off)
    body_wave: bool = True
    head_amplitude_m: float = 0.008
    """Lateral head oscillation amplitude at full speed [m] (eqs. 1-2)."""
    waves: bool = True
    wave_force_n: float = 0.02
    """Peak push of a swimming fish's wake on bodies near it [N]."""
    wave_range_m: float = 0.35
    disturbance: bool = True
    ou_sigma_n: float = 0.003
    """Strength of the residual current: a seeded Ornstein-Uhlenbeck force on the box
    and each fish, and a turning push on the box [N]. At 0.003 N a free box drifts a
    median 8 cm and turns 7 deg a minute; at 0.01 N, 24 cm and 22 deg."""
    ou_tau_s: float = 2.0
    """Correlation time of the residual current [s]."""
    # camera
    camera_hz: float = 25.0
    camera_latency_frames: int = 1
    position_noise_m: float = 0.002
    heading_noise_deg: float = 1.0
    drop_probability: float = 0.02

    def validate(self, key: str) -> None:
        _positive(key, "physics_hz", self.physics_hz)
        for name in (
            "box_linear_drag",
            "box_linear_damping",
            "box_angular_drag",
            "box_added_mass_factor",
            "fish_lateral_drag",
            "fish_thrust_gain",
            "friction",
            "head_amplitude_m",
            "wave_force_n",
            "wave_range_m",
            "ou_sigma_n",
            "position_noise_m",
            "heading_noise_deg",
        ):
            _nonneg(key, name, getattr(self, name))
        _positive(key, "ou_tau_s", self.ou_tau_s)
        _positive(key, "camera_hz", self.camera_hz)
        if self.camera_latency_frames < 0:
            raise ConfigError(f"{key}.camera_latency_frames", "must be >= 0")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ConfigError(f"{key}.drop_probability", "must be in [0, 1)")


@dataclass(frozen=True)
class EpisodeConfig:
    """How long an episode may run, on every world (simulator, HIL, tank)."""

    time_limit_s: float = 180.0
    """An episode that has not reached the goal by this world time ends [s]."""

    def validate(self, key: str) -> None:
        _positive(key, "time_limit_s", self.time_limit_s)


# ----------------------------------------------------------------------- hardware


@dataclass(frozen=True)
class CameraConfig:
    source: str = "0"
    """Device index, stream URL or video file."""
    width_px: int = 1280
    height_px: int = 720
    corners_px: tuple[tuple[float, float], ...] = ()
    """Image points of the tank corners (lower-left, lower-right, upper-right, upper-left)."""
    camera_matrix: tuple[tuple[float, float, float], ...] = ()
    dist_coeffs: tuple[float, ...] = ()

    def validate(self, key: str) -> None:
        _positive(key, "width_px", self.width_px)
        _positive(key, "height_px", self.height_px)
        if self.corners_px and len(self.corners_px) < 4:
            raise ConfigError(f"{key}.corners_px", "needs at least 4 points")
        if self.camera_matrix and len(self.camera_matrix) != 3:
            raise ConfigError(f"{key}.camera_matrix", "must be 3x3")


@dataclass(frozen=True)
class VisionConfig:
    mode: Literal["aruco", "colour"] = "aruco"
    fish_marker_ids: tuple[int, ...] = (1, 2)
    box_marker_id: int = 10
    marker_side_m: float = 0.06
    """Side of a fish's ArUco marker (its black square) [m]; ~17 px at 1280x720."""
    box_marker_side_m: float = 0.12
    """Side of the box's ArUco marker [m]."""
    fish_head_offset_m: float = 0.08
    """From the fish's marker centre forward to its head point [m]."""
    box_centre_offset_m: float = 0.0
    """From the box marker's centre forward (along the push heading) to the box centre [m]."""
    lost_after_s: float = 0.5
    roi_margin_m: float = 0.10
    """Search window beyond an object's extent around its predicted pose [m]."""
    track_accel_sigma_m_s2: float = 0.5
    """Tracking filter: white-noise acceleration of position [m/s^2] (higher = less smoothing)."""
    track_turn_accel_sigma_rad_s2: float = 3.0
    """Tracking filter: white-noise angular acceleration of heading [rad/s^2]."""
    # colour mode geometry: two disks on each fish's back
    colour_blob_radius_m: float = 0.018
    colour_head_offset_m: float = 0.04
    """From the head-colour disk's centre forward to the fish's head point [m]."""
    colour_tail_spacing_m: float = 0.12
    """From the head-colour disk's centre back to the tail-colour disk's centre [m]."""
    # colour mode: HSV ranges (OpenCV scale H 0-180, S/V 0-255), lower and upper
    fish_head_hsv: tuple[tuple[int, ...], ...] = (
        (0, 120, 80, 10, 255, 255),
        (0, 120, 80, 10, 255, 255),
    )
    fish_tail_hsv: tuple[tuple[int, ...], ...] = (
        (20, 120, 80, 35, 255, 255),
        (100, 120, 80, 130, 255, 255),
    )
    box_hsv: tuple[int, ...] = (40, 80, 60, 85, 255, 255)
    box_front_hsv: tuple[int, ...] = (140, 80, 60, 170, 255, 255)

    def validate(self, key: str) -> None:
        _positive(key, "marker_side_m", self.marker_side_m)
        _positive(key, "box_marker_side_m", self.box_marker_side_m)
        _positive(key, "lost_after_s", self.lost_after_s)
        _nonneg(key, "roi_margin_m", self.roi_margin_m)
        _positive(key, "track_accel_sigma_m_s2", self.track_accel_sigma_m_s2)
        _positive(key, "track_turn_accel_sigma_rad_s2", self.track_turn_accel_sigma_rad_s2)
        _positive(key, "colour_blob_radius_m", self.colour_blob_radius_m)
        _nonneg(key, "colour_head_offset_m", self.colour_head_offset_m)
        _positive(key, "colour_tail_spacing_m", self.colour_tail_spacing_m)
        if len(self.fish_marker_ids) != 2:
            raise ConfigError(f"{key}.fish_marker_ids", "needs one id per fish (2)")
        if not 0 <= self.box_marker_id < 50:
            raise ConfigError(f"{key}.box_marker_id", "marker ids must be 0-49")
        ids = (*self.fish_marker_ids, self.box_marker_id)
        if len(set(ids)) != 3 or any(not 0 <= i < 50 for i in ids):
            raise ConfigError(f"{key}.fish_marker_ids", "marker ids must differ and be 0-49")
        for name in ("fish_head_hsv", "fish_tail_hsv"):
            ranges = getattr(self, name)
            if len(ranges) != 2 or any(len(r) != 6 for r in ranges):
                raise ConfigError(f"{key}.{name}", "needs one 6-value HSV range per fish")
            for i, r in enumerate(ranges):
                _check_hsv(f"{key}.{name}[{i}]", r)
        for name in ("box_hsv", "box_front_hsv"):
            if len(getattr(self, name)) != 6:
                raise ConfigError(f"{key}.{name}", "needs 6 values: H S V low, H S V high")
            _check_hsv(f"{key}.{name}", getattr(self, name))


def _check_hsv(key: str, r: Sequence[int]) -> None:
    """An (H S V low, H S V high) range on OpenCV's scale: whole numbers, H 0-179, S and
    V 0-255, S and V low <= high (a hue range may wrap through 0: low > high is red)."""
    if any(isinstance(v, bool) or not isinstance(v, int) for v in r):
        raise ConfigError(key, f"HSV values must be whole numbers, got {list(r)}")
    for j, (v, top) in enumerate(zip(r, (179, 255, 255, 179, 255, 255), strict=True)):
        if not 0 <= v <= top:
            part = ("H", "S", "V")[j % 3] + (" low" if j < 3 else " high")
            raise ConfigError(key, f"{part} must be in 0-{top} (OpenCV's scale), got {v}")
    for j, part in ((1, "S"), (2, "V")):
        if r[j] > r[j + 3]:
            raise ConfigError(key, f"{part} low {r[j]} is above {part} high {r[j + 3]}")


@dataclass(frozen=True)
class RadioConfig:
    port: str = "/dev/ttyUSB0"
    """Anything serial.serial_for_url opens: a device, a pty path, loop://."""
    baudrate: int = 115200
    fish_ids: tuple[int, ...] = (0, 1)
    watchdog_s: float = 0.5
    """No fresh observation for this long stops every fish [s]."""
    stop_repeat: int = 5
    """Stop frames sent per fish when stopping."""
    write_timeout_s: float = 0.2
    """A write still blocked after this long takes the link down [s] (a receiver that
    stopped reading); unplugging fails at once. Keep it below watchdog_s."""
    codec: Literal["xor8", "crc16"] = "xor8"
    """Frame format: ``xor8`` is the 8-byte frame with an XOR checksum that today's fish
    firmware speaks; ``crc16`` (CRC-16/CCITT-FALSE) catches every error of up to 3 bits
    (see docs/radio.md for the measured limits of each)."""

    def validate(self, key: str) -> None:
        _positive(key, "baudrate", self.baudrate)
        _positive(key, "watchdog_s", self.watchdog_s)
        _positive(key, "write_timeout_s", self.write_timeout_s)
        if len(self.fish_ids) != 2 or any(not 0 <= i <= 254 for i in self.fish_ids):
            raise ConfigError(f"{key}.fish_ids", "needs two ids in 0-254")
        if self.stop_repeat < 1:
            raise ConfigError(f"{key}.stop_repeat", "must be >= 1")


@dataclass(frozen=True)
class ConsoleConfig:
    host: str = "127.0.0.1"
    port: int = 8080
    passphrase: str = ""
    """Operator passphrase; required when the console listens beyond loopback."""
    render_hz: float = 30.0
    presets_dir: str = "presets"
    goal_margin_m: float = 0.2
    """A goal dragged or clicked in the console is kept this far inside the walls [m]."""
    drag_margin_m: float = 0.1
    """The box or a fish placed by hand is kept this far inside the walls [m]."""
    runs_dir: str = "runs"
    """Where every run is recorded (a JSON-lines trial log per run; Replay lists them)."""
    runs_keep: int = 200
    """At most this many recordings are kept (the oldest are removed first)..."""
    runs_max_mb: float = 500.0
    """...and at most this many megabytes of them."""
    manual_timeout_s: float = 1.0
    """A fish steered by hand is stopped when neither input nor the operator's browser
    (a websocket ping answered) has been heard for this long [s]."""

    def validate(self, key: str) -> None:
        if not 0 < self.port < 65536:
            raise ConfigError(f"{key}.port", "must be in 1-65535")
        if not self.runs_dir.strip():
            raise ConfigError(f"{key}.runs_dir", "must name a folder")
        _positive(key, "render_hz", self.render_hz)
        _nonneg(key, "goal_margin_m", self.goal_margin_m)
        _nonneg(key, "drag_margin_m", self.drag_margin_m)


# ------------------------------------------------------------------ ranges of numbers

_R = tuple[float, float]

RANGES: dict[type, dict[str, _R]] = {
    TankConfig: {"length_m": (0.5, 20.0), "width_m": (0.5, 20.0), "wall_margin_m": (0.0, 0.5)},
    BoxConfig: {
        "length_m": (0.05, 2.0),
        "width_m": (0.05, 2.0),
        "mass_kg": (0.05, 50.0),
        "attack_offset_m": (0.0, 1.0),
    },
    FishConfig: {
        "length_m": (0.05, 1.0),
        "width_m": (0.01, 0.3),
        "mass_kg": (0.05, 20.0),
        "min_turn_radius_m": (0.02, 2.0),
        "max_speed_m_s": (0.01, 2.0),
        "speed_table_mm_s": (0.0, 2000.0),
        "turn_table_rad_s": (-10.0, 10.0),
        "sharp_turn_factor": (1.0, 5.0),
        "speed_tau_s": (0.01, 10.0),
        "turn_tau_s": (0.01, 10.0),
        "tail_beat_hz": (0.0, 10.0),
    },
    CCAConfig: {
        "comfortable_factor": (1.0, 5.0),
        "attack_region_factor": (0.01, 2.0),
        "face_tolerance_m": (0.0, 0.5),
        "feasible_angle_deg": (1.0, 179.0),
        "obstacle_near_m": (0.0, 5.0),
        "obstacle_margin_m": (0.0, 1.0),
        "fish_clearance_m": (0.0, 1.0),
        "k": (0.001, 100.0),
        "C": (0.001, 100.0),
        "role_lock_m": (0.0, 10.0),
        "goal_radius_m": (0.01, 5.0),
        "push_faces": (1, 4),
        "face_switch_margin_deg": (0.0, 180.0),
        "arrival_slack_deg": (0.0, 40.0),
        "wall_block_m": (0.0, 1.0),
        "hold_region_factor": (1.0, 4.0),
        "hold_angle_deg": (0.0, 89.0),
    },
    FuzzyConfig: {"centroid_resolution": (11, 2001)},
    ControlConfig: {
        "rate_hz": (1.0, 50.0),
        "lookahead_m": (0.01, 1.0),
        "heading_gain": (0.0, 20.0),
        "approach_speed_min_m_s": (0.0, 1.0),
        "nfad_speed_m_s": (0.005, 1.0),
        "push_angle_gain": (0.0, 10.0),
        "push_angle_max_deg": (0.0, 89.0),
        "push_line_gain": (0.0, 100.0),
        "push_line_max_deg": (0.0, 90.0),
        "contact_gain": (0.0, 20.0),
        "replan_distance_m": (0.001, 5.0),
        "replan_heading_deg": (0.1, 180.0),
        "replan_target_m": (0.001, 5.0),
        "replan_turn_deg": (0.1, 180.0),
        "keep_factor": (0.0, 20.0),
        "avoid_angle_deg": (0.0, 90.0),
        "stuck_s": (0.0, 600.0),
    },
    SimConfig: {
        # >= the drive update (50 Hz) so every drive period has a physics step; <= 2000
        # so a simulated second costs at most 2000 steps
        "physics_hz": (50.0, 2000.0),
        "box_linear_drag": (0.0, 100.0),
        "box_linear_damping": (0.0, 100.0),
        "box_angular_drag": (0.0, 10.0),
        "box_added_mass_factor": (0.0, 5.0),
        "fish_lateral_drag": (0.0, 500.0),
        "fish_thrust_gain": (0.0, 200.0),
        "friction": (0.0, 2.0),
        "head_amplitude_m": (0.0, 0.1),
        "wave_force_n": (0.0, 1.0),
        "wave_range_m": (0.0, 2.0),
        "ou_sigma_n": (0.0, 0.5),
        "ou_tau_s": (0.01, 100.0),
        "camera_hz": (1.0, 200.0),  # and at most physics_hz
        "camera_latency_frames": (0, 20),
        "position_noise_m": (0.0, 0.1),
        "heading_noise_deg": (0.0, 30.0),
        "drop_probability": (0.0, 0.999),
    },
    # an hour: the longest run the tank or the simulator is asked for
    EpisodeConfig: {"time_limit_s": (0.1, 3600.0)},
    CameraConfig: {
        "width_px": (16, 16384),
        "height_px": (16, 16384),
        "corners_px": (-1e5, 1e5),
        "camera_matrix": (-1e7, 1e7),
        "dist_coeffs": (-1e3, 1e3),
    },
    VisionConfig: {
        "fish_marker_ids": (0, 49),
        "box_marker_id": (0, 49),
        "marker_side_m": (0.005, 1.0),
        "box_marker_side_m": (0.005, 1.0),
        "fish_head_offset_m": (-1.0, 1.0),
        "box_centre_offset_m": (-1.0, 1.0),
        "lost_after_s": (0.01, 60.0),
        "roi_margin_m": (0.0, 2.0),
        "track_accel_sigma_m_s2": (0.001, 1000.0),
        "track_turn_accel_sigma_rad_s2": (0.001, 1000.0),
        "colour_blob_radius_m": (0.002, 0.5),
        "colour_head_offset_m": (0.0, 1.0),
        "colour_tail_spacing_m": (0.005, 1.0),
        "fish_head_hsv": (0, 255),
        "fish_tail_hsv": (0, 255),
        "box_hsv": (0, 255),
        "box_front_hsv": (0, 255),
    },
    RadioConfig: {
        "baudrate": (300, 4_000_000),
        "fish_ids": (0, 254),
        "watchdog_s": (0.01, 60.0),
        "stop_repeat": (1, 100),
        "write_timeout_s": (0.001, 60.0),
    },
    ConsoleConfig: {
        "port": (1, 65535),
        "render_hz": (1.0, 1000.0),  # tests render at 300 Hz: three advances a period
        "goal_margin_m": (0.0, 1.0),
        "drag_margin_m": (0.0, 1.0),
        "runs_keep": (1, 100000),
        "runs_max_mb": (1.0, 1e6),
        "manual_timeout_s": (0.2, 10.0),
    },
}
"""The sane range ``[lo, hi]`` of every number in the schema, by section and key (each
entry of an array key too); :meth:`Config.validate` checks them all after each section's
own checks, so a value that passes the types cannot make a run hang or degenerate
(``sim.physics_hz: must be in [50, 2000], got 1e+308``). A test walks the schema: a new
numeric key needs a range here."""

FUZZY_LIMIT = 1000.0
"""Every universe bound and breakpoint (a Gaussian's mean and sigma too) of
``[fuzzy.sync]`` and ``[fuzzy.push]`` lies in [-FUZZY_LIMIT, FUZZY_LIMIT] (metres of
cost, radians, m/s: all far smaller); every rule's ``weight`` in [0, 1]."""


def _fmt(v: float) -> str:
    return f"{v:g}"


def _check_range(key: str, value: Any, lo: float, hi: float) -> None:
    """``value`` (a number, or nested arrays of numbers) within [lo, hi], naming
    ``key`` (and the entry: ``fish.speed_table_mm_s[3]``)."""
    if isinstance(value, tuple | list):
        for i, v in enumerate(value):
            _check_range(f"{key}[{i}]", v, lo, hi)
        return
    if value is None:
        return  # an optional key left at its default
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"must be a number, got {value!r}")
    if not (_finite(value) and lo <= value <= hi):
        raise ConfigError(key, f"must be in [{_fmt(lo)}, {_fmt(hi)}], got {value!r:.40}")


def check_ranges(section: Any, key: str) -> None:
    """Every number of one config section within its declared :data:`RANGES`.

    Raises:
        ConfigError: ``{key}.{name}: must be in [lo, hi], got X``.
    """
    for name, (lo, hi) in RANGES.get(type(section), {}).items():
        _check_range(f"{key}.{name}", getattr(section, name), lo, hi)
    if isinstance(section, FuzzyConfig):
        for ctl in ("sync", "push"):
            spec: ControllerSpec = getattr(section, ctl)
            for role in ("inputs", "outputs"):
                for var, v in getattr(spec, role).items():
                    where = f"{key}.{ctl}.{role}.{var}"
                    _check_range(f"{where}.universe", v.universe, -FUZZY_LIMIT, FUZZY_LIMIT)
                    for label, s in v.sets.items():
                        _check_range(
                            f"{where}.sets.{label}.points", s.points, -FUZZY_LIMIT, FUZZY_LIMIT
                        )
            for i, rule in enumerate(spec.rules):
                _check_range(f"{key}.{ctl}.rules[{i}].weight", rule.weight, 0.0, 1.0)
    if isinstance(section, SimConfig) and section.camera_hz > section.physics_hz:
        raise ConfigError(
            f"{key}.camera_hz",
            f"must be at most sim.physics_hz ({_fmt(section.physics_hz)}), got "
            f"{section.camera_hz!r}",
        )


@dataclass(frozen=True)
class Config:
    tank: TankConfig = field(default_factory=TankConfig)
    box: BoxConfig = field(default_factory=BoxConfig)
    fish: FishConfig = field(default_factory=FishConfig)
    cca: CCAConfig = field(default_factory=CCAConfig)
    fuzzy: FuzzyConfig = field(default_factory=FuzzyConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    console: ConsoleConfig = field(default_factory=ConsoleConfig)

    @staticmethod
    def default() -> Config:
        """The project's configuration (``core/default.toml`` writes it out)."""
        return Config()

    @staticmethod
    def paper() -> Config:
        """The paper's own method: the defaults with every key that goes beyond Section
        III at its paper value (:func:`extensions`, ``docs/deviations.md``)."""
        return with_paper_method(Config())

    def fish_for(self, index: int) -> FishConfig:
        """Fish ``index``'s own model: ``[fish]`` with its ``[fish.N]`` table over it
        (what the simulator swims and the gear mapping uses for that fish)."""
        return self.fish.model_of(index)

    # derived values (never stored copies)
    @property
    def comfortable_radius(self) -> float:
        """Comfortable radius R_c = factor x minimum turn radius [m]."""
        return self.cca.comfortable_factor * self.fish.min_turn_radius_m

    @property
    def attack_region_radius(self) -> float:
        return self.cca.attack_region_factor * self.box.length_m

    def validate(self) -> Config:
        """Check every section; return self so it chains. Raises ConfigError."""
        for f in dataclasses.fields(self):
            section = getattr(self, f.name)
            section.validate(f.name)
            check_ranges(section, f.name)
        return self

    def replace(self, **sections: Any) -> Config:
        """A copy with whole sections replaced, validated."""
        return dataclasses.replace(self, **sections).validate()


# ------------------------------------------------------------ paper and methods


@dataclass(frozen=True)
class Extension:
    """One key that goes beyond the paper, as the schema declares it.

    Attributes:
        key: the dotted key (``control.contact_gain``).
        default: the project's value.
        paper: the paper's value, or :data:`NOT_IN_PAPER`.
        why: why the project differs.
        requires: the key whose extension this one tunes, or None.
        doc: the key's docstring in the schema.
        judged: the record where it was judged, when the ablation predates it.
    """

    key: str
    default: Any
    paper: Any
    why: str
    requires: str | None
    doc: str
    judged: str | None = None

    @property
    def has_paper_value(self) -> bool:
        return self.paper is not NOT_IN_PAPER


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string after each field)."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # pragma: no cover - no source (a frozen build)
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:]):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(b, ast.Expr)
            and isinstance(b.value, ast.Constant)
            and isinstance(b.value.value, str)
        ):
            out[a.target.id] = " ".join(b.value.value.split())
    return out


def extensions(config: Config | None = None) -> tuple[Extension, ...]:
    """Every key that goes beyond the paper, in schema order, with the value ``config``
    (default: the defaults) gives it."""
    config = config if config is not None else Config()
    out: list[Extension] = []
    for sf in dataclasses.fields(config):
        section = getattr(config, sf.name)
        if not dataclasses.is_dataclass(section):
            continue
        docs = _field_docs(type(section))
        for f in dataclasses.fields(section):
            if "paper" not in f.metadata:
                continue
            out.append(
                Extension(
                    key=f"{sf.name}.{f.name}",
                    default=getattr(section, f.name),
                    paper=f.metadata["paper"],
                    why=f.metadata["why"],
                    requires=f.metadata["requires"],
                    doc=docs.get(f.name, ""),
                    judged=f.metadata.get("judged"),
                )
            )
    return tuple(out)


def with_key(config: Config, key: str, value: Any) -> Config:
    """``config`` with the dotted ``key`` set to ``value``, validated.

    Raises:
        ConfigError: an unknown key or a bad value (naming the key).
    """
    section_name, _, name = key.partition(".")
    sections = {f.name for f in dataclasses.fields(config)}
    if section_name not in sections:
        raise ConfigError(key, "unknown key")
    section: Any = getattr(config, section_name)
    if not name or name not in {f.name for f in dataclasses.fields(section)}:
        raise ConfigError(key, "unknown key")
    return dataclasses.replace(
        config, **{section_name: dataclasses.replace(section, **{name: value})}
    ).validate()


def with_paper_method(config: Config) -> Config:
    """``config`` with every key that has a paper value at that value."""
    for ext in extensions(config):
        if ext.has_paper_value:
            config = with_key(config, ext.key, ext.paper)
    return config


METHODS: dict[str, Any] = {"defaults": Config.default, "paper": Config.paper}
"""What ``--method`` picks: the base configuration a config file applies over."""


def method_config(method: str) -> Config:
    """The base configuration of ``--method`` (``defaults`` or ``paper``).

    Raises:
        ConfigError: an unknown method.
    """
    try:
        return METHODS[method]()
    except KeyError:
        raise ConfigError(
            "method", f"unknown method {method!r} (known: {', '.join(METHODS)})"
        ) from None


# --------------------------------------------------------------- (de)serialisation


def _finite(value: float) -> bool:
    """A finite number; an int always is (math.isfinite overflows on a huge one)."""
    return isinstance(value, int) or math.isfinite(value)


def _positive(section: str, name: str, value: float) -> None:
    if not (isinstance(value, int | float) and _finite(value) and value > 0):
        raise ConfigError(f"{section}.{name}", f"must be a positive number, got {value!r}")


def _nonneg(section: str, name: str, value: float) -> None:
    if not (isinstance(value, int | float) and _finite(value) and value >= 0):
        raise ConfigError(f"{section}.{name}", f"must be a number >= 0, got {value!r}")


def finite_number(value: object, key: str) -> float:
    """``value`` as a finite float (not a boolean, not a string, not an integer too
    large for a float), or ConfigError naming ``key``; every number read from a file
    (config, scenario) goes through here."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"must be a number, got {value!r:.40}")
    try:
        number = float(value)
    except OverflowError:  # an integer too large for a float
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(key, f"must be finite, got {value!r:.40}")
    return number


def _convert(tp: Any, value: Any, key: str) -> Any:
    """Convert a TOML value to the annotated type ``tp``, or raise ConfigError."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(key, f"bad value {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(key, f"must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"must be a table, got {type(value).__name__}")
        return _build(tp, value, key)  # type: ignore[arg-type]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, f"must be an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(key, f"must have {len(args)} items, got {len(value)}")
        return tuple(_convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"must be a table, got {type(value).__name__}")
        kt, vt = args
        return {_convert(kt, k, key): _convert(vt, v, f"{key}.{k}") for k, v in value.items()}
    if tp is float:
        return finite_number(value, key)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}")
        return value
    raise ConfigError(key, f"unsupported type {tp!r}")  # pragma: no cover


MOVED_KEYS: dict[str, str] = {"sim.time_limit_s": "episode.time_limit_s"}
"""Keys that have moved: an old file that still sets one is told where it went."""
REMOVED_KEYS: frozenset[str] = frozenset(
    {
        # at the paper's or an identity value, so never more than a knob
        "cca.fish_horizon_m",
        "control.hold_gain",
        "control.push_speed_scale",
        # extensions that did not pay for themselves, with the keys that tuned them
        # (docs/experiments/2026-12-17-pruning.md): the code does what the paper does
        "cca.formation_m",
        "cca.role_margin_m",
        "cca.reach_penalty",
        "cca.box_turn_curvature_per_m",
        "control.curve_speed_factor",
        "control.give_way_m",
        "control.run_in_m",
        "control.run_in_blocked_m",
        "control.run_in_width_m",
        "control.arrive_gain",
        "control.arrive_speed_m_s",
        # judged within chance on top of cca.hold_angle_deg
        # (docs/experiments/2026-12-22-face-and-hold.md)
        "cca.box_turn_radius_m",
    }
)
"""Keys that are gone: an old file that still sets one is told so, and why."""


def _per_fish(
    data: Mapping[str, Any], prefix: str, base: FishConfig | None
) -> tuple[dict[str, Any], FishModels]:
    """Split ``[fish]``'s per-fish tables (``"0"``, ``"1"``) from its keys; the tables
    merged key by key over ``base``'s."""
    hints = typing.get_type_hints(FishConfig)
    shared: dict[str, Any] = {}
    tables = {i: dict(items) for i, items in (base.per_fish.tables if base else ())}
    for k, v in data.items():
        if k == "per_fish":
            raise ConfigError(
                f"{prefix}.{k}",
                "unknown key (one fish's own model is a [fish.0] or [fish.1] table)",
            )
        if not k.isdigit():
            shared[k] = v
            continue
        where = f"{prefix}.{k}"
        if int(k) not in FISH_INDICES:
            raise ConfigError(where, "there are two fish, 0 and 1")
        if not isinstance(v, Mapping):
            raise ConfigError(where, f"must be a table, got {type(v).__name__}")
        table = tables.setdefault(int(k), {})
        for name, value in v.items():
            if name not in FISH_MODEL_KEYS:
                raise ConfigError(
                    f"{where}.{name}",
                    f"cannot differ per fish (a fish's own table sets only "
                    f"{', '.join(FISH_MODEL_KEYS)})",
                )
            table[name] = _convert(hints[name], value, f"{where}.{name}")
    models = FishModels(
        tuple((i, tuple(sorted(t.items()))) for i, t in sorted(tables.items()) if t)
    )
    return shared, models


def _build(cls: type, data: Mapping[str, Any], prefix: str, base: Any = None) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    if cls is FishConfig:
        data, models = _per_fish(data, prefix, base)
        data = {**data, "per_fish": models}
    for k in data:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else k
            if where in MOVED_KEYS:
                raise ConfigError(where, f"moved to {MOVED_KEYS[where]}")
            if where in REMOVED_KEYS:
                raise ConfigError(
                    where, "removed: the paper's behaviour is used (see docs/deviations.md)"
                )
            raise ConfigError(where, f"unknown key (known: {', '.join(sorted(names))})")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if f.name in data:
            tp = hints[f.name]
            value = data[f.name]
            sub_base = getattr(base, f.name) if base is not None else None
            if isinstance(value, FishModels):
                kwargs[f.name] = value
            elif (
                dataclasses.is_dataclass(tp) and isinstance(value, Mapping) and sub_base is not None
            ):
                kwargs[f.name] = _build(tp, value, key, sub_base)  # type: ignore[arg-type]
            else:
                kwargs[f.name] = _convert(tp, value, key)
        elif base is not None:
            kwargs[f.name] = getattr(base, f.name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(key, "missing")
    try:
        return cls(**kwargs)
    except TypeError as e:  # pragma: no cover - guarded above
        raise ConfigError(prefix, str(e)) from e


def config_from_dict(data: Mapping[str, Any], base: Config | None = None) -> Config:
    """Build a validated Config: ``data`` overrides ``base`` (default: paper defaults)
    table by table. A section given in ``data`` overrides only the keys it names, except
    the fuzzy controllers, whose variables and rules are replaced whole when given."""
    cfg = _build(Config, data, "", base if base is not None else Config.default())
    return cfg.validate()


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {}
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if v is None:
                continue  # TOML has no null: absent means default (None)
            if isinstance(v, FishModels):  # the [fish.0] / [fish.1] tables
                out.update({str(i): _plain(dict(items)) for i, items in v.tables})
                continue
            out[f.name] = _plain(v)
        return out
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain TOML-ready dict of a Config (or any section)."""
    return _plain(config)


def load_config(path: str | os.PathLike[str] | None = None, base: Config | None = None) -> Config:
    """Read a TOML config file over ``base`` (default: the defaults); ``None`` gives
    ``base``.

    Raises:
        ConfigError: the file is missing or malformed, or a key is unknown or bad.
    """
    base = base if base is not None else Config.default()
    if path is None:
        return base
    data = read_toml(path, "config file")
    try:
        return config_from_dict(data, base)
    except ConfigError as e:
        raise in_file(e, path) from None


def save_config(config: Config, path: str | os.PathLike[str]) -> None:
    """Validate ``config`` and write it as TOML atomically."""
    config.validate()
    write_toml_atomic(config_to_dict(config), path)
