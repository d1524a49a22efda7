"""Stage `detector`: failure-detector data from the tubes, the detector, its conformal threshold, Table I,
baselines. ``evaluate_fd`` is also `workbench fd eval`: Table I, the qhat-alpha curve, the ROC (all test
images and the runways never seen in training), galleries of detected failures and of misses near
the tube boundary, and label maps over (px, theta) of the NRT against the detector and the baselines."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from airsim.errors import InputError
from reachability.domain import SLICE_PY_M
from safety.baselines import score_rows
from safety.conformal import DEFAULT_ALPHA
from safety.detector import FailureDetector
from safety.fd_data import FDData, FDDataConfig, Split, SplitSpec
from safety.fd_eval import calibrated_comparison, table_one
from safety.fd_fit import Scores, score_data
from tools.report import StageResult
from tools.stages.base import Context, Stage
from tools.table_one import summary_metrics, table_one_tables


class DetectorStageConfig(BaseModel):
    """Splits (default: the paper's, at CPU size), training, alpha, and which baselines to fit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    train: SplitSpec = FDDataConfig().train
    calib: SplitSpec = FDDataConfig().calib
    test: SplitSpec = FDDataConfig().test
    extra_tubes: tuple[str, ...] = Field(
        (), description="tube folders of other runways (the tube stage gives one runway's)"
    )
    states: Literal["runway", "domain"] = Field(
        "runway", description="FD states on the runway |px| < B, or over the domain (off-runway frames apart)"
    )
    store_size: tuple[int, int] | None = Field(
        None,
        description="(width, height) frames are stored at (None: as rendered; the paper's sizes: 180 x 100)",
    )
    alpha: float = Field(DEFAULT_ALPHA, gt=0, lt=1)
    online_share: float = Field(
        0.5, gt=0, lt=1, description="share of a test group's failures given to online re-calibration"
    )
    held_out: float = Field(
        FDDataConfig().held_out,
        ge=0,
        lt=1,
        description="share of the calibration states kept out of calibration: their failures test the guarantee",
    )
    epochs: int = Field(8, ge=1)
    seed: int = 0
    ensemble: bool = Field(True, description="fit the 5-controller ensemble baseline")
    ensemble_epochs: int | None = Field(None, ge=1, description="epochs per member (default: the recipe's)")
    scod: bool = Field(True, description="fit the SCOD baseline on the controller's training images")
    scod_k: int = Field(20, ge=1)
    label_map: tuple[str, str] | None = Field(
        None, description="(runway, condition) of the label maps at py = SLICE_PY_M (110 m)"
    )
    workers: int = Field(2, ge=0)


def run_detector(cfg: DetectorStageConfig, ctx: Context) -> StageResult:
    """Render and label the splits, train and calibrate the detector, evaluate it and the baselines."""
    from safety.baselines import fit_baselines
    from safety.detector import FDTrainConfig
    from safety.fd_data import build_fd_data
    from safety.fd_fit import calibrate_fd, train_fd

    tubes = [str(ctx.artifact("tube", "tube")), *cfg.extra_tubes]
    data_cfg = FDDataConfig(
        train=cfg.train,
        calib=cfg.calib,
        test=cfg.test,
        states=cfg.states,
        store_size=cfg.store_size,
        held_out=cfg.held_out,
        seed=cfg.seed,
    )
    data = build_fd_data(tubes, ctx.stage_dir / "data", data_cfg, workers=cfg.workers, overwrite=True)
    path, det = train_fd(
        data.path,
        ctx.stage_dir / "detector",
        FDTrainConfig(epochs=cfg.epochs, seed=cfg.seed),
        overwrite=True,  # the stage owns its folder: a rerun replaces its own detector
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
        overwrite=True,  # the stage's own cache
    )
    res = evaluate_fd(
        path,
        data.path,
        ctx.stage_dir,
        cfg.alpha,
        controller=controller,
        baselines=baselines,
        label_map=cfg.label_map,
        online_share=cfg.online_share,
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


def _train_runways(d: FDData) -> set[str]:
    return set(d.manifest["config"]["train"]["runways"])


def evaluate_fd(
    detector: str | Path,
    data: str | Path,
    out: str | Path,
    alpha: float = DEFAULT_ALPHA,
    *,
    controller: str | Path | None = None,
    baselines: dict[str, Any] | None = None,
    label_map: tuple[str, str] | None = None,
    label_map_cells: int = 25,
    online_share: float = 0.5,
    seed: int = 0,
) -> StageResult:
    """Table I, figures and (with ``controller``) the baselines of a detector on an FD dataset, into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    det = FailureDetector.load(detector)
    d = FDData(data)
    te = d.split("test")
    t0 = time.perf_counter()
    sc = score_data(det, d)
    score_s = time.perf_counter() - t0
    every = np.arange(len(te.labels))
    t1 = table_one(
        sc.test,
        te.labels,
        te.groups(),
        sc.calib_failures,
        alpha,
        held_out_failure_scores=sc.held_out_failures,
        all_rows=every,
        online_share=online_share,
        seed=seed,
    )
    res = StageResult()
    summary_metrics(res, t1.summary, alpha, score_s, sc)
    table_one_tables(res, t1, alpha)
    _curve_figures(res, sc, d, te, alpha, out)
    _galleries(res, sc, te, t1.offline.threshold, seed, out)
    if controller is not None:
        _baselines(res, det, d, sc, controller, alpha, out, baselines or {}, label_map, label_map_cells)
    return res


def _curve_figures(res: StageResult, sc: Scores, d: FDData, te: Split, alpha: float, out: Path) -> None:
    """The qhat-alpha curve and the ROC (all test images, and the runways never trained on) into ``res``."""
    from tools.figures.detector import qhat_alpha_png, roc_png

    fig = qhat_alpha_png(sc.calib_failures, out / "qhat_alpha.png", alpha)
    res.figures.append(("qhat against alpha (paper Fig. 6 left)", str(fig)))
    ds = te.dataset
    unseen = sorted(set(ds.runways) - _train_runways(d))
    on = te.on_runway
    curves = {"on-runway test frames": (sc.test[on], te.labels[on])}
    if not on.all():
        curves["all test frames (off the runway too)"] = (sc.test, te.labels)
    if unseen:
        rows = np.flatnonzero(np.isin(np.asarray(ds.runways)[ds.runway_index], unseen) & on)
        curves[f"unseen runways ({', '.join(unseen)}), on runway"] = (sc.test[rows], te.labels[rows])
    fig = roc_png(curves, out / "roc.png", "ROC at the held-out time of day (paper Fig. 6 right)")
    res.figures.append(("ROC on the test split (paper Fig. 6 right)", str(fig)))


def _galleries(res: StageResult, sc: Scores, te: Split, threshold: float, seed: int, out: Path) -> None:
    """Galleries of failures flagged at ``threshold`` and of misses nearest the tube boundary, and the miss count."""
    from tools.figures.detector import gallery_png

    flagged = sc.test >= threshold
    fails = (te.labels == 1) & te.on_runway
    rng = np.random.default_rng(seed)
    hit = rng.permutation(np.flatnonzero(fails & flagged))[:8]
    miss = np.flatnonzero(fails & ~flagged)
    miss = miss[np.argsort(-te.values[miss])][:8]  # V closest to 0 from below: at the tube boundary
    ds = te.dataset
    for name, rows, title in (
        ("detected.png", np.sort(hit), "failures the detector flags (paper Fig. 7)"),
        ("missed.png", np.sort(miss), "failures it misses, nearest the tube boundary (paper Fig. 8)"),
    ):
        if len(rows):
            b = ds[rows]
            caps = [
                f"{ds.runways[ds.runway_index[r]]} {ds.conditions[ds.condition_index[r]]}\n"
                f"px {st[0]:.1f} th {st[2]:.0f} sigma {sc.test[r]:.2f} V {te.values[r]:.2f}"
                for r, st in zip(rows, b.state, strict=True)
            ]
            fig = gallery_png(b.images, caps, out / name, title)
            res.figures.append((title, str(fig)))
    res.metrics["missed_failures"] = int((fails & ~flagged).sum())


def _baselines(
    res: StageResult,
    det: FailureDetector,
    d: FDData,
    sc: Scores,
    controller: str | Path,
    alpha: float,
    out: Path,
    opts: dict[str, Any],
    label_map: tuple[str, str] | None,
    cells: int,
) -> None:
    """Prediction error, ensemble variance and SCOD on the same data, at equal recall, and label maps."""
    from airsim.taxinet import load
    from safety.prediction_error import steering_error

    ctrl = load(controller)
    ca, te = d.split("calib"), d.split("test")
    cal_rows = d.calibration_rows()[0]  # the detector's calibration failures (held-out states apart)
    te_rows = np.flatnonzero(te.on_runway)  # the frames Table I scores
    est_cal = score_rows(ctrl.estimate, ca.dataset, cal_rows)  # (n, 2) estimates, batch by batch
    est_te = score_rows(ctrl.estimate, te.dataset, te_rows)
    named: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "NRT-trained detector (ours)": (sc.calib_failures, sc.test[te_rows])
    }
    named["prediction error (oracle: needs the true state)"] = (
        steering_error(est_cal, ca.dataset.state[cal_rows]),
        steering_error(est_te, te.dataset.state[te_rows]),
    )
    ens = opts.get("ensemble")
    if ens is not None:
        named["ensemble variance (5 controllers)"] = (
            score_rows(ens.variance, ca.dataset, cal_rows),
            score_rows(ens.variance, te.dataset, te_rows),
        )
    scod = opts.get("scod")
    if scod is not None:
        named["SCOD"] = (
            score_rows(scod.score_images, ca.dataset, cal_rows),
            score_rows(scod.score_images, te.dataset, te_rows),
        )
    rows = calibrated_comparison(named, te.labels[te_rows], alpha)
    res.tables.append(
        (
            f"detectors at equal recall: each score conformally calibrated on the same {len(cal_rows)} "
            f"on-runway calibration failures (alpha = {alpha:g}), then scored on the {len(te_rows)} on-runway "
            "test frames",
            ["detector", "threshold", "recall", "false alarm", "accuracy", "AUROC", "AUPR"],
            [
                [
                    r["detector"],
                    round(r.get("threshold", float("nan")), 4),
                    round(r.get("recall", float("nan")), 4),
                    round(r.get("false_alarm", float("nan")), 4),
                    round(r.get("accuracy", float("nan")), 4),
                    round(r.get("auroc", float("nan")), 4),
                    round(r.get("aupr", float("nan")), 4),
                ]
                for r in rows
            ],
        )
    )
    for r in rows:
        key = r["detector"].split(" (")[0].replace(" ", "_")
        if "false_alarm" in r:
            res.metrics[f"false_alarm_at_equal_recall[{key}]"] = round(r["false_alarm"], 4)
            res.metrics[f"auroc[{key}]"] = round(r["auroc"], 4)
    if label_map is not None:
        thresholds = {r["detector"]: r.get("threshold") for r in rows}
        fig = _label_maps(det, d, ctrl, label_map, cells, out / "label_maps.png", opts, thresholds)
        res.figures.append((f"label maps over (px, theta) at py = {SLICE_PY_M:g} m (paper Fig. 9)", str(fig)))


def _label_maps(
    det: FailureDetector,
    d: FDData,
    ctrl: Any,
    where: tuple[str, str],
    cells: int,
    out: Path,
    opts: dict[str, Any],
    thresholds: dict[str, Any],
) -> Path:
    """Render a (px, theta) grid at py = SLICE_PY_M and draw every labelling of it."""
    from airsim import Sensor
    from reachability.tube import Tube
    from safety.prediction_error import steering_error
    from tools.figures.detector import label_maps_png

    runway, cond = where
    if runway not in d.manifest["tubes"]:
        raise InputError(
            f"`label_map` runway must have a tube in the data ({', '.join(d.manifest['tubes'])}); got {runway}."
        )
    tube = Tube.load(d.manifest["tubes"][runway]["path"])
    X = tube.domain.domain_half_width_m
    t0, t1 = tube.domain.theta_range_deg
    px, th = np.linspace(-X, X, cells), np.linspace(t0, t1, cells)
    T, P = np.meshgrid(th, px, indexing="ij")  # (cells_theta, cells_px)
    states = np.stack([P.ravel(), np.full(P.size, SLICE_PY_M), T.ravel()], axis=1)
    res = tuple(d.manifest["config"]["resolution"])
    sensor = Sensor(runway, resolution=res)  # type: ignore[arg-type]
    try:
        images = sensor.render_batch(states, cond)
    finally:
        sensor.close()
    shape = T.shape
    maps: dict[str, np.ndarray] = {"NRT (tube membership)": tube.contains(states, cond).reshape(shape)}
    sigma = det.score(images)
    maps["detector, no CP (sigma >= 0.5)"] = (sigma >= 0.5).reshape(shape)
    maps[f"detector, offline CP (sigma >= {det.threshold:.2f})"] = (sigma >= det.threshold).reshape(shape)
    err = steering_error(ctrl.estimate(images), states)
    for tau in opts.get("error_thresholds", (0.3, 0.45, 0.6)):
        maps[f"prediction error > {tau:g}"] = (err > tau).reshape(shape)
    if opts.get("ensemble") is not None:
        var = opts["ensemble"].variance(images)
        for tau in opts.get("variance_thresholds", (0.25, 0.32)):
            maps[f"ensemble variance > {tau:g}"] = (var > tau).reshape(shape)
    th_scod = thresholds.get("SCOD")
    if opts.get("scod") is not None and th_scod is not None:
        maps["SCOD (calibrated)"] = (opts["scod"].score_images(images) >= th_scod).reshape(shape)
    return label_maps_png(
        maps,
        (-X, X, t0, t1),
        out,
        f"{runway} {cond}: images labelled as leading to failure, py = {SLICE_PY_M:g} m",
        half_width_m=tube.domain.half_width_m,
    )


STAGE = Stage("detector", DetectorStageConfig, ("tube", "controller"), run_detector)
