"""The detector's full evaluation at test size: Table I, baselines at equal recall, label maps, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from safety.detector import DetectorTrainConfig
from safety.detector.baselines import fit_baselines
from safety.detector.config import DetectorConfig
from safety.detector.data import DetectorData
from safety.detector.ensemble import Ensemble
from safety.detector.evaluation import evaluate_detector
from safety.detector.fit import calibrate_from_data, train_from_data
from safety.detector.scod import SCOD
from tools.detector_report import detector_report


def test_evaluation_compares_the_detector_with_every_baseline_and_draws_the_label_maps(
    fd_data: DetectorData, tiny_controller: Path, tmp_path: Path
) -> None:
    det, _ = train_from_data(fd_data.path, tmp_path / "det", DetectorTrainConfig(epochs=3))
    calibrate_from_data(det, fd_data.path, 0.1)
    base = fit_baselines(tiny_controller, tmp_path / "baselines", ensemble_epochs=5, scod_k=5)
    assert isinstance(base.ensemble, Ensemble) and len(base.ensemble) == 5
    assert isinstance(base.scod, SCOD)
    again = fit_baselines(tiny_controller, tmp_path / "baselines", ensemble_epochs=5, scod_k=5)  # cached
    imgs = fd_data.split("test").dataset[np.arange(8)].images
    assert again.ensemble is not None
    np.testing.assert_array_equal(again.ensemble.variance(imgs), base.ensemble.variance(imgs))
    # five fresh seeds, not the controller's own
    assert again.ensemble.card["seeds"] == [100, 101, 102, 103, 104]
    cfg = DetectorConfig(alpha=0.1, label_map=("KMWH", "night-overcast"), label_map_cells=6)
    ev = evaluate_detector(det, fd_data.path, cfg, controller=tiny_controller, baselines=base)
    assert ev.comparison is not None and ev.label_maps is not None
    assert ev.label_maps.maps["NRT (tube membership)"].shape == (6, 6)
    res = detector_report(ev, tmp_path / "eval")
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
    # the share of safe test frames the offline threshold flags, and its warning only past half
    te = fd_data.split("test")
    safe = te.on_runway & (te.labels == 0)
    share = float(np.mean(ev.scores.test[safe] >= ev.table.offline.threshold))
    assert res.metrics["offline_flagged_safe_share"] == round(share, 3)
    assert any(n.startswith("Warning: the offline threshold flags") for n in res.notes) == (share > 0.5)
