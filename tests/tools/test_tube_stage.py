"""The tube stage's calibration: tube-safe rollouts choose each level, fresh ones verify the grown tube."""

from __future__ import annotations

from typing import Any

import pytest

from airsim.infra.errors import InputError
from airsim.taxinet import TrueStateController
from reachability import flow_brt, sample_state_policy
from tools.stages.tube import TubeStageConfig, _calibrated


def test_calibration_grows_an_optimistic_tube_until_fresh_rollouts_hold() -> None:
    samples = sample_state_policy(TrueStateController(), "KMWH", ["night-overcast"], grid=(21, 3, 21))
    exact = flow_brt(samples)
    optimistic = exact.at_level(-1.5)  # calls safe the states within 1.5 m of leaving the runway
    metrics: dict[str, Any] = {}
    title, columns, rows, grown = _calibrated(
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
    assert grown.volume_safe_start("night-overcast") > optimistic.volume_safe_start("night-overcast")


def test_the_stage_and_the_cli_train_the_librarys_presets_with_what_they_set() -> None:
    from reachability import TrainConfig
    from reachability.nrt_config import PRESETS
    from tools.stages.tube import nrt_config

    assert nrt_config(TubeStageConfig()) == TrainConfig()  # the default preset is the library's defaults
    assert nrt_config(TubeStageConfig(preset="fast")) == TrainConfig(hidden=128, iterations=1000, lr=1e-3)
    assert nrt_config(TubeStageConfig(preset="fast", lr=5e-4, seed=2)) == TrainConfig(
        hidden=128, iterations=1000, lr=5e-4, seed=2
    )
    for name, fields in PRESETS.items():
        cfg = TrainConfig.preset(name)
        assert all(getattr(cfg, k) == v for k, v in fields.items())
    with pytest.raises(InputError, match="`preset` must be one of fast, cpu, paper-cpu, paper; got 'huge'"):
        TrainConfig.preset("huge")


def test_later_tubes_are_trained_as_the_tube_was_but_for_what_is_given() -> None:
    from dataclasses import replace

    import pytest

    from reachability import TrainConfig, train
    from reachability.nrt_config import config_of

    samples = sample_state_policy(TrueStateController(), "KMWH", ["night-overcast"], grid=(5, 2, 5))
    cfg = TrainConfig(hidden=16, layers=2, iterations=5, points=256, supervise_pool=4096, lr=2e-3)
    tube = train(samples, cfg, progress=False)
    assert config_of(tube) == cfg
    assert config_of(tube, seed=3) == replace(cfg, seed=3)
    assert config_of(tube, seed=0, iterations=7, hidden=32, lr=None) == replace(cfg, iterations=7, hidden=32)
    tube.card.pop("training")
    with pytest.raises(ValueError, match=r"must carry its training config in card\.json"):
        config_of(tube)
