"""Stage `tube`: the DeepReach NRT of the sampled policy, judged against vision-in-the-loop rollouts.

The headline is the truth table (``tools.truth``): ``verify_n`` rollouts per condition from
uniform initially safe starts, and on those same rollouts the exact reference of the samples,
the exact reference of an independent sampling (when the policy stage made one), the grid
reference, the residual-only NRT (DeepReach as the paper) and the shipped NRT. Beside it the
references' agreement over the scored cells, the calibrated tube and the slices. The report opens
with the vision-caused failures of those rollouts (``tools.stages.tube_vision``): the starts the
vision loop fails from and the true-state loop does not, the day-only and night-only directions,
and the paper's Fig. 4 regenerated from them.
With ``day`` set, it closes with the day section (``tools.stages.tube_day``): the NRT swept over the
sun hour, the hour its failure share crosses a threshold, and rollouts either side of it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from airsim.infra import defaults
from reachability.domain import SLICE_PY_M
from tools import headlines
from tools.report import StageResult
from tools.stages.base import Bench, Context, RecordedTube, Stage
from tools.stages.tube_day import DayConfig, continuum_tube, day_section
from tools.stages.tube_vision import vision_section

if TYPE_CHECKING:
    from reachability import ReachableSet, TrainConfig


class TubeStageConfig(BaseModel):
    """NRT training (CPU defaults), the grid reference, and how many vision-in-the-loop rollouts check it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # the NRT: a named scale of ``reachability.TrainConfig``, and any of its fields on top
    preset: Literal["fast", "cpu", "paper-cpu", "paper"] = Field(
        "cpu", description="reachability.nrt_config.PRESETS"
    )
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
    verify_n: int = Field(
        100,
        ge=1,
        description="truth rollouts per condition (vision in the loop) from uniform initially safe starts",
    )
    workers: int = Field(defaults.WORKERS, ge=0, description="processes the rollouts run on (0: this one)")
    residual_only: bool = Field(
        True,
        description="also train the NRT on the HJB-VI residual alone (DeepReach as the paper) and "
        "score it beside the shipped one",
    )
    calibrate_n: int = Field(
        0,
        ge=0,
        description="M: tube-safe rollouts per condition that choose the level delta (0: no calibration)",
    )
    calibrate_verify_n: int | None = Field(
        None,
        ge=1,
        description="N: fresh tube-safe rollouts per condition that verify {V > delta} (default: M)",
    )
    slice_py: float = Field(SLICE_PY_M, description="down-track position [m] of the slices")
    overlay: tuple[str, str] | None = Field(
        None, description="(base, over) conditions, e.g. morning-clear, night-clear"
    )
    directions: tuple[str, str] | None = Field(
        None,
        description="(day, night) conditions compared from the same starts: each one's truth starts also rolled "
        "out under the other (the vision loop), for the paper's day-only and night-only failures and its Fig. 4",
    )
    fig4_frames: int = Field(5, ge=1, le=12, description="camera frames along each path of a Fig. 4 panel")
    day: DayConfig | None = Field(
        None,
        description="the day sweep: from which hour the NRT's failure share passes a threshold, confirmed by "
        "rollouts (day.json, day.png; off unless set)",
    )


def nrt_config(cfg: TubeStageConfig) -> TrainConfig:
    """The stage's NRT: its preset with the fields it sets."""
    from reachability import TrainConfig

    fields = ("hidden", "layers", "iterations", "points", "supervise_points", "lr", "seed")
    return TrainConfig.preset(cfg.preset, **{k: getattr(cfg, k) for k in fields})


