"""History detector benchmark: the single-frame detector beside one that also sees the controller's last estimates.

It reads a finished study run (``WORKBENCH_RUN``, default ``runs/quickstart``: its controller, its KMWH
tube and its detector config: train 3,000 states a condition by morning and night, calib 9,000 a
condition, test 800 at the unseen evening, here also at the training morning and night) and builds, in ``runs/bench/detector_history/``, the same
splits with every row at the end of ``STEPS`` control periods of the controller's own closed loop
(``safety.detector.history_data``). Three detectors train on the same frames by the compact recipe
(8 epochs), are calibrated at alpha = 0.005 on the same failures and scored on the same test rows: the
frame alone, the frame with the history, and the history alone. Each is trained with ``SEEDS`` seeds
(the spread between seeds is larger than some of the differences). ``--quick``: a tenth of the states,
one seed of one epoch, alpha 0.05.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

STEPS = 3  # control periods of history (0.3 s): the estimates at t-3 .. t and the yaw rates at t-3 .. t-1
SEEDS = (0, 1, 2, 3, 4)
TEST_CONDITIONS = (
    "evening-clear",
    "morning-clear",
    "night-clear",
)  # the unseen evening, and the training two
ALPHA = 0.005
QUICK_ALPHA = 0.05  # a tenth of the states holds ~40 calibration failures: too few for 0.005
COLUMNS = [
    "detector",
    "seeds",
    *[f"AUROC {c} (mean, range)" for c in TEST_CONDITIONS],
    "recall / accuracy evening [%]",
    "held-out recall [%]",
    "train [s]",
]


def _data_config(run_dir: Path, quick: bool) -> Any:
    """The study's detector splits (its ``[detector]`` config), a tenth of the states with ``quick``."""
    from safety.detector import DetectorDataConfig
    from tools.bench.common import study_stage

    stage = study_stage(run_dir, "detector")["config"]
    keys = ("train", "calib", "test", "states", "store_size", "held_out", "confirm_band_m", "seed")
    cfg = DetectorDataConfig.model_validate({k: stage[k] for k in keys if k in stage})
    # the test split at the training conditions too: what the history adds in distribution, beside the evening
    cfg = cfg.model_copy(update={"test": cfg.test.model_copy(update={"conditions": TEST_CONDITIONS})})
    if quick:
        cfg = cfg.model_copy(
            update={
                s: getattr(cfg, s).model_copy(update={"n": max(getattr(cfg, s).n // 10, 50)})
                for s in ("train", "calib", "test")
            }
        )
    return cfg


def _row(name: str, rows: list[Any], runway: str) -> list[Any]:
    """One detector over its seeds: per-condition AUROC (mean and range), the evening's recall and accuracy."""

    def spread(values: list[float]) -> str:
        a = np.array(values)
        return f"{a.mean():.3f} ({a.min():.3f}-{a.max():.3f})"

    evening = [r.groups[f"{runway} {TEST_CONDITIONS[0]}"] for r in rows]
    return [
        name,
        len(rows),
        *[spread([r.groups[f"{runway} {c}"]["auroc"] for r in rows]) for c in TEST_CONDITIONS],
        f"{100 * np.mean([g['recall'] for g in evening]):.1f} / {100 * np.mean([g['accuracy'] for g in evening]):.1f}",
        f"{100 * np.mean([r.held_out_recall for r in rows]):.1f}",
        f"{np.mean([r.train_seconds for r in rows]):.1f}",
    ]


def run(quick: bool = False) -> dict[str, Any]:
    import torch

    from safety.detector import DetectorTrainConfig
    from safety.detector.history_data import build_history_data
    from safety.detector.history_fit import DETECTORS, compare_history
    from tools.bench.common import RESULTS, report, study_artifacts, timed

    torch.set_num_threads(2)
    run_dir = Path(os.environ.get("WORKBENCH_RUN", "runs/quickstart"))
    art = study_artifacts(run_dir, {"controller": "model", "tube": "tube"})
    controller = art["controller"].with_suffix("")
    root = RESULTS / ("detector_history" + ("-quick" if quick else ""))
    config = _data_config(run_dir, quick)
    data, data_s = timed(
        lambda: build_history_data([art["tube"]], root / "data", controller, config, steps=STEPS, workers=2)
    )
    per: dict[str, list[Any]] = {name: [] for name in DETECTORS}
    for seed in SEEDS[: 1 if quick else None]:
        cfg = DetectorTrainConfig.preset("compact", seed=seed, epochs=1 if quick else None)
        for r in compare_history(data, cfg, QUICK_ALPHA if quick else ALPHA):
            per[r.detector].append(r)
    counts = data.manifest["counts"]
    extra = {
        "steps": STEPS,
        "alpha": QUICK_ALPHA if quick else ALPHA,
        "data_s": data_s,
        "counts": counts,
        "rows": {name: [r.to_json() for r in rs] for name, rs in per.items()},
        "quick": quick,
    }
    table = [_row(n, rs, config.test.runways[0]) for n, rs in per.items()]
    report(f"detector_history{'-quick' if quick else ''}", COLUMNS, table, extra=extra)
    return extra
