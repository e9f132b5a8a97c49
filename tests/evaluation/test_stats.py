"""The interval and the test every reported rate carries, against reference values."""

from __future__ import annotations

import math

import pytest

from robograsp.evaluation.stats import Z95, fisher_exact, wilson


def _wilson_by_bisection(k: int, n: int) -> tuple[float, float]:
    """The Wilson interval from its definition: the p where |k/n - p| equals
    z * sqrt(p (1 - p) / n), found by bisection (independent of the closed form)."""
    phat = k / n

    def outside(p: float) -> float:
        return abs(phat - p) - Z95 * math.sqrt(p * (1 - p) / n)

    def root(lo: float, hi: float) -> float:
        for _ in range(200):
            mid = (lo + hi) / 2
            if (outside(lo) > 0) == (outside(mid) > 0):
                lo = mid
            else:
                hi = mid
        return (lo + hi) / 2
    low = 0.0 if k == 0 else root(0.0, phat)
    high = 1.0 if k == n else root(phat, 1.0)
    return low, high


@pytest.mark.parametrize("k,n", [(0, 10), (10, 10), (1, 8), (19, 32), (32, 32), (34, 40),
                                 (4, 32), (150, 320)])
def test_wilson_matches_its_definition(k: int, n: int) -> None:
    low, high = wilson(k, n)
    ref = _wilson_by_bisection(k, n)
    assert low == pytest.approx(ref[0], abs=1e-9) and high == pytest.approx(ref[1], abs=1e-9)
    assert low <= k / n <= high


def test_wilson_known_values_and_bad_input() -> None:
    # 0 of 10 and 10 of 10: the textbook bounds 27.75 % and 72.25 %.
    assert wilson(0, 10).high == pytest.approx(0.2775, abs=1e-4)
    assert wilson(10, 10).low == pytest.approx(0.7225, abs=1e-4)
    # 32 of 32 (the measured DP-without-box PickBig result) is not "100 %" but >= 89 %.
    assert wilson(32, 32).low == pytest.approx(0.8928, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson(5, 4)


@pytest.mark.parametrize("a,an,b,bn,p", [
    (1, 10, 11, 14, 0.0027595),  # R: fisher.test(matrix(c(1, 9, 11, 3), 2, byrow = TRUE))
    (4, 32, 16, 32, 0.0025144),  # the committed PickGoods pooled result (DP vs RoboGrasp)
    (14, 16, 15, 16, 1.0),       # the committed PickBig one: no evidence either way
    (34, 40, 31, 40, 0.56787),   # PickCup
    (0, 5, 0, 5, 1.0),
])
def test_fisher_exact_known_tables(a: int, an: int, b: int, bn: int, p: float) -> None:
    assert fisher_exact(a, an, b, bn) == pytest.approx(p, rel=1e-4)
    assert fisher_exact(b, bn, a, an) == pytest.approx(p, rel=1e-4)  # symmetric


def test_fisher_exact_and_wilson_agree_with_scipy_on_a_grid() -> None:
    stats = pytest.importorskip("scipy.stats")  # an Ultralytics dependency, always here
    for an, bn in ((8, 8), (20, 20), (32, 40)):
        for a in range(0, an + 1, 3):
            for b in range(0, bn + 1, 4):
                ref = stats.fisher_exact([[a, an - a], [b, bn - b]])[1]
                assert fisher_exact(a, an, b, bn) == pytest.approx(ref, rel=1e-9, abs=1e-12)
            ci = stats.binomtest(a, an).proportion_ci(method="wilson")
            assert wilson(a, an) == pytest.approx((ci.low, ci.high), abs=1e-12)
