"""The tube stage's day section: its config (off by default) and the sweep kept inside the tube's box."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from tools.stages.tube import TubeStageConfig
from tools.stages.tube_day import DayConfig, _sweep_hours


def test_day_is_off_by_default_and_checked() -> None:
    assert TubeStageConfig().day is None
    cfg = TubeStageConfig(day={"threshold": 0.2, "confirm_n": 4})  # type: ignore[arg-type]
    assert cfg.day == DayConfig(threshold=0.2, confirm_n=4)
    with pytest.raises(ValidationError, match="threshold"):
        TubeStageConfig(day={"threshold": 1.5})  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="extra"):
        TubeStageConfig(day={"hour": [6, 22]})  # type: ignore[arg-type]


def test_sweep_stays_inside_the_box_of_a_preset_tube() -> None:
    hours = _sweep_hours(DayConfig(step_h=0.5), ((8.5, 22.5), (0.0, 0.9)))
    assert hours[0] == 8.5 and hours[-1] == 22.0 and len(hours) == 28


def test_a_crossing_is_confirmed_only_when_the_rollouts_fail_less_before_and_more_after() -> None:
    from tools.stages.tube_day import _verdict

    def sides(before: float, after: float) -> dict[str, dict[str, float]]:
        return {"before": {"failed_share": before}, "after": {"failed_share": after}}

    assert _verdict(sides(0.0, 0.125), 0.10) == "yes"
    assert _verdict(sides(0.0, 0.0), 0.10) == "no"  # the quickstart's preset tube at 12 h
    assert _verdict(sides(0.2, 0.3), 0.10) == "no"
    assert _verdict({}, 0.10) == "-"
