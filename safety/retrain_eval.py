"""How a retraining is judged: each network's prediction error on the same frames, and each controller's failures.

The paper reports the retrained controller's "prediction error over 125 random sampled
trajectories". A controller's error along its own closed loop is no common measure: a path cut
short at failure, or one that stays near the centreline, sees other frames. So the frames are
those along shared paths of the true-state P-controller (the same starts for every network,
``n`` per runway), and every network estimates ``(px, theta)`` on each of them::

    e_net = mean over frames I_k of |px_hat_net(I_k) - px_k|          [m]   (and |theta error| [deg])

Closed-loop failures are counted apart: every controller flies from the same starts. Both are
jobs for ``safety.retraining.fleet`` (``frame_jobs``, ``comparison_jobs``), so they can share a
process pool with other rollouts; ``common_frame_errors`` and ``closed_loop_comparison`` run them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from airsim.world.runways import runway as runway_spec

Key = tuple[str, str]  # (runway, condition)


def trajectory_starts(runway: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` shared starts (n, 3) uniform over the initially safe box of ``runway``: |px| < B, py 100-250 m, theta +-30."""
    B = runway_spec(runway).half_width_m
    return rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], size=(n, 3))


@dataclass(frozen=True)
class FrameErrors:
    """Every network's mean absolute error on the frames along the true-state controller's shared paths."""

    runway: str
    condition: str
    trajectories: int  # shared starts
    frames: int  # frames seen, the same for every network
    cte_m: tuple[float, ...]  # (M,) mean |CTE error| [m] per network, in the order given
    he_deg: tuple[float, ...]  # (M,) mean |HE error| [deg] per network
    true_state_failed: int  # starts the true-state controller itself could not save


class _Probe:
    """The true-state P-controller, which shows each frame it is given to every network and sums their errors."""

    needs_images = True

    def __init__(self, nets: Sequence[Any]) -> None:
        from airsim.taxinet import TrueStateController

        self.nets, self.truth = list(nets), TrueStateController()
        self.sums = np.zeros((len(self.nets), 2))  # (M, 2) sum of |error| (m, deg)
        self.frames = 0

    def __call__(self, states: np.ndarray, images: np.ndarray) -> np.ndarray:
        true = states[:, [0, 2]]  # (n, 2) px [m], theta [deg]
        for i, net in enumerate(self.nets):
            self.sums[i] += np.abs(net.estimate(images) - true).sum(axis=0)  # (2,)
        self.frames += len(states)
        return self.truth.control(states)


def probe_errors(
    nets: Sequence[Any], runway: str, condition: str, starts: np.ndarray, horizon: float, sensor: Any = None
) -> tuple[np.ndarray, int, int]:
    """The true-state controller from ``starts``: every network's summed |error| (M, 2), frames, failed starts."""
    from airsim.loop import rollout

    probe = _Probe(nets)
    traj = rollout.run(probe, runway, condition, starts, horizon=horizon, sensor=sensor)
    return probe.sums, probe.frames, int(traj.failed.sum())


def _starts(runways: Sequence[str], n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` shared starts per runway, drawn in runway order from the stream ``seed``."""
    if n < 1:
        raise InputError(f"`n` must be >= 1 trajectory; got {n}.")
    rng = np.random.default_rng(seed)
    return {rw: trajectory_starts(rw, n, rng) for rw in runways}


def frame_jobs(
    models: Sequence[str | Path],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
) -> dict[Key, Any]:
    """(runway, condition) -> the fleet Probe of every model on the true-state paths from ``n`` starts (``seed + 11``)."""
    from safety.retraining.fleet import Probe

    nets = tuple(str(m) for m in models)
    return {
        (rw, c): Probe(nets, rw, c, x, horizon)
        for rw, x in _starts(runways, n, seed + 11).items()
        for c in conditions
    }


def frame_errors(
    starts: dict[Key, int], results: Sequence[tuple[np.ndarray, int, int]]
) -> dict[Key, FrameErrors]:
    """The probes' results, in ``starts`` order (its values: the starts of each), as FrameErrors per (runway, condition)."""
    out = {}
    for (rw, c), n, (sums, frames, failed) in zip(starts, starts.values(), results, strict=True):
        mean = sums / max(frames, 1)  # (M, 2)
        out[(rw, c)] = FrameErrors(
            rw, c, n, frames, tuple(map(float, mean[:, 0])), tuple(map(float, mean[:, 1])), failed
        )
    return out


def common_frame_errors(
    models: Sequence[str | Path | Any],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
    workers: int = 0,
) -> dict[Key, FrameErrors]:
    """(runway, condition) -> every model's error on the same frames: those along the true-state controller's
    paths from ``n`` starts per runway (drawn with ``seed + 11``). Each frame is rendered once, for all models;
    saved models fly on ``workers`` processes, estimators given as objects in this one."""
    from airsim import Sensor
    from airsim.taxinet import load
    from safety.retraining.fleet import fly

    if workers and all(isinstance(m, (str, Path)) for m in models):
        jobs = frame_jobs(models, runways, conditions, n, seed, horizon)
        return frame_errors({k: n for k in jobs}, fly(list(jobs.values()), workers))
    nets = [load(m) if isinstance(m, (str, Path)) else m for m in models]
    results: dict[Key, tuple[np.ndarray, int, int]] = {}
    for rw, x in _starts(runways, n, seed + 11).items():
        with Sensor(rw) as sensor:
            for c in conditions:
                results[(rw, c)] = probe_errors(nets, rw, c, x, horizon, sensor)
    return frame_errors({k: n for k in results}, list(results.values()))


def comparison_jobs(
    models: Sequence[str | Path],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
) -> dict[tuple[str, str, int], Any]:
    """(runway, condition, model index) -> the fleet Flight of that controller from ``n`` shared starts per runway
    (drawn with ``seed + 7``): every controller from the same starts."""
    from safety.retraining.fleet import Flight

    return {
        (rw, c, i): Flight(str(m), rw, c, x, horizon)
        for rw, x in _starts(runways, n, seed + 7).items()
        for c in conditions
        for i, m in enumerate(models)
    }


def flown_by_key(jobs: dict[tuple[str, str, int], Any], results: Sequence[Any]) -> dict[Key, list[Any]]:
    """The flights' trajectories (``fleet.fly`` order of ``jobs``) as (runway, condition) -> [per model]."""
    out: dict[Key, list[Any]] = {}
    for (rw, c, _), traj in zip(jobs, results, strict=True):
        out.setdefault((rw, c), []).append(traj)
    return out


def closed_loop_comparison(
    models: Sequence[str | Path],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
    workers: int = 0,
) -> dict[Key, list[Any]]:
    """Every controller from the same ``n`` starts per runway (drawn with ``seed + 7``), per condition:
    (runway, condition) -> [trajectories per model, in ``models`` order] (their failures are the measure)."""
    from safety.retraining.fleet import fly

    jobs = comparison_jobs(models, runways, conditions, n, seed, horizon)
    return flown_by_key(jobs, fly(list(jobs.values()), workers))
