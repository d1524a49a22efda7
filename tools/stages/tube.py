"""Stage `tube`: the DeepReach NRT of the sampled policy, its exact and grid references, rollout checks, figures."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from reachability.domain import SLICE_PY_M
from tools.report import StageResult
from tools.stages.base import Context, Stage

if TYPE_CHECKING:
    from reachability import ReachableSet, TrainConfig


class TubeStageConfig(BaseModel):
    """NRT training (CPU defaults), the grid reference, and how many vision-in-the-loop rollouts check it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # the NRT: a named scale of ``reachability.TrainConfig``, and any of its fields on top
    preset: Literal["fast", "cpu", "paper"] = Field("cpu", description="reachability.nrt_config.PRESETS")
    hidden: int | None = Field(None, ge=8, description="units per hidden layer (default: the preset's)")
    layers: int | None = Field(None, ge=1, description="hidden layers (default: the preset's)")
    iterations: int | None = Field(None, ge=1, description="Adam steps (default: the preset's)")
    points: int | None = Field(None, ge=64, description="collocation points per step (default: the preset's)")
    supervise_points: int | None = Field(
        None,
        ge=0,
        description="rollout-supervised points per step (0: HJB-VI residual only; default: the preset's)",
    )
    lr: float | None = Field(None, gt=0, description="Adam learning rate (default: the preset's)")
    seed: int = 0
    grid_shape: tuple[int, int, int] = Field(
        (121, 9, 121), description="grid reference nodes (px, py, theta)"
    )
    verify_n: int = Field(100, ge=1, description="vision-in-the-loop rollouts per condition")
    calibrate_n: int = Field(
        0,
        ge=0,
        description="tube-safe rollouts per condition that choose the level delta, and as many fresh "
        "ones that verify {V > delta} (0: no calibration)",
    )
    slice_py: float = Field(SLICE_PY_M, description="down-track position [m] of the slices")
    overlay: tuple[str, str] | None = Field(
        None, description="(base, over) conditions, e.g. morning-clear, night-clear"
    )


def nrt_config(cfg: TubeStageConfig) -> TrainConfig:
    """The stage's NRT: its preset with the fields it sets."""
    from reachability import TrainConfig

    fields = ("hidden", "layers", "iterations", "points", "supervise_points", "lr", "seed")
    return TrainConfig.preset(cfg.preset, **{k: getattr(cfg, k) for k in fields})


def run_tube(cfg: TubeStageConfig, ctx: Context) -> StageResult:
    """Train the NRT, solve the exact and grid references, compare, verify by rollouts, draw the slices."""
    import time

    from airsim.taxinet import load
    from reachability import PolicySamples, flow_brt, grid_brt, train, verify

    samples = PolicySamples.load(ctx.artifact("policy", "samples"))
    conds = list(samples.condition_names)
    t0 = time.perf_counter()
    tube = train(
        samples,
        nrt_config(cfg),
        out=ctx.stage_dir / "nrt",
        resume=True,
        stale="restart",  # the stage reruns because its inputs changed: old checkpoints are not this tube
    )
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = grid_brt(samples, shape=cfg.grid_shape)
    grid_s = time.perf_counter() - t0
    exact = flow_brt(samples)
    ctrl = load(ctx.artifact("controller", "model"))
    ver = verify(tube, ctrl, conditions=conds, n=cfg.verify_n, seed=cfg.seed)
    res = StageResult(artifacts={"tube": str((ctx.stage_dir / "nrt").relative_to(ctx.run_dir))})
    res.metrics.update(train_seconds=round(train_s, 1), grid_seconds=round(grid_s, 1))
    res.tables.append(_comparison_table(tube, ref, exact, ver, conds, res.metrics))
    if cfg.calibrate_n:
        res.tables.append(_calibrated(tube, exact, ctrl, conds, cfg, res.metrics))
    _figures(tube, ref, ctrl, samples.domain, conds, cfg, ctx, res)
    return res


