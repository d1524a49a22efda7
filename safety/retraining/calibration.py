"""Calibrated tubes of several controllers, each tube as the tube stage calibrates one, its rollouts shared.

deepreach-verification's protocol (``reachability.verify.calibrate_and_verify``), counts fixed
before the run: per condition, ``m`` rollouts from the tube's safe set ``{V > 0}`` choose the
level ``max(0, max V over failed starts)``, and ``n`` fresh ones from ``{V > level}`` (another
seed) verify the calibrated tube. A tube's starts are the first ``m`` (then ``n``) of one stream
of uniform draws over the scored box that fall in its safe set: an i.i.d. sample of it, as
``calibrate_and_verify`` draws. Tubes of one controller (the original's NRT over seeds) read one
stream, so a start in several of their safe sets is flown once and scores each of them; the
outcome of a start depends on the controller only. Every controller's first phase flies on one
process pool (with any ``alongside`` jobs), then every second phase on another.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsim.infra import defaults
from airsim.infra.errors import InputError
from reachability.sets import ReachableSet
from reachability.verify import Calibration, Verification, calibrated_levels, score, scored_box
from safety.retraining.fleet import Flight, Job, fly

TRIES = 100  # batches of uniform draws before a too-small safe set is an error


@dataclass(frozen=True)
class TubeGroup:
    """Tubes of one controller (a saved controller's path): their starts come from one shared stream."""

    policy: str
    tubes: tuple[ReachableSet, ...]


@dataclass(frozen=True)
class _Draw:
    """One condition's starts for a group: the union flown (u, 3), and each tube's rows of it, in draw order."""

    states: np.ndarray
    rows: tuple[np.ndarray, ...]


def shared_draw(tubes: Sequence[ReachableSet], condition: str, count: int, rng: np.random.Generator) -> _Draw:
    """The first ``count`` uniform draws over the scored box inside each tube's safe set {V > 0}, from one stream."""
    lo, hi = scored_box(tubes[0])
    batch = max(4 * count, 1024)
    kept: list[np.ndarray] = []
    got = np.zeros(len(tubes), int)
    for _ in range(TRIES):
        x = rng.uniform(lo, hi, size=(batch, 3))
        safe = np.stack([t.value(x, condition) > 0.0 for t in tubes])  # (K, batch)
        rank = got[:, None] + np.cumsum(safe, axis=1)  # (K, batch): this draw's place in each tube's sample
        member = safe & (rank <= count)  # (K, batch)
        need = member.any(axis=0)
        kept.append(np.concatenate([x[need], member[:, need].T], axis=1))  # (k, 3 + K)
        got = np.minimum(got + safe.sum(axis=1), count)
        if (got >= count).all():
            both = np.concatenate(kept)
            return _Draw(both[:, :3], tuple(np.flatnonzero(both[:, 3 + k]) for k in range(len(tubes))))
    raise InputError(
        f"`calibrate_n` needs safe states; a {condition!r} tube called {int(got.min())} of "
        f"{TRIES * batch} uniform states safe, short of {count}."
    )


def _draws(
    groups: Sequence[TubeGroup], conditions: Sequence[str], count: int, seed: int
) -> list[dict[str, _Draw]]:
    """Per group and condition, the shared starts (group ``g`` reads the stream ``(seed, g)``)."""
    out = []
    for g, group in enumerate(groups):
        rng = np.random.default_rng([seed, g])
        out.append({c: shared_draw(group.tubes, c, count, rng) for c in conditions})
    return out


def _jobs(groups: Sequence[TubeGroup], draws: list[dict[str, _Draw]]) -> list[Job]:
    return [
        Flight(grp.policy, grp.tubes[0].domain.runway, c, d.states, grp.tubes[0].domain.horizon_s)
        for grp, dr in zip(groups, draws, strict=True)
        for c, d in dr.items()
    ]


def _scored(
    groups: Sequence[TubeGroup],
    tubes: Sequence[Sequence[ReachableSet]],
    draws: list[dict[str, _Draw]],
    trajs: list[Any],
    seed: int,
) -> list[list[Verification]]:
    """Each tube scored on its own rows of its group's rollouts: a tube-safe Verification per tube."""
    it = iter(trajs)
    out = []
    for grp, group_tubes, dr in zip(groups, tubes, draws, strict=True):
        failed = {c: next(it).failed for c in dr}
        vers = []
        for k, tube in enumerate(group_tubes):
            states = {c: d.states[d.rows[k]] for c, d in dr.items()}
            fails = {c: failed[c][d.rows[k]] for c, d in dr.items()}
            meta = {"policy": grp.policy, "n_per_condition": len(next(iter(states.values())))}
            vers.append(score(tube, states, fails, seed=seed, sampling="tube-safe", meta=meta))
        out.append(vers)
    return out


def calibrate_groups(
    groups: Sequence[TubeGroup],
    conditions: Sequence[str],
    m: int,
    n: int,
    seed: int,
    workers: int = defaults.WORKERS,
    alongside: Sequence[Job] = (),
) -> tuple[list[list[Calibration]], list[Any]]:
    """Every tube of every group calibrated (``m`` tube-safe rollouts choose each level, ``n`` fresh ones from
    {V > level} verify it; seeds ``seed`` and ``seed + 1``), and the results of the ``alongside`` jobs, which fly
    on the first phase's pool. Returns [[Calibration per tube] per group], [result per alongside job]."""
    if m < 1 or n < 1:
        raise InputError(
            f"`calibrate_n` and `verify_n` must be >= 1 rollouts per condition; got {m} and {n}."
        )
    first = _draws(groups, conditions, m, seed)
    jobs = _jobs(groups, first)
    results = fly([*jobs, *alongside], workers)
    chosen = _scored(groups, [g.tubes for g in groups], first, results[: len(jobs)], seed)
    levels = [[calibrated_levels(v) for v in vers] for vers in chosen]
    grown = [
        tuple(t.at_level(lv) for t, lv in zip(g.tubes, lvs, strict=True))
        for g, lvs in zip(groups, levels, strict=True)
    ]
    grown_groups = [TubeGroup(g.policy, ts) for g, ts in zip(groups, grown, strict=True)]
    second = _draws(grown_groups, conditions, n, seed + 1)
    fresh = _scored(grown_groups, grown, second, fly(_jobs(grown_groups, second), workers), seed + 1)
    cals = [
        [Calibration(lv, t, ch, fr) for lv, t, ch, fr in zip(lvs, ts, chs, frs, strict=True)]
        for lvs, ts, chs, frs in zip(levels, grown, chosen, fresh, strict=True)
    ]
    return cals, results[len(jobs) :]
