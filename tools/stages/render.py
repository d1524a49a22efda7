"""Stage `render`: an image dataset (resumable), with a contact sheet of samples."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from pydantic import Field

from airsim.datasets import Dataset, DatasetConfig, render_dataset
from airsim.infra import defaults
from tools.report import StageResult
from tools.stages.base import Bench, Context, Stage


class RenderStageConfig(DatasetConfig):
    """A dataset config plus how many worker processes render it."""

    workers: int = Field(defaults.WORKERS, ge=0, description="worker processes (0 = in the study's process)")


def contact_sheet(ds: Dataset, out: Path, per_condition: int = 4) -> Path:
    """A few images of every (runway, condition) of a dataset, one row each, labelled."""
    rows = []
    for r, rname in enumerate(ds.runways):
        for c, cname in enumerate(ds.conditions):
            idx = np.nonzero((ds.runway_index == r) & (ds.condition_index == c))[0][:per_condition]
            if len(idx) == 0:
                continue
            imgs = ds[idx].images
            tiles = [np.pad(im, ((0, 2), (0, 2), (0, 0))) for im in imgs]
            row = np.concatenate(tiles, axis=1)
            bar = np.full((16, row.shape[1], 3), 30, np.uint8)
            cv2.putText(
                bar,
                f"{rname} {cname}",
                (4, 12),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (235, 235, 235),
                1,
                cv2.LINE_AA,
            )
            rows.append(np.concatenate([bar, row], axis=0))
    width = max(r.shape[1] for r in rows)
    sheet = np.concatenate([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows], axis=0)
    cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return out


def run_render(cfg: RenderStageConfig, ctx: Context) -> StageResult:
    """Render the image dataset (resumes a partial one)."""
    data_cfg = DatasetConfig.model_validate(cfg.model_dump(exclude={"workers"}))
    out = ctx.stage_dir / "dataset"
    # the stage owns its folder: a changed config replaces the dataset, an unchanged one resumes
    summary = render_dataset(data_cfg, out, workers=cfg.workers, overwrite=True)
    ds = Dataset(out)
    sheet = contact_sheet(ds, ctx.stage_dir / "samples.png")
    res = StageResult(artifacts={"dataset": str(out.relative_to(ctx.run_dir))})
    res.metrics.update(
        images=summary.rows,
        rendered_now=summary.rendered,
        img_per_s=round(summary.rate, 1),
        size_mb=round(summary.size_bytes / 1e6, 1),
        resolution="x".join(map(str, cfg.resolution)),
    )
    res.figures.append(("sample images per runway and condition", str(sheet.relative_to(ctx.run_dir))))
    return res


STAGE = Stage(
    "render",
    RenderStageConfig,
    (),
    run_render,
    expected_s=12,
    benches=(
        Bench("sensor", "images/s per condition and size, beside a bare renderer and two workers"),
        Bench("datasets", "images/s end to end to zarr with 1 and 2 workers; peak memory against N"),
    ),
)