def run_tube(cfg: TubeStageConfig, ctx: Context) -> StageResult:
    """Train the NRT (and its residual-only twin), solve the references, judge all by rollouts, draw the slices."""
    import time
    from dataclasses import replace

    from airsim.taxinet import load
    from reachability import PolicySamples, flow_brt, grid_brt, train, verify
    from reachability.verify import rescore

    samples = PolicySamples.load(ctx.artifact("policy", "samples"))
    conds = list(samples.condition_names)
    config = nrt_config(cfg)
    t0 = time.perf_counter()
    tube = train(
        samples,
        config,
        out=ctx.stage_dir / "nrt",
        resume=True,
        stale="restart",  # the stage reruns because its inputs changed: old checkpoints are not this tube
    )
    train_s = time.perf_counter() - t0
    residual = None
    if cfg.residual_only and config.supervise_points > 0:
        t0 = time.perf_counter()
        residual = train(
            samples,
            replace(config, supervise_points=0),
            out=ctx.stage_dir / "nrt-residual",
            resume=True,
            stale="restart",
        )
        residual_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = grid_brt(samples, shape=cfg.grid_shape)
    grid_s = time.perf_counter() - t0
    exact = flow_brt(samples)
    independent = None
    if "independent" in ctx.upstream["policy"].artifacts:
        independent = flow_brt(PolicySamples.load(ctx.artifact("policy", "independent")))
    model = ctx.artifact("controller", "model")
    ctrl = load(model)
    truth = verify(tube, str(model), conditions=conds, n=cfg.verify_n, seed=cfg.seed, workers=cfg.workers)
    truth.save(ctx.stage_dir / "truth")
    res = StageResult(artifacts={"tube": str((ctx.stage_dir / "nrt").relative_to(ctx.run_dir))})
    vision_section(tube, truth, str(model), ctrl, cfg, ctx, res)  # the report opens with these
    shipped = "NRT, residual only (shipped)" if config.supervise_points == 0 else "NRT, supervised (shipped)"
    scored = {"exact reference": rescore(exact, truth)}
    if independent is not None:
        scored["exact reference, independent sampling"] = rescore(independent, truth)
    scored["grid reference"] = rescore(ref, truth)
    if residual is not None:
        scored["NRT, residual only (DeepReach)"] = rescore(residual, truth)
    scored[shipped] = truth
    res.metrics.update(
        train_seconds=round(train_s, 1),
        grid_seconds=round(grid_s, 1),
        rollouts_per_second=round(truth.rollouts_per_second(), 2),
    )
    if residual is not None:
        res.metrics["residual_only_train_seconds"] = round(residual_s, 1)
    calibration = None
    if cfg.calibrate_n:
        calibration = _calibrated(tube, exact, str(model), conds, cfg, res.metrics)
        scored["NRT, calibrated"] = rescore(calibration[3], truth)
    res.tables.append(_truth_table(scored, truth, conds, res.metrics))
    res.tables.append(_comparison_table(tube, residual, ref, exact, independent, conds, res.metrics))
    if calibration is not None:
        res.tables.append(calibration[:3])
    _figures(tube, ref, ctrl, samples.domain, conds, cfg, ctx, res)
    if cfg.day is not None:
        continuum = None
        if cfg.day.design_n:
            t0 = time.perf_counter()
            continuum = continuum_tube(str(model), samples.domain.runway, cfg.day, config, ctx, cfg.workers)
            res.metrics["day_nrt_seconds"] = round(time.perf_counter() - t0, 1)
        day_section(tube, ctrl, cfg.day, ctx, res, continuum)
    return res


def _truth_table(
    scored: dict[str, Any], truth: Any, conds: list[str], metrics: dict[str, Any]
) -> tuple[str, list[str], list[list[Any]]]:
    """The headline: every tube against the same rollouts; the shipped NRT's figures also as metrics."""
    from tools.truth import HEADERS, title, truth_rows

    for c in conds:
        k = truth.checks[c]
        metrics[f"truth_iou[{c}]"] = round(k.iou, 3)
        metrics[f"truth_false_safe_upper95[{c}]"] = round(k.false_safe_upper, 4)
        metrics[f"truth_false_safe[{c}]"] = f"{k.false_safe}/{k.n_tube_safe}"
    return (title(truth), HEADERS, truth_rows(scored, conds))


