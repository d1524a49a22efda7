"""The cost model: stage sums of its rows, renders kept or made again, disk per stage, and its error on measured runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.tools.test_bench_costs import UNIT
from tools.cost_model import (
    STAGES,
    measured_stages,
    prediction_errors,
    stage_costs,
    stage_disk_bytes,
    stage_seconds,
)
from tools.study import load_study

ROOT = Path(__file__).resolve().parents[2]


def _study(name: str, images: str | None = None) -> dict[str, Any]:
    study = dict(load_study(ROOT / "studies" / f"{name}.toml").configs)
    if images is not None:
        study["policy"] = study["policy"].model_copy(update={"images": images})
    return study


def test_stage_seconds_are_their_rows_summed_and_add_up_to_the_total() -> None:
    rows = stage_costs(_study("paper-cpu"), UNIT)
    per = stage_seconds(rows)
    assert set(per) == set(STAGES) and all(v > 0 for v in per.values())
    assert sum(per.values()) == pytest.approx(rows[-1][2])
    tube = sum(r[2] for r in rows if r[0].startswith("tube"))
    assert per["tube"] == pytest.approx(tube)


def test_renders_made_again_cost_the_in_memory_rate_where_kept_ones_cost_the_disk_and_a_read() -> None:
    none, kept = _study("paper", "none"), _study("paper", "all")
    pol = none["policy"]
    main = int(np.prod(pol.grid)) * len(pol.conditions)  # 61 x 21 x 61 x 6
    grid = main + int(np.prod(pol.independent_grid)) * len(pol.conditions)
    rows = {r[0]: r for r in stage_costs(none, UNIT)}
    assert rows["policy samples"][2] == pytest.approx(grid / UNIT["sample_ips"])
    assert rows["mitigation: the detector on the policy renders"][2] == pytest.approx(
        main / UNIT["sample_ips"]
    )
    krows = {r[0]: r for r in stage_costs(kept, UNIT)}
    assert krows["policy samples"][2] == pytest.approx(
        main / UNIT["render_ips"] + (grid - main) / UNIT["sample_ips"]
    )
    assert krows["mitigation: the detector on the policy renders"][2] == pytest.approx(
        main * UNIT["controller_s_per_image"]
    )


def test_the_policy_stage_stores_only_its_samples_unless_it_keeps_the_renders() -> None:
    none, kept = (
        stage_disk_bytes(_study("paper", "none"), UNIT),
        stage_disk_bytes(_study("paper", "all"), UNIT),
    )
    assert none["policy"] == pytest.approx(900_846 * UNIT["sample_bytes"])  # every sample, no render
    assert kept["policy"] - none["policy"] == pytest.approx(
        468_846 * 360 * 200 * UNIT["image_bytes_per_pixel"]
    )
    assert (
        none["detector"] == kept["detector"] == pytest.approx(400_000 * 180 * 100 * 2.0)
    )  # stored at 180 x 100


def test_prediction_errors_are_relative_to_the_measured_and_pooled_over_the_stages_both_name() -> None:
    err = prediction_errors({"render": 110.0, "tube": 90.0, "retrain": 5.0}, {"render": 100.0, "tube": 100.0})
    assert err == pytest.approx({"render": 0.1, "tube": -0.1, "all": 0.0})


def test_measured_stages_read_a_runs_metrics() -> None:
    metrics = {
        "render": {"metrics": {"seconds": 12.0, "disk_mb": 904.3}},
        "tube": {"seconds": 103.1},
        "run": {},
    }
    assert measured_stages(metrics) == {"render": (12.0, 904.3e6), "tube": (103.1, 0.0)}


def test_an_nrt_step_costs_its_points_at_the_presets_measured_rate() -> None:
    rows = {
        r[0]: r for r in stage_costs(_study("quickstart"), UNIT)
    }  # fast preset cut to 2,048 + 2,048 points
    tube = _study("quickstart")["tube"]
    full = tube.iterations * UNIT["nrt_step_s[fast]"] * (2048 + 2048) / (8192 + 8192)
    assert rows["mitigation: two NRTs (GPS, speed)"][2] == pytest.approx(2 * full)
