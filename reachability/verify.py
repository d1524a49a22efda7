"""Verification of a tube by closed-loop rollouts: does a start the tube calls safe stay on the runway?

Per condition ``d``, ``n`` states are drawn (``reachability.starts``: by default uniform over
the initially safe box ``|px| < B``, ``py`` in [100, 250] m) and the real closed loop is run
from each for ``T`` (``airsim.loop.rollout.run``: a vision policy renders every control step). The
outcomes are scored by ``reachability.verdicts`` (IoU with the failed starts, false-safe and
false-unsafe rates, each with its Clopper-Pearson bounds); ``rescore`` scores another tube on
the same rollouts at no render cost.

``calibrated_levels(ver)`` turns the deltas into levels, and ``tube.at_level(levels)`` into the
calibrated tube: the deepreach-verification step. Its false-safe rate is then measured on
fresh rollouts (another seed), not on the ones that chose the level, which would score it 0
by construction; ``calibrate_and_verify`` takes both counts before it runs (one look).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsim.camera.sensor import Sensor
from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.loop import rollout
from reachability.sets import ReachableSet
from reachability.starts import SAMPLINGS, Sampling, describe_starts, safe_starts, scored_box, starts
from reachability.verdicts import CONFIDENCE, FORMAT, ConditionCheck, Verification, check, rescore, score

__all__ = [  # the verdicts and starts are re-exported: ``reachability.verify`` stays their one import
    "CONFIDENCE",
    "FORMAT",
    "SAMPLINGS",
    "Calibration",
    "ConditionCheck",
    "Sampling",
    "Verification",
    "calibrate_and_verify",
    "calibrated_levels",
    "check",
    "describe_starts",
    "rescore",
    "roll_failed",
    "safe_starts",
    "score",
    "scored_box",
    "starts",
    "verify",
]


def roll_failed(
    policy: str | Callable[..., Any],
    runway: str,
    condition: str,
    x: np.ndarray,
    horizon: float,
    sensor: Sensor | None,
    resolution: tuple[int, int] | None,
    workers: int,
    progress: bool,
) -> np.ndarray:
    """Whether each rollout from ``x`` left the runway (n,): in this process, or on ``workers`` for a named policy."""
    if isinstance(policy, str):
        from airsim.loop.jobs import run_many

        traj = run_many(
            policy,
            runway,
            condition,
            x,
            horizon=horizon,
            workers=workers,
            resolution=resolution or defaults.RESOLUTION,
        )
        return traj.failed
    traj = rollout.run(
        policy, runway, condition, x, horizon=horizon, sensor=sensor, resolution=resolution, progress=progress
    )
    return traj.failed


def verify(
    tube: ReachableSet,
    policy: str | Callable[..., Any],
    runway: str | None = None,
    conditions: Sequence[str] | None = None,
    n: int = 1000,
    seed: int = 0,
    confidence: float = CONFIDENCE,
    sensor: Sensor | None = None,
    resolution: tuple[int, int] | None = None,
    progress: bool = False,
    sampling: Sampling = "safe-start",
    workers: int = 0,
) -> Verification:
    """Roll ``policy`` out from ``n`` starts per condition and score ``tube`` against the outcomes.

    ``policy`` is a policy object, or a name (``true``, ``gps``, a saved controller's path) that
    ``workers`` processes load and run in chunks (``airsim.loop.jobs.run_many``; the same
    outcomes for any number of workers). ``runway`` defaults to the tube's (and must equal
    it); ``conditions`` to all of the tube's. ``sensor``/``resolution`` go to
    ``airsim.loop.rollout.run`` for policies that need images. ``sampling`` picks the starts
    (module docstring): ``"safe-start"`` (default) is the truth over the initially safe box;
    ``"tube-safe"`` spends every rollout on the false-safe rate (false-unsafe and IoU are then
    not measured).
    """
    if sampling not in SAMPLINGS:
        raise InputError(f"`sampling` must be one of {', '.join(SAMPLINGS)}; got {sampling!r}.")
    d = tube.domain
    if runway is not None and runway != d.runway:
        raise InputError(f"`runway` must be the tube's runway {d.runway!r}; got {runway!r}.")
    if n < 1:
        raise InputError(f"`n` must be >= 1 rollouts per condition; got {n}.")
    if workers < 0:
        raise InputError(f"`workers` must be >= 0 (0: in this process); got {workers}.")
    names = list(conditions) if conditions is not None else list(tube.table.names)
    for c in names:
        tube.check_condition(c)  # unknown conditions fail before any rollout
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    states = {c: starts(tube, c, n, rng, sampling) for c in names}  # drawn in condition order, as before
    if isinstance(
        policy, str
    ):  # every condition on one pool (``run_conditions``: in this process when small)
        from airsim.loop.jobs import run_conditions

        trajs = run_conditions(
            policy,
            d.runway,
            states,
            horizon=d.horizon_s,
            workers=workers,
            resolution=resolution or defaults.RESOLUTION,
        )
        failed = {c: trajs[c].failed for c in names}
    else:
        failed = {
            c: roll_failed(policy, d.runway, c, x, d.horizon_s, sensor, resolution, workers, progress)
            for c, x in states.items()
        }
    meta = {
        "policy": policy if isinstance(policy, str) else getattr(policy, "__name__", type(policy).__name__),
        "rollout_s": time.perf_counter() - t0,
        "workers": workers if isinstance(policy, str) else 0,
        "n_per_condition": n,
        "starts": describe_starts(tube, sampling),
    }
    return score(tube, states, failed, confidence=confidence, seed=seed, sampling=sampling, meta=meta)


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
    workers: int = 0,
    sensor: Sensor | None = None,
) -> Calibration:
    """deepreach-verification's protocol, counts fixed before it runs: ``n_calibrate`` tube-safe rollouts per
    condition (seed ``seed``) choose each level, ``n_verify`` fresh ones (seed ``seed + 1``) test ``{V > level}``.

    ``sensor`` renders every rollout of an in-process policy (one is built per run when None)."""
    first = verify(
        tube,
        policy,
        conditions=conditions,
        n=n_calibrate,
        seed=seed,
        progress=progress,
        sampling="tube-safe",
        workers=workers,
        sensor=sensor,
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
        workers=workers,
        sensor=sensor,
    )
    return Calibration(levels, grown, first, fresh)