def _comparison_table(
    tube: ReachableSet,
    residual: ReachableSet | None,
    ref: ReachableSet,
    exact: ReachableSet,
    independent: ReachableSet | None,
    conds: list[str],
    metrics: dict[str, Any],
) -> tuple[str, list[str], list[list[Any]]]:
    """Per condition: volumes, and IoU and false-safe against the references over the scored cells."""
    rows = []
    for c in conds:
        on_exact = tube.compare(exact, c)
        other = tube.compare(independent, c) if independent is not None else None
        grid_exact = ref.compare(exact, c)
        res_exact = residual.compare(exact, c) if residual is not None else None
        rows.append(
            [
                c,
                round(100 * tube.volume(c), 2),
                round(100 * tube.volume_safe_start(c), 2),
                round(100 * on_exact["volume_reference"], 2),
                round(on_exact["iou"], 3),
                round(100 * on_exact["false_safe"], 2),
                None if other is None else round(other["iou"], 3),
                None if res_exact is None else round(res_exact["iou"], 3),
                None if res_exact is None else round(100 * res_exact["false_safe"], 2),
                round(tube.compare(ref, c)["iou"], 3),
                round(grid_exact["iou"], 3),
            ]
        )
        metrics[f"iou_vs_exact[{c}]"] = round(on_exact["iou"], 3)
        if other is not None:
            metrics[f"iou_vs_independent_exact[{c}]"] = round(other["iou"], 3)
    return (
        "tube against the references over the scored cells (py in [100, 250] m; volumes in %; IoU and "
        "false-safe over the safe starts |px| < B). The exact reference simulates the sampled policy's "
        "closed loop from each cell, the same simulation the supervised NRT is trained towards (at other "
        "states); the independent one does so for a sampling on other nodes; the grid solves the HJB-VI "
        "on 121 x 9 x 121 nodes",
        [
            "condition",
            "NRT volume (scored box)",
            "NRT (safe starts)",
            "exact (safe starts)",
            "NRT IoU vs exact",
            "NRT false-safe vs exact %",
            "NRT IoU vs independent exact",
            "residual-only IoU vs exact",
            "residual-only false-safe vs exact %",
            "NRT IoU vs grid",
            "grid IoU vs exact",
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
    from airsim.loop import rollout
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
    model: str,
    conds: list[str],
    cfg: TubeStageConfig,
    metrics: dict[str, Any],
) -> tuple[str, list[str], list[list[Any]], ReachableSet]:
    """deepreach-verification: M tube-safe rollouts choose each level, N fresh ones (another seed) test
    {V > level}; both counts come from the config (one look). Returns the table and the calibrated tube."""
    from reachability.verify import calibrate_and_verify

    m = cfg.calibrate_n
    n = cfg.calibrate_verify_n or m
    cal = calibrate_and_verify(tube, model, conds, m, n, seed=cfg.seed + 1, workers=cfg.workers)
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
        f"calibrated tube (counts fixed in the config: M = {m}, N = {n}): {m} rollouts per condition from "
        f"the tube's safe set choose the level (the largest V of a failed start), {n} fresh ones verify "
        "{V > level}; one draw, reported as drawn",
        [
            "condition",
            f"false-safe of {m} tube-safe",
            "upper 95%",
            "level m",
            "calibrated tube (safe starts) %",
            "IoU vs exact",
            f"false-safe of {n} fresh",
            "upper 95%",
        ],
        rows,
        grown,
    )


STAGE = Stage(
    "tube",
    TubeStageConfig,
    ("policy", "controller"),
    run_tube,
    expected_s=103,
    headline=headlines.TUBE,
    tubes=(RecordedTube("tube", "tube", (214, 39, 40)),),
    benches=(
        Bench("tube", "the true-state P-controller's NRT against the grid reference, KMWH, two conditions"),
        Bench("tube_vision", "the vision controller's tubes against 1,000 rollouts a condition, KMWH x six"),
        Bench(
            "tube_vision_calibrated", "tube_vision's densest NRT calibrated by 300 rollouts, checked by 600"
        ),
        Bench("tube_day", "one NRT over a continuum of conditions, checked at held-out ones"),
        Bench(
            "tube_day_ceiling",
            "the exact reference sampled at and around tube_day's held-out conditions: its ceiling, how near a sample must be",
        ),
        Bench(
            "tube_day_presets",
            "the day's NRT against the presets' at the same number of policy samples: IoU and training time",
        ),
        Bench(
            "nrt_presets",
            "NRT widths, points and steps by IoU against 300 rollouts a condition per CPU-minute",
        ),
    ),
)
