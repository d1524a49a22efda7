"""Verification of a tube by closed-loop rollouts: how often it calls safe a state that fails.

Per condition ``d``, ``n`` states are drawn uniformly over the tube's domain (or over its safe
set ``{V > 0}``, ``sampling="tube-safe"``) and the real closed loop is run from each for ``T``
(``airsim.rollout.run``: a vision policy renders every control step). With ``A = {V <= 0}``
the tube and ``F`` the states whose rollout left the runway::

    false-safe rate   = |F \\ A| / |not A|               (of the states the tube calls safe)
    false-unsafe rate = |A \\ F| / |A and |px| < B|      (of the initially safe states it calls unsafe)

each with a one-sided 95% Clopper–Pearson upper bound (``reachability.stats``). States already
in the failure set ``|px| >= B`` lie in every tube and fail at once, so they are left out of the
false-unsafe denominator. ``delta = max V over failed starts`` is the smallest level whose
super-level set ``{V > delta}`` held no failure on these rollouts (``delta <= 0`` when the tube
was conservative; ``None`` when nothing failed).

``calibrated_levels(ver)`` turns those into levels, and ``tube.at_level(levels)`` into the
calibrated tube: the deepreach-verification step. Its false-safe rate is then measured on
fresh rollouts (another seed), not on the ones that chose the level, which would score it 0
by construction.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from airsim import rollout
from airsim.errors import InputError
from airsim.sensor import Sensor
from reachability.sets import ReachableSet
from reachability.stats import clopper_pearson_upper

CONFIDENCE = 0.95
Sampling = Literal["domain", "tube-safe"]
SAMPLINGS = ("domain", "tube-safe")


@dataclass(frozen=True)
class ConditionCheck:
    """Rollout verdicts of one condition."""

    condition: str
    n: int  # rollouts
    n_failed: int  # rollouts that left the runway within T
    n_tube_safe: int  # states with V > 0
    n_tube_unsafe_on_runway: int  # states with V <= 0 and |px| < B
    false_safe: int  # V > 0 but failed
    false_unsafe: int  # V <= 0, |px| < B, but did not fail
    false_safe_rate: float
    false_safe_upper: float  # one-sided CONFIDENCE Clopper–Pearson upper bound
    false_unsafe_rate: float
    false_unsafe_upper: float
    delta: float | None  # max V over failed starts: {V > delta} held no failure


@dataclass
class Verification:
    """Per-condition rollout checks of a tube, with the sampled states, values and outcomes."""

    checks: dict[str, ConditionCheck]
    states: dict[str, np.ndarray]  # (n, 3) per condition
    values: dict[str, np.ndarray]  # (n,) V [m]
    failed: dict[str, np.ndarray]  # (n,) bool
    confidence: float = CONFIDENCE
    seed: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "confidence": self.confidence,
            "bound": "one-sided Clopper-Pearson upper",
            "seed": self.seed,
            "conditions": {k: asdict(v) for k, v in self.checks.items()},
        }


def _rate(k: int, n: int, confidence: float) -> tuple[float, float]:
    if n == 0:
        return float("nan"), 1.0
    return k / n, clopper_pearson_upper(k, n, confidence)


def check(
    values: np.ndarray,
    failed: np.ndarray,
    on_runway: np.ndarray,
    condition: str,
    confidence: float = CONFIDENCE,
) -> ConditionCheck:
    """The verdict counts and bounds of values (n,) [m] against rollout outcomes failed (n,), on_runway (n,)."""
    safe = values > 0.0  # (n,)
    unsafe_rw = ~safe & on_runway  # (n,)
    fs, fu = int((safe & failed).sum()), int((unsafe_rw & ~failed).sum())
    fs_rate, fs_up = _rate(fs, int(safe.sum()), confidence)
    fu_rate, fu_up = _rate(fu, int(unsafe_rw.sum()), confidence)
    return ConditionCheck(
        condition=condition,
        n=len(values),
        n_failed=int(failed.sum()),
        n_tube_safe=int(safe.sum()),
        n_tube_unsafe_on_runway=int(unsafe_rw.sum()),
        false_safe=fs,
        false_unsafe=fu,
        false_safe_rate=fs_rate,
        false_safe_upper=fs_up,
        false_unsafe_rate=fu_rate,
        false_unsafe_upper=fu_up,
        delta=float(values[failed].max()) if failed.any() else None,
    )


def _draw(
    tube: ReachableSet, condition: str, n: int, rng: np.random.Generator, tries: int = 100
) -> np.ndarray:
    """``n`` states (n, 3) uniform over the tube's safe set ``{V > 0}`` (rejection from the domain)."""
    d = tube.domain
    kept: list[np.ndarray] = []
    got = 0
    for _ in range(tries):
        x = rng.uniform(d.lower, d.upper, size=(max(4 * n, 1024), 3))
        kept.append(x[tube.value(x, condition) > 0.0])
        got += len(kept[-1])
        if got >= n:
            return np.concatenate(kept)[:n]
    raise InputError(
        f"`sampling='tube-safe'` needs safe states; the {condition!r} tube called {got} of "
        f"{tries * max(4 * n, 1024)} uniform states safe, short of n = {n}."
    )