def _comparison_table(
    tube: ReachableSet,
    ref: ReachableSet,
    exact: ReachableSet,
    ver: Any,
    conds: list[str],
    metrics: dict[str, Any],
) -> tuple[str, list[str], list[list[Any]]]:
    """Per condition: volumes, IoU and false-safe against the exact and grid references, and the rollouts."""
    rows = []
    for c in conds:
        cmp = tube.compare(ref, c)
        on_exact = tube.compare(exact, c)
        grid_exact = ref.compare(exact, c)
        chk = ver.checks[c]
        rows.append(
            [
                c,
                round(100 * tube.volume(c), 2),
                round(100 * tube.volume_safe_start(c), 2),
                round(100 * on_exact["volume_reference"], 2),
                round(on_exact["iou"], 3),
                round(100 * on_exact["false_safe"], 2),
                round(cmp["iou"], 3),
                round(grid_exact["iou"], 3),
                chk.n,
                chk.false_safe,
                round(chk.false_safe_rate, 4),
                round(chk.false_safe_upper, 4),
                chk.false_unsafe,
                round(chk.false_unsafe_rate, 4),
            ]
        )
        metrics[f"iou_vs_exact[{c}]"] = round(on_exact["iou"], 3)
        metrics[f"iou_vs_grid[{c}]"] = round(cmp["iou"], 3)
        metrics[f"false_safe_upper95[{c}]"] = round(chk.false_safe_upper, 4)
    return (
        "tube per condition (volumes in %; IoU and false-safe over safe starts |px| < B against the "
        "exact reference, the sampled policy's closed loop simulated from each state, and against the "
        "grid; rollouts with vision in the loop, one-sided 95% Clopper-Pearson upper bound)",
        [
            "condition",
            "NRT volume (domain)",
            "NRT (safe starts)",
            "exact (safe starts)",
            "IoU vs exact",
            "false-safe vs exact %",
            "IoU vs grid",
            "grid IoU vs exact",
            "rollouts",
            "false-safe",
            "false-safe rate",
            "upper 95%",
            "false-unsafe",
            "false-unsafe rate",
        ],
        rows,
    )


def _figures(
    tube: ReachableSet,
    ref: ReachableSet,
    ctrl: Any,
    domain: Any,
    conds: list[str],
    cfg: TubeStageConfig,
    ctx: Context,
    res: StageResult,
) -> None:
    """The slices, and with ``overlay`` one condition's tube over another's and a start that fails in one only."""
    from airsim import rollout
    from reachability.sets import inside_one_outside_other
    from tools.figures import fig4_png, overlay_png, slices_png

    fig = slices_png({"NRT": tube, "grid": ref}, conds, ctx.stage_dir / "slices.png", py=cfg.slice_py)
    res.figures.append(
        (
            f"slices at py = {cfg.slice_py:g} m (NRT above, grid reference below)",
            str(fig.relative_to(ctx.run_dir)),
        )
    )
    if not cfg.overlay:
        return
    base, over = cfg.overlay
    fig = overlay_png(tube, base, over, ctx.stage_dir / "overlay.png", py=cfg.slice_py)
    res.figures.append((f"{over} over {base}", str(fig.relative_to(ctx.run_dir))))
    x0 = inside_one_outside_other(tube, over, base, py=cfg.slice_py)
    if x0 is None:
        res.notes.append(
            f"No state at py = {cfg.slice_py:g} m lies in the {over} tube and outside the {base} tube."
        )
        return
    trajs = {
        c: rollout.run(ctrl, domain.runway, c, x0[None], horizon=domain.horizon_s, keep_frames=True)
        for c in (base, over)
    }
    fig = fig4_png(trajs, ctx.stage_dir / "fig4.png")
    res.figures.append(
        (
            f"a start inside the {over} tube but outside the {base} tube: both runs and the "
            f"frames the camera saw (px={x0[0]:.1f} m, theta={x0[2]:.1f} deg)",
            str(fig.relative_to(ctx.run_dir)),
        )
    )


def _calibrated(
    tube: ReachableSet,
    exact: ReachableSet,
    ctrl: Any,
    conds: list[str],
    cfg: TubeStageConfig,
    metrics: dict[str, Any],
) -> tuple[str, list[str], list[list[Any]]]:
    """deepreach-verification: tube-safe rollouts choose each level, fresh ones (another seed) test {V > level}."""
    from reachability.verify import calibrate_and_verify

    n = cfg.calibrate_n
    cal = calibrate_and_verify(tube, ctrl, conds, n, n, seed=cfg.seed + 1)
    first, level, grown, fresh = cal.chosen_by, cal.levels, cal.tube, cal.verified_by
    rows = []
    for c in conds:
        k, h = first.checks[c], fresh.checks[c]
        rows.append(
            [
                c,
                k.false_safe,
                round(k.false_safe_upper, 4),
                round(level[c], 3),
                round(100 * grown.volume_safe_start(c), 2),
                round(grown.compare(exact, c)["iou"], 3),
                h.false_safe,
                round(h.false_safe_upper, 4),
            ]
        )
        metrics[f"level_m[{c}]"] = round(level[c], 3)
        metrics[f"calibrated_false_safe_upper95[{c}]"] = round(h.false_safe_upper, 4)
    return (
        f"calibrated tube: {n} rollouts per condition from the tube's safe set choose the level "
        f"(the largest V of a failed start), {n} fresh ones verify {{V > level}}",
        [
            "condition",
            f"false-safe of {n} tube-safe",
            "upper 95%",
            "level m",
            "calibrated tube (safe starts) %",
            "IoU vs exact",
            f"false-safe of {n} fresh",
            "upper 95%",
        ],
        rows,
    )


STAGE = Stage("tube", TubeStageConfig, ("policy", "controller"), run_tube)
