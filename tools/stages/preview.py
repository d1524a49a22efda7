"""Stage `preview`: a labelled sheet of every condition for each chosen runway."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from airsim.camera.config import CameraConfig
from airsim.infra import defaults
from tools.report import StageResult
from tools.stages.base import Context, Stage


class PreviewConfig(BaseModel):
    """Which runways to show, at what size."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runways: tuple[str, ...] = Field(("KMWH", "KATL", "PAEI", "KEWR", "KSFO"), min_length=1)
    resolution: tuple[int, int] = defaults.RESOLUTION
    dusk_sweep: bool = Field(True, description="the first runway from 17 to 21 h, clear and overcast")
    statistics_n: int = Field(
        24, ge=0, description="states per condition for the image statistics (0 = none)"
    )


def run_preview(cfg: PreviewConfig, ctx: Context) -> StageResult:
    """Preview sheets: each runway under the six conditions at four states."""
    from tools.preview import preview_sheet

    res = StageResult()
    for name in cfg.runways:
        # the stage owns its folder: a rerun replaces its own sheets
        path = preview_sheet(name, ctx.stage_dir / f"{name}.png", cfg.resolution, overwrite=True)
        res.figures.append((f"{name}: six conditions at four states", str(path.relative_to(ctx.run_dir))))
    res.metrics["runways"] = len(cfg.runways)
    camera = CameraConfig(resolution=cfg.resolution)
    if cfg.dusk_sweep:
        from tools.figures.camera import dusk_sweep_png

        sweep = dusk_sweep_png(ctx.stage_dir / "dusk_sweep.png", cfg.runways[0], camera)
        res.figures.append(
            (
                f"{cfg.runways[0]} at dusk (17-21 h): brightness, lamps, lit pool",
                str(Path(sweep["png"]).relative_to(ctx.run_dir)),
            )
        )
        res.metrics["dusk_largest_step_brightness"] = round(sweep["largest_step_brightness"], 3)
        res.metrics["dusk_largest_step_pool"] = round(sweep["largest_step_pool"], 3)
    if cfg.statistics_n:
        from airsim.world.conditions import conditions
        from tools.figures.camera import image_statistics

        stats = image_statistics(cfg.runways[0], conditions(), camera, cfg.statistics_n)
        res.tables.append(
            (
                f"{cfg.runways[0]}: image statistics per condition ({cfg.statistics_n} random states)",
                ["condition", "mean brightness", "centreline contrast (4-30 m)", "gain", "taxi light"],
                [
                    [
                        c,
                        f"{v['mean_brightness']:.0f}",
                        f"{v['centreline_contrast']:.2f}",
                        f"{v['gain']:.2f}",
                        f"{v['taxi_light']:.0%}",
                    ]
                    for c, v in stats.items()
                ],
            )
        )
    return res


STAGE = Stage("preview", PreviewConfig, (), run_preview, expected_s=11)