def verify(
    tube: ReachableSet,
    policy: Callable[..., Any],
    runway: str | None = None,
    conditions: Sequence[str] | None = None,
    n: int = 1000,
    seed: int = 0,
    confidence: float = CONFIDENCE,
    sensor: Sensor | None = None,
    resolution: tuple[int, int] | None = None,
    progress: bool = False,
    sampling: Sampling = "domain",
) -> Verification:
    """Roll ``policy`` out from ``n`` uniform states per condition and score ``tube`` against the outcomes.

    ``runway`` defaults to the tube's (and must equal it); ``conditions`` to all of the tube's.
    ``sensor``/``resolution`` go to ``airsim.rollout.run`` for policies that need images.
    ``sampling="tube-safe"`` draws the states uniformly from the tube's safe set ``{V > 0}``
    instead of the domain: the false-safe rate is a rate over that set, so every rollout
    counts towards its bound (where the tube fills most of the domain, as at night, a
    uniform draw wastes most rollouts); false-unsafe is then not measured.
    """
    if sampling not in SAMPLINGS:
        raise InputError(f"`sampling` must be one of {', '.join(SAMPLINGS)}; got {sampling!r}.")
    d = tube.domain
    if runway is not None and runway != d.runway:
        raise InputError(f"`runway` must be the tube's runway {d.runway!r}; got {runway!r}.")
    if n < 1:
        raise InputError(f"`n` must be >= 1 rollouts per condition; got {n}.")
    names = list(conditions) if conditions is not None else list(tube.table.names)
    for c in names:
        tube.table.index(c)  # unknown conditions fail before any rollout
    rng = np.random.default_rng(seed)
    checks, states, values, failed = {}, {}, {}, {}
    for c in names:
        x = _draw(tube, c, n, rng) if sampling == "tube-safe" else rng.uniform(d.lower, d.upper, (n, 3))
        traj = rollout.run(
            policy,
            d.runway,
            c,
            x,
            horizon=d.horizon_s,
            sensor=sensor,
            resolution=resolution,
            progress=progress,
        )
        v = tube.value(x, c)  # (n,)
        on_runway = np.abs(x[:, 0]) < d.half_width_m
        checks[c] = check(v, traj.failed, on_runway, c, confidence)
        states[c], values[c], failed[c] = x, v, traj.failed
    return Verification(
        checks=checks, states=states, values=values, failed=failed, confidence=confidence, seed=seed
    )


def calibrated_levels(ver: Verification) -> dict[str, float]:
    """Per condition, the level [m] above which these rollouts held no failure: ``max(delta, 0)``.

    0 where nothing failed or every failure was already inside the tube. ``tube.at_level`` of
    them is the calibrated tube; verify it on rollouts of another seed.
    """
    return {c: max(k.delta, 0.0) if k.delta is not None else 0.0 for c, k in ver.checks.items()}


@dataclass
class Calibration:
    """A calibrated tube and how it was made: the rollouts that chose the levels, and the fresh ones that test it."""

    levels: dict[str, float]  # condition -> level [m]
    tube: ReachableSet  # {V <= level}
    chosen_by: Verification  # the tube-safe rollouts that chose the levels
    verified_by: Verification  # fresh tube-safe rollouts (another seed) of the calibrated tube


def calibrate_and_verify(
    tube: ReachableSet,
    policy: Any,
    conditions: Sequence[str],
    n_calibrate: int,
    n_verify: int,
    seed: int,
    *,
    progress: bool = False,
) -> Calibration:
    """deepreach-verification's protocol, counts fixed before it runs: ``n_calibrate`` tube-safe rollouts per
    condition (seed ``seed``) choose each level, ``n_verify`` fresh ones (seed ``seed + 1``) test ``{V > level}``."""
    first = verify(
        tube, policy, conditions=conditions, n=n_calibrate, seed=seed, progress=progress, sampling="tube-safe"
    )
    levels = calibrated_levels(first)
    grown = tube.at_level(levels)
    fresh = verify(
        grown,
        policy,
        conditions=conditions,
        n=n_verify,
        seed=seed + 1,
        progress=progress,
        sampling="tube-safe",
    )
    return Calibration(levels, grown, first, fresh)
