"""The GPS pipeline's tube over its noise: the union of K noisy runs of its sampled loop, against rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.loop import rollout
from airsim.taxinet import TrueStateController
from airsim.taxinet.controller import NoisyStateController
from reachability import PolicySamples, flow_brt, sample_state_policy, verify
from reachability.speed.pipeline import flag_field
from reachability.stochastic_gps import StochasticGPSBRT

RUNWAY, DAY = "KMWH", "morning-clear"


class Drift:
    """A poor VBC: a small constant yaw rate, whatever the state (most starts leave the runway)."""

    needs_images = False

    def __call__(self, states: np.ndarray, images: object) -> np.ndarray:
        return np.full(len(states), 0.02)


def _union(flag_all: bool, **kw: object) -> tuple[PolicySamples, StochasticGPSBRT]:
    s = sample_state_policy(Drift(), RUNWAY, [DAY], grid=(11, 3, 11))
    flags = np.full(len(s), flag_all)
    return s, StochasticGPSBRT(flow_brt(s).field, flag_field(s, flags), **kw)  # type: ignore[arg-type]


def _starts(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-9.9, 9.9, n), rng.uniform(100, 250, n), rng.uniform(-30, 30, n)]


def test_without_noise_the_union_is_the_true_state_p_controllers_closed_loop() -> None:
    _, union = _union(True, std=(0.0, 0.0), draws=2)
    x = _starts(200)
    traj = rollout.run(TrueStateController(), RUNWAY, DAY, x, horizon=10.0)
    np.testing.assert_array_equal(union.value(x, DAY) <= 0, traj.failed)
    s, none = _union(False, draws=2)  # nothing flagged: the VBC's own loop
    np.testing.assert_allclose(none.value(x, DAY), flow_brt(s).value(x, DAY), atol=1e-9)


def test_more_draws_grow_the_union_and_it_holds_the_stochastic_loops_failures() -> None:
    _, one = _union(True, draws=1, seed=3)
    _, many = _union(True, draws=16, seed=3)
    x = _starts(400, 1)
    v1, v16 = one.value(x, DAY), many.value(x, DAY)
    assert (v16 <= v1 + 1e-12).all() and (v16 <= 0).sum() > (v1 <= 0).sum()  # a superset, strictly larger
    np.testing.assert_array_equal(many.value(x, DAY), v16)  # seeded: the same query, the same answer
    ver = verify(many, NoisyStateController(seed=11), conditions=[DAY], n=400, seed=2)
    chk = ver.checks[DAY]
    assert chk.n_failed >= 10 and chk.false_safe <= 2 and chk.false_safe_upper < 0.02, (
        chk
    )  # fresh noise, independent of the union's
    with pytest.raises(ValueError, match="`draws` must be >= 1 noise draws per start"):
        _union(True, draws=0)
