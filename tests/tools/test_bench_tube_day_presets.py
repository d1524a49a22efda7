"""The presets-against-the-day benchmark scores each NRT only where it answers, on the same rollouts (nothing rendered)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from airsim.infra.errors import InputError
from tools.bench import tube_day_presets as bp


class _Boxed:
    """V = edge - |px| at the conditions of its box; any other condition is refused, as a tube refuses it."""

    domain = SimpleNamespace(half_width_m=10.0, runway="KMWH")
    continuous = True

    def __init__(self, edge: dict[str, float]) -> None:
        self.edge = edge

    def check_condition(self, condition: str) -> None:
        if condition not in self.edge:
            raise InputError(f"`condition` must lie in the box; got {condition!r}.")

    def value(self, states: np.ndarray, condition: str) -> np.ndarray:
        self.check_condition(condition)
        return self.edge[condition] - np.abs(states[:, 0])  # type: ignore[no-any-return]


def test_each_nrt_is_scored_at_the_conditions_inside_its_box_only() -> None:
    px = np.linspace(-9.5, 9.5, 20)
    states = np.stack([px, np.full(20, 150.0), np.zeros(20)], axis=1)
    truth = SimpleNamespace(
        states={"a": states, "b": states, "c": states},
        failed={"a": np.abs(px) >= 5.0, "b": np.abs(px) >= 5.0, "c": np.abs(px) >= 5.0},
    )
    tube = _Boxed({"a": 5.0, "b": 8.0})
    at = bp.inside(tube, ["a", "b", "c"])
    assert at == ["a", "b"]  # "c" lies outside its box
    mean, each = bp.mean_iou(tube, truth, at)
    assert each == {"a": 1.0, "b": 0.4}  # b calls |px| < 8 safe: 4 of the 10 failed starts found
    assert np.isclose(mean, 0.7)


def test_the_preset_grid_spends_the_days_samples() -> None:
    from tools.bench.tube_day import DESIGN, GRID

    day = DESIGN.size * int(np.prod(GRID))
    presets = len(bp.PRESETS) * int(np.prod(bp.PRESET_GRID))
    assert abs(presets - day) / day < 0.05  # the same total within 5%
