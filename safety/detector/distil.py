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
from typing import Any, cast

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


def teacher_from_data(
    data: str | Path,
    out: str | Path,
    config: DetectorTrainConfig,
    *,
    alpha: float = DEFAULT_ALPHA,
    overwrite: bool = False,
    progress: bool = True,
) -> tuple[Path, np.ndarray]:
    """The pretrained teacher (``config``, an effnet-lite0 recipe with all 16 blocks frozen) trained on the detector
    data's train split, saved at ``out`` and calibrated at ``alpha``; returns its path and its scores (N,) of the
    train split, read off the features training cached (the backbone runs once per frame, not again to distil)."""
    import torch

    from airsim.infra.model_files import claim_pair
    from safety.detector.data import DetectorData, dataset_inputs
    from safety.detector.fit import calibrate_from_data, training_card
    from safety.detector.model import SCHEMA
    from safety.detector.pretrained import BLOCKS, PretrainedDetectorNet, cache_features

    if config.arch != "effnet-lite0" or config.frozen_blocks != BLOCKS:
        raise InputError(
            f"the teacher must be effnet-lite0 with all {BLOCKS} blocks frozen (its features cached); "
            f"got arch {config.arch} with {config.frozen_blocks} frozen."
        )
    claim_pair(out, overwrite=overwrite, option="out", schema=SCHEMA)
    d = DetectorData(data)
    tr = d.split("train")
    x = dataset_inputs(tr.dataset, size=config.input_size)
    if progress:
        print(f"caching the teacher's frozen features of {len(x)} training frames")
    feats = cache_features(PretrainedDetectorNet.from_imagenet(config.input_size, BLOCKS), x)
    det, _ = train_detector(x, tr.labels, config, values=tr.values, features=feats, progress=progress)
    with torch.inference_mode():
        net = cast(PretrainedDetectorNet, det.model)
        logits = torch.cat([net.tail(feats[i : i + 512]) for i in range(0, len(feats), 512)])
    det.card.update(training_card(d))
    path = det.save(out, overwrite=overwrite)
    calibrate_from_data(path, d.path, alpha)
    return path, torch.sigmoid(logits).double().numpy()


def student_from_data(
    teacher: str | Path,
    data: str | Path,
    out: str | Path,
    *,
    rows: np.ndarray | None = None,
    extra: Any = None,
    alpha: float = DEFAULT_ALPHA,
    teacher_sigma: np.ndarray | None = None,
    overwrite: bool = False,
) -> tuple[Path, float]:
    """The compact student of a saved ``teacher``'s scores over the detector data's train split (``rows``, default
    all) and every frame of ``extra`` (an unlabelled ``Dataset``, or None), saved at ``out`` and calibrated itself
    on the data's calibration failures at ``alpha``; returns its path and the seconds of scoring and training.
    ``teacher_sigma``: the teacher's scores of those train rows when already known (``teacher_from_data``'s)."""
    from safety.detector.data import DetectorData, dataset_inputs, score_rows
    from safety.detector.fit import calibrate_from_data

    d = DetectorData(data)
    tr = d.split("train")
    rows = np.arange(len(tr.labels)) if rows is None else np.asarray(rows)
    parts = [(tr.dataset, rows)] + ([] if extra is None else [(extra, np.arange(len(extra)))])
    if teacher_sigma is not None and np.shape(teacher_sigma) != rows.shape:
        raise InputError(
            f"`teacher_sigma` must be ({len(rows)},), one per train row; got {np.shape(teacher_sigma)}."
        )
    t0 = time.perf_counter()
    teach = FailureDetector.load(teacher)
    known = [] if teacher_sigma is None else [np.asarray(teacher_sigma, np.float64)]
    sigma = np.concatenate(known + [score_rows(teach.score, ds, r) for ds, r in parts[len(known) :]])
    cfg = DetectorTrainConfig.preset("compact")
    x = np.concatenate([dataset_inputs(ds, r, size=cfg.input_size) for ds, r in parts])
    det, _ = distil(sigma, x, cfg, progress=False)
    seconds = time.perf_counter() - t0
    det.card["training_data"] = {"path": str(d.path.resolve()), "digest": d.digest, "rows": len(rows)}
    path = det.save(out, overwrite=overwrite)
    calibrate_from_data(path, d.path, alpha)
    return path, seconds
