"""The one gear mapping: round trips on the tables, signs, limits."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.config import Config
from core.world import MotionCommand
from hw.gears import STOP_GEARS, STRAIGHT, Gears, steady_values, to_gears

FISH = Config.default().fish


def test_stop_gears() -> None:
    assert STOP_GEARS == Gears(0, 7, 0)
    assert to_gears(MotionCommand(0.0, 0.0), FISH) == STOP_GEARS
    assert steady_values(STOP_GEARS, FISH) == (0.0, 0.0)


@pytest.mark.parametrize("gear", range(16))
def test_speed_round_trip_on_every_table_value(gear: int) -> None:
    v = FISH.speed_table_mm_s[gear] / 1000.0
    g = to_gears(MotionCommand(v, 0.0), FISH)
    # gear 15 repeats gear 14, so compare steady values, and the lower gear wins ties
    assert steady_values(g, FISH)[0] == pytest.approx(v)
    assert g.speed_gear <= gear


def test_speed_table_is_not_monotonic_at_13_and_nearest_still_wins() -> None:
    table = FISH.speed_table_mm_s
    assert table[13] < table[12]
    assert to_gears(MotionCommand(table[13] / 1000.0, 0.0), FISH).speed_gear == 13
    assert to_gears(MotionCommand(table[12] / 1000.0, 0.0), FISH).speed_gear == 12
    # between 12 (295.7) and 14 (303.7), above both 13 and 12
    assert to_gears(MotionCommand(0.2995, 0.0), FISH).speed_gear == 12
    assert to_gears(MotionCommand(0.302, 0.0), FISH).speed_gear == 14


@pytest.mark.parametrize("gear", range(15))
def test_turn_round_trip_on_every_normal_table_value(gear: int) -> None:
    rate = FISH.turn_table_rad_s[gear]
    g = to_gears(MotionCommand(0.1, rate), FISH)
    assert (g.direction_gear, g.turn_mode) == (gear, 0)
    assert steady_values(g, FISH)[1] == pytest.approx(rate)


def test_sharp_mode_only_beyond_the_normal_gears() -> None:
    f = FISH.sharp_turn_factor
    table = FISH.turn_table_rad_s
    left_max, right_max = max(table), min(table)
    # every sharp value beyond the normal range round-trips to sharp mode
    for gear, rate in enumerate(table):
        sharp = rate * f
        if sharp > left_max or sharp < right_max:
            g = to_gears(MotionCommand(0.1, sharp), FISH)
            assert (g.direction_gear, g.turn_mode) == (gear, 1)
            assert steady_values(g, FISH)[1] == pytest.approx(sharp)
    # inside the normal range, normal mode even if a sharp gear were nearer
    inside = table[5] * f  # 0.1176: a sharp gear 5 value, but normal gear 4 is near
    assert to_gears(MotionCommand(0.1, inside), FISH).turn_mode == 0
    # just beyond the strongest normal gear, the strongest normal gear is still nearer
    g = to_gears(MotionCommand(0.1, left_max + 0.01), FISH)
    assert (g.direction_gear, g.turn_mode) == (0, 0)
    # far beyond: the sharpest gear
    g = to_gears(MotionCommand(0.1, 10.0), FISH)
    assert (g.direction_gear, g.turn_mode) == (0, 1)
    g = to_gears(MotionCommand(0.1, -10.0), FISH)
    assert (g.direction_gear, g.turn_mode) == (14, 1)


def test_left_is_below_seven_positive_rate() -> None:
    assert to_gears(MotionCommand(0.1, 0.2), FISH).direction_gear < STRAIGHT
    assert to_gears(MotionCommand(0.1, -0.2), FISH).direction_gear > STRAIGHT
    assert steady_values(Gears(5, 2, 0), FISH)[1] > 0.0
    assert steady_values(Gears(5, 12, 1), FISH)[1] < 0.0


rates = st.floats(-2.0, 2.0, allow_nan=False)
speeds = st.floats(-1.0, 1.0, allow_nan=False)


@given(speeds, rates)
def test_gears_in_range_never_negative_speed(speed: float, rate: float) -> None:
    g = to_gears(MotionCommand(speed, rate), FISH)
    assert g.in_range
    v, w = steady_values(g, FISH)
    assert v >= 0.0
    if speed <= 0.0:
        assert g.speed_gear == 0
    # the direction has the sign of the asked rate (or straight)
    assert w * rate >= 0.0
    if rate == 0.0:
        assert (g.direction_gear, g.turn_mode) == (STRAIGHT, 0)


@given(rates, rates)
def test_direction_is_monotonic_in_the_asked_rate(a: float, b: float) -> None:
    lo, hi = min(a, b), max(a, b)
    w_lo = steady_values(to_gears(MotionCommand(0.1, lo), FISH), FISH)[1]
    w_hi = steady_values(to_gears(MotionCommand(0.1, hi), FISH), FISH)[1]
    assert w_lo <= w_hi + 1e-12


@given(speeds, rates)
def test_nearest_normal_gear_when_reachable(speed: float, rate: float) -> None:
    table = FISH.turn_table_rad_s
    if not min(table) <= rate <= max(table):
        return
    g = to_gears(MotionCommand(speed, rate), FISH)
    assert g.turn_mode == 0
    err = abs(table[g.direction_gear] - rate)
    assert all(err <= abs(r - rate) + 1e-12 for r in table)


def test_other_tables_are_used() -> None:
    fish = dataclasses.replace(FISH, sharp_turn_factor=2.0)
    g = to_gears(MotionCommand(0.0, 0.7), fish)
    assert (g.direction_gear, g.turn_mode) == (0, 1)
    assert steady_values(g, fish)[1] == pytest.approx(0.7104)


def test_non_finite_and_out_of_range() -> None:
    with pytest.raises(ValueError):
        to_gears(MotionCommand(math.nan, 0.0), FISH)
    with pytest.raises(ValueError):
        to_gears(MotionCommand(0.1, math.inf), FISH)
    assert not Gears(16, 7, 0).in_range
    with pytest.raises(ValueError):
        steady_values(Gears(0, 15, 0), FISH)
