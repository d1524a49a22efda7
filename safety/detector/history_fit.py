"""Train, calibrate and compare history detectors beside the single-frame one, on the same history data.

Every detector of the comparison is trained by the compact detector's recipe (``DetectorTrainConfig``:
Adam on binary cross-entropy, its epochs, batch and seed) on the ``train`` split's frames, calibrated
on the ``calib`` split's on-runway failures (less the held-out states', whose failures test the
guarantee) at the same ``alpha``, and scored on the ``test`` split: pooled and per (runway,
condition) AUROC, recall and accuracy at the calibrated threshold.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from rich.progress import Progress
from torch import nn

from airsim.infra.errors import InputError
from safety.detector.conformal import DEFAULT_ALPHA, calibrate
from safety.detector.data import DetectorData, dataset_inputs
from safety.detector.history import HistoryDetector, HistoryNet, history_features
from safety.detector.history_data import load_history
from safety.detector.metrics import auroc, rates
from safety.detector.training import DetectorTrainConfig, train_detector

DETECTORS = ("frame", "frame + history", "history alone")


def train_history_detector(
    inputs: np.ndarray,
    features: np.ndarray,
    labels: np.ndarray,
    config: DetectorTrainConfig = DetectorTrainConfig(),
    *,
    frame: bool = True,
    progress: bool = True,
) -> tuple[HistoryDetector, dict[str, Any]]:
    """Fit a ``HistoryNet`` to inputs (N, 3, h, w) uint8, history features (N, F) and 0/1 labels (N,) by the
    compact recipe of ``config`` (its ``augment`` and ``soft_label_m`` are not taken: they must be off)."""
    y = np.asarray(labels)
    if config.arch != "compact" or config.augment or config.soft_label_m:
        raise InputError(
            f"a history detector trains by the compact recipe without augment or soft labels; got arch "
            f"{config.arch!r}, augment {config.augment}, soft_label_m {config.soft_label_m}."
        )
    if not len(inputs) == len(features) == len(y) or len(np.unique(y)) < 2:
        raise InputError(
            f"`inputs`, `features` and `labels` must have one row each ({len(inputs)}, {len(features)}, "
            f"{len(y)}) and both classes; got {np.unique(y).tolist()}."
        )
    rng = np.random.default_rng(config.seed)
    perm = rng.permutation(len(y))
    n_val = round(len(y) * config.val_fraction)
    val, tr = perm[:n_val], perm[n_val:]
    torch.manual_seed(config.seed)
    net = HistoryNet(features.shape[1], frame, config.channels, config.hidden, input_size=config.input_size)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    x, h = torch.from_numpy(np.ascontiguousarray(inputs)), torch.from_numpy(features.astype(np.float32))
    target = torch.from_numpy(y.astype(np.float32))
    t0 = time.perf_counter()
    loss_sum = 0.0
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("train history detector", total=config.epochs)
        net.train()
        for _ in range(config.epochs):
            order = torch.from_numpy(tr)[torch.randperm(len(tr), generator=gen)]
            loss_sum = 0.0
            for i in range(0, len(tr), config.batch_size):
                idx = order[i : i + config.batch_size]
                loss = nn.functional.binary_cross_entropy_with_logits(net(x[idx], h[idx]), target[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()  # type: ignore[no-untyped-call]
                opt.step()
                loss_sum += loss.item() * len(idx)
            bar.advance(task)
    det = HistoryDetector(net.eval())
    metrics: dict[str, Any] = {
        "n_train": len(tr),
        "train_loss": loss_sum / max(len(tr), 1),
        "seconds": time.perf_counter() - t0,
        "frame": frame,
    }
    if n_val:
        metrics["val_accuracy"] = float(
            ((det.score_inputs(inputs[val], features[val]) >= 0.5) == (y[val] == 1)).mean()
        )
    det.card["training"] = {**metrics, "config": config.model_dump()}
    return det, metrics


@dataclass
class DetectorRow:
    """One detector on the test split: threshold, held-out recall in distribution, pooled and per-group figures."""

    detector: str
    threshold: float
    calib_failures: int
    held_out_recall: float
    auroc: float
    recall: float
    accuracy: float
    groups: dict[str, dict[str, float]]
    train_seconds: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _inputs(
    d: DetectorData, split: str, rows: np.ndarray | None, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    hist = load_history(d, split)
    idx = np.arange(len(hist.controls)) if rows is None else rows
    return dataset_inputs(d.split(split).dataset, idx, size=size), history_features(hist.rows(idx))


def compare_history(
    data: DetectorData, config: DetectorTrainConfig = DetectorTrainConfig(), alpha: float = DEFAULT_ALPHA,
    *, progress: bool = True,
) -> list[DetectorRow]:  # fmt: skip
    """The single-frame detector, the history detector and the history alone on the same rows (``DETECTORS``)."""
    size = config.input_size
    tr = data.split("train")
    x_tr, h_tr = _inputs(data, "train", None, size)
    cal_rows, held_rows = data.calibration_rows()
    x_ca, h_ca = _inputs(data, "calib", cal_rows, size)
    x_ho, h_ho = _inputs(data, "calib", held_rows, size)
    te = data.split("test")
    x_te, h_te = _inputs(data, "test", None, size)
    on = te.on_runway
    out = []
    for name in DETECTORS:
        if name == "frame":
            det, m = train_detector(x_tr, tr.labels, config, progress=progress)

            def score(x: np.ndarray, h: np.ndarray, det: Any = det) -> np.ndarray:
                return det.score_inputs(x)  # type: ignore[no-any-return]
        else:
            hdet, m = train_history_detector(x_tr, h_tr, tr.labels, config, frame=name != "history alone",
                                            progress=progress)  # fmt: skip

            def score(x: np.ndarray, h: np.ndarray, det: Any = hdet) -> np.ndarray:
                return det.score_inputs(x, h)  # type: ignore[no-any-return]

        th = calibrate(score(x_ca, h_ca), alpha)
        s_te = score(x_te, h_te)
        flags = s_te >= th.threshold
        groups = {}
        for runway, cond, rows in te.groups():
            r = rates(flags[rows], te.labels[rows])
            groups[f"{runway} {cond}"] = {"auroc": auroc(s_te[rows], te.labels[rows]), **r}
        pooled = rates(flags[on], te.labels[on])
        out.append(
            DetectorRow(
                name,
                th.threshold,
                th.n,
                float((score(x_ho, h_ho) >= th.threshold).mean()) if len(held_rows) else float("nan"),
                auroc(s_te[on], te.labels[on]),
                pooled["recall"],
                pooled["accuracy"],
                groups,
                float(m["seconds"]),
            )
        )
    return out
