"""Fit a failure detector to failure-detector data: train on the ``train`` split, calibrate on the
``calib`` split's on-runway failures, and score a whole split batch by batch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safety.baselines import score_rows
from safety.conformal import DEFAULT_ALPHA, Threshold, calibrate
from safety.detector import FailureDetector, FDTrainConfig, train_detector
from safety.fd_data import FDData, dataset_inputs


def train_fd(
    data: str | Path, out: str | Path, config: FDTrainConfig = FDTrainConfig()
) -> tuple[Path, FailureDetector]:
    """Train a detector on the data's ``train`` split; saved uncalibrated (flags at sigma >= 0.5)."""
    d = FDData(data)
    tr = d.split("train")
    x = dataset_inputs(tr.dataset, size=config.input_size)
    det, _ = train_detector(x, tr.labels, config, values=tr.values)
    det.card.update(
        training_data={"path": str(Path(data).resolve()), "digest": d.digest},
        tubes=d.manifest["tubes"],
    )
    return det.save(out), det


def calibrate_fd(
    detector: str | Path, data: str | Path, alpha: float = DEFAULT_ALPHA
) -> tuple[Path, Threshold]:
    """Calibrate a saved detector on the data's ``calib`` failures at ``alpha`` and rewrite its card."""
    det = FailureDetector.load(detector)
    d = FDData(data)
    ca = d.split("calib")
    rows = ca.failures()  # on the runway: the failures a rollout can show
    th = calibrate(score_rows(det.score, ca.dataset, rows), alpha)
    det = det.calibrated(th)
    det.card["calibration_data"] = {"path": str(Path(data).resolve()), "digest": d.digest, "split": "calib"}
    return det.save(detector), th


@dataclass
class Scores:
    """Detector scores of the on-runway calibration failures and of every test row."""

    calib_failures: np.ndarray
    test: np.ndarray


def score_data(det: FailureDetector, d: FDData) -> Scores:
    ca, te = d.split("calib"), d.split("test")
    return Scores(  # batch by batch: the images never all sit in memory
        score_rows(det.score, ca.dataset, ca.failures()),
        score_rows(det.score, te.dataset, np.arange(len(te.dataset))),
    )
