"""Stage `mitigation`: the safety pipeline (detector + fallback) against the VBC: tubes, rollouts, control rate."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from tools.report import StageResult
from tools.stages.base import Context, Stage


class MitigationStageConfig(BaseModel):
    """The pipeline tube's NRT (as the VBC's), its verification, and the rollouts from shared starts."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    hidden: int | None = Field(None, ge=8, description="the pipeline tube's NRT (default: the VBC tube's)")
    iterations: int | None = Field(None, ge=1, description="its Adam steps (default: the VBC tube's)")
    lr: float | None = Field(None, gt=0, description="its learning rate (default: the VBC tube's)")
    verify_n: int = Field(40, ge=1, description="pipeline rollouts per condition checking its tube")
    rollouts_n: int = Field(40, ge=1, description="starts shared by the VBC and both pipelines")
    rate_frames: int = Field(150, ge=10, description="control steps per timing of the control rate")
    seed: int = 0


def run_mitigation(cfg: MitigationStageConfig, ctx: Context) -> StageResult:
    """The pipeline's tube with the GPS fallback, rollouts with both fallbacks, the control rate."""
    from tools.safety_run import evaluate_pipeline

    res = evaluate_pipeline(
        ctx.artifact("controller", "model"),
        ctx.artifact("detector", "detector"),
        ctx.artifact("tube", "tube"),
        ctx.artifact("policy", "samples").parent,
        ctx.stage_dir,
        iterations=cfg.iterations,
        hidden=cfg.hidden,
        lr=cfg.lr,
        verify_n=cfg.verify_n,
        rollouts_n=cfg.rollouts_n,
        seed=cfg.seed,
        rate_frames=cfg.rate_frames,
    )
    res.figures = [(t, str(Path(f).relative_to(ctx.run_dir))) for t, f in res.figures]
    res.artifacts["pipeline_tube"] = str((ctx.stage_dir / "pipeline_tube").relative_to(ctx.run_dir))
    return res


STAGE = Stage(
    "mitigation", MitigationStageConfig, ("policy", "tube", "detector", "controller"), run_mitigation
)
