"""The day-only and night-only directions: by hand, from crossed rollouts of the same starts, and the start a figure shows."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from airsim.taxinet import TrueStateController
from reachability.directions import crossed, directions, pick
from reachability.stats import clopper_pearson
from reachability.verdicts import Verification
from reachability.vision_caused import true_state_failed


def test_each_direction_is_the_starts_failing_under_one_condition_only() -> None:
    x = np.array([[0.0, 150, 0], [1.0, 150, 0], [2.0, 150, 0], [3.0, 150, 0], [11.0, 150, 0]])
    fa = np.array([True, True, False, False, True])
    fb = np.array([True, False, True, False, False])  # row 4 is off the runway: not in the pool
    true = np.array([False, True, False, False, False])
    a_only, b_only = directions(x, fa, fb, true, ("morning-clear", "night-clear"), half_width_m=10.0)
    assert (a_only.fails, a_only.holds, b_only.fails) == ("morning-clear", "night-clear", "night-clear")
    assert np.array_equal(a_only.starts, x[[1]]) and a_only.true_failed.tolist() == [True]
    assert np.array_equal(b_only.starts, x[[2]]) and b_only.n_pool == 4
    assert b_only.ci == pytest.approx(clopper_pearson(1, 4)) and b_only.share == 0.25


def test_a_figure_shows_a_start_the_true_state_holds_nearest_the_centreline() -> None:
    x = np.array([[0.5, 150, 0], [-4.0, 150, 0], [2.0, 150, 0]])
    fa = np.ones(3, bool)
    (d, _) = directions(x, fa, ~fa, np.array([True, False, False]), ("a", "b"), half_width_m=10.0)
    chosen = pick(d)  # row 0 is nearer, but the true-state loop fails from it
    assert chosen is not None and np.array_equal(chosen, x[2])
    (empty, _) = directions(x, ~fa, ~fa, fa, ("a", "b"), half_width_m=10.0)
    assert pick(empty) is None and empty.count == 0


def test_crossed_reuses_each_conditions_own_outcomes_and_rolls_out_the_other_starts() -> None:
    rng = np.random.default_rng(1)
    xa = np.column_stack([rng.uniform(-10, 10, 12), rng.uniform(100, 250, 12), rng.uniform(-30, 30, 12)])
    xb = xa[::-1] * np.array([-1.0, 1.0, 1.0])
    ver = Verification(
        checks={}, states={"morning-clear": xa, "night-clear": xb}, values={}, failed={}, runway="KMWH"
    )
    true = true_state_failed(ver, 10.0)
    ver.failed.update(
        {"morning-clear": np.ones(12, bool), "night-clear": true["night-clear"]}
    )  # a's own rollouts: all failed (as recorded)
    a_only, b_only = crossed(ver, TrueStateController(), ("morning-clear", "night-clear"), true, 10.0, 10.0)
    assert a_only.n_pool == 24 and b_only.count == 0
    assert np.array_equal(
        a_only.starts, xa[~true["morning-clear"]]
    )  # b's starts rolled out under a hold as the true state
    with pytest.raises(InputError, match="two different conditions"):
        crossed(ver, TrueStateController(), ("night-clear", "night-clear"), true, 10.0, 10.0)
