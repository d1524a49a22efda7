"""The exact characteristic reference: it is the sampled policy's closed loop, and the grid converges to it."""

from __future__ import annotations

import numpy as np
import pytest

import airsim
from airsim.loop import dynamics
from airsim.taxinet.controller import p_control
from reachability import PolicyField, grid_brt, sample_state_policy
from reachability.references.exact import flow_brt
from tests.reachability.conftest import RUNWAY, Biased


class Weaving:
    """A P-controller whose aim point weaves with down-track position: ``V`` gets fine structure in py."""

    needs_images = False

    def __call__(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        x = np.asarray(states, np.float64)
        return p_control(np.column_stack([x[:, 0] - 6.0 * np.sin(x[:, 1] / 12.0), x[:, 2]]))


class FieldPolicy:
    """The sampled policy itself, as a state policy: ``u`` read from the interpolated field."""

    needs_images = False

    def __init__(self, field: PolicyField) -> None:
        self.field = field

    def __call__(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        return self.field.numpy(np.asarray(states), 0)


def test_flow_reference_is_the_closed_loop_of_the_sampled_policy() -> None:
    samples = sample_state_policy(Biased(2.0), RUNWAY, ["morning-clear"], grid=(21, 5, 21))
    ref = flow_brt(samples)
    x = np.random.default_rng(0).uniform(ref.domain.lower, ref.domain.upper, (3000, 3))
    traj = airsim.loop.rollout.run(FieldPolicy(PolicyField.from_samples(samples)), RUNWAY, "morning-clear", x)
    np.testing.assert_array_equal(ref.contains(x, "morning-clear"), traj.failed)
    # and V is the smallest margin along each path that stayed on the runway, sampled every period
    safe = ~traj.failed
    want = dynamics.failure_margin(traj.states[safe], 10.0).min(axis=1)  # (S,)
    np.testing.assert_allclose(ref.value(x[safe], "morning-clear"), want, atol=1e-6)


def test_grid_converges_to_the_flow_reference_as_its_py_nodes_grow() -> None:
    samples = sample_state_policy(Weaving(), RUNWAY, ["morning-clear"], grid=(31, 41, 31))
    ref = flow_brt(samples)
    coarse = grid_brt(samples, shape=(61, 5, 61)).compare(ref, "morning-clear")["iou"]
    fine = grid_brt(samples, shape=(61, 41, 61)).compare(ref, "morning-clear")["iou"]
    assert coarse < fine - 0.02, (coarse, fine)
    assert fine >= 0.95, fine


def test_flow_reference_refuses_a_step_that_does_not_divide_the_horizon() -> None:
    samples = sample_state_policy(Biased(0.0), RUNWAY, ["morning-clear"], grid=(3, 2, 3))
    with pytest.raises(ValueError, match=r"`dt` must divide the horizon 10 s into whole steps; got 0.3"):
        flow_brt(samples, dt=0.3)
