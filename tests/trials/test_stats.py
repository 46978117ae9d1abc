"""Wilson intervals and the exact McNemar test, against hand-solved values and scipy."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binomtest

from trials.stats import mcnemar_exact, wilson_interval


def test_mcnemar_by_hand() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32)  # all five discordant pairs one way
    assert mcnemar_exact(10, 2) == pytest.approx(2 * (1 + 12 + 66) / 4096)
    assert mcnemar_exact(3, 3) == 1.0
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


@given(st.integers(0, 300), st.integers(0, 300))
def test_mcnemar_is_the_two_sided_binomial_test(a: int, b: int) -> None:
    p = mcnemar_exact(a, b)
    assert p == mcnemar_exact(b, a) and 0.0 < p <= 1.0
    if a + b:
        assert p == pytest.approx(binomtest(min(a, b), a + b, 0.5).pvalue, rel=1e-9, abs=1e-300)


def test_mcnemar_of_thousands_of_pairs_does_not_overflow() -> None:
    assert 0.0 <= mcnemar_exact(1600, 1400) < 1e-3
    assert math.isfinite(mcnemar_exact(5000, 5000))


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(93, 100)
    assert lo == pytest.approx(0.8625, abs=1e-3) and hi == pytest.approx(0.9657, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
