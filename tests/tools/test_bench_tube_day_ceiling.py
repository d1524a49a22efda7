"""The day-ceiling benchmark's scoring of a reference's failure set on another condition's rollouts (nothing rendered)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tools.bench import tube_day_ceiling as bc


class _Shifted:
    """V = |px| distance to a per-condition edge: the failure set is |px| >= edge[condition]."""

    domain = SimpleNamespace(half_width_m=10.0)

    def __init__(self, edge: dict[str, float]) -> None:
        self.edge = edge

    def value(self, states: np.ndarray, condition: str) -> np.ndarray:
        return self.edge[condition] - np.abs(states[:, 0])  # type: ignore[no-any-return]


def test_a_neighbours_failure_set_is_scored_on_the_targets_rollouts() -> None:
    px = np.linspace(-9.5, 9.5, 20)
    states = np.stack([px, np.full(20, 150.0), np.zeros(20)], axis=1)
    failed = np.abs(px) >= 5.0  # the target's own failure set: |px| >= 5
    ref = _Shifted({"hour=18.3,cloud=0": 5.0, "hour=18.5,cloud=0": 8.0})
    own = bc.scored(ref, "hour=18.3,cloud=0", (states, failed))
    assert own == {"iou": 1.0, "false_safe": "0/10", "failed": "10/20"}
    near = bc.scored(ref, "hour=18.5,cloud=0", (states, failed))  # calls |px| < 8 safe: 6 of them fail
    assert near["false_safe"] == "6/16" and near["iou"] == round(4 / 10, 3)
