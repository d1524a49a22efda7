"""Shared fixtures: the true-state P-controller's samples on KMWH, its grid reference, a small NRT, rollouts."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch

import airsim
from airsim.taxinet import TrueStateController
from airsim.taxinet.controller import p_control
from reachability import GridBRT, PolicySamples, TrainConfig, Tube, grid_brt, sample_state_policy, train

RUNWAY = "KMWH"
CONDITIONS = ["morning-clear", "night-overcast"]
SAMPLE_GRID = (61, 3, 61)  # px every 0.5 m, theta every 1 deg: u = tan(phi) is smooth
GRID_SHAPE = (121, 3, 121)  # the reference: px every 0.25 m, theta every 0.5 deg
# test-size NRT: 3 x 64, 800 steps of 4096 points and as many supervised ones (~12 s on one core)
SMALL = TrainConfig(
    hidden=64,
    layers=3,
    iterations=800,
    points=4096,
    supervise_points=4096,
    lr=1e-3,
    seed=0,
    checkpoint_every=200,
)


class Biased:
    """The P-controller steering toward ``px = offset_m`` instead of the centreline: an asymmetric state policy.

    ``u = tan(-0.74 (px - offset) - 0.44 theta)``; its mirror image ``-u(-px, -theta)`` is ``Biased(-offset)``.
    """

    needs_images = False

    def __init__(self, offset_m: float) -> None:
        self.offset_m = offset_m

    def __call__(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        x = np.asarray(states, np.float64)
        return p_control(np.column_stack([x[:, 0] - self.offset_m, x[:, 2]]))


@pytest.fixture(autouse=True, scope="session")
def _one_thread() -> Iterator[None]:
    """One torch thread: the machine's two cores are shared, and one thread is faster under contention."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def samples() -> PolicySamples:
    return sample_state_policy(TrueStateController(), RUNWAY, CONDITIONS, grid=SAMPLE_GRID)


@pytest.fixture(scope="session")
def grid(samples: PolicySamples) -> GridBRT:
    return grid_brt(samples, shape=GRID_SHAPE)


@pytest.fixture(scope="session")
def nrt(samples: PolicySamples) -> Tube:
    return train(samples, SMALL, progress=False)


@pytest.fixture(scope="session")
def rollouts() -> dict[str, np.ndarray]:
    """Dense true-state rollouts from 20,000 uniform initially safe states: states (n, 3), failed (n,)."""
    rng = np.random.default_rng(0)
    spec = airsim.runway(RUNWAY)
    B = spec.half_width_m
    n = 20_000
    x = np.column_stack([rng.uniform(-B, B, n), rng.uniform(100, 300, n), rng.uniform(-30, 30, n)])
    traj = airsim.loop.rollout.run(TrueStateController(), RUNWAY, CONDITIONS[0], x, horizon=10.0)
    return {"states": x, "failed": traj.failed}
