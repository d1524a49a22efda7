"""The history detector's figure and table read the benchmark's rows: one value per seed and test condition."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tools.bench.detector_history import _row
from tools.figures.detector_history import auroc_by_condition, draw


def _rows(aurocs: list[float]) -> list[dict[str, object]]:
    groups = ("KMWH evening-clear", "KMWH morning-clear", "KMWH night-clear")
    return [
        {
            "auroc": a,
            "recall": 0.5,
            "accuracy": 0.8,
            "held_out_recall": 1.0,
            "threshold": 0.01,
            "train_seconds": 1.0,
            "groups": {
                g: {"auroc": a + 0.1 * i, "recall": 0.5, "accuracy": 0.8} for i, g in enumerate(groups)
            },
        }
        for a in aurocs
    ]


def test_the_figure_has_a_dot_per_seed_and_condition(tmp_path: Path) -> None:
    bench = {"extra": {"rows": {"frame": _rows([0.6, 0.7]), "frame + history": _rows([0.7, 0.8])}}}
    (tmp_path / "b.json").write_text(json.dumps(bench))
    per = auroc_by_condition(bench)
    assert np.allclose(per["frame"]["KMWH night-clear"], [0.8, 0.9])
    png = draw(tmp_path / "b.json", tmp_path / "f.png")
    assert png.stat().st_size > 10_000


def test_the_table_row_gives_each_conditions_mean_and_range() -> None:
    from types import SimpleNamespace

    rows = [SimpleNamespace(**r) for r in _rows([0.6, 0.7])]
    row = _row("frame", rows, "KMWH")
    assert row[:5] == ["frame", 2, "0.650 (0.600-0.700)", "0.750 (0.700-0.800)", "0.850 (0.800-0.900)"]
    assert row[5] == "50.0 / 80.0"
