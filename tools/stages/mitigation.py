"""Stage `mitigation` (also `workbench mitigation eval`): the safety pipeline (detector + fallback) against the VBC.

Config -> call -> report: the study file's ``[mitigation]`` table is a
``safety.mitigation.PipelineEvalConfig``; ``safety.mitigation.evaluate_pipeline`` does the work
(both pipelines' tubes, rollouts from shared starts, the control rate) and
``tools.mitigation_report`` turns its typed result into the stage's tables and figures.
"""

from __future__ import annotations

from pathlib import Path

from safety.mitigation import PipelineEvalConfig, evaluate_pipeline
from tools import headlines
from tools.mitigation_report import mitigation_report, tube_stage_levels
from tools.report import StageResult
from tools.stages.base import Bench, Context, RecordedTube, Stage


def run_mitigation(cfg: PipelineEvalConfig, ctx: Context) -> StageResult:
    """The pipeline's tube with the GPS fallback, rollouts with both fallbacks, the control rate."""
    ev = evaluate_pipeline(
        ctx.artifact("controller", "model"),
        ctx.artifact("detector", "detector"),
        ctx.artifact("tube", "tube"),
        ctx.artifact("policy", "samples").parent,
        ctx.stage_dir,
        cfg,
        vbc_levels=tube_stage_levels(ctx.upstream["tube"].metrics),
    )
    res = mitigation_report(ev)
    res.figures = [(t, str(Path(f).relative_to(ctx.run_dir))) for t, f in res.figures]
    res.artifacts["pipeline_tube"] = str((ctx.stage_dir / "pipeline_tube").relative_to(ctx.run_dir))
    res.artifacts["speed_tube"] = str((ctx.stage_dir / "speed_tube").relative_to(ctx.run_dir))
    return res


STAGE = Stage(
    "mitigation",
    PipelineEvalConfig,
    ("policy", "tube", "detector", "controller"),
    run_mitigation,
    expected_s=150,
    headline=headlines.MITIGATION,
    tubes=(
        RecordedTube("pipeline_tube", "pipeline_tube", (255, 127, 14)),
        RecordedTube("speed_tube", "speed_tube", (44, 160, 44)),  # read at its 5 m/s start
    ),
    benches=(
        Bench(
            "control_rate", "the control rate of the VBC alone and of the pipeline, one aircraft at 360x200"
        ),
        Bench(
            "mitigation",
            "both pipelines' tubes checked by 300 rollouts a condition",
            study="bench-mitigation",
            quick={
                "mitigation": {
                    "verify_n": 30,
                    "calibrate_n": 30,
                    "speed_calibrate_n": 30,
                    "speed_verify_n": 30,
                    "rollouts_n": 10,
                    "expected_s": 300,
                }
            },
        ),
    ),
)
