"""Fit a failure detector to detector data: train on the ``train`` split, calibrate on the
``calib`` split's on-runway failures (less those of its held-out states), and score a whole split batch by batch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.model_files import claim_pair
from safety.detector.conformal import DEFAULT_ALPHA, Threshold, calibrate
from safety.detector.data import DetectorData, dataset_inputs, score_rows
from safety.detector.model import SCHEMA, FailureDetector
from safety.detector.training import DetectorTrainConfig, train_detector


def train_from_data(
    data: str | Path,
    out: str | Path,
    config: DetectorTrainConfig = DetectorTrainConfig(),
    *,
    overwrite: bool = False,
    option: str = "out",
) -> tuple[Path, FailureDetector]:
    """Train a detector on the data's ``train`` split; saved uncalibrated (flags at sigma >= 0.5).

    A detector already at ``out`` is replaced only with ``overwrite``, checked before training
    (``option`` names ``out`` in the refusal: ``--out`` on the command line).
    """
    claim_pair(out, overwrite=overwrite, option=option, schema=SCHEMA)
    d = DetectorData(data)
    tr = d.split("train")
    x = dataset_inputs(tr.dataset, size=config.input_size)
    det, _ = train_detector(x, tr.labels, config, values=tr.values)
    det.card.update(training_card(d))
    return det.save(out, overwrite=overwrite), det


def training_card(d: DetectorData) -> dict[str, Any]:
    """The card entries naming the detector data a detector was trained on (its train split) and its tubes."""
    return {
        "training_data": {"path": str(d.path.resolve()), "digest": d.digest},
        "tubes": d.manifest["tubes"],
    }


def calibrate_from_data(
    detector: str | Path, data: str | Path, alpha: float = DEFAULT_ALPHA
) -> tuple[Path, Threshold]:
    """Calibrate a saved detector on the data's ``calib`` failures (on the runway, less the held-out states')
    at ``alpha`` and rewrite its card (calibration updates the detector it is given: its weights stay as they were)."""
    det = FailureDetector.load(detector)
    d = DetectorData(data)
    ca = d.split("calib")
    rows, held = d.calibration_rows()  # on the runway: the failures a rollout can show
    th = calibrate(score_rows(det.score, ca.dataset, rows), alpha)
    det = det.calibrated(th)
    det.card["calibration_data"] = {
        "path": str(Path(data).resolve()),
        "digest": d.digest,
        "split": "calib",
        "failures": len(rows),
        "held_out_failures": len(held),
    }
    return det.save(
        detector, overwrite=True
    ), th  # the detector just loaded: a saved detector, not a user's file


@dataclass
class Scores:
    """Detector scores of the on-runway calibration failures, of the held-out in-distribution failures
    (other states of the calib split) and of every test row."""

    calib_failures: np.ndarray
    test: np.ndarray
    held_out_failures: np.ndarray


def score_data(det: FailureDetector, d: DetectorData) -> Scores:
    """The detector's scores of the calibration failures, the held-out failures and the test split."""
    ca, te = d.split("calib"), d.split("test")
    rows, held = d.calibration_rows()
    return Scores(  # batch by batch: the images never all sit in memory
        score_rows(det.score, ca.dataset, rows),
        score_rows(det.score, te.dataset, np.arange(len(te.dataset))),
        score_rows(det.score, ca.dataset, held),
    )
