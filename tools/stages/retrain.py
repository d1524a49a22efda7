"""Stage `retrain`: incremental retraining on failures mined from the tube, and the retrained controller's tube.

The retrained controller is sampled on the policy stage's own renders (no new rendering),
its NRT trained like the original's and verified by rollouts; then both controllers fly
from the same starts on the training runway and on a test runway.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from reachability.domain import SLICE_PY_M
from tools.figures.trajectories import top_view_png
from tools.report import StageResult
from tools.stages.base import Context, Stage

if TYPE_CHECKING:
    from reachability import PolicySamples, Tube, Verification


class RetrainStageConfig(BaseModel):
    """What is mined (paper: KMWH, morning and night, clear), the share, and how the result is judged."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    conditions: tuple[str, ...] = Field(("morning-clear", "night-clear"), min_length=1)
    n: int = Field(1000, ge=1, description="failure states mined per condition")
    share: float = Field(0.3, gt=0, lt=1, description="mined images' share of the retraining set")
    epochs: int | None = Field(None, ge=1, description="default: the original recipe's")
    from_scratch: bool = Field(
        False, description="fresh weights (default: fine-tune the parent's, the paper)"
    )
    hidden: int | None = Field(
        None, ge=8, description="NRT of the retrained controller (default: the tube's)"
    )
    iterations: int | None = Field(None, ge=1, description="its Adam steps (default: the tube's)")
    lr: float | None = Field(None, gt=0, description="its learning rate (default: the tube's)")
    verify_n: int = Field(30, ge=1)
    test_runway: str = Field("KATL", description="a runway never trained on, for the trajectories")
    trajectories: int = Field(40, ge=1, description="shared starts per runway and condition (paper: 125)")
    seed: int = 0
    workers: int = Field(2, ge=0)


def _error(traj: Any) -> tuple[float, float]:
    """Mean |CTE error| [m] and |HE error| [deg] over every step the controller saw a frame."""
    est, x = traj.estimates[:, :-1], traj.states[:, :-1]
    ok = np.isfinite(est).all(axis=-1)
    return float(np.abs(est[..., 0] - x[..., 0])[ok].mean()), float(
        np.abs(est[..., 1] - x[..., 2])[ok].mean()
    )


def run_retrain(cfg: RetrainStageConfig, ctx: Context) -> StageResult:
    """Mine failures from the tube, retrain, and compare tubes, trajectories and errors before and after."""
    import time

    from airsim.taxinet import load
    from reachability import PolicySamples, Tube, verify
    from safety.retrain import retrain

    old_path = ctx.artifact("controller", "model")
    old_tube = Tube.load(ctx.artifact("tube", "tube"))
    samples = PolicySamples.load(ctx.artifact("policy", "samples"))
    t0 = time.perf_counter()
    new_path, card = retrain(
        old_path,
        ctx.artifact("tube", "tube"),
        ctx.stage_dir / "model",
        conditions=cfg.conditions,
        n=cfg.n,
        share=cfg.share,
        seed=cfg.seed,
        workers=cfg.workers,
        epochs=cfg.epochs,
        fine_tune=not cfg.from_scratch,
        overwrite=True,
    )
    retrain_s = time.perf_counter() - t0
    new_samples, new_tube = _retrained_tube(cfg, ctx, new_path, samples, old_tube)
    old, new = load(old_path), load(new_path)
    conds = list(samples.condition_names)
    ver = verify(new_tube, new, conditions=conds, n=cfg.verify_n, seed=cfg.seed)
    res = StageResult(
        artifacts={
            "model": str(new_path.with_suffix("").relative_to(ctx.run_dir)),
            "tube": str((ctx.stage_dir / "nrt").relative_to(ctx.run_dir)),
        }
    )
    rows_info = card["retraining"]["rows"]
    res.metrics.update(
        retrain_seconds=round(retrain_s, 1),
        mined=int(rows_info["mined"]),
        training_rows=int(rows_info["total"]),
        mined_share=round(float(rows_info["mined_share"]), 3),
    )
    _tube_table(res, cfg.conditions, old_tube, new_tube, samples, new_samples, ver)
    _tube_figures(res, ctx, conds, old_tube, new_tube)
    _trajectory_table(res, cfg, ctx, samples, old, new)
    return res


def _retrained_tube(
    cfg: RetrainStageConfig, ctx: Context, new_path: Path, samples: PolicySamples, old_tube: Tube
) -> tuple[PolicySamples, Tube]:
    """The retrained controller's samples on the policy stage's renders, and its NRT trained as the original's."""
    from reachability import train
    from reachability.nrt_config import config_of
    from reachability.vision_samples import samples_of_images

    assert samples.grid_shape is not None
    new_samples = samples_of_images(
        new_path,
        ctx.artifact("policy", "samples").parent / "images",
        samples.grid_shape,
        samples.domain.py_range_m,
        samples.domain.theta_range_deg,
    )
    new_samples.save(ctx.stage_dir / "samples")
    tc = config_of(old_tube, seed=cfg.seed, hidden=cfg.hidden, iterations=cfg.iterations, lr=cfg.lr)
    new_tube = train(new_samples, tc, out=ctx.stage_dir / "nrt", resume=True, stale="restart")
    return new_samples, new_tube


