"""Stage `retrain`: incremental retraining on failures mined from the tube, judged on calibrated tubes.

Config -> call -> report: ``safety.retraining.run_retraining`` retrains over ``repeats`` seeds
(the mined sample, the fine-tuning's shuffle, the NRT), trains the original's NRT with every
seed, calibrates every tube as the tube stage does (``calibrate_n`` tube-safe rollouts per
condition choose its level, ``verify_n`` fresh ones verify it), measures each network's error on
common frames and counts each controller's failures from shared starts. The headline compares the
calibrated tubes, each seed against its own baseline, with the raw (level 0) figures beside. The
first seed's controller, tube and figures are the stage's artifacts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reachability.domain import SLICE_PY_M
from safety.retraining import RetrainingConfig, RetrainingInputs, RetrainingResult, spread
from tools import headlines
from tools.figures.trajectories import top_view_png
from tools.report import StageResult
from tools.stages.base import Bench, Context, RecordedTube, Stage

RetrainStageConfig = RetrainingConfig  # the study file's [retrain] table is the workflow's config


def run_retrain(cfg: RetrainingConfig, ctx: Context) -> StageResult:
    """Mine failures from the tube, retrain (over ``repeats`` seeds), and compare calibrated tubes, errors and failures."""
    from safety.retraining import run_retraining

    samples_dir = ctx.artifact("policy", "samples")
    kept = samples_dir.parent / "images"  # the policy stage's renders, where it kept every one
    inputs = RetrainingInputs(
        controller=ctx.artifact("controller", "model"),
        tube=ctx.artifact("tube", "tube"),
        samples=samples_dir,
        images=kept if kept.is_dir() else None,
    )
    result = run_retraining(cfg, inputs, ctx.stage_dir)
    first = result.runs[0]  # the first seed's first round: the stage's controller, tube and figures
    res = StageResult(
        artifacts={
            "model": str(first.model.with_suffix("").relative_to(ctx.run_dir)),
            "tube": str((first.out / "nrt").relative_to(ctx.run_dir)),
        }
    )
    rows_info = first.card["retraining"]["rows"]
    res.metrics.update(
        retrain_seconds=round(first.seconds, 1),
        nrt_seconds=round(result.seconds["nrts"], 1),
        rollout_seconds=round(result.seconds["rollouts"], 1),
        mined=int(rows_info["mined"]),
        training_rows=int(rows_info["total"]),
        mined_share=round(float(rows_info["mined_share"]), 3),
        seeds=cfg.repeats,
        rounds=cfg.rounds,
        calibrate_n=cfg.calibrate_n,
        verify_n=cfg.verify_n,
    )
    _tube_table(res, result)
    _tube_figures(res, ctx, result)
    _failures_table(res, ctx, result)
    _seeds_table(res, result)
    _baseline_truth(res, ctx, result)
    return res


def _cal_cells(cal: Any, c: str) -> list[Any]:
    """Level, false-safe of the M choosing rollouts, of the N fresh ones, and the fresh ones' upper 95%."""
    k, h = cal.chosen_by.checks[c], cal.verified_by.checks[c]
    return [
        round(cal.levels[c], 3),
        f"{k.false_safe}/{k.n}",
        f"{h.false_safe}/{h.n}",
        round(h.false_safe_upper, 4),
    ]


def _cte_rmse(samples: Any, condition: str) -> float:
    """RMSE [m] of a network's CTE estimates over the policy grid of ``condition``."""
    sel = samples.condition_index == samples.condition_names.index(condition)
    return float(np.sqrt(((samples.estimates[sel][:, 0] - samples.states[sel][:, 0]) ** 2).mean()))


def _tube_table(res: StageResult, result: RetrainingResult) -> None:
    """The first seed, per condition: its baseline and retrained tube, calibrated (raw beside), their checks."""
    cfg, first = result.config, result.runs[0]
    base_cal, new_cal = result.baseline_calibrated[first.seed], result.calibrated[0]
    x = first.tube.cell_centres(safe_start=True)  # the safe starts both tubes are scored on
    rows = []
    for c in result.conditions:
        vb, va = result.volume(base_cal.tube, c), result.volume(new_cal.tube, c)
        rb, ra = result.volume(result.baselines[first.seed], c), result.volume(first.tube, c)
        worse = float((new_cal.tube.contains(x, c) & ~base_cal.tube.contains(x, c)).mean())
        e_old, e_new = (_cte_rmse(s, c) for s in (result.samples, first.samples))
        rows.append(
            [
                c,
                c in cfg.conditions,
                round(100 * vb, 2),
                round(100 * va, 2),
                round(100 * rb, 2),
                round(100 * ra, 2),
                round(100 * worse, 2),
                round(e_old, 2),
                round(e_new, 2),
                *_cal_cells(base_cal, c),
                *_cal_cells(new_cal, c),
            ]
        )
        res.metrics[f"tube_safe_start_pct_before[{c}]"] = round(100 * vb, 2)
        res.metrics[f"tube_safe_start_pct_after[{c}]"] = round(100 * va, 2)
        res.metrics[f"tube_raw_safe_start_pct_before[{c}]"] = round(100 * rb, 2)
        res.metrics[f"tube_raw_safe_start_pct_after[{c}]"] = round(100 * ra, 2)
        res.metrics[f"calibrated_false_safe[{c}]"] = rows[-1][-2]
        res.metrics[f"calibrated_false_safe_upper95[{c}]"] = rows[-1][-1]
    m, n = cfg.calibrate_n, cfg.verify_n
    res.tables.append(
        (
            f"the first seed's tube before (the original's NRT) and after retraining, % of safe starts |px| < B: "
            f"calibrated (M = {m} tube-safe rollouts per condition choose each level, N = {n} fresh ones from "
            "{V > level} verify it; counts fixed in the study file) and raw (the NRT at level 0); 'newly unsafe' = "
            "safe before, in the retrained tube (both calibrated); CTE RMSE over the policy grid",
            [
                "condition",
                "mined",
                "before",
                "after",
                "before (raw)",
                "after (raw)",
                "newly unsafe %",
                "CTE RMSE before [m]",
                "CTE RMSE after [m]",
                "level before [m]",
                f"false-safe of {m}",
                f"of {n} fresh",
                "upper 95%",
                "level after [m]",
                f"false-safe of {m} ",
                f"of {n} fresh ",
                "upper 95% ",
            ],
            rows,
        )
    )


