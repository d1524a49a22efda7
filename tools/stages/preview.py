"""Stage `preview`: a labelled sheet of every condition for each chosen runway."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from tools.report import StageResult
from tools.stages.base import Context, Stage


class PreviewConfig(BaseModel):
    """Which runways to show, at what size."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runways: tuple[str, ...] = Field(("KMWH", "KATL", "PAEI", "KEWR", "KSFO"), min_length=1)
    resolution: tuple[int, int] = (360, 200)


def run_preview(cfg: PreviewConfig, ctx: Context) -> StageResult:
    """Preview sheets: each runway under the six conditions at four states."""
    from tools.preview import preview_sheet

    res = StageResult()
    for name in cfg.runways:
        path = preview_sheet(name, ctx.stage_dir / f"{name}.png", cfg.resolution)
        res.figures.append((f"{name}: six conditions at four states", str(path.relative_to(ctx.run_dir))))
    res.metrics["runways"] = len(cfg.runways)
    return res


STAGE = Stage("preview", PreviewConfig, (), run_preview)
