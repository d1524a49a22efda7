"""Stage `rollouts`: the trained controller in closed loop (vision in the loop) against the true-state one."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from airsim.infra import defaults
from tools import headlines
from tools.figures.trajectories import top_view_png
from tools.report import StageResult
from tools.stages.base import Context, Stage


class RolloutStageConfig(BaseModel):
    """Where and from how many starts the closed loop runs."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runway: str = defaults.RUNWAY
    conditions: tuple[str, ...] = Field(defaults.CONDITIONS, min_length=1)
    n: int = Field(
        40, ge=1, description="starts per condition, uniform over the initially safe states |px| < B"
    )
    horizon_s: float = Field(10.0, gt=0)
    seed: int = 0
    workers: int = Field(defaults.WORKERS, ge=0)
    resolution: tuple[int, int] = defaults.RESOLUTION


def run_rollouts(cfg: RolloutStageConfig, ctx: Context) -> StageResult:
    """Closed-loop rollouts of the trained controller per condition, beside the true-state controller."""
    from airsim.loop.jobs import run_many
    from airsim.world.runways import runway

    model = str(ctx.artifact("controller", "model"))
    B = runway(cfg.runway).half_width_m
    starts = np.random.default_rng(cfg.seed).uniform([-B, 100, -30], [B, 250, 30], size=(cfg.n, 3))
    truth = run_many("true", cfg.runway, cfg.conditions[0], starts, horizon=cfg.horizon_s)
    res = StageResult()
    rows = []
    for cond in cfg.conditions:
        traj = run_many(
            model,
            cfg.runway,
            cond,
            starts,
            horizon=cfg.horizon_s,
            workers=cfg.workers,
            resolution=cfg.resolution,
            seed=cfg.seed,
        )
        out = ctx.stage_dir / cond
        traj.save(out, overwrite=True)  # the stage's own folder: a rerun replaces it
        png = top_view_png(traj, out / "top_view.png")
        from tools.rerun_log import recording_of

        rrd = recording_of(out)  # `rerun FILE` shows the paths, poses, controls and estimates on a timeline
        res.artifacts[f"recording[{cond}]"] = str(rrd.relative_to(ctx.run_dir))
        both = traj.failed & truth.failed
        rows.append(
            [
                cond,
                cfg.n,
                int(traj.failed.sum()),
                round(float(traj.failed.mean()), 3),
                int(truth.failed.sum()),
                int((traj.failed & ~truth.failed).sum()),
                int(both.sum()),
            ]
        )
        res.metrics[f"vision_failure_rate[{cond}]"] = round(float(traj.failed.mean()), 3)
        res.figures.append(
            (f"{cfg.runway} {cond}: vision-in-the-loop trajectories", str(png.relative_to(ctx.run_dir)))
        )
        res.artifacts[f"trajectories[{cond}]"] = str(out.relative_to(ctx.run_dir))
    res.metrics["true_state_failure_rate"] = round(float(truth.failed.mean()), 3)
    res.tables.append(
        (
            "closed-loop failures from the same starts",
            [
                "condition",
                "starts",
                "vision failed",
                "vision failure rate",
                "true-state failed",
                "failed only with vision",
                "failed with both",
            ],
            rows,
        )
    )
    res.notes.append(
        "Starts are uniform over the initially safe states (|px| < B, py in [100, 250], |theta| <= 30 deg); "
        "some begin too close to an edge, heading out, to be saved by any controller (the true-state column)."
    )
    return res


STAGE = Stage(
    "rollouts", RolloutStageConfig, ("controller",), run_rollouts, expected_s=12, headline=headlines.ROLLOUTS
)
