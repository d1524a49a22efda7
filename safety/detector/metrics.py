"""Detector scores against labels: recall, accuracy, false alarms, ROC, AUROC and AUPR (numpy only)."""

from __future__ import annotations

import numpy as np

from airsim.infra.errors import InputError


def _check(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise InputError(f"`scores` and `labels` must have one value per image; got {s.shape} and {y.shape}.")
    return s, y


def rates(flags: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Recall (failures flagged), accuracy, false-alarm rate (safe images flagged) and counts."""
    f = np.asarray(flags, bool).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    pos, neg = int(y.sum()), int((~y).sum())
    return {
        "recall": float(f[y].mean()) if pos else float("nan"),
        "accuracy": float((f == y).mean()) if len(y) else float("nan"),
        "false_alarm": float(f[~y].mean()) if neg else float("nan"),
        "failures": pos,
        "safe": neg,
    }


def roc(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(fpr, tpr, thresholds)`` of flagging ``score >= threshold``, thresholds descending from +inf."""
    s, y = _check(scores, labels)
    order = np.argsort(-s, kind="stable")
    s, y = s[order], y[order]
    distinct = np.flatnonzero(np.diff(s)) if len(s) else np.empty(0, int)
    cut = np.r_[distinct, len(s) - 1] if len(s) else np.empty(0, int)
    tp = np.cumsum(y)[cut]
    fp = (cut + 1) - tp
    P, N = max(int(y.sum()), 1), max(int((~y).sum()), 1)
    return np.r_[0.0, fp / N], np.r_[0.0, tp / P], np.r_[np.inf, s[cut]]


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (trapezoids; 0.5 is chance)."""
    fpr, tpr, _ = roc(scores, labels)
    return float(np.trapezoid(tpr, fpr))


def aupr(scores: np.ndarray, labels: np.ndarray) -> float:
    """Average precision, ``AP = sum_t (R_t - R_{t-1}) P_t`` over the distinct score thresholds ``t``
    (sklearn's ``average_precision_score``): tied scores enter at once, so row order cannot change it."""
    s, y = _check(scores, labels)
    if not y.any():
        return float("nan")
    order = np.argsort(-s, kind="stable")
    s, y = s[order], y[order]
    cut = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]  # last row of each run of tied scores
    tp = np.cumsum(y)[cut]  # (thresholds,)
    precision = tp / (cut + 1)
    recall = tp / y.sum()
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))
