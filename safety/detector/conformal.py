"""Class-conditional conformal calibration of a failure detector: a threshold with recall >= 1 - alpha.

On ``n`` calibration images that all lead to failure, the nonconformity score of image ``i``
is ``s_i = 1 - sigma(I_i)``. With ``k = ceil((n + 1)(1 - alpha))`` and ``qhat`` the ``k``-th
smallest ``s_i``, the detector flags ``sigma(I) >= 1 - qhat``; a fresh failure from the same
distribution is then flagged with probability at least ``1 - alpha`` (the calibration points
and the new one are exchangeable). Conditional on the calibration set, that recall is
distributed as ``Beta(k, n + 1 - k)``: the reference a held-out test of failures kept out of
calibration (``held_out_recall``) is judged by.
When ``k > n`` no threshold can promise the recall and we refuse: never a threshold returned silently.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from airsim.infra.errors import InputError
from reachability.stats import beta_quantile, betainc, clopper_pearson

log = logging.getLogger(__name__)
DEFAULT_ALPHA = (
    0.005  # recall >= 99.5%, the paper's Table I (qhat 0.981 there); needs >= 199 calibration failures
)


class TooFewFailures(InputError):
    """The calibration set holds too few failures for the requested alpha."""


@dataclass(frozen=True)
class Threshold:
    """A calibrated threshold: flag ``score >= threshold``; ``n`` failures, rank ``k``, ``qhat``, ``alpha``."""

    alpha: float
    n: int
    k: int
    qhat: float

    @property
    def threshold(self) -> float:
        """The detector's flagging level on ``sigma``: ``1 - qhat``."""
        return 1.0 - self.qhat

    def to_json(self) -> dict[str, float | int]:
        return {**asdict(self), "threshold": self.threshold}


def _check_alpha(alpha: float) -> float:
    a = float(alpha)
    if not 0.0 < a < 1.0:
        raise InputError(f"`alpha` must be in (0, 1); got {alpha}.")
    return a


def rank(n: int, alpha: float) -> int:
    """``k = ceil((n + 1)(1 - alpha))``: which order statistic of the failure scores is ``qhat``."""
    a = _check_alpha(alpha)
    # round away float noise before the ceiling: (n + 1)(1 - alpha) is often an integer on paper
    return math.ceil(round((n + 1) * (1.0 - a), 9))


def failures_needed(alpha: float) -> int:
    """The smallest ``n`` with ``k <= n``: ``ceil(1 / alpha) - 1`` failures."""
    a = _check_alpha(alpha)
    n = max(1, math.ceil(round(1.0 / a, 9)) - 1)
    while rank(n, a) > n:
        n += 1
    return n


def calibrate(
    failure_scores: Sequence[float] | np.ndarray, alpha: float, *, probabilities: bool = True
) -> Threshold:
    """The conformal threshold from detector scores ``sigma`` (n,) of failure-only calibration images.

    ``probabilities=False`` accepts any real score where larger means more likely to fail (the
    baselines' prediction error, ensemble variance, SCOD); otherwise scores outside [0, 1] warn.
    """
    raw = np.asarray(failure_scores, np.float64)
    if raw.ndim > 1:
        log.warning(
            "`failure_scores` has shape %s; calibrating on its %d values flattened", raw.shape, raw.size
        )
    s = raw.ravel()
    a = _check_alpha(alpha)
    outside = int(((s < 0) | (s > 1)).sum()) if probabilities and np.isfinite(s).all() else 0
    if outside:
        log.warning(
            "%d of %d `failure_scores` lie outside [0, 1]: sigma is a probability; is this a logit?",
            outside,
            len(s),
        )
    if len(s) == 0 or not np.isfinite(s).all():
        raise InputError(
            f"`failure_scores` must be a non-empty array of finite scores; got {len(s)} values, "
            f"{int((~np.isfinite(s)).sum())} not finite."
        )
    n = len(s)
    k = rank(n, a)
    if k > n:
        raise TooFewFailures(
            f"alpha = {a:g} needs at least {failures_needed(a)} calibration failures; got {n}: "
            "render more failures or raise alpha."
        )
    nonconformity = np.sort(1.0 - s)  # (n,)
    return Threshold(alpha=a, n=n, k=k, qhat=float(nonconformity[k - 1]))


