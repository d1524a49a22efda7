"""Distillation: a compact student trained on a teacher detector's scores, to keep the control rate.

The pretrained detector sees what the compact one misses (other runways) but scores a frame ~40x
slower. The student fits the teacher's ``sigma`` (soft targets, binary cross-entropy) over the
teacher's own training frames and any extra unlabelled renders (other runways, other conditions:
the teacher labels them), and is then calibrated itself: its conformal guarantee is its own, on the
tube-labelled calibration failures, never inherited from the teacher.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from airsim.infra.errors import InputError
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
