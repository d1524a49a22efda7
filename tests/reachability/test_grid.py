"""The grid reference: analytic values for straight and circular paths, rollouts, mirror symmetry."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from reachability import GridBRT, PolicySamples, grid_brt, sample_state_policy
from tests.reachability.conftest import GRID_SHAPE, RUNWAY, SAMPLE_GRID, Biased

B, V = 10.0, dynamics.SPEED_MPS


class Constant:
    """A state policy holding one yaw rate [rad/s]."""

    needs_images = False

    def __init__(self, u: float) -> None:
        self.u = u

    def __call__(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        return np.full(len(states), self.u)


def _uniform(grid: GridBRT, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(grid.domain.lower, grid.domain.upper, (n, 3))


def _exact_sampled_min(x: np.ndarray, u: float, steps: int = 100, dt: float = 0.1) -> np.ndarray:
    """``min_k l(x_k)`` along the exact path sampled every dt (what the grid approximates)."""
    v = dynamics.failure_margin(x, B)
    for _ in range(steps):
        x = dynamics.step(x, np.full(len(x), u), dt)
        v = np.minimum(v, dynamics.failure_margin(x, B))
    return v


def test_straight_paths_match_the_closed_form() -> None:
    """u = 0: px moves linearly, so V(x, T) = B - max(|px|, |px + v T sin(theta)|).

    Paths that leave the grid (|px| > X) see the edge value B - X: the grid's V saturates there.
    """
    g = grid_brt(sample_state_policy(Constant(0.0), RUNWAY, ["morning-clear"], grid=(3, 2, 3)), GRID_SHAPE)
    x = _uniform(g, 5000, 0)
    want = B - np.maximum(np.abs(x[:, 0]), np.abs(x[:, 0] + V * 10.0 * np.sin(np.deg2rad(x[:, 2]))))
    got = g.value(x, "morning-clear")
    near = np.abs(want) < 3.0  # the boundary V = 0 and its neighbourhood, away from the saturated edge
    err = np.abs(got - want)[near]
    assert near.sum() > 1000 and err.max() < 0.2 and err.mean() < 0.01
    assert ((got <= 0) != (want <= 0)).mean() < 1e-3


@pytest.mark.parametrize("u", [0.02, -0.04])
def test_circular_paths_match_exact_integration(u: float) -> None:
    g = grid_brt(sample_state_policy(Constant(u), RUNWAY, ["morning-clear"], grid=(3, 2, 3)), GRID_SHAPE)
    x = _uniform(g, 5000, 1)
    # constant u turns theta beyond the grid's +-30 deg, where the grid clamps: compare where it stays inside
    th_end = x[:, 2] + np.rad2deg(u) * 10.0
    keep = np.abs(th_end) <= 30.0
    want = _exact_sampled_min(x[keep], u)
    got = g.value(x[keep], "morning-clear")
    near = np.abs(want) < 3.0
    err = np.abs(got - want)[near]
    assert near.sum() > 500 and err.max() < 0.2 and err.mean() < 0.03  # theta interpolation diffuses a little
    assert ((got <= 0) != (want <= 0)).mean() < 2e-3


def test_grid_agrees_with_dense_rollouts(grid: GridBRT, rollouts: dict[str, np.ndarray]) -> None:
    a = grid.contains(rollouts["states"], "morning-clear")
    r = rollouts["failed"]
    iou = (a & r).sum() / (a | r).sum()
    assert iou >= 0.98, iou
    assert 0.03 < r.mean() < 0.08  # about 5% of initially safe states leave the runway


def test_p_controller_tube_is_mirror_symmetric(grid: GridBRT) -> None:
    np.testing.assert_allclose(grid.values, grid.mirrored().values, atol=1e-9)


def _two_policies(a: Biased, b: Biased) -> PolicySamples:
    """One sample set whose first condition runs policy a and second runs policy b."""
    sa = sample_state_policy(a, RUNWAY, ["morning-clear"], grid=SAMPLE_GRID)
    sb = sample_state_policy(b, RUNWAY, ["night-overcast"], grid=SAMPLE_GRID)
    return PolicySamples(
        states=np.concatenate([sa.states, sb.states]),
        condition=np.concatenate([sa.condition, sb.condition]),
        condition_names=["morning-clear", "night-overcast"],
        condition_index=np.repeat([0, 1], len(sa)),
        estimates=np.concatenate([sa.estimates, sb.estimates]),
        u=np.concatenate([sa.u, sb.u]),
        domain=sa.domain,
        grid_shape=SAMPLE_GRID,
    )


@pytest.fixture(scope="module")
def mirrored_pair() -> PolicySamples:
    return _two_policies(Biased(3.0), Biased(-3.0))  # Biased(-3) is Biased(3) mirrored in px


def test_mirrored_policy_gives_the_mirrored_tube(mirrored_pair: PolicySamples) -> None:
    g = grid_brt(mirrored_pair, GRID_SHAPE)
    np.testing.assert_allclose(g.values[1].numpy(), g.values[0].flip(0, 2).numpy(), atol=1e-9)
    asymmetry = float((g.values[0] - g.values[0].flip(0, 2)).abs().max())
    assert asymmetry > 1.0  # the biased tube itself is not symmetric: the test has teeth
    x = _uniform(g, 2000, 2)
    mirror = x * np.array([-1.0, 1.0, -1.0])
    np.testing.assert_allclose(g.value(x, "night-overcast"), g.value(mirror, "morning-clear"), atol=1e-9)


def test_dt_must_divide_the_horizon(samples: PolicySamples) -> None:
    with pytest.raises(ValueError, match="`dt` must divide the horizon 10 s"):
        grid_brt(samples, (5, 2, 5), dt=0.3)


@pytest.mark.parametrize("shape", [(1, 1, 1), (4, 9, 121), (121, 1, 121), (121, 9, 3)])
def test_a_grid_too_coarse_to_score_a_tube_is_refused_naming_the_minimum(shape: tuple[int, int, int]) -> None:
    tiny = sample_state_policy(Constant(0.0), RUNWAY, ["morning-clear"], grid=(3, 2, 3))
    with pytest.raises(InputError, match=r"at least 5 x 2 x 5 nodes along \(px, py, theta\)") as err:
        grid_brt(tiny, shape)
    assert " x ".join(map(str, shape)) in str(err.value) and "\n" not in str(err.value)
    assert grid_brt(tiny, (5, 2, 5)).values.shape == (1, 5, 2, 5)  # the minimum itself is scored
