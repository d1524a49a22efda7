"""Stage `retrain`: incremental retraining on failures mined from the tube, and the retrained controller's tube.

The retrained controller is sampled on the policy stage's own renders (no new rendering),
its NRT trained like the original's and verified by rollouts. Retraining moves between runs by
more than its effect, so it is repeated over ``seeds`` (the mined sample, the fine-tuning's
shuffle, the NRT); the original controller's NRT is trained again with each seed, so every
seed's tube change is against the same seed's baseline (the baselines scored on the tube
stage's own rollouts of the original, no new rollouts). Each network's prediction error is
measured on the same frames, those along the true-state controller's paths from shared starts
(``safety.retrain_eval``), and the controllers' closed-loop failures from shared starts are
counted apart. The first seed's controller, tube and figures are the stage's artifacts.
"""

from __future__ import annotations

from dataclasses import dataclass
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
    from safety.retrain_eval import FrameErrors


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
    trajectories: int = Field(
        40, ge=1, description="shared starts per runway of every controller's closed loop (failures)"
    )
    error_trajectories: int = Field(
        125,
        ge=1,
        description="true-state trajectories per runway whose frames every network's prediction error is "
        "measured on (paper: 125)",
    )
    seed: int = Field(0, description="the first seed: its controller and tube are the stage's artifacts")
    repeats: int = Field(3, ge=1, description="retrainings with seeds seed, seed + 1, ... (means and spread)")
    rounds: int = Field(
        1,
        ge=1,
        le=3,
        description="iterations per seed: round k mines the tube of round k-1's controller (paper: 1)",
    )
    workers: int = Field(2, ge=0)


def run_retrain(cfg: RetrainStageConfig, ctx: Context) -> StageResult:
    """Mine failures from the tube, retrain (over ``repeats`` seeds), and compare tubes, errors and failures."""
    from airsim.taxinet import load
    from reachability import PolicySamples, Tube, verify
    from safety.retrain_eval import closed_loop_comparison, common_frame_errors

    old_path = ctx.artifact("controller", "model")
    old_tube = Tube.load(ctx.artifact("tube", "tube"))
    samples = PolicySamples.load(ctx.artifact("policy", "samples"))
    runs = [
        r for i in range(cfg.repeats) for r in _one_seed(cfg, ctx, cfg.seed + i, old_path, samples, old_tube)
    ]
    baselines, base_s = _baseline_tubes(cfg, ctx, samples, old_tube)
    first = runs[0]  # the first seed's first round: the stage's controller, tube and figures
    new = load(first.model)
    conds = list(samples.condition_names)
    ver = verify(first.tube, new, conditions=conds, n=cfg.verify_n, seed=cfg.seed)
    res = StageResult(
        artifacts={
            "model": str(first.model.with_suffix("").relative_to(ctx.run_dir)),
            "tube": str((first.out / "nrt").relative_to(ctx.run_dir)),
        }
    )
    rows_info = first.card["retraining"]["rows"]
    res.metrics.update(
        retrain_seconds=round(first.seconds, 1),
        baseline_nrt_seconds=round(base_s, 1),
        mined=int(rows_info["mined"]),
        training_rows=int(rows_info["total"]),
        mined_share=round(float(rows_info["mined_share"]), 3),
        seeds=cfg.repeats,
        rounds=cfg.rounds,
    )
    base = baselines[cfg.seed]
    _tube_table(res, cfg.conditions, base, first.tube, samples, first.samples, ver)
    _tube_figures(res, ctx, conds, base, first.tube)
    runways = (samples.domain.runway, cfg.test_runway)
    models = [old_path, *(r.model for r in runs)]
    horizon = samples.domain.horizon_s
    flown = closed_loop_comparison(
        models, runways, cfg.conditions, cfg.trajectories, cfg.seed, horizon, cfg.workers
    )
    _failures_table(res, cfg, ctx, flown)
    frames = common_frame_errors(models, runways, cfg.conditions, cfg.error_trajectories, cfg.seed, horizon)
    _seeds_table(res, cfg, baselines, runs, conds, frames, flown)
    _baseline_truth(res, ctx, baselines, conds)
    return res


def _baseline_tubes(
    cfg: RetrainStageConfig, ctx: Context, samples: PolicySamples, old_tube: Tube
) -> tuple[dict[int, Tube], float]:
    """The original controller's NRT trained with each seed the retrained ones use (its samples, their NRT
    settings): seed -> tube, and the seconds it took. The tube stage's NRT serves where its config is the same."""
    import time
    from dataclasses import asdict

    from reachability import train
    from reachability.nrt_config import config_of

    out, t0 = {}, time.perf_counter()
    own = asdict(config_of(old_tube))
    for seed in range(cfg.seed, cfg.seed + cfg.repeats):
        tc = config_of(old_tube, seed=seed, hidden=cfg.hidden, iterations=cfg.iterations, lr=cfg.lr)
        if asdict(tc) == own:
            out[seed] = old_tube
        else:
            d = ctx.stage_dir / "baseline" / f"seed{seed}"
            out[seed] = train(samples, tc, out=d, resume=True, stale="restart")
    return out, time.perf_counter() - t0


