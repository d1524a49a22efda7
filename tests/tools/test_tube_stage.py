"""The tube stage's calibration: tube-safe rollouts choose each level, fresh ones verify the grown tube."""

from __future__ import annotations

from typing import Any

from airsim.taxinet import TrueStateController
from reachability import flow_brt, sample_state_policy
from tools.stages.tube import TubeStageConfig, _calibrated


def test_calibration_grows_an_optimistic_tube_until_fresh_rollouts_hold() -> None:
    samples = sample_state_policy(TrueStateController(), "KMWH", ["night-overcast"], grid=(21, 3, 21))
    exact = flow_brt(samples)
    optimistic = exact.at_level(-1.5)  # calls safe the states within 1.5 m of leaving the runway
    metrics: dict[str, Any] = {}
    title, columns, rows = _calibrated(
        optimistic,
        exact,
        TrueStateController(),
        ["night-overcast"],
        TubeStageConfig(calibrate_n=120),
        metrics,
    )
    (row,) = rows
    found, level, iou, fresh = row[1], row[3], row[5], row[6]
    assert found >= 5 and 1.0 < level <= 1.6  # the level undoes most of the optimism ...
    assert fresh <= 1 and iou > 0.9  # ... so fresh starts hold and the tube is near the exact one
    assert metrics["level_m[night-overcast]"] == level
    assert "120 fresh ones verify {V > level}" in title and len(columns) == len(row)
