"""Answers at a condition never sampled from a reference over sampled ones: what a user could pick instead of an NRT.

A reference tube (``flow_brt`` of policy samples) answers only at the conditions it sampled.
At another point ``d`` of the condition box, with distances measured in box units (each
parameter divided by its range, so an hour and a cloud cover weigh alike)::

    nearest   V(x, d) = V(x, d_1)                                  d_1 the nearest sampled condition
    blend     V(x, d) = w V(x, d_1) + (1 - w) V(x, d_2),  w = |d - d_2| / (|d - d_1| + |d - d_2|)

the blend being the linear (inverse-distance) interpolation between the two nearest.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from airsim.infra.errors import InputError
from reachability.condition_design import condition_vector, inside
from reachability.sets import Condition, ReachableSet

Mode = Literal["nearest", "blend"]
MODES = ("nearest", "blend")


class NearestCondition(ReachableSet):
    """``ref`` answered at any point of ``box`` by its nearest sampled condition, or the blend of the two nearest."""

    def __init__(self, ref: ReachableSet, mode: Mode, box: Sequence[Sequence[float]] | None = None) -> None:
        if mode not in MODES:
            raise InputError(f"`mode` must be one of {', '.join(MODES)}; got {mode!r}.")
        self.ref, self.mode, self.domain, self.table = ref, mode, ref.domain, ref.table
        p = ref.table.params.astype(np.float64)  # (C, k)
        self.box = np.asarray(box if box is not None else np.stack([p.min(0), p.max(0)], 1), np.float64)
        self._scale = np.where(self.box[:, 1] - self.box[:, 0] > 1e-6, self.box[:, 1] - self.box[:, 0], 1.0)

    def _vector(self, condition: Condition) -> np.ndarray:
        vec = condition_vector(condition)
        if not inside(vec, self.box):
            raise InputError(
                f"`condition` must lie inside the reference's condition box {self.box.tolist()}; got {condition!r}."
            )
        return vec.astype(np.float64)

    def check_condition(self, condition: Condition) -> None:
        self._vector(condition)

    def neighbours(self, condition: Condition) -> tuple[list[int], list[float]]:
        """Rows of the nearest sampled condition (nearest) or of the two nearest (blend), and their weights."""
        d = np.linalg.norm((self.ref.table.params - self._vector(condition)) / self._scale, axis=1)  # (C,)
        order = np.argsort(d, kind="stable")
        if self.mode == "nearest" or len(order) == 1 or d[order[0]] < 1e-9:
            return [int(order[0])], [1.0]
        i, j = int(order[0]), int(order[1])
        w = float(d[j] / (d[i] + d[j]))
        return [i, j], [w, 1.0 - w]

    def value(self, states: Any, condition: Condition) -> np.ndarray:
        rows, weights = self.neighbours(condition)
        x = self.domain.check(states)
        return sum(w * self.ref._values(x, r) for r, w in zip(rows, weights, strict=True))  # type: ignore[return-value]

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.ref._values(states, row)
