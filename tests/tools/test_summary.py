"""The report's summary: each stage's headline beside the paper's figure, from the stages' own metrics."""

from __future__ import annotations

from safety.paper import TABLE_I, TABLE_I_MEAN, paper_row
from tools.report import StageResult
from tools.summary import summary_markdown


def _rows(lines: list[str]) -> dict[str, list[str]]:
    """Table rows of the summary by finding: [stage, finding, ours, paper]."""
    out = {}
    for line in lines:
        if line.startswith("| [") or line.startswith("| "):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == 4 and cells[0] != "stage" and not cells[0].startswith("---"):
                out[cells[1]] = cells
    return out


def test_detector_headlines_put_the_papers_table_i_mean_beside_ours() -> None:
    m = {
        "mean_recall_nocp": 0.9,
        "mean_accuracy_nocp": 0.8,
        "mean_recall_offline": 0.991,
        "mean_accuracy_offline": 0.85,
        "mean_recall_online": 0.995,
        "mean_accuracy_online": 0.83,
        "auroc": 0.96,
        "alpha": 0.005,
        "qhat": 0.9,
    }
    rows = _rows(summary_markdown({"detector": StageResult(metrics=m)}))
    (offline,) = [r for f, r in rows.items() if "offline CP" in f]
    assert offline[2] == "99.1 / 85.0" and offline[3] == f"{TABLE_I_MEAN[2]:.1f} / {TABLE_I_MEAN[3]:.1f}"
    (online,) = [r for f, r in rows.items() if "online CP" in f]
    assert online[2] == "99.5 / 83.0" and online[3] == "99.5 / 87.3"
    assert any(r[2] == "0.005, 0.9" and r[3] == "0.005, 0.981" for r in rows.values())


def test_stages_that_did_not_run_or_metrics_missing_leave_their_rows_out() -> None:
    tube = StageResult(
        metrics={
            "truth_iou[morning-clear]": 0.95,
            "truth_iou[night-clear]": 0.91,
            "truth_false_safe_upper95[night-clear]": 0.018,
            "truth_false_safe[night-clear]": "7/796",
        },
        figures=[("slices", "tube/slices.png")],
    )
    lines = summary_markdown({"tube": tube, "preview": StageResult()})
    rows = _rows(lines)
    assert {r[0] for r in rows.values()} == {"[tube](#tube)"}
    iou = next(r for f, r in rows.items() if f.startswith("tube against"))
    assert iou[2] == "0.910 to 0.950"
    fs = next(r for f, r in rows.items() if f.startswith("starts the tube calls safe"))
    assert fs[2] == "night-clear 7/796 (<= 1.8%)"
    assert "- tube: [slices](tube/slices.png)" in lines
    assert summary_markdown({}) == ["## Summary", ""]


def test_the_papers_table_i_rows_are_found_by_runway_and_evening_condition() -> None:
    assert paper_row("KSFO", "evening-overcast") == TABLE_I[("KSFO", "overcast")]
    assert paper_row("KMWH", "morning-clear") is None  # the paper's Table I is evening only
    means = [sum(r[i] for r in TABLE_I.values()) / len(TABLE_I) for i in range(6)]
    # the copied rows give the paper's mean row (within its rounding of the rows)
    assert all(abs(x - p) <= 0.1 for x, p in zip(means, TABLE_I_MEAN, strict=True))


def test_mitigation_and_retraining_headlines_are_means_beside_the_papers() -> None:
    mit = {
        "vbc_tube_volume_pct[night-clear]": 60.0,
        "vbc_tube_volume_pct[morning-clear]": 20.0,
        "speed_tube_volume_pct[night-clear]": 30.0,
        "speed_tube_volume_pct[morning-clear]": 20.0,
        "pipeline_tube_volume_pct[night-clear]": 20.0,
        "rate_ratio": 0.81,
    }
    ret = {
        "seeds": 3,
        "tube_change_pct_mean[night-clear]": -30.0,
        "tube_change_pct_std[night-clear]": 12.0,
        "trajectory_cte_error_change_pct[KATL][night-clear]": -8.0,  # the first seed's
        "cte_error_change_pct_mean[KATL][night-clear]": -13.0,  # the mean over the seeds
    }
    rows = _rows(
        summary_markdown({"mitigation": StageResult(metrics=mit), "retrain": StageResult(metrics=ret)})
    )
    speed = next(r for f, r in rows.items() if "speed fallback" in f)
    assert (
        speed[2] == "25.0% vs 40.0% (-38%)" and speed[3] == "14.83% vs 25.75% (-42%)"
    )  # means over 2 conditions
    gps = next(r for f, r in rows.items() if "GPS fallback" in f)
    assert gps[2] == "20.0% vs 60.0% (-67%)"  # only the condition both have
    seeds = next(r for f, r in rows.items() if "over 3 seeds" in f)
    assert seeds[2] == "night-clear -30% ± 12" and seeds[3] == "-20% tube volume"
    katl = next(r for f, r in rows.items() if "KATL, mean over 3 seeds" in f)
    assert katl[2] == "night-clear -13%"
