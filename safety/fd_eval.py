"""The paper's Table I and its companions: a detector's recall and accuracy on held-out conditions.

For every runway x cloud of the test split: recall and accuracy without conformal prediction
(flag ``sigma >= 0.5``), with the offline threshold (calibrated on in-distribution failures),
and with online re-calibration (a random half of that group's own failures, privileged
test samples, calibrate; the other half and all its safe images are scored). Beside them:
the false-alarm rate, AUROC and AUPR over the whole test split, and recall over repeated
random calibration splits against the ``Beta(k, n + 1 - k)`` reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safety.conformal import BetaReference, Threshold, TooFewFailures, calibrate, recall_over_splits
from safety.detector import DEFAULT_THRESHOLD
from safety.metrics import aupr, auroc, rates


@dataclass
class TableOne:
    """Rows of Table I (one per runway x condition) and the summary numbers."""

    alpha: float
    offline: Threshold
    rows: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    COLUMNS = (
        "runway",
        "condition",
        "images",
        "failures",
        "recall (no CP)",
        "accuracy (no CP)",
        "recall (offline CP)",
        "accuracy (offline CP)",
        "recall (online CP)",
        "accuracy (online CP)",
        "false alarm (offline CP)",
    )

    def table(self) -> list[list[Any]]:
        keys = (
            "runway",
            "condition",
            "images",
            "failures",
            "recall_nocp",
            "accuracy_nocp",
            "recall_offline",
            "accuracy_offline",
            "recall_online",
            "accuracy_online",
            "false_alarm_offline",
        )
        return [[_round(r[k]) for k in keys] for r in self.rows]


def _round(v: Any) -> Any:
    return round(v, 4) if isinstance(v, float) else v


def online_threshold(
    scores: np.ndarray, labels: np.ndarray, alpha: float, seed: int = 0
) -> tuple[Threshold | None, np.ndarray]:
    """Calibrate on a random half of the group's failures; returns it and the mask of rows left to score."""
    fail = np.flatnonzero(labels == 1)
    rng = np.random.default_rng(seed)
    priv = rng.permutation(fail)[: len(fail) // 2]
    keep = np.ones(len(labels), bool)
    keep[priv] = False
    try:
        return calibrate(scores[priv], alpha), keep
    except (TooFewFailures, ValueError):
        return None, keep


def table_one(
    test_scores: np.ndarray,
    test_labels: np.ndarray,
    groups: list[tuple[str, str, np.ndarray]],
    calib_failure_scores: np.ndarray,
    alpha: float,
    *,
    seed: int = 0,
    repeats: int = 500,
) -> TableOne:
    """Table I of scores ``sigma`` on the test split, with the offline threshold from ``calib_failure_scores``."""
    offline = calibrate(calib_failure_scores, alpha)
    out = TableOne(alpha=alpha, offline=offline)
    for gi, (runway, cond, rows) in enumerate(groups):
        s, y = test_scores[rows], test_labels[rows]
        no = rates(s >= DEFAULT_THRESHOLD, y)
        off = rates(s >= offline.threshold, y)
        th, keep = online_threshold(s, y, alpha, seed=seed + gi)
        on = (
            rates(s[keep] >= th.threshold, y[keep])
            if th
            else {"recall": float("nan"), "accuracy": float("nan")}
        )
        out.rows.append(
            {
                "runway": runway,
                "condition": cond,
                "images": len(rows),
                "failures": int(y.sum()),
                "recall_nocp": no["recall"],
                "accuracy_nocp": no["accuracy"],
                "recall_offline": off["recall"],
                "accuracy_offline": off["accuracy"],
                "recall_online": on["recall"],
                "accuracy_online": on["accuracy"],
                "false_alarm_offline": off["false_alarm"],
                "online_n": th.n if th else 0,
                "online_qhat": th.qhat if th else float("nan"),
            }
        )
    all_off = rates(test_scores >= offline.threshold, test_labels)
    all_no = rates(test_scores >= DEFAULT_THRESHOLD, test_labels)
    summary: dict[str, Any] = {
        "alpha": alpha,
        "calibration_n": offline.n,
        "calibration_k": offline.k,
        "qhat": offline.qhat,
        "threshold": offline.threshold,
        "test_images": len(test_labels),
        "test_failures": int(np.sum(test_labels)),
        "recall_nocp": all_no["recall"],
        "false_alarm_nocp": all_no["false_alarm"],
        "recall_offline": all_off["recall"],
        "accuracy_offline": all_off["accuracy"],
        "false_alarm_offline": all_off["false_alarm"],
        "auroc": auroc(test_scores, test_labels),
        "aupr": aupr(test_scores, test_labels),
    }
    n_cal = len(calib_failure_scores) // 2
    try:
        rec = recall_over_splits(calib_failure_scores, alpha, n_cal, repeats=repeats, seed=seed)
        ref = BetaReference.of(n_cal, alpha, held_out=len(calib_failure_scores) - n_cal)
        summary.update(
            split_n_cal=n_cal,
            split_repeats=repeats,
            split_recall_mean=float(rec.mean()),
            split_recall_q05=float(np.quantile(rec, 0.05)),
            split_recall_q95=float(np.quantile(rec, 0.95)),
            split_share_below_target=float((rec < 1 - alpha).mean()),
            reference_share_below_target=ref.cdf(1 - alpha - 1e-12),
            beta_mean=ref.mean,
            beta_q05=ref.quantile(0.05),
            beta_q95=ref.quantile(0.95),
        )
    except (TooFewFailures, ValueError) as err:
        summary["split_note"] = str(err)
    out.summary = summary
    return out


def calibrated_comparison(
    named_scores: dict[str, tuple[np.ndarray, np.ndarray]], test_labels: np.ndarray, alpha: float
) -> list[dict[str, Any]]:
    """Detectors at equal recall: each score calibrated on its own calibration failures, then tested.

    ``named_scores`` maps a detector's name to ``(calib_failure_scores, test_scores)``, any
    real scores where larger means more likely to fail.
    """
    rows: list[dict[str, Any]] = []
    for name, (cal, test) in named_scores.items():
        try:
            th = calibrate(cal, alpha, probabilities=False)
        except TooFewFailures as err:
            rows.append({"detector": name, "note": str(err)})
            continue
        r = rates(test >= th.threshold, test_labels)
        rows.append(
            {
                "detector": name,
                "n": th.n,
                "k": th.k,
                "threshold": th.threshold,
                "recall": r["recall"],
                "false_alarm": r["false_alarm"],
                "accuracy": r["accuracy"],
                "auroc": auroc(test, test_labels),
                "aupr": aupr(test, test_labels),
            }
        )
    return rows
