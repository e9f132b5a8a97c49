"""The statistics every success rate in a report carries: a Wilson 95 % interval, and an
exact test of one model against another on the same placements.

Pure Python on purpose (no SciPy in the stack): the sums are small (n is a few hundred
rollouts at most), and exact arithmetic on binomial coefficients keeps p-values exact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


class Interval(NamedTuple):
    low: float
    high: float


def wilson(successes: int, n: int, z: float = Z95) -> Interval:
    """The Wilson score interval of a binomial proportion successes / n, as fractions.
    (0, 1) for n == 0: no rollouts say nothing."""
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return Interval(0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # Exact ends where the data sit at a bound (rounding would put 0/n above 0).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(low, high)


def fisher_exact(a_success: int, a_n: int, b_success: int, b_n: int) -> float:
    """Two-sided p-value of Fisher's exact test that two success rates are equal:
    the probability, under the hypergeometric law with all margins fixed, of a table at
    most as likely as the one seen (R's `fisher.test`, SciPy's `fisher_exact`)."""
    for k, n in ((a_success, a_n), (b_success, b_n)):
        if n < 0 or not 0 <= k <= n:
            raise ValueError(f"need 0 <= successes <= n, got {k} of {n}")
    successes, total = a_success + b_success, a_n + b_n
    if total == 0:
        return 1.0
    lo, hi = max(0, successes - b_n), min(successes, a_n)
    denominator = math.comb(total, successes)

    def prob(k: int) -> float:
        return math.comb(a_n, k) * math.comb(b_n, successes - k) / denominator

    seen = prob(a_success)
    # A relative tolerance, as R uses, so tables as likely as the one seen are included
    # despite floating-point noise.
    p = sum(q for k in range(lo, hi + 1) if (q := prob(k)) <= seen * (1 + 1e-7))
    return min(1.0, p)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided p-value of McNemar's exact test for paired outcomes: two models on the
    same placements, `only_a` rollouts won by A alone and `only_b` by B alone (the pairs
    they agree on carry no information about which is better). Under "equally good" each
    discordant pair goes either way with probability 1/2, so this is the two-sided exact
    binomial test of only_a in only_a + only_b at 1/2 (R's `binom.test`, `mcnemar.exact`).
    More powerful than Fisher on pooled rates when most placements are won or lost by
    both."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"need counts >= 0, got {only_a} and {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1))
    return min(1.0, 2 * tail / 2 ** n)
