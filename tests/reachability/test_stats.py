"""Exact binomial bounds against closed forms, published intervals and direct sums."""

from __future__ import annotations

import math

import pytest

from reachability.stats import (
    betainc,
    binom_cdf,
    clopper_pearson,
    clopper_pearson_lower,
    clopper_pearson_upper,
)


@pytest.mark.parametrize("x", [0.0, 0.1, 0.37, 0.5, 0.9, 1.0])
def test_betainc_closed_forms(x: float) -> None:
    assert betainc(1, 1, x) == pytest.approx(x, abs=1e-14)
    assert betainc(1, 4.5, x) == pytest.approx(1 - (1 - x) ** 4.5, abs=1e-13)  # I_x(1, b) = 1 - (1 - x)^b
    assert betainc(3.2, 1, x) == pytest.approx(x**3.2, abs=1e-13)  # I_x(a, 1) = x^a
    assert betainc(2.5, 7, x) == pytest.approx(1 - betainc(7, 2.5, 1 - x), abs=1e-13)  # symmetry


def test_betainc_half_of_symmetric() -> None:
    for a in (0.5, 3.0, 40.0, 700.0):
        assert betainc(a, a, 0.5) == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize(("k", "n", "p"), [(0, 5, 0.3), (3, 10, 0.3), (17, 40, 0.55), (99, 200, 0.01)])
def test_binomial_cdf_equals_the_sum(k: int, n: int, p: float) -> None:
    direct = sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))
    assert binom_cdf(k, n, p) == pytest.approx(direct, rel=1e-11, abs=1e-300)


@pytest.mark.parametrize("n", [1, 10, 100, 10_000])
def test_zero_failures_closed_form(n: int) -> None:
    assert clopper_pearson_upper(0, n, 0.95) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-10)  # one-sided
    lo, hi = clopper_pearson(0, n, 0.95)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-10)  # two-sided, alpha / 2
    lo, hi = clopper_pearson(n, n, 0.95)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / n), rel=1e-10)


def test_published_intervals() -> None:
    # R: binom.test(5, 10)$conf.int, binom.test(1, 20)$conf.int
    assert clopper_pearson(5, 10) == pytest.approx((0.187086, 0.812914), abs=1e-6)
    assert clopper_pearson(1, 20) == pytest.approx((0.001265, 0.248733), abs=1e-6)


def test_bound_definition_and_order() -> None:
    for k, n in [(0, 30), (4, 30), (29, 30), (12, 1000)]:
        up = clopper_pearson_upper(k, n)
        assert binom_cdf(k, n, up) == pytest.approx(0.05, abs=1e-9)  # P(K <= k | p_up) = alpha
        assert clopper_pearson_lower(k, n) <= k / n <= up


def test_bad_counts() -> None:
    with pytest.raises(ValueError, match="`k` must be in"):
        clopper_pearson_upper(5, 3)
    with pytest.raises(ValueError, match="`confidence` must be in"):
        clopper_pearson_upper(1, 3, 1.5)
