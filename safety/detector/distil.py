"""Distillation: a compact student trained on a teacher detector's scores, to keep the control rate.

The pretrained detector sees what the compact one misses (other runways) but scores a frame ~40x
slower. The student fits the teacher's ``sigma`` (soft targets, binary cross-entropy) over the
teacher's own training frames and any extra unlabelled renders (other runways, other conditions:
the teacher labels them), and is then calibrated itself: its conformal guarantee is its own, on the
tube-labelled calibration failures, never inherited from the teacher.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from safety.detector.conformal import DEFAULT_ALPHA
from safety.detector.model import FailureDetector
from safety.detector.training import DetectorTrainConfig, train_detector


def distil(
    teacher_sigma: np.ndarray,
    inputs: np.ndarray,
    config: DetectorTrainConfig = DetectorTrainConfig(),
    *,
    progress: bool = True,
) -> tuple[FailureDetector, dict[str, Any]]:
    """A student (``config``, compact by default) fitted to the teacher's scores (N,) of the same frames, given as
    the student's inputs (N, 3, h, w) uint8 (``detector_inputs`` at ``config.input_size``)."""
    sigma = np.asarray(teacher_sigma, np.float64)
    if sigma.shape != (len(inputs),):
        raise InputError(f"`teacher_sigma` must be ({len(inputs)},), one per input; got {sigma.shape}.")
    hard = (sigma >= 0.5).astype(np.int8)  # the classes the teacher calls: train_detector's checks need both
    det, metrics = train_detector(inputs, hard, config, targets=np.clip(sigma, 0.0, 1.0), progress=progress)
    det.card["distilled"] = {"frames": len(inputs), "teacher_failure_share": float(hard.mean())}
    return det, metrics


def student_from_data(
    teacher: str | Path,
    data: str | Path,
    out: str | Path,
    *,
    rows: np.ndarray | None = None,
    extra: Any = None,
    alpha: float = DEFAULT_ALPHA,
    overwrite: bool = False,
) -> tuple[Path, float]:
    """The compact student of a saved ``teacher``'s scores over the detector data's train split (``rows``, default
    all) and every frame of ``extra`` (an unlabelled ``Dataset``, or None), saved at ``out`` and calibrated itself
    on the data's calibration failures at ``alpha``; returns its path and the seconds of scoring and training."""
    from safety.detector.data import DetectorData, dataset_inputs, score_rows
    from safety.detector.fit import calibrate_from_data

    d = DetectorData(data)
    tr = d.split("train")
    rows = np.arange(len(tr.labels)) if rows is None else np.asarray(rows)
    parts = [(tr.dataset, rows)] + ([] if extra is None else [(extra, np.arange(len(extra)))])
    t0 = time.perf_counter()
    teach = FailureDetector.load(teacher)
    sigma = np.concatenate([score_rows(teach.score, ds, r) for ds, r in parts])
    cfg = DetectorTrainConfig.preset("compact")
    x = np.concatenate([dataset_inputs(ds, r, size=cfg.input_size) for ds, r in parts])
    det, _ = distil(sigma, x, cfg, progress=False)
    seconds = time.perf_counter() - t0
    det.card["training_data"] = {"path": str(d.path.resolve()), "digest": d.digest, "rows": len(rows)}
    path = det.save(out, overwrite=overwrite)
    calibrate_from_data(path, d.path, alpha)
    return path, seconds
