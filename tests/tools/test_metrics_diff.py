"""Two runs' metrics.json compared: a changed figure is named, moved wall times and rates are set apart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from airsim.infra.errors import MissingInput
from tests.cli_run import cli_here
from tools.metrics_diff import diff_runs


def _run(folder: Path, auroc: float, seconds: float, hz: float) -> Path:
    folder.mkdir(parents=True)
    metrics = {
        "run": {"commit": f"c{seconds}", "written": "2026-12-24"},
        "detector": {
            "metrics": {"auroc": auroc, "seconds": seconds, "peak_rss_mb": 900 + seconds},
            "tables": {"Table I": {"columns": ["group", "recall"], "rows": [["KMWH", auroc]]}},
        },
        "mitigation": {
            "metrics": {"vbc_hz": hz, "rate_ratio": hz / 500},
            "tables": {"t": {"rows": [[f"{hz} Hz"]]}},
        },
    }
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_timings_are_set_apart_and_a_changed_figure_is_named(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", auroc=0.81, seconds=10.0, hz=400.0)
    same = diff_runs(a, _run(tmp_path / "b", auroc=0.81, seconds=12.5, hz=380.0))
    assert (
        same.figures == [] and len(same.timing) == 6 and same.same == 6
    )  # the rest: auroc, its cell, labels
    changed = diff_runs(a, _run(tmp_path / "c", auroc=0.79, seconds=10.0, hz=400.0))
    assert [k for k, _, _ in changed.figures] == [
        "/detector/metrics/auroc",
        "/detector/tables/Table I/rows[0][1]",
    ]
    assert changed.figures[0][1:] == (0.81, 0.79)


def test_the_results_command_prints_the_comparison(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", auroc=0.81, seconds=10.0, hz=400.0)
    b = _run(tmp_path / "b", auroc=0.79, seconds=11.0, hz=400.0)
    res = cli_here("results", str(a), "--diff", str(b))
    assert res.returncode == 0, res.stderr
    assert "2 figures differ" in res.stdout and "/detector/metrics/auroc: 0.81 -> 0.79" in res.stdout
    with pytest.raises(MissingInput, match="finished study run folder"):
        diff_runs(a, tmp_path / "nowhere")


def test_a_key_only_one_run_holds_is_a_figure_and_the_same_count_is_of_shared_keys(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", auroc=0.81, seconds=10.0, hz=400.0)
    b = _run(tmp_path / "b", auroc=0.81, seconds=10.0, hz=400.0)
    m = json.loads((b / "metrics.json").read_text())
    m["detector"]["metrics"]["new_figure"] = 1.0
    (b / "metrics.json").write_text(json.dumps(m))
    d = diff_runs(a, b)
    assert d.figures == [("/detector/metrics/new_figure", None, 1.0)] and d.timing == []
    assert d.same == d.n_before == d.n_after - 1
