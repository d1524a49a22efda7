"""The detector's full evaluation at test size: Table I, baselines at equal recall, label maps, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from safety.baselines import fit_baselines
from safety.detector import FDTrainConfig
from safety.ensemble import Ensemble
from safety.fd_data import FDData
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
