"""Stage `policy`: policy samples of the trained controller (renders on a grid per condition)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from airsim.infra import defaults
from tools.report import StageResult
from tools.stages.base import Context, Stage


class PolicyStageConfig(BaseModel):
    """Where and how densely the controller is sampled."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runway: str = defaults.RUNWAY
    conditions: tuple[str, ...] = Field(defaults.CONDITIONS, min_length=1)
    grid: tuple[int, int, int] = Field(
        (31, 21, 31), description="nodes along px, py (100-300 m, 10 m apart), theta"
    )
    independent_grid: tuple[int, int, int] | None = Field(
        None,
        description="a second sampling on other nodes (e.g. one fewer per axis: interleaved, only the box's "
        "corners shared), whose exact reference the tube stage scores the NRT against",
    )
    resolution: tuple[int, int] = defaults.RESOLUTION
    images: Literal["none", "all"] | int = Field(
        "none",
        description="renders kept in policy/images: none (the samples hold what the tube needs), all, or the "
        "renders of that many seeded grid states under every condition (a gallery); the independent "
        "sampling keeps none",
    )
    seed: int = Field(0, ge=0, description="seed of the grid states whose renders an integer `images` keeps")
    workers: int = Field(defaults.WORKERS, ge=0)

    @model_validator(mode="after")
    def _independent(self) -> PolicyStageConfig:
        if self.independent_grid is not None and tuple(self.independent_grid) == tuple(self.grid):
            raise ValueError(
                f"`independent_grid` must differ from `grid` {list(self.grid)} (the same nodes are the same "
                "sampling); e.g. one fewer node per axis"
            )
        if isinstance(self.images, int):
            from reachability.vision_samples import images_option

            images_option(self.images, math.prod(self.grid))
        return self


def run_policy(cfg: PolicyStageConfig, ctx: Context) -> StageResult:
    """Render the grid per condition and record the controller's estimates and u (the tube's input)."""
    import numpy as np

    from reachability.vision_samples import sample_policy

    model = str(ctx.artifact("controller", "model"))
    s = sample_policy(
        model,
        cfg.runway,
        list(cfg.conditions),
        ctx.stage_dir,
        grid=cfg.grid,
        resolution=cfg.resolution,
        images=cfg.images,
        seed=cfg.seed,
        workers=cfg.workers,
        overwrite=True,  # a changed config reruns the stage: its old renders are not this dataset
    )
    res = StageResult(artifacts={"samples": str((ctx.stage_dir / "samples").relative_to(ctx.run_dir))})
    res.metrics.update(samples=len(s), renders=len(s), grid="x".join(map(str, cfg.grid)))
    if cfg.independent_grid is not None:
        other = sample_policy(
            model,
            cfg.runway,
            list(cfg.conditions),
            ctx.stage_dir / "independent",
            grid=cfg.independent_grid,
            resolution=cfg.resolution,
            workers=cfg.workers,
            overwrite=True,
        )
        res.artifacts["independent"] = str(
            (ctx.stage_dir / "independent" / "samples").relative_to(ctx.run_dir)
        )
        res.metrics.update(
            independent_grid="x".join(map(str, cfg.independent_grid)), renders=len(s) + len(other)
        )
    rows = []
    for i, c in enumerate(s.condition_names):
        sel = s.condition_index == i
        err = s.estimates[sel] - s.states[sel][:, [0, 2]]
        rows.append(
            [
                c,
                int(sel.sum()),
                float(np.sqrt((err[:, 0] ** 2).mean())),
                float(np.sqrt((err[:, 1] ** 2).mean())),
            ]
        )
    res.tables.append(
        (
            "controller error over the sampling grid",
            ["condition", "samples", "CTE RMSE [m]", "HE RMSE [deg]"],
            rows,
        )
    )
    return res


STAGE = Stage("policy", PolicyStageConfig, ("controller",), run_policy, expected_s=27)
