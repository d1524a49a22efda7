"""DeepReach as in the paper, the HJB-VI residual alone (no rollout supervision), held to an accuracy floor.

The true-state P-controller on KMWH, scored against the exact tube ``flow_brt`` and against
true-state rollouts. Measured with SMALL at seed 0: IoU 0.980 / 0.959 (morning-clear /
night-overcast) against the exact tube, false-safe <= 0.0004, rollout IoU 0.975; seeds 1 and 2
give IoU >= 0.963 and rollout IoU >= 0.950. An untrained network (IoU <= 0.02), one trained for 1
step (<= 0.30) or 200 steps (<= 0.89) and one trained with the sign of ``f`` flipped (0.00) all
fall below the floors, so they tell a working solver from a broken one.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from reachability import FlowBRT, PolicySamples, Tube, flow_brt, train
from reachability.value_net import ValueNet
from tests.reachability.conftest import CONDITIONS, SMALL

RESIDUAL_ONLY = dataclasses.replace(SMALL, supervise_points=0)  # L = L_ham only (exact form)
IOU_FLOOR = 0.92  # against the exact tube, per condition
FALSE_SAFE_CEILING = 0.003  # of the safe starts; the exact tube holds 4.9 % of them
ROLLOUT_IOU_FLOOR = 0.9  # against the starts whose true-state rollout failed


@pytest.fixture(scope="module")
def residual_only(samples: PolicySamples) -> Tube:
    return train(samples, RESIDUAL_ONLY, progress=False)


@pytest.fixture(scope="module")
def exact(samples: PolicySamples) -> FlowBRT:
    return flow_brt(samples)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_residual_only_nrt_matches_the_exact_tube(
    residual_only: Tube, exact: FlowBRT, condition: str
) -> None:
    """The residual alone must recover the exact tube: IoU >= 0.92 and almost nothing called safe that fails."""
    scores = residual_only.compare(exact, condition)
    assert scores["iou"] >= IOU_FLOOR, scores
    assert scores["false_safe"] <= FALSE_SAFE_CEILING, scores


def test_residual_only_nrt_matches_true_state_rollouts(
    residual_only: Tube, rollouts: dict[str, np.ndarray]
) -> None:
    """Independent of the policy field: the tube must agree with the starts whose rollouts left the runway."""
    a = residual_only.contains(rollouts["states"], CONDITIONS[0])
    r = rollouts["failed"]
    assert (a & r).sum() / (a | r).sum() >= ROLLOUT_IOU_FLOOR


@pytest.mark.parametrize("iterations", [0, 1], ids=["untrained", "one-step"])
def test_the_floors_reject_an_unsolved_network(
    samples: PolicySamples, residual_only: Tube, exact: FlowBRT, iterations: int
) -> None:
    """A network that has not solved the HJB-VI fails both floors: they measure the solver, not the setup."""
    if iterations:
        tube = train(samples, dataclasses.replace(RESIDUAL_ONLY, iterations=iterations), progress=False)
    else:
        torch.manual_seed(0)
        net = ValueNet(residual_only.model.arch, residual_only.model.norm)
        tube = Tube(net, residual_only.domain, residual_only.table)
    for condition in CONDITIONS:
        scores = tube.compare(exact, condition)
        assert scores["iou"] < IOU_FLOOR, scores
        assert scores["false_safe"] > FALSE_SAFE_CEILING, scores