def _tube_figures(res: StageResult, ctx: Context, result: RetrainingResult) -> None:
    """The first seed's calibrated tube over its calibrated baseline, and both as slices, into ``res``."""
    from tools.figures import overlays_png, slices_png

    old, new = result.tubes(0, calibrated=True)
    conds = result.conditions
    fig = overlays_png(
        {c: [("original", old, c), ("retrained", new, c)] for c in conds}, ctx.stage_dir / "overlay.png"
    )
    res.figures.append(
        (
            f"the retrained tube over the original, both calibrated, at py = {SLICE_PY_M:g} m (Fig. 11a, d)",
            _rel(fig, ctx),
        )
    )
    fig = slices_png({"original": old, "retrained": new}, conds, ctx.stage_dir / "slices.png")
    res.figures.append(
        (
            f"calibrated slices at py = {SLICE_PY_M:g} m before (above) and after (below) retraining",
            _rel(fig, ctx),
        )
    )


def _failures_table(res: StageResult, ctx: Context, result: RetrainingResult) -> None:
    """Closed-loop failures of the original and the first seed's controller from the same starts, with the
    paths on the last mined condition, into ``res`` (every seed's failures go to the table over seeds)."""
    cfg, rows = result.config, []
    for (rw, c), trajs in result.flown.items():
        t0, t1 = trajs[0], trajs[1]
        rows.append([rw, c, cfg.trajectories, int(t0.failed.sum()), int(t1.failed.sum())])
        if c == cfg.conditions[-1]:
            for name, traj in (("original", t0), ("retrained", t1)):
                fig = top_view_png(traj, ctx.stage_dir / f"paths_{rw}_{name}.png")
                res.figures.append(
                    (f"{rw} {c}: the {name} controller from shared starts (Fig. 11)", _rel(fig, ctx))
                )
    res.tables.append(
        (
            "closed loop from the same starts, original against retrained (the first seed): failures",
            ["runway", "condition", "starts", "failed (original)", "failed (retrained)"],
            rows,
        )
    )


def _fmt_spread(values: list[float]) -> str:
    """``mean ± std (min to max)`` of per-seed values, or the one value."""
    if len(values) == 1:
        return f"{values[0]:+.1f}"
    mean, std = spread(values)
    return f"{mean:+.1f} ± {std:.1f} ({min(values):+.1f} to {max(values):+.1f})"


def _mean_std(v: list[float]) -> str:
    """``mean ± std`` of per-seed values [%], or the one value."""
    return f"{v[0]:.2f}" if len(v) == 1 else "{:.2f} ± {:.2f}".format(*spread(v))


def _tube_rows(res: StageResult, result: RetrainingResult, k: int, label: str, tag: str) -> list[list[Any]]:
    """Round ``k``'s tube change per condition, calibrated (metrics ``tube_change_pct_*``) and raw (``_raw``)."""
    rows = []
    for c in result.conditions:
        kind = "mined" if c in result.config.conditions else "unmined"
        for calibrated, name in ((True, ""), (False, "_raw")):
            before, _ = result.tube_volumes(c, k, calibrated)
            changes = result.tube_changes(c, k, calibrated)
            what = "calibrated tubes" if calibrated else "raw NRTs (level 0)"
            rows.append(
                [
                    f"{label}tube volume (safe starts), {what}, against the same seed's original",
                    c,
                    kind,
                    _mean_std([100 * b for b in before]),
                    _fmt_spread(changes),
                ]
            )
            mean, std = spread(changes)
            res.metrics[f"tube_change{name}_pct_mean{tag}[{c}]"] = round(mean, 1)
            res.metrics[f"tube_change{name}_pct_std{tag}[{c}]"] = round(std, 1)
            if k == 1:
                res.metrics[f"baseline_tube{name}_safe_start_pct_mean[{c}]"] = round(
                    100 * float(np.mean(before)), 2
                )
    return rows


