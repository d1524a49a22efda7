"""Exact binomial confidence bounds (Clopper–Pearson) without scipy.

For ``k`` events in ``n`` independent trials with rate ``p``, ``P(K <= k) = I_{1-p}(n - k, k + 1)``
with ``I_x(a, b)`` the regularised incomplete beta function. The one-sided upper bound at
confidence ``1 - alpha`` is the ``p`` at which seeing ``k`` or fewer events has probability
``alpha``::

    p_up(k, n) = the p with I_p(k + 1, n - k) = 1 - alpha      (p_up = 1 when k = n)

so ``P(p <= p_up) >= 1 - alpha`` for every ``p``. For ``k = 0`` it is ``1 - alpha^(1/n)``. The
two-sided interval puts ``alpha / 2`` on each side. ``I_x`` is evaluated with its continued
fraction (modified Lentz) and inverted by bisection, to about 1e-12.
"""

from __future__ import annotations

import math

from airsim.infra.errors import InputError

_EPS = 1e-15
_TINY = 1e-300


def _check_counts(k: int, n: int) -> None:
    if n < 1 or not 0 <= k <= n:
        raise InputError(f"`k` must be in [0, n] and `n` >= 1; got k={k}, n={n}.")


def _beta_cf(a: float, b: float, x: float) -> float:
    """Continued fraction of ``I_x(a, b)`` (Numerical Recipes ``betacf``), modified Lentz."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, 10_000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > _TINY else _TINY)
        c = 1.0 + aa / c
        c = c if abs(c) > _TINY else _TINY
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > _TINY else _TINY)
        c = 1.0 + aa / c
        c = c if abs(c) > _TINY else _TINY
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            return h
    raise RuntimeError(f"incomplete beta continued fraction did not converge for a={a}, b={b}, x={x}")


def betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta ``I_x(a, b) = B(x; a, b) / B(a, b)`` for ``a, b > 0``, ``x in [0, 1]``."""
    if not (a > 0 and b > 0):
        raise InputError(f"`a` and `b` must be > 0; got a={a}, b={b}.")
    if not 0.0 <= x <= 1.0:
        raise InputError(f"`x` must be in [0, 1]; got {x}.")
    if x == 0.0 or x == 1.0:
        return x
    ln_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(ln_front)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_cf(a, b, x) / a
    return 1.0 - front * _beta_cf(b, a, 1.0 - x) / b


def binom_cdf(k: int, n: int, p: float) -> float:
    """``P(K <= k)`` for ``K ~ Binomial(n, p)``: ``I_{1-p}(n - k, k + 1)``."""
    _check_counts(k, n)
    if k == n:
        return 1.0
    return betainc(n - k, k + 1, 1.0 - p)


def _beta_quantile(q: float, a: float, b: float) -> float:
    """The x in [0, 1] with ``I_x(a, b) = q``, by bisection (I_x is increasing in x)."""
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if betainc(a, b, mid) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return 0.5 * (lo + hi)


def beta_quantile(q: float, a: float, b: float) -> float:
    """The ``q``-quantile of ``Beta(a, b)``: the x with ``I_x(a, b) = q``."""
    if not 0.0 <= q <= 1.0:
        raise InputError(f"`q` must be in [0, 1]; got {q}.")
    if not (a > 0 and b > 0):
        raise InputError(f"`a` and `b` must be > 0; got a={a}, b={b}.")
    return _beta_quantile(q, a, b)


def clopper_pearson_upper(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound on a rate after ``k`` events in ``n`` trials (``P(p <= bound) >= confidence``)."""
    _check_counts(k, n)
    if not 0.0 < confidence < 1.0:
        raise InputError(f"`confidence` must be in (0, 1); got {confidence}.")
    if k == n:
        return 1.0
    return _beta_quantile(confidence, k + 1, n - k)


def clopper_pearson_lower(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided lower confidence bound on a rate after ``k`` events in ``n`` trials."""
    _check_counts(k, n)
    if not 0.0 < confidence < 1.0:
        raise InputError(f"`confidence` must be in (0, 1); got {confidence}.")
    if k == 0:
        return 0.0
    return _beta_quantile(1.0 - confidence, k, n - k + 1)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper–Pearson interval ``(lower, upper)``, ``(1 - confidence) / 2`` on each side."""
    side = 1.0 - (1.0 - confidence) / 2.0
    return clopper_pearson_lower(k, n, side), clopper_pearson_upper(k, n, side)
