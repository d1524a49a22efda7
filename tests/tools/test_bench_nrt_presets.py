"""The NRT-preset benchmark's choice rule and scores, on hand-made rows and checks (nothing trained)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from tools.bench import nrt_presets as bp


def _row(name: str, cpu_min: float, iou: float, upper: float = 0.01) -> dict[str, Any]:
    return {"candidate": name, "cpu_min": cpu_min, "mean_iou": iou, "false_safe_upper": upper}


def test_the_cheapest_candidate_within_the_tolerance_of_the_best_and_the_ceiling_is_chosen() -> None:
    rows = [_row("small", 1.0, 0.80), _row("mid", 4.0, 0.91), _row("large", 16.0, 0.92)]
    assert bp.choose(rows, ceiling=0.92) == "mid"
    assert bp.choose(rows, ceiling=0.96) is None  # no candidate comes within 0.02 of the exact reference
    assert bp.choose([], ceiling=0.9) is None


def test_a_cheaper_candidate_past_the_false_safe_target_is_not_chosen() -> None:
    rows = [_row("cheap", 1.0, 0.915, upper=0.03), _row("dear", 8.0, 0.92, upper=0.015)]
    assert bp.choose(rows, ceiling=0.92) == "dear"


def test_score_row_averages_the_conditions_and_bounds_the_pooled_false_safes() -> None:
    checks = {
        c: SimpleNamespace(condition=c, iou=iou, false_safe=fs, n_tube_safe=100)
        for c, iou, fs in (("morning-clear", 0.9, 0), ("night-clear", 0.7, 2))
    }
    row = bp.score_row("x", 60.0, SimpleNamespace(checks=checks))
    assert row["mean_iou"] == pytest.approx(0.8) and row["worst_iou"] == pytest.approx(0.7)
    assert row["false_safe"] == "2/200" and 0.01 < row["false_safe_upper"] < 0.04
    assert row["cpu_min"] == 2.0  # two cores for a minute
