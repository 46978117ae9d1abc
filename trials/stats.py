"""Statistics of success rates: Wilson intervals and the exact McNemar test.

A success rate k/n from a few hundred seeded layouts moves by a few points by chance
alone, so every rate is quoted with its interval, and two configurations are compared
on the *same* seeds (paired): only the discordant pairs (one succeeded, the other did
not) carry information about the difference, and McNemar's exact test asks how likely
that split is if both were equally good.
"""

from __future__ import annotations

import math

__all__ = ["Z95", "mcnemar_exact", "wilson_interval"]

Z95 = 1.959963984540054
"""The two-sided 95 % quantile of the standard normal."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (default 95 %).

    Args:
        successes: how many succeeded (0 <= successes <= n).
        n: how many were tried; 0 gives the whole range (0, 1).
    """
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of a paired comparison.

    Under the null hypothesis (both equally good) each of the ``only_a + only_b``
    discordant pairs is won by either side with probability 1/2; the p-value is twice
    the smaller binomial tail, at most 1. No discordant pair gives 1.

    Args:
        only_a: pairs where A succeeded and B did not.
        only_b: pairs where B succeeded and A did not.
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"counts must be >= 0, got {only_a}, {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    # P(X <= k) for X ~ Binomial(n, 1/2), summed exactly in integers
    tail = sum(math.comb(n, i) for i in range(k + 1))
    return min(1.0, 2 * tail / (1 << n))
