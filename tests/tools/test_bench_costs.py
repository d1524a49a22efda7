"""The paper-scale cost model: each study's counts times unit costs, the paper's own counts, the CPU study's."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tools.bench.paper_scale import stage_costs
from tools.study import load_study

ROOT = Path(__file__).resolve().parents[2]
UNIT = {  # seconds (rates per second) of the kind the benchmark measures
    "render_ips": 250.0,
    "sample_ips": 400.0,
    "image_bytes_per_pixel": 2.0,
    "sample_bytes": 13.0,
    "loop_steps_per_s": 300.0,
    "nrt_step_s[paper]": 15.0,
    "nrt_step_s[cpu]": 0.15,
    "nrt_step_s[fast]": 0.06,
    "nrt_step_s[paper-cpu]": 0.12,
    "controller_s_per_image": 4e-3,
    "controller_s_per_image_epoch": 4e-4,
    "detector_s_per_image": 1e-4,
    "detector_s_per_image_epoch": 2e-4,
}


def _rows(name: str) -> dict[str, list[Any]]:
    study = dict(load_study(ROOT / "studies" / f"{name}.toml").configs)
    return {row[0]: row for row in stage_costs(study, UNIT)}


@pytest.mark.parametrize("name", ["quickstart", "paper-cpu", "paper"])
def test_every_stage_costs_something_and_the_total_is_their_sum(name: str) -> None:
    rows = _rows(name)
    total = rows.pop("all stages")[2]
    assert all(row[2] > 0 for row in rows.values()), rows
    assert total == pytest.approx(sum(row[2] for row in rows.values()))


def _paper_with(preset: str) -> dict[str, list[Any]]:
    study = dict(load_study(ROOT / "studies" / "paper.toml").configs)
    study["tube"] = study["tube"].model_copy(update={"preset": preset})
    return {row[0]: row for row in stage_costs(study, UNIT)}


def test_the_paper_study_is_costed_at_the_papers_counts() -> None:
    rows = _paper_with("paper")
    assert rows["detector: data"][1] == "400,000 renders"  # 240K + 40K + 120K
    assert rows["tube: NRT and its residual-only twin"][1] == "2 x 100,000 steps"
    # the supervised NRT's 65,536 + 65,536 points a step, its residual-only twin's 65,536
    assert rows["tube: NRT and its residual-only twin"][2] == pytest.approx(100_000 * 15.0 * 1.5)


def test_the_paper_study_trains_the_cpu_preset_at_a_fiftieth_of_the_paper_presets_cost() -> None:
    rows = _rows("paper")  # preset "paper-cpu": 2,000 steps of 16,384 + 16,384 points
    assert rows["tube: NRT and its residual-only twin"][1] == "2 x 2,000 steps"
    assert rows["tube: NRT and its residual-only twin"][2] == pytest.approx(2_000 * 0.12 * 1.5)
    assert 50 * rows["all stages"][2] < _paper_with("paper")["all stages"][2]


def test_the_cpu_study_keeps_the_papers_detector_data_and_is_costed_in_hours_not_days() -> None:
    rows = _rows("paper-cpu")
    assert rows["detector: data"][1] == "400,000 renders"
    assert rows["all stages"][2] < 3 * 3600 < _paper_with("paper")["all stages"][2]
