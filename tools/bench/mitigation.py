"""Mitigation benchmark: both pipelines' tubes checked by >= 300 rollouts per condition at night and in the evening.

It reads a finished study run (``WORKBENCH_RUN``, default ``runs/quickstart``: its controller,
detector, tube and policy samples) and runs the pipeline's evaluation
(``safety.mitigation.evaluate_pipeline``) on the night and evening conditions the run holds, with
300 rollouts per condition for each pipeline's check (``--quick``: 30): the speed pipeline's
four-state tube (its NRT calibrated on 300 tube-safe rollouts, checked on 300 fresh ones from its
safe set; the exact reference on the same) and the GPS pipeline's NRT (raw, on 300 uniform safe
starts, and calibrated as the speed one is) and its union over K = 16 noise draws, each with its
false-safe count and 95% Clopper-Pearson bound (target: <= 2%), the tube volumes against the VBC's,
the control rates. Writes ``runs/bench/mitigation.json`` and the report's metrics under
``runs/bench/mitigation/``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from airsim.infra.errors import MissingInput
from tools.bench.common import RESULTS, report, study_artifacts, study_stage

if TYPE_CHECKING:
    from safety.mitigation import PipelineEvaluation

TARGET_UPPER = 0.02  # the 95% upper bound of the false-safe rate each tube must meet
COLUMNS = [
    "tube",
    "condition",
    "VBC % safe starts",
    "tube % safe starts",
    "rollouts",
    "false-safe (95% upper)",
]


def run(quick: bool = False) -> None:
    """The evaluation at the benchmark's size on the study's night and evening conditions, and its table."""
    import json

    from reachability import PolicySamples
    from safety.mitigation import PipelineEvalConfig, evaluate_pipeline
    from tools.mitigation_report import mitigation_report, tube_stage_levels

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
    cfg = PipelineEvalConfig(
        verify_n=n, calibrate_n=n, speed_verify_n=n, speed_calibrate_n=n, rollouts_n=n // 3, gps_draws=16
    )
    levels = tube_stage_levels(study_stage(root, "tube")["result"]["metrics"])
    out = RESULTS / "mitigation"
    t0 = time.perf_counter()
    ev = evaluate_pipeline(
        art["controller"], art["detector"], art["tube"], art["policy"].parent, out, cfg,
        conditions=conds, vbc_levels=levels,
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    res = mitigation_report(ev)
    (out / "metrics.json").write_text(json.dumps(res.metrics, indent=1, default=str))
    report(
        "mitigation",
        COLUMNS,
        rows(ev),
        extra={
            "rollouts_per_check": n,
            "seconds": round(seconds, 1),
            "target_false_safe_upper": TARGET_UPPER,
            "metrics": res.metrics,
            "tables": [[t, h, b] for t, h, b in res.tables],
        },
    )


def _check(k: Any) -> str:
    return f"{k.false_safe} ({k.false_safe_upper:.3f})"


def _pct(x: float) -> float:
    return round(100 * x, 2)


def rows(ev: PipelineEvaluation) -> list[list[Any]]:
    """Per condition, each tube's % of the safe starts beside the VBC's, and its rollout check (false-safe
    count, 95% upper bound): the GPS NRT and union, the speed NRT at its level and reference, the GPS NRT
    calibrated."""
    out: list[list[Any]] = []
    for u in ev.union:
        c, vbc = u.condition, _pct(u.vbc_safe_start)
        out.append(["GPS NRT (one noise draw)", c, vbc, _pct(u.nrt_safe_start), u.check.n, _check(u.check)])
        out.append([f"GPS union (K = {ev.union_draws})", c, vbc, _pct(u.union_safe_start), u.check.n,
                    _check(u.union_check)])  # fmt: skip
    for s in ev.speed.rows:
        c, vbc, ref = s.condition, _pct(s.vbc_safe_start), s.reference_check
        out.append([f"speed NRT (4 states) at level {round(s.level_m, 3)} m", c, vbc,
                    _pct(s.at_level_safe_start), s.check.n, _check(s.check)])  # fmt: skip
        out.append(["speed exact reference", c, vbc, _pct(s.reference_safe_start), s.check.n,
                    f"{ref.false_safe} of {ref.n_tube_safe} ({ref.false_safe_upper:.3f})"])  # fmt: skip
    for g in ev.gps:
        if g.level_m is None or g.calibrated_check is None or g.calibrated_safe_start is None:
            continue
        vbc_start = g.vbc_safe_start if g.vbc_calibrated_safe_start is None else g.vbc_calibrated_safe_start
        out.append([f"GPS NRT at level {round(g.level_m, 3)} m (calibrated)", g.condition, _pct(vbc_start),
                    _pct(g.calibrated_safe_start), g.calibrated_check.n, _check(g.calibrated_check)])  # fmt: skip
    return out