def _seeds_table(res: StageResult, result: RetrainingResult) -> None:
    """Over the seeds, per round: the tube's change (calibrated, raw beside) against the same seed's baseline,
    each network's prediction error on the same frames against the original's, and the closed-loop failures."""
    cfg, rows = result.config, []
    many = len(result.rounds()) > 1
    for k in result.rounds():
        tag, label = ("" if k == 1 else f"_round{k}"), (f"round {k}: " if many else "")
        rows += _tube_rows(res, result, k, label, tag)
        for (rw, c), fe in result.frames.items():
            changes = result.error_changes((rw, c), k)
            where = "test runway" if rw == cfg.test_runway else "training runway"
            rows.append(
                [
                    f"{label}|CTE error| [m] on the frames of {fe.trajectories} true-state trajectories ({fe.frames} frames)",
                    f"{rw} {c}",
                    where,
                    round(fe.cte_m[0], 3),
                    _fmt_spread(changes),
                ]
            )
            mean, std = spread(changes)
            res.metrics[f"prediction_error_cte_m[original]{tag}[{rw}][{c}]"] = round(fe.cte_m[0], 3)
            res.metrics[f"prediction_error_change_pct_mean{tag}[{rw}][{c}]"] = round(mean, 1)
            res.metrics[f"prediction_error_change_pct_std{tag}[{rw}][{c}]"] = round(std, 1)
        for (rw, c), trajs in result.flown.items():
            f0, fails = result.failures((rw, c), k)
            where = "test runway" if rw == cfg.test_runway else "training runway"
            rows.append(
                [
                    f"{label}closed-loop failures of {len(trajs[0].failed)} shared starts",
                    f"{rw} {c}",
                    where,
                    f0,
                    ", ".join(map(str, fails)),
                ]
            )
            res.metrics[f"failures[original]{tag}[{rw}][{c}]"] = f0
            res.metrics[f"failures_retrained_mean{tag}[{rw}][{c}]"] = round(float(np.mean(fails)), 1)
    seeds = cfg.seeds()
    res.tables.append(
        (
            f"retraining over {len(seeds)} seeds ({', '.join(map(str, seeds))}: mined sample, fine-tuning's "
            "shuffle, NRT; the original's NRT retrained with each seed): change in % against the original, mean ± "
            f"sample std (min to max); tubes calibrated (M = {cfg.calibrate_n}, N = {cfg.verify_n} per condition) "
            "with the raw NRTs beside; prediction error on the same frames for every network; unmined conditions "
            "and the test runway show forgetting (paper, one run: tube -20%, KATL prediction error -10% over 125 "
            "trajectories)",
            ["measure", "where", "", "original", "change % over seeds (failures: per seed)"],
            rows,
        )
    )


def _baseline_truth(res: StageResult, ctx: Context, result: RetrainingResult) -> None:
    """Each seed's baseline NRT, raw and calibrated, scored on the tube stage's rollouts of the original."""
    from reachability.verify import Verification, rescore

    truth = ctx.artifact("tube", "tube").parent / "truth"
    if not (truth / "verification.json").exists():
        res.notes.append(
            f"No saved rollouts of the original controller at {truth}: the baselines are unchecked."
        )
        return
    rows = []
    for seed, tube in result.baselines.items():
        raw = Verification.load(truth, tube)
        cal = rescore(result.baseline_calibrated[seed].tube, raw)
        for c in result.conditions:
            if c in raw.checks:
                k, h = raw.checks[c], cal.checks[c]
                rows.append(
                    [
                        seed,
                        c,
                        k.n,
                        round(k.iou, 3),
                        k.false_safe,
                        round(k.false_safe_upper, 4),
                        round(h.iou, 3),
                        h.false_safe,
                        round(h.false_safe_upper, 4),
                    ]
                )
                res.metrics[f"baseline_false_safe[seed{seed}][{c}]"] = f"{h.false_safe}/{h.n_tube_safe}"
    res.tables.append(
        (
            "the original controller's NRT over the seeds, raw and calibrated, scored on the tube stage's rollouts "
            "of the original (uniform safe starts, the same rollouts for every seed)",
            [
                "NRT seed",
                "condition",
                "rollouts",
                "IoU (raw)",
                "false-safe (raw)",
                "upper 95% (raw)",
                "IoU (calibrated)",
                "false-safe (calibrated)",
                "upper 95% (calibrated)",
            ],
            rows,
        )
    )


def _rel(path: Path, ctx: Context) -> str:
    return str(Path(path).relative_to(ctx.run_dir))


STAGE = Stage(
    "retrain",
    RetrainingConfig,
    ("policy", "tube", "controller"),
    run_retrain,
    expected_s=192,
    headline=headlines.RETRAIN,
    tubes=(RecordedTube("tube", "retrained_tube", (31, 119, 180)),),
    benches=(
        Bench(
            "retrain",
            "every network's prediction error and failures on 125 shared paths a runway",
            study="bench-retrain",
            quick={"retrain": {"trajectories": 20, "error_trajectories": 20, "expected_s": 300}},
        ),
    ),
)
