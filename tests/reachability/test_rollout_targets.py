"""Rollout supervision: the pool holds the sampled policy's closed-loop values, and an NRT fitted to them gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import airsim
from reachability import PolicyField, sample_state_policy, train
from reachability.references.exact import flow_brt
from reachability.rollout_targets import RolloutTargets
from tests.reachability.conftest import RUNWAY, SMALL, Biased
from tests.reachability.references.test_exact import FieldPolicy, Weaving


def test_pool_values_are_the_closed_loop_values_at_every_time_to_go() -> None:
    samples = sample_state_policy(Biased(2.0), RUNWAY, ["morning-clear", "night-clear"], grid=(21, 5, 21))
    field = PolicyField.from_samples(samples)
    pool = RolloutTargets(field, 3000, seed=0)
    v = pool.values.double().numpy()  # (n, K + 1)
    B = samples.domain.half_width_m
    np.testing.assert_allclose(v[:, 0], B - np.abs(pool.starts[:, 0].numpy()), atol=1e-5)  # l(x_0)
    assert (np.diff(v, axis=1) <= 1e-6).all()  # a running minimum
    assert v[:, -1].min() < 0 < v[:, -1].max()  # failures and recoveries both
    ref = flow_brt(field)  # the exact reference at T, simulated separately, condition by condition
    x, c = pool.starts.double().numpy(), pool.conditions.numpy()
    for ci, name in enumerate(samples.condition_names):
        np.testing.assert_allclose(v[c == ci, -1], ref.value(x[c == ci], name), atol=1e-4)
    # on the way: the sign of V at 1 s to go is whether the real closed loop fails within 1 s
    k = 10
    first = c == 0
    traj = airsim.loop.rollout.run(FieldPolicy(field), RUNWAY, "morning-clear", x[first], horizon=k * pool.dt)
    np.testing.assert_array_equal(v[first, k] < 0, traj.failed)
    assert 0 < traj.failed.sum() < (v[first, -1] < 0).sum()  # some fail later than 1 s


def test_draw_keeps_to_the_curriculum_and_returns_the_pool_values() -> None:
    samples = sample_state_policy(Biased(0.0), RUNWAY, ["morning-clear"], grid=(11, 3, 11))
    pool = RolloutTargets(PolicyField.from_samples(samples), 500, seed=1)
    gen = torch.Generator().manual_seed(0)
    x, t, c, v = pool.draw(4000, 2.35, gen)
    assert float(t.max()) == pytest.approx(2.3)  # whole control steps, none past t_max
    k = torch.round(t / pool.dt).long()
    rows = (x[:, None, :] == pool.starts[None]).all(-1).float().argmax(1)  # (n,) pool row of each draw
    torch.testing.assert_close(v, pool.values[rows, k])
    torch.testing.assert_close(c, pool.conditions[rows])
    assert float(pool.draw(100, 0.0, gen)[1].abs().max()) == 0.0


def test_supervision_sharpens_an_nrt_of_fine_structure() -> None:
    """A policy weaving down the runway: at equal steps the supervised NRT is nearer the exact tube."""
    torch.set_num_threads(1)
    samples = sample_state_policy(Weaving(), RUNWAY, ["morning-clear"], grid=(31, 41, 31))
    ref = flow_brt(samples)
    base = dataclasses.replace(SMALL, iterations=400, points=2048, supervise_points=0)
    plain = train(samples, base, progress=False)
    sup = train(
        samples, dataclasses.replace(base, supervise_points=2048, supervise_pool=16384), progress=False
    )
    iou_plain = plain.compare(ref, "morning-clear")["iou"]
    iou_sup = sup.compare(ref, "morning-clear")["iou"]
    assert iou_sup > iou_plain + 0.02, (iou_plain, iou_sup)
    assert sup.card["metrics"]["loss_sup"] < 0.2  # [m] mean |V - V_rollout| of its last steps
    assert plain.card["metrics"]["loss_sup"] == 0.0
