"""Calibration of several tubes of one controller from one stream of draws: each tube's sample as its own draw."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from reachability import Domain
from reachability.domain import ConditionTable
from reachability.sets import ReachableSet
from safety.retraining.calibration import shared_draw

CONDS = ["morning-clear", "night-clear"]


class Edge(ReachableSet):
    """The starts with ``|px| >= w`` (V = w - |px|): safe where |px| < w."""

    def __init__(self, width: float) -> None:
        self.domain = Domain.of_runway("KMWH")
        self.table = ConditionTable.of(CONDS)
        self.width = width

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.width - np.abs(states[:, 0])


def test_each_tube_gets_the_first_count_draws_of_the_stream_in_its_safe_set() -> None:
    tubes = [Edge(2.0), Edge(6.0), Edge(4.0)]
    d = shared_draw(tubes, "night-clear", 50, np.random.default_rng(3))
    for t, rows in zip(tubes, d.rows, strict=True):
        x = d.states[rows]
        assert len(rows) == 50 and (np.abs(x[:, 0]) < t.width).all()  # in its safe set, count of them
    # the union is flown once: every state belongs to some tube's sample
    assert len(d.states) == len(np.unique(np.concatenate(d.rows)))
    # a tube alone, from the same stream, gets exactly the same starts: sharing changes no tube's sample
    for t, rows in zip(tubes, d.rows, strict=True):
        alone = shared_draw([t], "night-clear", 50, np.random.default_rng(3))
        np.testing.assert_array_equal(alone.states, d.states[rows])


def test_the_draws_are_uniform_over_the_safe_set_of_the_scored_box() -> None:
    (rows,) = shared_draw([Edge(6.0)], "morning-clear", 4000, np.random.default_rng(0)).rows
    x = shared_draw([Edge(6.0)], "morning-clear", 4000, np.random.default_rng(0)).states[rows]
    assert x[:, 1].min() >= 100.0 and x[:, 1].max() <= 250.0  # the scored py range, not the domain's 300 m
    assert abs(float(np.mean(np.abs(x[:, 0]) < 3.0)) - 0.5) < 0.03  # uniform in px over (-6, 6)


def test_a_tube_with_no_safe_state_is_a_one_line_error() -> None:
    with pytest.raises(InputError, match="short of 5"):
        shared_draw([Edge(-1.0)], "night-clear", 5, np.random.default_rng(0))
