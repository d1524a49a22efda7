"""The paper's two directions between conditions: starts that fail by day and not at night, and vice versa.

Its Fig. 4: from one start the network mistakes a side-stripe marking for the centreline by day
and steers off, while at night the marking is too dark to mislead it; from another, at night the
centreline cannot be seen and the aircraft leaves the runway. To compare two conditions ``a``
and ``b`` from the *same* starts, each condition's verification starts are rolled out under the
other condition too (the vision loop, as ``reachability.verify`` runs it), so that every start of
the pool (``a``'s starts then ``b``'s, on the runway) has an outcome under both::

    a-only = {x : fails under a} \\ {x : fails under b}      b-only = the other way round
    share  = |a-only| / |pool|                             (two-sided 95% Clopper-Pearson)

Each direction also keeps, per start, whether the true-state loop fails from it, so that a
figure can prefer a start that only vision loses (``pick``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.loop import rollout
from airsim.loop.rollout import Trajectories
from airsim.taxinet.controller import TrueStateController
from reachability.stats import clopper_pearson
from reachability.verdicts import Verification
from reachability.verify import roll_failed


@dataclass(frozen=True)
class Direction:
    """Starts that fail under ``fails`` and hold under ``holds`` (vision loop), out of a shared pool."""

    fails: str
    holds: str
    starts: np.ndarray  # (k, 3) (px [m], py [m], theta [deg])
    true_failed: np.ndarray  # (k,) bool: whether the true-state loop fails from each
    n_pool: int  # starts rolled out under both conditions (on the runway)
    share: float  # k / n_pool
    ci: tuple[float, float]  # two-sided Clopper-Pearson

    @property
    def count(self) -> int:
        return len(self.starts)

    def to_json(self) -> dict[str, Any]:
        return {
            "fails": self.fails,
            "holds": self.holds,
            "starts": [[round(float(v), 4) for v in x] for x in self.starts],
            "true_failed": [bool(t) for t in self.true_failed],
            "n_pool": self.n_pool,
            "count": self.count,
            "share": None if np.isnan(self.share) else self.share,
            "ci": [self.ci[0], self.ci[1]],
        }


def directions(
    states: np.ndarray,
    failed_a: np.ndarray,
    failed_b: np.ndarray,
    true_failed: np.ndarray,
    pair: tuple[str, str],
    half_width_m: float,
    confidence: float = 0.95,
) -> tuple[Direction, Direction]:
    """(a-only, b-only) of a pool of starts (n, 3) with each loop's outcome (n,) under ``a`` and ``b``."""
    x = np.asarray(states, np.float64)
    fa, fb, ft = (np.asarray(v, bool) for v in (failed_a, failed_b, true_failed))
    if not (len(x) == len(fa) == len(fb) == len(ft)):
        raise InputError(
            f"`states` and the outcomes must have one row per start; got {len(x)}, {len(fa)}, {len(fb)}, {len(ft)}."
        )
    on = np.abs(x[:, 0]) < half_width_m  # (n,) the pool: starts on the runway
    n = int(on.sum())

    def one(fails: str, holds: str, mask: np.ndarray) -> Direction:
        k = int(mask.sum())
        return Direction(
            fails=fails,
            holds=holds,
            starts=x[mask],
            true_failed=ft[mask],
            n_pool=n,
            share=k / n if n else float("nan"),
            ci=clopper_pearson(k, n, confidence) if n else (0.0, 1.0),
        )

    a, b = pair
    return one(a, b, on & fa & ~fb), one(b, a, on & fb & ~fa)


def crossed(
    ver: Verification,
    policy: str | Callable[..., Any],
    pair: tuple[str, str],
    true_failed: dict[str, np.ndarray],
    half_width_m: float,
    horizon_s: float,
    *,
    workers: int = 0,
    resolution: tuple[int, int] | None = None,
) -> tuple[Direction, Direction]:
    """Both directions of ``pair``: each condition's starts in ``ver`` rolled out under the other condition too.

    ``policy`` is the vision policy ``ver`` rolled out (a name for ``workers`` processes, or an
    object); ``true_failed`` the true-state outcomes of ``ver``'s starts (``true_state_failed``).
    Costs one vision rollout per start of the two conditions.
    """
    a, b = pair
    if a == b:
        raise InputError(f"`pair` must name two different conditions; got {a!r} twice.")
    for c in pair:
        if c not in ver.states:
            raise InputError(
                f"`pair` must name conditions of the verification ({', '.join(ver.states)}); got {c!r}."
            )

    def under(c: str, x: np.ndarray) -> np.ndarray:
        return roll_failed(policy, ver.runway, c, x, horizon_s, None, resolution, workers, False)

    xa, xb = ver.states[a], ver.states[b]
    pool = np.concatenate([xa, xb])  # (na + nb, 3)
    fa = np.concatenate([ver.failed[a], under(a, xb)])  # every pooled start under a ...
    fb = np.concatenate([under(b, xa), ver.failed[b]])  # ... and under b
    ft = np.concatenate([true_failed[a], true_failed[b]])
    return directions(pool, fa, fb, ft, pair, half_width_m, ver.confidence)


def pick(direction: Direction) -> np.ndarray | None:
    """The start (3,) a figure shows for ``direction``: one the true-state loop holds if any, nearest the centreline.

    None when the direction is empty.
    """
    if not direction.count:
        return None
    order = np.lexsort((np.abs(direction.starts[:, 0]), direction.true_failed))  # true-state holds first
    return direction.starts[order[0]].copy()


def fig4_runs(
    policy: Any,
    runway: str,
    start: np.ndarray,
    conditions: tuple[str, str],
    horizon_s: float,
    resolution: tuple[int, int] = defaults.RESOLUTION,
) -> tuple[dict[str, Trajectories], Trajectories]:
    """The runs a figure of one start shows: the vision loop under both conditions, with the frames it saw,
    and the true-state loop (no frames) from the same start. One sensor renders both conditions."""
    from airsim.camera.sensor import Sensor

    x0 = np.asarray(start, np.float64).reshape(1, 3)
    with Sensor(runway, resolution=resolution) as sensor:
        trajs = {
            c: rollout.run(policy, runway, c, x0, horizon=horizon_s, sensor=sensor, keep_frames=True)
            for c in conditions
        }
    true = rollout.run(TrueStateController(), runway, conditions[0], x0, horizon=horizon_s)
    return trajs, true
