"""The detector workflow in one call: data from the tubes, the detector trained and calibrated, the baselines
fitted, the evaluation; into ``OUT/data``, ``OUT/detector`` and ``OUT/baselines`` (the study's detector stage)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safety.detector.baselines import fit_baselines
from safety.detector.config import DetectorConfig
from safety.detector.conformal import Threshold
from safety.detector.data import DetectorData, build_detector_data
from safety.detector.evaluation import DetectorEvaluation, evaluate_detector
from safety.detector.fit import calibrate_from_data, train_from_data


@dataclass(frozen=True)
class DetectorRun:
    """What the workflow made: the data, the saved detector, its threshold, its training record, the evaluation."""

    data: DetectorData
    detector_path: Path
    threshold: Threshold
    training: dict[str, Any]
    evaluation: DetectorEvaluation


def run_workflow(
    tubes: Sequence[str | Path],
    out: str | Path,
    config: DetectorConfig = DetectorConfig(),
    *,
    controller: str | Path,
    progress: bool = True,
) -> DetectorRun:
    """Render and label the splits from ``tubes`` (one per runway), train and calibrate the detector, fit the
    baselines of ``controller`` and evaluate all of them. ``out`` is the workflow's own folder: a rerun resumes
    its renders and replaces its detector and its baselines."""
    out = Path(out)
    data = build_detector_data(
        tubes,
        out / "data",
        config.data_config(),
        workers=config.workers,
        progress=progress,
        overwrite=True,
        controller=controller,
    )
    path, det = train_from_data(data.path, out / "detector", config.train_config(), overwrite=True)
    _, th = calibrate_from_data(path, data.path, config.alpha)
    baselines = fit_baselines(
        controller,
        out / "baselines",
        ensemble=config.ensemble,
        ensemble_epochs=config.ensemble_epochs,
        scod=config.scod,
        scod_k=config.scod_k,
        seed=config.seed,
        workers=config.workers,
        overwrite=True,  # the workflow's own cache
    )
    ev = evaluate_detector(path, data.path, config, controller=controller, baselines=baselines)
    return DetectorRun(data, path, th, det.card["training"], ev)