def qhat_curve(failure_scores: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    """``qhat`` (len(alphas),) for each alpha; NaN where the set is too small for that alpha."""
    out = np.full(len(alphas), np.nan)
    for i, a in enumerate(alphas):
        with contextlib.suppress(TooFewFailures):
            out[i] = calibrate(failure_scores, float(a)).qhat
    return out


def rank_spread_over_halvings(
    failure_scores: np.ndarray, alpha: float, n_cal: int, repeats: int = 1000, seed: int = 0
) -> np.ndarray:
    """The spread of the calibration ranks: recall (repeats,) on the rest of one fixed pool after
    ``repeats`` random re-splits with ``n_cal`` for calibration.

    Only the scores' ranks enter, so any pool of distinct scores gives the same figures (its Beta
    reference): a check of the rank arithmetic, not of the guarantee. The guarantee is tested on
    failures kept out of calibration (``held_out_recall``).
    """
    s = np.asarray(failure_scores, np.float64).ravel()
    if not 1 <= n_cal < len(s):
        raise InputError(f"`n_cal` must be in [1, {len(s) - 1}] (leaving failures to test); got {n_cal}.")
    rng = np.random.default_rng(seed)
    out = np.empty(repeats)
    for r in range(repeats):
        perm = rng.permutation(len(s))
        th = calibrate(s[perm[:n_cal]], alpha).threshold
        out[r] = float((s[perm[n_cal:]] >= th).mean())
    return out


@dataclass(frozen=True)
class HeldOutRecall:
    """Recall of a threshold on ``n`` held-out failures, its two-sided Clopper-Pearson interval, and
    ``p_low``: the chance, were the held-out failures exchangeable with the calibration ones, of a recall
    this low or lower (the beta-binomial of ``Beta(k, n_cal + 1 - k)`` over ``n``)."""

    n: int
    flagged: int
    recall: float
    interval: tuple[float, float]
    p_low: float
    confidence: float

    def holds(self, alpha: float) -> bool:
        """Whether the interval reaches the promised recall ``1 - alpha`` (the guarantee is not refuted)."""
        return self.interval[1] >= 1.0 - alpha


def held_out_recall(
    threshold: Threshold, held_out_scores: np.ndarray, confidence: float = 0.95
) -> HeldOutRecall:
    """The guarantee tested where it can fail: ``threshold`` on failures ``held_out_scores`` (m,) kept out of its
    calibration (other states of the same runways and conditions)."""
    s = np.asarray(held_out_scores, np.float64).ravel()
    if len(s) == 0:
        raise InputError("`held_out_scores` must hold at least one held-out failure; got none.")
    hit = int((s >= threshold.threshold).sum())
    ref = BetaReference.of(threshold.n, threshold.alpha, held_out=len(s))
    return HeldOutRecall(
        n=len(s),
        flagged=hit,
        recall=hit / len(s),
        interval=clopper_pearson(hit, len(s), confidence),
        p_low=ref.cdf(hit / len(s)),
        confidence=confidence,
    )


@dataclass(frozen=True)
class BetaReference:
    """The distribution of recall given the calibration set: ``Beta(k, n + 1 - k)``.

    Measured on ``m`` held-out failures, the recall is ``X / m`` with ``X`` beta-binomial
    (``m``, ``k``, ``n + 1 - k``): the Beta widened by the finite test set. ``held_out``
    picks that form.
    """

    a: float
    b: float
    held_out: int | None = None

    @classmethod
    def of(cls, n: int, alpha: float, held_out: int | None = None) -> BetaReference:
        k = rank(n, alpha)
        if k > n:
            raise TooFewFailures(
                f"alpha = {alpha:g} needs at least {failures_needed(alpha)} failures; got {n}."
            )
        if held_out is not None and held_out < 1:
            raise InputError(f"`held_out` must be >= 1 failures; got {held_out}.")
        return cls(float(k), float(n + 1 - k), held_out)

    @property
    def mean(self) -> float:
        return self.a / (self.a + self.b)

    def _pmf(self) -> np.ndarray:
        m = int(self.held_out or 0)
        x = np.arange(m + 1)
        lg = np.vectorize(math.lgamma)
        log_c = lg(m + 1) - lg(x + 1) - lg(m - x + 1)
        log_b = lg(x + self.a) + lg(m - x + self.b) - lg(m + self.a + self.b)
        log_b0 = math.lgamma(self.a) + math.lgamma(self.b) - math.lgamma(self.a + self.b)
        p = np.exp(log_c + log_b - log_b0)
        return p / p.sum()  # (m + 1,)

    def quantile(self, q: float) -> float:
        """The ``q``-quantile of recall."""
        if self.held_out is None:
            return beta_quantile(q, self.a, self.b)
        cdf = np.cumsum(self._pmf())
        return float(np.searchsorted(cdf, q - 1e-12) / self.held_out)

    def cdf(self, x: float) -> float:
        """``P(recall <= x)``."""
        if self.held_out is None:
            return betainc(self.a, self.b, min(max(x, 0.0), 1.0))
        m = self.held_out
        return float(self._pmf()[: math.floor(x * m + 1e-9) + 1].sum())
