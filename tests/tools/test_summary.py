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


def test_the_teacher_and_student_headline_appears_only_where_the_stage_ran_them() -> None:
    m = {"auroc": 0.81, "auroc[teacher]": 0.76, "auroc[student]": 0.9}
    m |= {"mean_recall_offline[teacher]": 0.697, "mean_accuracy_offline[teacher]": 0.672}
    m |= {"mean_recall_offline[student]": 0.937, "mean_accuracy_offline[student]": 0.658}
    rows = _rows(summary_markdown({"detector": StageResult(metrics=m)}))
    (row,) = [r for f, r in rows.items() if "distilled compact student" in f]
    assert row[2] == "teacher 0.760 (69.7 / 67.2), student 0.900 (93.7 / 65.8)"
    rows = _rows(summary_markdown({"detector": StageResult(metrics={"auroc": 0.81})}))
    assert not [f for f in rows if "student" in f]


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


def test_the_speed_pipelines_headline_reads_the_calibrated_tubes_with_the_raw_beside() -> None:
    mit = {  # the night numbers of the issue: the raw speed NRT 68.7%, calibrated 79.9%, of the safe starts
        "vbc_tube_safe_start_pct[night-clear]": 92.6,
        "vbc_tube_calibrated_safe_start_pct[night-clear]": 92.6,
        "speed_tube_safe_start_pct[night-clear]": 68.7,
        "speed_tube_calibrated_safe_start_pct[night-clear]": 79.9,
        "speed_tube_volume_pct[night-clear]": 40.0,  # % of the whole domain, raw: the old headline's input
        "vbc_tube_volume_pct[night-clear]": 60.0,
        "pipeline_tube_safe_start_pct[night-clear]": 4.9,  # the GPS tube was not calibrated: no row
        "rate_ratio": 0.7,
    }
    rows = _rows(summary_markdown({"mitigation": StageResult(metrics=mit)}))
    speed = next(r for f, r in rows.items() if "speed fallback" in f)
    assert speed[2] == "calibrated 79.9% vs 92.6% (-14%); raw NRTs 68.7% vs 92.6% (-26%)"
    assert speed[3] == "14.83% vs 25.75% (-42%)"
    assert not [f for f in rows if "GPS fallback" in f]
    rate = next(r for f, r in rows.items() if f.startswith("control rate"))
    assert "measured closed loop" in rate[1] and rate[2] == "0.70x"
    del mit["vbc_tube_calibrated_safe_start_pct[night-clear]"]  # an uncalibrated VBC tube: no tube figure
    assert not [f for f in _rows(summary_markdown({"mitigation": StageResult(metrics=mit)})) if "tube" in f]


def test_mitigation_and_retraining_headlines_are_means_beside_the_papers() -> None:
    mit = {
        "vbc_tube_calibrated_safe_start_pct[night-clear]": 60.0,
        "vbc_tube_calibrated_safe_start_pct[morning-clear]": 20.0,
        "speed_tube_calibrated_safe_start_pct[night-clear]": 30.0,
        "speed_tube_calibrated_safe_start_pct[morning-clear]": 20.0,
        "pipeline_tube_calibrated_safe_start_pct[night-clear]": 20.0,
        "rate_ratio": 0.81,
    }
    ret = {
        "seeds": 3,
        "tube_change_pct_mean[night-clear]": -30.0,
        "tube_change_pct_std[night-clear]": 12.0,
        "prediction_error_change_pct_mean[KATL][night-clear]": -13.0,  # the mean over the seeds, same frames
        "prediction_error_change_pct_std[KATL][night-clear]": 4.0,
    }
    rows = _rows(
        summary_markdown({"mitigation": StageResult(metrics=mit), "retrain": StageResult(metrics=ret)})
    )
    speed = next(r for f, r in rows.items() if "speed fallback" in f)
    assert speed[2] == "calibrated 25.0% vs 40.0% (-38%)"  # means over 2 conditions
    gps = next(r for f, r in rows.items() if "GPS fallback" in f)
    assert gps[2] == "calibrated 20.0% vs 60.0% (-67%)"  # only the condition both have
    seeds = next(r for f, r in rows.items() if "over 3 seeds" in f and f.startswith("tube change"))
    assert seeds[2] == "night-clear -30% ± 12" and seeds[3] == "-20% tube volume"
    katl = next(r for f, r in rows.items() if "KATL, the same frames" in f)
    assert katl[2] == "night-clear -13% ± 4"


def test_the_mitigation_stages_paper_table_quotes_the_calibrated_tubes_first() -> None:
    from tools.mitigation_report import paper_table as _paper_table

    m = {
        "vbc_tube_safe_start_pct[night-clear]": 92.6,
        "vbc_tube_calibrated_safe_start_pct[night-clear]": 92.6,
        "speed_tube_safe_start_pct[night-clear]": 68.7,
        "speed_tube_calibrated_safe_start_pct[night-clear]": 79.9,
        "pipeline_tube_safe_start_pct[night-clear]": 4.9,
        "vbc_hz": 33.0,
        "pipeline_hz": 23.1,
        "rate_ratio": 0.7,
    }
    res = StageResult(metrics=m)
    _paper_table(res, ["night-clear"])
    rows = {r[0]: r[2] for r in res.tables[0][2]}
    assert (
        rows["tube volume, VBC -> speed pipeline"]
        == "calibrated 92.6% -> 79.9% (-14%); raw NRTs 92.6% -> 68.7% (-26%)"
    )
    assert rows["tube volume, VBC -> GPS pipeline"].startswith("not calibrated; raw NRTs 92.6% -> 4.9%")
    assert rows["control rate, VBC -> pipeline (measured closed loop)"] == "33.0 -> 23.1 Hz (0.7x)"