def _baseline_truth(res: StageResult, ctx: Context, baselines: dict[int, Tube], conds: list[str]) -> None:
    """Each seed's baseline NRT scored on the tube stage's rollouts of the original controller (one truth set)."""
    from reachability.verify import Verification

    truth = ctx.artifact("tube", "tube").parent / "truth"
    if not (truth / "verification.json").exists():
        res.notes.append(
            f"No saved rollouts of the original controller at {truth}: the baselines are unchecked."
        )
        return
    rows = []
    for seed, tube in baselines.items():
        ver = Verification.load(truth, tube)
        for c in conds:
            if c in ver.checks:
                k = ver.checks[c]
                rows.append([seed, c, k.n, round(k.iou, 3), k.false_safe, round(k.false_safe_upper, 4)])
                res.metrics[f"baseline_false_safe[seed{seed}][{c}]"] = f"{k.false_safe}/{k.n_tube_safe}"
    res.tables.append(
        (
            "the original controller's NRT over the seeds, scored on the tube stage's rollouts of the original "
            "(the same rollouts for every seed)",
            ["NRT seed", "condition", "rollouts", "IoU with failed starts", "false-safe", "upper 95%"],
            rows,
        )
    )


@dataclass
class _Retrained:
    """One seed's round of retraining: the controller, its samples and NRT, where they are, what it took."""

    seed: int
    round: int
    model: Path
    card: dict[str, Any]
    samples: PolicySamples
    tube: Tube
    out: Path
    seconds: float


def _one_seed(
    cfg: RetrainStageConfig, ctx: Context, seed: int, old_path: Path, samples: PolicySamples, old_tube: Tube
) -> list[_Retrained]:
    """``cfg.rounds`` retrainings with ``seed`` (mined states, fine-tuning, NRT), each mining the previous round's
    tube; into the stage folder (the first seed's first round), ``seed<k>/`` and ``.../round<r>/``."""
    import time

    from safety.retrain import retrain

    parent, parent_tube, out_runs = old_path, ctx.artifact("tube", "tube"), []
    for k in range(1, cfg.rounds + 1):
        out = _round_dir(ctx.stage_dir, cfg, seed, k)
        t0 = time.perf_counter()
        new_path, card = retrain(
            parent,
            parent_tube,
            out / "model",
            conditions=cfg.conditions,
            n=cfg.n,
            share=cfg.share,
            seed=seed,
            workers=cfg.workers,
            epochs=cfg.epochs,
            fine_tune=not cfg.from_scratch,
            overwrite=True,
        )
        seconds = time.perf_counter() - t0
        new_samples, new_tube = _retrained_tube(cfg, ctx, new_path, samples, old_tube, seed, out)
        out_runs.append(_Retrained(seed, k, new_path, card, new_samples, new_tube, out, seconds))
        parent, parent_tube = new_path, out / "nrt"
    return out_runs


