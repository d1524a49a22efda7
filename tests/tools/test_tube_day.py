"""The tube stage's day section: its config (off by default), the sweep kept inside the tube's box, and the
curve's truth points."""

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


def test_a_crossing_is_confirmed_contradicted_or_left_open_by_its_rollouts_intervals() -> None:
    from reachability.stats import clopper_pearson
    from tools.stages.tube_day import _verdict

    def side(failed: int, n: int) -> dict[str, object]:
        return {"failed_share": failed / n, "failed_ci95": list(clopper_pearson(failed, n))}

    def sides(before: tuple[int, int], after: tuple[int, int]) -> dict[str, dict[str, object]]:
        return {"before": side(*before), "after": side(*after)}

    assert _verdict(sides((0, 8), (1, 8)), 0.10) == "yes"
    assert _verdict(sides((0, 8), (0, 8)), 0.10) == "inconclusive"  # 0/8 after: its interval holds 10%
    assert _verdict(sides((0, 100), (0, 100)), 0.10) == "no"  # 0/100 after: under 10% for sure
    assert _verdict(sides((20, 40), (30, 40)), 0.10) == "no"  # half fail already before the crossing
    assert _verdict({}, 0.10) == "-"


def test_the_day_section_trains_an_nrt_of_the_day_only_when_asked() -> None:
    assert DayConfig().design_n == 0  # off: the shipped tube is swept
    cfg = DayConfig(design_n=16, design_grid=(9, 3, 9))
    assert cfg.design_grid == (9, 3, 9)
    with pytest.raises(ValidationError, match="design_n"):
        DayConfig(design_n=-1)


def test_a_focus_band_goes_with_its_points_inside_the_swept_hours() -> None:
    cfg = DayConfig(design_n=16, focus_hours=(17.0, 20.0), focus_n=128)
    assert (cfg.focus_hours, cfg.focus_n) == ((17.0, 20.0), 128)
    for bad in ({"focus_hours": (17.0, 20.0)}, {"focus_n": 8}, {"focus_hours": (21.0, 23.0), "focus_n": 8}):
        with pytest.raises(ValidationError, match="`focus_hours` must be a band") as err:
            DayConfig(design_n=16, **bad)  # type: ignore[arg-type]
        assert "got focus_hours=" in str(err.value)


def test_truth_hours_are_points_per_cloud_inside_the_box_without_repeats() -> None:
    from tools.stages.tube_day import curve_points

    assert DayConfig().truth_hours == ()  # none unless asked
    pts = curve_points((6.0, 12.0, 23.5, 22.0), [0.0, 0.9], (8.5, 22.0))
    assert pts == [(8.5, 0.0), (12.0, 0.0), (22.0, 0.0), (8.5, 0.9), (12.0, 0.9), (22.0, 0.9)]
    with pytest.raises(
        ValidationError, match=r"`truth_hours` must lie inside `hours` \[6.0, 22.0\]; got 23.5"
    ):
        DayConfig(truth_hours=(8.0, 23.5))


def test_truth_hours_take_their_own_rollout_count_or_the_crossings() -> None:
    assert DayConfig(confirm_n=24).truth_rollouts == 24
    assert DayConfig(confirm_n=24, truth_n=8).truth_rollouts == 8
    with pytest.raises(ValidationError, match="truth_n"):
        DayConfig(truth_n=-1)


def test_a_truth_row_says_whether_the_tube_lies_inside_the_rollouts_interval() -> None:
    from reachability.day import TruthPoint
    from reachability.stats import clopper_pearson
    from tools.report import StageResult
    from tools.stages.tube_day import truth_rows

    def point(hour: float, failed: int, n: int, tube: float) -> dict[str, object]:
        ci = clopper_pearson(failed, n)
        return TruthPoint(hour, 0.0, n, failed, failed, tube, ci, ci).to_json()

    res = StageResult()
    rows = truth_rows([point(9.0, 1, 20, 0.05), point(18.5, 10, 20, 0.05)], res)
    assert [r[-1] for r in rows] == ["yes", "no"]  # 10/20 failed: 5% lies under its interval [27%, 73%]
    assert rows[1][:4] == ["0", "18.5 h", "5%", "10/20 [27%, 73%]"]
    assert res.metrics["day_truth_inside_ci"] == "1/2"
