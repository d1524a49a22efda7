"""Stage `detector`: failure-detector data from the tubes, the detector, its conformal threshold, Table I, baselines."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from safety.fd_data import FDDataConfig, SplitSpec
from tools.report import StageResult
from tools.stages.base import Context, Stage


class DetectorStageConfig(BaseModel):
    """Splits (default: the paper's, at CPU size), training, alpha, and which baselines to fit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    train: SplitSpec = FDDataConfig().train
    calib: SplitSpec = FDDataConfig().calib
    test: SplitSpec = FDDataConfig().test
    extra_tubes: tuple[str, ...] = Field(
        (), description="tube folders of other runways (the tube stage gives one runway's)"
    )
    alpha: float = Field(0.05, gt=0, lt=1)
    epochs: int = Field(8, ge=1)
    seed: int = 0
    ensemble: bool = Field(True, description="fit the 5-controller ensemble baseline")
    ensemble_epochs: int | None = Field(None, ge=1, description="epochs per member (default: the recipe's)")
    scod: bool = Field(True, description="fit the SCOD baseline on the controller's training images")
    scod_k: int = Field(20, ge=1)
    label_map: tuple[str, str] | None = Field(
        None, description="(runway, condition) of the label maps at py = 110 m"
    )
    workers: int = Field(2, ge=0)


def run_detector(cfg: DetectorStageConfig, ctx: Context) -> StageResult:
    """Render and label the splits, train and calibrate the detector, evaluate it and the baselines."""
    from safety.baselines import fit_baselines
    from safety.detector import FDTrainConfig
    from safety.fd_data import build_fd_data
    from tools.fd_run import calibrate_fd, evaluate_fd, train_fd

    tubes = [str(ctx.artifact("tube", "tube")), *cfg.extra_tubes]
    data_cfg = FDDataConfig(train=cfg.train, calib=cfg.calib, test=cfg.test, seed=cfg.seed)
    data = build_fd_data(tubes, ctx.stage_dir / "data", data_cfg, workers=cfg.workers, overwrite=True)
    path, det = train_fd(
        data.path, ctx.stage_dir / "detector", FDTrainConfig(epochs=cfg.epochs, seed=cfg.seed)
    )
    _, th = calibrate_fd(path, data.path, cfg.alpha)
    controller = ctx.artifact("controller", "model")
    baselines = fit_baselines(
        controller,
        ctx.stage_dir / "baselines",
        ensemble=cfg.ensemble,
        ensemble_epochs=cfg.ensemble_epochs,
        scod=cfg.scod,
        scod_k=cfg.scod_k,
        seed=cfg.seed,
    )
    res = evaluate_fd(
        path,
        data.path,
        ctx.stage_dir,
        cfg.alpha,
        controller=controller,
        baselines=baselines,
        label_map=cfg.label_map,
        seed=cfg.seed,
    )
    res.figures = [(t, str(Path(f).relative_to(ctx.run_dir))) for t, f in res.figures]
    res.artifacts.update(
        detector=str(path.relative_to(ctx.run_dir)),
        data=str(data.path.relative_to(ctx.run_dir)),
    )
    tr = det.card["training"]
    res.metrics.update(
        train_images=tr["n_train"],
        train_failure_share=round(tr["failure_share"], 3),
        train_seconds=round(tr["seconds"], 1),
        threshold=round(th.threshold, 4),
    )
    res.notes.append(
        f"Detector card: {path.with_suffix('.json').relative_to(ctx.run_dir)} (threshold {th.threshold:.4f}, "
        f"n = {th.n}, k = {th.k}, qhat = {th.qhat:.4f}, alpha = {th.alpha:g})."
    )
    return res


STAGE = Stage("detector", DetectorStageConfig, ("tube", "controller"), run_detector)