def _tube_table(
    res: StageResult,
    mined: tuple[str, ...],
    old_tube: Tube,
    new_tube: Tube,
    samples: PolicySamples,
    new_samples: PolicySamples,
    ver: Verification,
) -> None:
    """Per condition, the tube before and after (safe-start volumes, newly unsafe, CTE RMSE, check) into ``res``."""
    rows = []
    x = new_tube.cell_centres(safe_start=True)  # the safe starts both tubes are scored on
    for i, c in enumerate(samples.condition_names):
        vb, va = old_tube.volume_safe_start(c), new_tube.volume_safe_start(c)
        worse = float((new_tube.contains(x, c) & ~old_tube.contains(x, c)).mean())
        sel = samples.condition_index == i
        e_old = np.sqrt(((samples.estimates[sel][:, 0] - samples.states[sel][:, 0]) ** 2).mean())
        e_new = np.sqrt(((new_samples.estimates[sel][:, 0] - new_samples.states[sel][:, 0]) ** 2).mean())
        chk = ver.checks[c]
        rows.append(
            [
                c,
                c in mined,
                round(100 * vb, 2),
                round(100 * va, 2),
                round(100 * (va - vb) / vb, 1) if vb > 0 else float("nan"),
                round(100 * worse, 2),
                round(float(e_old), 2),
                round(float(e_new), 2),
                chk.n,
                chk.false_safe,
                round(chk.false_safe_upper, 4),
            ]
        )
        res.metrics[f"tube_safe_start_pct_before[{c}]"] = round(100 * vb, 2)
        res.metrics[f"tube_safe_start_pct_after[{c}]"] = round(100 * va, 2)
    res.tables.append(
        (
            "tube before and after retraining (% of safe starts |px| < B); 'newly unsafe' = safe before, in the "
            "retrained tube (where retraining made it worse); CTE RMSE over the policy grid; retrained tube verified "
            "by rollouts",
            [
                "condition",
                "mined",
                "before",
                "after",
                "change %",
                "newly unsafe %",
                "CTE RMSE before [m]",
                "CTE RMSE after [m]",
                "rollouts",
                "false-safe",
                "upper 95%",
            ],
            rows,
        )
    )


def _tube_figures(res: StageResult, ctx: Context, conds: list[str], old_tube: Tube, new_tube: Tube) -> None:
    """The retrained tube overlaid on the original, and both as slices at py = SLICE_PY_M, into ``res``."""
    from tools.figures import overlays_png, slices_png

    fig = overlays_png(
        {c: [("original", old_tube, c), ("retrained", new_tube, c)] for c in conds},
        ctx.stage_dir / "overlay.png",
    )
    res.figures.append(
        (f"the retrained tube over the original at py = {SLICE_PY_M:g} m (paper Fig. 11a, d)", _rel(fig, ctx))
    )
    fig = slices_png({"original": old_tube, "retrained": new_tube}, conds, ctx.stage_dir / "slices.png")
    res.figures.append(
        (f"slices at py = {SLICE_PY_M:g} m before (above) and after (below) retraining", _rel(fig, ctx))
    )


def _trajectory_table(
    res: StageResult, cfg: RetrainStageConfig, ctx: Context, samples: PolicySamples, old: Any, new: Any
) -> None:
    """Both controllers from the same starts on the training and the test runway: failures, |CTE error|, paths."""
    from airsim.runway_specs import runway as runway_spec

    traj_rows = []
    rng = np.random.default_rng(cfg.seed + 7)
    for rw in (samples.domain.runway, cfg.test_runway):
        B = runway_spec(rw).half_width_m
        starts = rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], size=(cfg.trajectories, 3))
        for c in cfg.conditions:
            row = _trajectory_row(res, cfg, ctx, rw, c, starts, samples.domain.horizon_s, old, new)
            res.metrics[f"trajectory_cte_error_change_pct[{rw}][{c}]"] = row[-1]
            traj_rows.append(row)
    res.tables.append(
        (
            "closed loop from the same starts, original against retrained: failures and mean |CTE error| along "
            "the trajectories (paper: -10% prediction error on a test runway)",
            [
                "runway",
                "condition",
                "starts",
                "failed (original)",
                "CTE error (original) [m]",
                "failed (retrained)",
                "CTE error (retrained) [m]",
                "error change %",
            ],
            traj_rows,
        )
    )


def _trajectory_row(
    res: StageResult,
    cfg: RetrainStageConfig,
    ctx: Context,
    rw: str,
    c: str,
    starts: np.ndarray,
    horizon: float,
    old: Any,
    new: Any,
) -> list[Any]:
    """One runway x condition: both controllers' failures and |CTE error| [m] from ``starts`` (n, 3), the change %.

    At the last mined condition the paths also go into ``res`` as figures.
    """
    from airsim import rollout

    row: list[Any] = [rw, c, cfg.trajectories]
    errs = []
    for name, ctrl in (("original", old), ("retrained", new)):
        traj = rollout.run(ctrl, rw, c, starts, horizon=horizon)
        e = _error(traj)
        errs.append(e)
        row += [int(traj.failed.sum()), round(e[0], 2)]
        if c == cfg.conditions[-1]:
            fig = top_view_png(traj, ctx.stage_dir / f"paths_{rw}_{name}.png")
            res.figures.append(
                (f"{rw} {c}: the {name} controller from shared starts (Fig. 11)", _rel(fig, ctx))
            )
    change = 100 * (errs[1][0] - errs[0][0]) / errs[0][0] if errs[0][0] > 0 else float("nan")
    row.append(round(change, 1))
    return row


def _rel(path: Path, ctx: Context) -> str:
    return str(Path(path).relative_to(ctx.run_dir))


STAGE = Stage("retrain", RetrainStageConfig, ("policy", "tube", "controller"), run_retrain)
