"""How a retraining is judged: each network's prediction error on the same frames, and each controller's failures.

The paper reports the retrained controller's "prediction error over 125 random sampled
trajectories". A controller's error along its own closed loop is no common measure: a path cut
short at failure, or one that stays near the centreline, sees other frames. So the frames are
those along shared paths of the true-state P-controller (the same starts for every network,
``n`` per runway), and every network estimates ``(px, theta)`` on each of them::

    e_net = mean over frames I_k of |px_hat_net(I_k) - px_k|          [m]   (and |theta error| [deg])

Closed-loop failures are counted apart: every controller flies from the same starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.errors import InputError
from airsim.runway_specs import runway as runway_spec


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


def common_frame_errors(
    models: Sequence[str | Path | Any],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
) -> dict[tuple[str, str], FrameErrors]:
    """(runway, condition) -> every model's error on the same frames: those along the true-state controller's
    paths from ``n`` starts per runway (drawn with ``seed + 11``). Each frame is rendered once, for all models."""
    from airsim import Sensor, rollout
    from airsim.taxinet import load

    if n < 1:
        raise InputError(f"`n` must be >= 1 trajectory; got {n}.")
    nets = [load(m) if isinstance(m, (str, Path)) else m for m in models]
    rng = np.random.default_rng(seed + 11)
    out: dict[tuple[str, str], FrameErrors] = {}
    for rw in runways:
        starts = trajectory_starts(rw, n, rng)
        with Sensor(rw) as sensor:
            for c in conditions:
                probe = _Probe(nets)
                traj = rollout.run(probe, rw, c, starts, horizon=horizon, sensor=sensor)
                mean = probe.sums / max(probe.frames, 1)  # (M, 2)
                out[(rw, c)] = FrameErrors(
                    rw,
                    c,
                    n,
                    probe.frames,
                    tuple(float(v) for v in mean[:, 0]),
                    tuple(float(v) for v in mean[:, 1]),
                    int(traj.failed.sum()),
                )
    return out


def closed_loop(
    model: str | Path, runway: str, condition: str, starts: np.ndarray, horizon: float, workers: int = 0
) -> Any:
    """The saved controller's closed loop from ``starts`` (n, 3): its ``Trajectories``.

    More starts than one chunk go to ``workers`` processes (``airsim.rollout_jobs.run_many``: the same
    paths for any number of workers); fewer fly in this process, sparing the workers' start-up.
    """
    from airsim import rollout
    from airsim.rollout_jobs import CHUNK, run_many
    from airsim.taxinet import load

    if workers and len(starts) > CHUNK:
        return run_many(str(model), runway, condition, starts, horizon=horizon, workers=workers)
    return rollout.run(load(model), runway, condition, starts, horizon=horizon)


def closed_loop_comparison(
    models: Sequence[str | Path],
    runways: Sequence[str],
    conditions: Sequence[str],
    n: int,
    seed: int,
    horizon: float,
    workers: int = 0,
) -> dict[tuple[str, str], list[Any]]:
    """Every controller from the same ``n`` starts per runway (drawn with ``seed + 7``), per condition:
    (runway, condition) -> [trajectories per model, in ``models`` order] (their failures are the measure)."""
    rng = np.random.default_rng(seed + 7)
    out: dict[tuple[str, str], list[Any]] = {}
    for rw in runways:
        starts = trajectory_starts(rw, n, rng)
        for c in conditions:
            out[(rw, c)] = [closed_loop(m, rw, c, starts, horizon, workers) for m in models]
    return out
