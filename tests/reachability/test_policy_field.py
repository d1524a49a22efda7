"""The policy field: multilinear interpolation is exact on affine fields, clamps outside, bins scattered samples."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reachability import PolicyField, PolicySamples, sample_state_policy
from reachability.interp import RegularGrid
from tests.reachability.conftest import RUNWAY, Biased

COEF = np.array([[0.03, -0.002, 0.01], [-0.05, 0.001, 0.02]])  # per condition (px, py, theta)
OFFSET = np.array([0.1, -0.2])


def _affine_samples(grid: tuple[int, int, int] | None, n: int = 0, seed: int = 0) -> PolicySamples:
    """Samples of ``u = COEF[c] . x + OFFSET[c]`` on a grid (or at n scattered states)."""
    base = sample_state_policy(
        Biased(0.0), RUNWAY, ["morning-clear", "evening-overcast"], grid=grid or (3, 2, 3)
    )
    if grid is None:
        rng = np.random.default_rng(seed)
        c = rng.integers(0, 2, n)
        x = rng.uniform(base.domain.lower, base.domain.upper, (n, 3))
        params = base.table.params[c]
    else:
        x, c, params = base.states.astype(np.float64), base.condition_index, base.condition
    u = (COEF[c] * x).sum(1) + OFFSET[c]
    return PolicySamples(
        states=x,
        condition=params,
        condition_names=base.condition_names,
        condition_index=c,
        estimates=np.full((len(x), 2), np.nan),
        u=u,
        domain=base.domain,
        grid_shape=grid,
    )


def test_multilinear_is_exact_on_affine_fields() -> None:
    s = _affine_samples((7, 4, 9))
    field = PolicyField.from_samples(s)
    rng = np.random.default_rng(1)
    x = rng.uniform(s.domain.lower, s.domain.upper, (2000, 3))  # (N, 3)
    c = rng.integers(0, 2, 2000)
    want = (COEF[c] * x).sum(1) + OFFSET[c]
    np.testing.assert_allclose(field.numpy(x, c), want, atol=2e-6)  # float32 samples


def test_nodes_reproduce_samples_and_outside_clamps(samples: PolicySamples) -> None:
    field = PolicyField.from_samples(samples)
    np.testing.assert_allclose(field.numpy(samples.states, samples.condition_index), samples.u, atol=1e-7)
    inside = np.array([[15.0, 300.0, 30.0], [-15.0, 100.0, -30.0]])
    outside = np.array([[19.0, 340.0, 45.0], [-30.0, 0.0, -31.0]])
    np.testing.assert_array_equal(field.numpy(outside, 0), field.numpy(inside, 0))


def test_single_node_axis_is_constant() -> None:
    grid = RegularGrid([0, 0, 0], [1, 1, 1], (2, 1, 2))
    values = torch.tensor([[[[0.0, 1.0]], [[2.0, 3.0]]]])  # (1, 2, 1, 2): v = 2 px + theta
    pts = torch.tensor([[0.5, 0.0, 0.5], [0.5, 0.9, 0.5], [0.25, 0.3, 1.0]])
    np.testing.assert_allclose(grid.interpolate(values, pts, torch.tensor(0)).numpy(), [1.5, 1.5, 1.5])


def test_binning_means_and_nearest_fill() -> None:
    s = _affine_samples(None, n=40_000)
    field = PolicyField.from_samples(s, bins=(11, 3, 11))
    # every bin is filled; a node's value is the mean of an affine field over its cell ~ the node value
    nodes = field.grid.nodes().reshape(-1, 3).numpy()
    for c in (0, 1):
        want = nodes @ COEF[c] + OFFSET[c]
        got = field.values[c].reshape(-1).numpy()
        interior = (
            (np.abs(nodes[:, 0]) < 14)
            & (np.abs(nodes[:, 2]) < 28)
            & (nodes[:, 1] > 100)
            & (nodes[:, 1] < 300)
        )
        np.testing.assert_allclose(got[interior], want[interior], atol=0.04)
    # two samples only: every node takes the value of the nearer one (distance in node units)
    base = _affine_samples((3, 2, 3))
    x = np.array([[-10.0, 150.0, -20.0], [12.0, 280.0, 25.0]])
    two = PolicySamples(
        states=x,
        condition=np.tile(base.table.params[0], (2, 1)),
        condition_names=["morning-clear"],
        condition_index=np.zeros(2, int),
        estimates=np.full((2, 2), np.nan),
        u=np.array([1.0, -1.0]),
        domain=base.domain,
    )
    f2 = PolicyField.from_samples(two, bins=(5, 3, 5))
    h = np.array(f2.grid.spacing)
    node_units = (f2.grid.nodes().reshape(-1, 3).numpy() - np.array(f2.grid.lower)) / h  # (M, 3)
    own = np.rint((x - np.array(f2.grid.lower)) / h)  # (2, 3) the samples' nodes
    d = np.linalg.norm(node_units[:, None] - own[None], axis=2)  # (M, 2)
    np.testing.assert_array_equal(f2.values[0].reshape(-1).numpy(), np.where(d[:, 0] <= d[:, 1], 1.0, -1.0))


def test_a_condition_without_samples_is_an_error() -> None:
    s = _affine_samples(None, n=100)
    only0 = PolicySamples(
        states=s.states,
        condition=np.tile(s.table.params[0], (100, 1)),
        condition_names=s.condition_names,
        condition_index=np.zeros(100, int),
        estimates=s.estimates,
        u=s.u,
        domain=s.domain,
    )
    with pytest.raises(ValueError, match="'evening-overcast' has none"):
        PolicyField.from_samples(only0)
