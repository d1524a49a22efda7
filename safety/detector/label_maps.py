"""Label maps (paper Fig. 9): a (px, theta) grid at py = SLICE_PY_M rendered under one condition, labelled
"leads to failure" by the NRT, by the detector (without and with conformal prediction) and by the baselines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from reachability.domain import SLICE_PY_M
from safety.detector.baselines import Baselines
from safety.detector.data import DetectorData
from safety.detector.model import DEFAULT_THRESHOLD, FailureDetector

ERROR_THRESHOLDS = (0.3, 0.45, 0.6)  # prediction-error levels [deg of steering] shown as maps
VARIANCE_THRESHOLDS = (0.25, 0.32)  # ensemble-variance levels shown as maps


@dataclass(frozen=True)
class LabelMaps:
    """Boolean maps (cells_theta, cells_px) by labelling, over ``extent`` = (px0, px1, theta0, theta1) at py."""

    runway: str
    condition: str
    maps: dict[str, np.ndarray]
    extent: tuple[float, float, float, float]
    half_width_m: float
    py_m: float = SLICE_PY_M


def check_label_map_runway(data: DetectorData, runway: str) -> None:
    """Refuse, in one line, a label-map runway the data has no tube of."""
    if runway not in data.manifest["tubes"]:
        raise InputError(
            f"`label_map` runway must have a tube in the data ({', '.join(data.manifest['tubes'])}); got {runway}."
        )


def label_maps(
    det: FailureDetector,
    data: DetectorData,
    controller: Any,
    where: tuple[str, str],
    cells: int,
    baselines: Baselines,
    scod_threshold: float | None = None,
) -> LabelMaps:
    """Render a ``cells`` x ``cells`` (px, theta) grid of ``where`` = (runway, condition) and label it every way."""
    from airsim import Sensor
    from reachability.tube import Tube
    from safety.detector.prediction_error import steering_error

    runway, cond = where
    check_label_map_runway(data, runway)
    tube = Tube.load(data.manifest["tubes"][runway]["path"])
    X = tube.domain.domain_half_width_m
    t0, t1 = tube.domain.theta_range_deg
    px, th = np.linspace(-X, X, cells), np.linspace(t0, t1, cells)
    T, P = np.meshgrid(th, px, indexing="ij")  # (cells_theta, cells_px)
    states = np.stack([P.ravel(), np.full(P.size, SLICE_PY_M), T.ravel()], axis=1)
    sensor = Sensor(runway, resolution=tuple(data.manifest["config"]["resolution"]))  # type: ignore[arg-type]
    try:
        images = sensor.render_batch(states, cond)
    finally:
        sensor.close()
    shape = T.shape
    maps: dict[str, np.ndarray] = {"NRT (tube membership)": tube.contains(states, cond).reshape(shape)}
    sigma = det.score(images)
    maps[f"detector, no CP (sigma >= {DEFAULT_THRESHOLD:g})"] = (sigma >= DEFAULT_THRESHOLD).reshape(shape)
    maps[f"detector, offline CP (sigma >= {det.threshold:.2f})"] = (sigma >= det.threshold).reshape(shape)
    err = steering_error(controller.estimate(images), states)
    for tau in ERROR_THRESHOLDS:
        maps[f"prediction error > {tau:g}"] = (err > tau).reshape(shape)
    if baselines.ensemble is not None:
        var = baselines.ensemble.variance(images)
        for tau in VARIANCE_THRESHOLDS:
            maps[f"ensemble variance > {tau:g}"] = (var > tau).reshape(shape)
    if baselines.scod is not None and scod_threshold is not None:
        maps["SCOD (calibrated)"] = (baselines.scod.score_images(images) >= scod_threshold).reshape(shape)
    return LabelMaps(runway, cond, maps, (-X, X, t0, t1), tube.domain.half_width_m)
