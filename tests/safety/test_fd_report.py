"""The detector's full evaluation at test size: Table I, baselines at equal recall, label maps, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reachability.stats import clopper_pearson_lower
from safety.baselines import fit_baselines
from safety.detector import FDTrainConfig
from safety.ensemble import Ensemble
from safety.fd_data import FDData
from safety.fd_eval import table_one
from safety.fd_fit import calibrate_fd, train_fd
from safety.scod import SCOD
from tools.stages.detector import evaluate_fd


def test_evaluation_compares_the_detector_with_every_baseline_and_draws_the_label_maps(
    fd_data: FDData, tiny_controller: Path, tmp_path: Path
) -> None:
    det, _ = train_fd(fd_data.path, tmp_path / "fd", FDTrainConfig(epochs=3))
    calibrate_fd(det, fd_data.path, 0.1)
    base = fit_baselines(tiny_controller, tmp_path / "baselines", ensemble_epochs=5, scod_k=5)
    assert isinstance(base["ensemble"], Ensemble) and len(base["ensemble"]) == 5
    assert isinstance(base["scod"], SCOD)
    again = fit_baselines(tiny_controller, tmp_path / "baselines", ensemble_epochs=5, scod_k=5)  # cached
    imgs = fd_data.split("test").dataset[np.arange(8)].images
    np.testing.assert_array_equal(again["ensemble"].variance(imgs), base["ensemble"].variance(imgs))
    res = evaluate_fd(
        det,
        fd_data.path,
        tmp_path / "eval",
        0.1,
        controller=tiny_controller,
        baselines=base,
        label_map=("KMWH", "night-overcast"),
        label_map_cells=6,
    )
    (t1,) = [t for t in res.tables if t[0].startswith("Table I:")]
    *groups, mean = t1[2]
    assert mean[0] == "mean" and mean[2] == sum(r[2] for r in groups) and mean[3] == sum(r[3] for r in groups)
    assert mean[6] == pytest.approx(np.mean([r[6] for r in groups]), abs=1e-4)  # recall offline, averaged
    (beside,) = [t for t in res.tables if t[0].startswith("Table I beside the paper's")]
    assert beside[2][-1][0] == "mean" and beside[2][-1][4].endswith(" / 99.2")  # the paper's offline recall
    (cmp,) = [t for t in res.tables if t[0].startswith("detectors at equal recall")]
    names = [r[0] for r in cmp[2]]
    assert len(names) == 4 and names[0].startswith("NRT-trained") and "SCOD" in names
    for row in cmp[2]:
        recall = row[2]
        assert (
            recall >= 0.75
        )  # every score is calibrated to the same target recall (0.9) on the calibration set
    figures = {Path(f).name for _, f in res.figures}
    assert {"qhat_alpha.png", "roc.png", "label_maps.png"} <= figures
    for _, f in res.figures:
        assert Path(f).stat().st_size > 5_000
    assert 0.5 < res.metrics["auroc"] <= 1.0 and res.metrics["calibration_n"] > 0
    # the guarantee, tested on failures of calibration states kept out of calibration
    cal, held = fd_data.calibration_rows()
    assert res.metrics["calibration_n"] == len(cal) and res.metrics["held_out_n"] == len(held) > 0
    lo, hi = res.metrics["held_out_recall_lo95"], res.metrics["held_out_recall_hi95"]
    assert lo <= res.metrics["held_out_recall"] <= hi
    titles = [t[0] for t in res.tables]
    assert any(t.startswith("the guarantee in distribution") for t in titles)


def test_table_one_scores_no_cp_and_offline_over_the_whole_group_and_online_without_its_privileged_rows() -> (
    None
):
    """A hand-built group of 10 frames, 4 failures; every number below is counted by hand."""
    scores = np.array([0.95, 0.9, 0.92, 0.2, 0.8, 0.6, 0.4, 0.1, 0.05, 0.0])
    labels = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 0])
    # alpha 0.25, n = 7: k = ceil(8 * 0.75) = 6, the 6th largest score 0.75 is the offline threshold
    calib = np.array([0.99, 0.97, 0.92, 0.85, 0.8, 0.75, 0.1])
    t1 = table_one(
        scores, labels, [("KMWH", "evening-clear", np.arange(10))], calib, 0.25, seed=0, repeats=10
    )
    (r,) = t1.rows
    assert t1.offline.threshold == pytest.approx(0.75)
    assert (r["images"], r["failures"]) == (10, 4)  # the full group
    # no CP (sigma >= 0.5): failures 0.95, 0.9, 0.92 flagged, safe 0.8 and 0.6 flagged: 3 + 4 right of 10
    assert (r["recall_nocp"], r["accuracy_nocp"], r["false_alarm_nocp"]) == pytest.approx((0.75, 0.7, 2 / 6))
    # offline (>= 0.75): the same 3 failures, only 0.8 of the safe: 3 + 5 right of 10
    assert (r["recall_offline"], r["accuracy_offline"]) == pytest.approx((0.75, 0.8))
    assert r["false_alarm_offline"] == pytest.approx(1 / 6)
    # online: seed 0 gives rows 0 and 2 (0.95, 0.92) as privileged; n = 9, k = ceil(10 * 0.75) = 8, the
    # 8th largest of the 9 is 0.75; scored on the other 8 rows: 0.9 flagged, 0.2 not, 0.8 a false alarm
    assert (r["privileged"], r["online_images"], r["online_failures"], r["online_n"]) == (2, 8, 2, 9)
    assert (r["recall_online"], r["accuracy_online"]) == pytest.approx((0.5, 0.75))
    assert t1.summary["mean_accuracy_offline"] == pytest.approx(0.8)
    # the bounds count the failures each column scored: offline 3 of 4, online 1 of 2
    assert r["recall_offline_lower95"] == pytest.approx(clopper_pearson_lower(3, 4))
    assert r["recall_online_lower95"] == pytest.approx(clopper_pearson_lower(1, 2))


def test_table_one_tests_the_guarantee_on_held_out_failures_where_it_can_fail() -> None:
    """Held-out failures scored below the calibration ones: the held-out recall falls under 1 - alpha and its
    interval excludes the target, while the rank spread over halvings of the calibration set is unmoved."""
    rng = np.random.default_rng(0)
    calib, alpha = rng.beta(50, 1, 400), 0.1
    scores, labels = np.r_[rng.beta(50, 1, 50), rng.random(50)], np.r_[np.ones(50, int), np.zeros(50, int)]
    groups = [("KMWH", "evening-clear", np.arange(100))]
    fresh = rng.beta(50, 1, 300)
    good = table_one(scores, labels, groups, calib, alpha, held_out_failure_scores=fresh, repeats=100).summary
    bad = table_one(scores, labels, groups, calib, alpha, held_out_failure_scores=fresh - 0.05, repeats=100)
    b = bad.summary
    assert good["held_out_holds"] and good["held_out_recall_hi95"] >= 1 - alpha and good["held_out_n"] == 300
    assert (
        b["held_out_recall"] < 1 - alpha and b["held_out_recall_hi95"] < 1 - alpha and not b["held_out_holds"]
    )
    for k in ("rank_spread_mean", "rank_spread_q05", "rank_spread_q95"):  # the old figure cannot see it
        assert b[k] == good[k]
