"""Mitigation benchmark: both pipelines' tubes checked by >= 300 rollouts per condition at night and in the evening.

It reads a finished study run (``WORKBENCH_RUN``, default ``runs/quickstart``: its controller,
detector, tube and policy samples) and runs the mitigation stage's evaluation on the night and
evening conditions the run holds, with 300 rollouts per condition for each pipeline's check
(``--quick``: 30): the speed pipeline's four-state tube (its NRT calibrated on 300 tube-safe
rollouts, checked on 300 fresh ones from its safe set; the exact reference on the same) and the GPS
pipeline's NRT (raw, on 300 uniform safe starts, and calibrated as the speed one is) and its union
over K = 16 noise draws, each with its false-safe count and 95%
Clopper-Pearson bound (target: <= 2%), the tube volumes against the VBC's, the control rates.
Writes ``runs/bench/mitigation.json`` and the stage's report under ``runs/bench/mitigation/``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from airsim.errors import MissingInput
from tools.bench.common import RESULTS, report, study_artifacts, study_stage

TARGET_UPPER = 0.02  # the 95% upper bound of the false-safe rate each tube must meet


def run(quick: bool = False) -> None:
    import json

    from reachability import PolicySamples
    from tools.stages.mitigation import evaluate_pipeline

    root = Path(os.environ.get("WORKBENCH_RUN", "runs/quickstart"))
    art = study_artifacts(
        root, {"controller": "model", "tube": "tube", "detector": "detector", "policy": "samples"}
    )
    samples = PolicySamples.load(art["policy"])
    conds = [c for c in samples.condition_names if c.startswith(("night", "evening"))]
    if not conds:
        raise MissingInput(
            f"the study at {root} samples no night or evening condition; got {samples.condition_names}."
        )
    n = 30 if quick else 300
    tube_metrics = study_stage(root, "tube")["result"]["metrics"]
    levels = {k[len("level_m[") : -1]: float(v) for k, v in tube_metrics.items() if k.startswith("level_m[")}
    out = RESULTS / "mitigation"
    t0 = time.perf_counter()
    res = evaluate_pipeline(
        art["controller"],
        art["detector"],
        art["tube"],
        art["policy"].parent,
        out,
        conditions=conds,
        vbc_levels=levels or None,
        verify_n=n,
        calibrate_n=n,
        speed_verify_n=n,
        speed_calibrate_n=n,
        rollouts_n=n // 3,
        gps_draws=16,
    )
    seconds = time.perf_counter() - t0
    (out / "metrics.json").write_text(json.dumps(res.metrics, indent=1, default=str))
    rows = []
    for title, _, body in res.tables:
        for r in body:
            if title.startswith(
                "the VBC's tube against the speed"
            ):  # condition, VBC, NRT, level, NRT at level, ref, ..., n, fs, fs
                rows.append([f"speed NRT (4 states) at level {r[3]} m", r[0], r[1], r[4], r[9], r[10]])
                rows.append(["speed exact reference", r[0], r[1], r[5], r[9], r[11]])
            elif title.startswith(
                "the GPS pipeline over its noise"
            ):  # condition, VBC, NRT, union, n, failed, fs, fs
                rows.append(["GPS NRT (one noise draw)", r[0], r[1], r[2], r[4], r[6]])
                rows.append(["GPS union (K = 16)", r[0], r[1], r[3], r[4], r[7]])
    m = res.metrics
    for c in conds:
        if f"pipeline_level_m[{c}]" in m:
            fs = m[f"pipeline_calibrated_false_safe[{c}]"]
            upper = m[f"pipeline_calibrated_false_safe_upper95[{c}]"]
            rows.append(
                [
                    f"GPS NRT at level {m[f'pipeline_level_m[{c}]']} m (calibrated)",
                    c,
                    m.get(f"vbc_tube_calibrated_safe_start_pct[{c}]", m[f"vbc_tube_safe_start_pct[{c}]"]),
                    m[f"pipeline_tube_calibrated_safe_start_pct[{c}]"],
                    int(fs.split("/")[1]),
                    f"{fs.split('/')[0]} ({upper:.3f})",
                ]
            )
    report(
        "mitigation",
        [
            "tube",
            "condition",
            "VBC % safe starts",
            "tube % safe starts",
            "rollouts",
            "false-safe (95% upper)",
        ],
        rows,
        extra={
            "rollouts_per_check": n,
            "seconds": round(seconds, 1),
            "target_false_safe_upper": TARGET_UPPER,
            "metrics": res.metrics,
            "tables": [[t, h, b] for t, h, b in res.tables],
        },
    )
