"""The one mapping between the controller's motion commands and the fish's radio gears.

A fish takes a speed gear 0-15 (0 = stop), a direction gear 0-14 (7 = straight, below 7
turns left, further from 7 = sharper) and a turn mode (0 normal, 1 sharp). Each gear has
a steady value in the configuration's tables (``FishConfig.speed_table_mm_s`` and
``FishConfig.turn_table_rad_s``, positive turn rate = left/CCW); sharp mode multiplies the
direction gear's turn rate by ``FishConfig.sharp_turn_factor``.

The simulator and the real radio both go through :func:`to_gears`, so a command means the
same thing on the tank and in simulation; :func:`steady_values` is the inverse the
simulator integrates toward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.config import FishConfig
from core.world import MotionCommand

__all__ = ["Gears", "STOP_GEARS", "STRAIGHT", "steady_values", "to_gears"]

STRAIGHT = 7
"""The direction gear that swims straight."""


@dataclass(frozen=True, slots=True)
class Gears:
    """One radio command for one fish.

    Attributes:
        speed_gear: 0-15, 0 = stop.
        direction_gear: 0-14, 7 = straight, 0-6 turn left, 8-14 turn right.
        turn_mode: 0 = normal turn, 1 = sharp turn.

    Values are not range-checked here: the radio codec rejects frames a fish would refuse
    and names the field, and tests build out-of-range gears on purpose.
    """

    speed_gear: int
    direction_gear: int
    turn_mode: int = 0

    @property
    def in_range(self) -> bool:
        """True when every field is one a fish accepts."""
        return (
            0 <= self.speed_gear <= 15
            and 0 <= self.direction_gear <= 14
            and self.turn_mode in (0, 1)
        )


STOP_GEARS = Gears(0, STRAIGHT, 0)
"""Speed gear 0, straight, normal mode: what every fish gets on STOP."""


def steady_values(g: Gears, fish: FishConfig) -> tuple[float, float]:
    """The steady forward speed [m/s] and turn rate [rad/s, positive left] of gears ``g``.

    Raises:
        ValueError: a gear is out of range.
    """
    if not g.in_range:
        raise ValueError(f"gears out of range: {g}")
    speed = fish.speed_table_mm_s[g.speed_gear] / 1000.0
    turn = fish.turn_table_rad_s[g.direction_gear]
    if g.turn_mode == 1:
        turn *= fish.sharp_turn_factor
    return speed, turn


def to_gears(cmd: MotionCommand, fish: FishConfig) -> Gears:
    """The gears whose steady values are nearest the command.

    Speed: the gear whose steady speed is nearest ``cmd.speed`` (the table need not be
    monotonic: the defaults dip at gear 13); ties go to the lower gear; a speed <= 0 is
    gear 0. Direction: the normal-mode gear whose steady turn rate is nearest
    ``cmd.turn_rate``; sharp mode is chosen only when the asked rate lies beyond the
    strongest normal gear on that side and a sharp gear comes nearer to it. A zero turn
    rate is always gear 7 (straight), normal mode.

    Args:
        cmd: forward speed [m/s] and turn rate [rad/s, positive = left].
        fish: the fish configuration holding the tables.

    Raises:
        ValueError: the command is not finite.
    """
    speed, rate = cmd.speed, cmd.turn_rate
    if not (math.isfinite(speed) and math.isfinite(rate)):
        raise ValueError(f"motion command must be finite, got {cmd}")

    speed_gear = 0
    if speed > 0.0:
        target_mm_s = speed * 1000.0
        table = fish.speed_table_mm_s
        best = abs(table[0] - target_mm_s)
        for g in range(1, len(table)):
            err = abs(table[g] - target_mm_s)
            if err < best:  # strict: ties keep the lower gear
                best, speed_gear = err, g

    turns = fish.turn_table_rad_s
    direction_gear, mode = STRAIGHT, 0
    if rate != 0.0:
        best = abs(rate)  # error of going straight
        for g, r in enumerate(turns):
            err = abs(r - rate)
            if err < best:
                best, direction_gear = err, g
        strongest = max(turns) if rate > 0.0 else min(turns)
        if abs(rate) > abs(strongest):
            # beyond what normal gears reach: try sharp mode on the same side only
            factor = fish.sharp_turn_factor
            for g, r in enumerate(turns):
                if r == 0.0 or (r > 0.0) != (rate > 0.0):
                    continue
                err = abs(r * factor - rate)
                if err < best:
                    best, direction_gear, mode = err, g, 1
    return Gears(speed_gear, direction_gear, mode)
