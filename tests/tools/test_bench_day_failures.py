"""The day-failures benchmark's counts, tables and saved cells, on hand-made cells (nothing rendered)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from reachability.stats import clopper_pearson
from tools.bench import day_failures as df


def _cell(runway: str, condition: str, n_safe: int, caused: int, saved_by: list[list[str]]) -> dict[str, Any]:
    starts = [{"start": [0.0, 150.0, 0.0], "failed": True, "saved_by": s} for s in saved_by]
    starts.append(
        {"start": [1.0, 150.0, 0.0], "failed": False, "saved_by": []}
    )  # not reproduced: not counted
    return {
        "runway": runway,
        "condition": condition,
        "vision_caused": {
            "n_safe": n_safe,
            "n_vision_failed": caused + 1,
            "n_true_failed": 1,
            "n_vision_caused": caused,
        },
        "attribution": {"starts": starts} if saved_by else None,
        "rollout_s": 1.0,
        "explain_s": 2.0,
    }


CELLS = [
    {
        **_cell("KATL", "morning-clear", 50, 3, [["side_stripes"], ["side_stripes", "sky"], []]),
        "joint": {"all_markings": [False], "everything": [True]},  # the one unexplained failure
    },
    _cell("KATL", "evening-clear", 50, 0, []),
    _cell("KEWR", "morning-clear", 40, 1, [["taxiway_lines"]]),
]


def test_counts_sum_the_cells_and_count_a_failure_once_per_element_that_saves_it() -> None:
    k = df._counts(CELLS)
    assert (k["n_safe"], k["vision_caused"], k["reproduced"], k["explained"]) == (140, 4, 4, 3)
    assert k["by"]["side_stripes"] == 2 and k["by"]["sky"] == 1 and k["by"]["taxiway_lines"] == 1
    assert k["only"]["side_stripes"] == 1 and k["only"]["sky"] == 0  # the second is saved by two


def test_the_tables_hold_a_row_per_cell_per_runway_and_in_all_with_the_interval() -> None:
    columns, rows = df.cell_rows(CELLS)
    assert len(rows) == 3 + 2 + 1 and columns[4] == "vision-caused"
    assert rows[1][4] == "0/50" and rows[1][6] == "[0.0, 7.1]"  # a 0 of 50: below 7.1%, two-sided 95%
    assert rows[-1][:5] == ["all", "all three", "7/140", "3/140", "4/140"]
    _, arows = df.attribution_rows(CELLS)
    named = {r[0]: r for r in arows}
    assert named["side_stripes"][1:4] == [2, 0, 2] and named["unexplained"][3] == 1
    assert named["unexplained, saved by everything"][1:4] == [1, 0, 1]
    assert named["unexplained, saved by all_markings"][3] == 0
    s = df.summary(CELLS, "model", 50)
    assert s["all"]["explained_share"] == pytest.approx(0.75)
    assert s["runways"]["KATL"]["share"] == pytest.approx(3 / 100)
    assert s["runways"]["KATL"]["ci95"] == pytest.approx(list(clopper_pearson(3, 100)))


def test_starts_are_seeded_per_runway_and_inside_its_safe_box() -> None:
    a, b = df.day_starts("KEWR", 30), df.day_starts("KEWR", 30)
    assert np.array_equal(a, b) and not np.array_equal(a, df.day_starts("KATL", 30))
    assert np.abs(a[:, 0]).max() < 9.0 and a[:, 1].min() >= 100 and a[:, 1].max() <= 250
    assert np.abs(a[:, 2]).max() <= 30


def test_saved_cells_are_reused_only_for_the_same_weights_size_and_elements(tmp_path: Path) -> None:
    model = tmp_path / "model"
    model.with_suffix(".pt").write_bytes(b"weights")
    from airsim.camera.elements import ELEMENTS
    from tools.bench.common import weights_digest

    doc = {"weights": weights_digest(model), "n_starts": 50, "elements": list(ELEMENTS), "cells": CELLS[:2]}
    (tmp_path / "KATL.json").write_text(json.dumps(doc))
    assert df.load_runway(tmp_path, "KATL", model, 50) == CELLS[:2]
    assert df.load_runway(tmp_path, "KATL", model, 40) is None
    assert df.load_runway(tmp_path, "KEWR", model, 50) is None
    (tmp_path / "KATL.json").write_text(json.dumps({**doc, "elements": list(ELEMENTS[:-1])}))
    assert df.load_runway(tmp_path, "KATL", model, 50) is None  # explained with fewer elements: again
    (tmp_path / "KATL.json").write_text(json.dumps(doc))
    model.with_suffix(".pt").write_bytes(b"retrained")
    assert df.load_runway(tmp_path, "KATL", model, 50) is None


def test_an_unknown_runway_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        df.main(["KXYZ"])
    assert "unknown runway 'KXYZ'; valid: KMWH" in capsys.readouterr().err


def test_a_failure_several_groups_save_counts_once_and_a_seed_row_splits_day_from_evening() -> None:
    cells = [{**CELLS[0], "joint": {"all_markings": [True], "everything": [True]}}, *CELLS[1:]]
    assert df._counts(cells)["any_group"] == 1 and df._counts(cells)["joint"]["all_markings"] == 1
    row = df.seed_row("seed 0", cells)
    assert row[0] == "seed 0" and row[1] == "4/90"  # the mornings: KATL's 3 and KEWR's 1 of 50 + 40
    assert row[2:4] == ["75", "100"]  # 3 of 4 alone, the fourth by a group
    assert row[5:8] == ["0/50", "0", "0"]  # the evening: nothing failed
