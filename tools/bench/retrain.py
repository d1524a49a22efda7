"""Retraining benchmark: the original and every retrained controller over 125 shared trajectories per runway.

It reads a finished study run (``WORKBENCH_RUN``, default ``runs/quickstart``: its controller and
its retrain stage's controllers, one per seed and round) and flies every controller from the
same 125 starts (the paper's count; ``--quick``: 20) per runway (the training runway and the
stage's test runway, KATL) and mined condition, on 2 worker processes. Per runway x condition:
the original's failures and mean |CTE error|, and the retrained controllers' change in %,
mean ± sample std (min to max) over the seeds, per round. Writes ``runs/bench/retrain.json``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from tools.bench.common import report, study_artifacts, study_stage

N = 125  # the paper's trajectories per runway
WORKERS = 2


def run(quick: bool = False) -> None:
    from reachability import PolicySamples
    from tools.stages.retrain import RetrainStageConfig, seed_models, trajectory_comparison

    root = Path(os.environ.get("WORKBENCH_RUN", "runs/quickstart"))
    art = study_artifacts(root, {"controller": "model", "policy": "samples"})
    cfg = RetrainStageConfig(**study_stage(root, "retrain")["config"])
    retrained = seed_models(root / "retrain", cfg)
    samples = PolicySamples.load(art["policy"])
    n = 20 if quick else N
    t0 = time.perf_counter()
    flown = trajectory_comparison(
        [art["controller"], *(p for _, _, p in retrained)],
        (samples.domain.runway, cfg.test_runway),
        cfg.conditions,
        n,
        cfg.seed,
        samples.domain.horizon_s,
        WORKERS,
    )
    seconds = time.perf_counter() - t0
    rows, per_seed = [], {}
    for (rw, c), runs in flown.items():
        (t_old, e_old), new = runs[0], runs[1:]
        for k in sorted({r for _, r, _ in retrained}):
            mine = [(t, e) for (_, r, _), (t, e) in zip(retrained, new, strict=True) if r == k]
            change = np.array([100 * (e - e_old) / e_old for _, e in mine])
            fails = [int(t.failed.sum()) for t, _ in mine]
            spread = f"{change.mean():+.1f} ± {change.std(ddof=1) if len(change) > 1 else 0.0:.1f}"
            rows.append(
                [
                    rw,
                    c,
                    k,
                    n,
                    int(t_old.failed.sum()),
                    round(e_old, 3),
                    ", ".join(map(str, fails)),
                    f"{spread} ({change.min():+.1f} to {change.max():+.1f})",
                ]
            )
            per_seed[f"{rw}/{c}/round{k}"] = {
                "original_cte_error_m": e_old,
                "retrained_cte_error_m": [e for _, e in mine],
                "change_pct": change.tolist(),
                "failed_original": int(t_old.failed.sum()),
                "failed_retrained": fails,
            }
    report(
        "retrain",
        [
            "runway",
            "condition",
            "round",
            "trajectories",
            "failed (original)",
            "|CTE error| original [m]",
            "failed (retrained, per seed)",
            "|CTE error| change % over seeds",
        ],
        rows,
        extra={
            "run": str(root),
            "trajectories": n,
            "seeds": sorted({s for s, _, _ in retrained}),
            "seconds": round(seconds, 1),
            "per_seed": per_seed,
        },
    )