def _retrained_tube(
    cfg: RetrainStageConfig,
    ctx: Context,
    new_path: Path,
    samples: PolicySamples,
    old_tube: Tube,
    seed: int,
    out: Path,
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
    new_samples.save(out / "samples")
    tc = config_of(old_tube, seed=seed, hidden=cfg.hidden, iterations=cfg.iterations, lr=cfg.lr)
    new_tube = train(new_samples, tc, out=out / "nrt", resume=True, stale="restart")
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


def _failures_table(
    res: StageResult, cfg: RetrainStageConfig, ctx: Context, flown: dict[tuple[str, str], list[Any]]
) -> None:
    """Closed-loop failures of the original and the first seed's retrained controller from the same starts, with
    the paths on the last mined condition, into ``res`` (every seed's failures go to the table over seeds)."""
    rows = []
    for (rw, c), trajs in flown.items():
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


def seed_models(stage_dir: Path, cfg: RetrainStageConfig) -> list[tuple[int, int, Path]]:
    """(seed, round, controller path) of every retraining the stage wrote into ``stage_dir`` (``_one_seed``'s layout)."""
    return [
        (seed, k, _round_dir(stage_dir, cfg, seed, k) / "model.pt")
        for seed in range(cfg.seed, cfg.seed + cfg.repeats)
        for k in range(1, cfg.rounds + 1)
    ]


def _round_dir(stage_dir: Path, cfg: RetrainStageConfig, seed: int, k: int) -> Path:
    """Where round ``k`` of ``seed`` lives: the stage folder (the first seed's first round), ``seed<s>/``, ``.../round<k>/``."""
    base = stage_dir if seed == cfg.seed else stage_dir / f"seed{seed}"
    return base if k == 1 else base / f"round{k}"


def _spread(values: list[float]) -> str:
    """``mean ± std (min to max)`` of per-seed values, or the one value."""
    v = np.asarray(values, np.float64)
    if len(v) == 1:
        return f"{v[0]:+.1f}"
    return f"{v.mean():+.1f} ± {v.std(ddof=1):.1f} ({v.min():+.1f} to {v.max():+.1f})"


def _seeds_table(
    res: StageResult,
    cfg: RetrainStageConfig,
    baselines: dict[int, Tube],
    runs: list[_Retrained],
    conds: list[str],
    frames: dict[tuple[str, str], FrameErrors],
    flown: dict[tuple[str, str], list[Any]],
) -> None:
    """Over the seeds, per round: the tube's change against the same seed's baseline NRT, on mined and unmined
    conditions (forgetting); each network's prediction error on the same frames against the original's; and the
    closed-loop failures. ``frames`` and ``flown`` list the original first, then the controllers of ``runs``."""
    rows: list[list[Any]] = []
    for k in sorted({r.round for r in runs}):
        mine = [i for i, r in enumerate(runs) if r.round == k]
        tag = "" if k == 1 else f"_round{k}"
        label = f"round {k}: " if len({r.round for r in runs}) > 1 else ""
        for c in conds:
            vbs = [baselines[runs[i].seed].volume_safe_start(c) for i in mine]
            changes = [
                100 * (runs[i].tube.volume_safe_start(c) - vb) / vb if vb > 0 else float("nan")
                for i, vb in zip(mine, vbs, strict=True)
            ]
            rows.append(
                [
                    f"{label}tube volume (safe starts), against the same seed's NRT of the original",
                    c,
                    "mined" if c in cfg.conditions else "unmined",
                    _mean_std(100 * np.asarray(vbs)),
                    _spread(changes),
                ]
            )
            res.metrics[f"tube_change_pct_mean{tag}[{c}]"] = round(float(np.mean(changes)), 1)
            res.metrics[f"tube_change_pct_std{tag}[{c}]"] = (
                round(float(np.std(changes, ddof=1)), 1) if len(changes) > 1 else 0.0
            )
            if k == 1:
                res.metrics[f"baseline_tube_safe_start_pct_mean[{c}]"] = round(100 * float(np.mean(vbs)), 2)
        for (rw, c), fe in frames.items():
            e0 = fe.cte_m[0]
            changes = [100 * (fe.cte_m[1 + i] - e0) / e0 if e0 > 0 else float("nan") for i in mine]
            where = "test runway" if rw == cfg.test_runway else "training runway"
            rows.append(
                [
                    f"{label}|CTE error| [m] on the frames of {fe.trajectories} true-state trajectories "
                    f"({fe.frames} frames)",
                    f"{rw} {c}",
                    where,
                    round(e0, 3),
                    _spread(changes),
                ]
            )
            res.metrics[f"prediction_error_cte_m[original]{tag}[{rw}][{c}]"] = round(e0, 3)
            res.metrics[f"prediction_error_change_pct_mean{tag}[{rw}][{c}]"] = round(
                float(np.mean(changes)), 1
            )
            res.metrics[f"prediction_error_change_pct_std{tag}[{rw}][{c}]"] = (
                round(float(np.std(changes, ddof=1)), 1) if len(changes) > 1 else 0.0
            )
        for (rw, c), trajs in flown.items():
            f0 = int(trajs[0].failed.sum())
            fails = [int(trajs[1 + i].failed.sum()) for i in mine]
            rows.append(
                [
                    f"{label}closed-loop failures of {len(trajs[0].failed)} shared starts",
                    f"{rw} {c}",
                    "test runway" if rw == cfg.test_runway else "training runway",
                    f0,
                    ", ".join(map(str, fails)),
                ]
            )
            res.metrics[f"failures[original]{tag}[{rw}][{c}]"] = f0
            res.metrics[f"failures_retrained_mean{tag}[{rw}][{c}]"] = round(float(np.mean(fails)), 1)
    seeds = sorted({r.seed for r in runs})
    res.tables.append(
        (
            f"retraining over {len(seeds)} seeds ({', '.join(map(str, seeds))}: mined sample, fine-tuning's "
            "shuffle, NRT; the original's NRT retrained with each seed): change in % against the original, mean ± "
            "sample std (min to max); prediction error on the same frames for every network; unmined conditions "
            "and the test runway show forgetting (paper, one run: tube -20%, KATL prediction error -10% over 125 "
            "trajectories)",
            ["measure", "where", "", "original", "change % over seeds (failures: per seed)"],
            rows,
        )
    )


def _mean_std(v: np.ndarray) -> str:
    """``mean ± std`` of per-seed values, or the one value."""
    return f"{v[0]:.2f}" if len(v) == 1 else f"{v.mean():.2f} ± {v.std(ddof=1):.2f}"


def _rel(path: Path, ctx: Context) -> str:
    return str(Path(path).relative_to(ctx.run_dir))


STAGE = Stage("retrain", RetrainStageConfig, ("policy", "tube", "controller"), run_retrain)
