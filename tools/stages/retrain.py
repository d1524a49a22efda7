"""Stage `retrain`: incremental retraining on failures mined from the tube, and the retrained controller's tube.

The retrained controller is sampled on the policy stage's own renders (no new rendering),
its NRT trained like the original's and verified by rollouts; then both controllers fly
from the same starts on the training runway and on a test runway. Retraining moves between
runs by more than its effect, so it is repeated over ``seeds`` (the mined states, the
fine-tuning's shuffles, the new NRT): the first seed's controller, tube and figures are the
stage's artifacts; every seed's tube change and trajectory error go into a table of means
with their spread.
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
    seed: int = Field(0, description="the first seed: its controller and tube are the stage's artifacts")
    repeats: int = Field(3, ge=1, description="retrainings with seeds seed, seed + 1, ... (means and spread)")
    rounds: int = Field(
        1,
        ge=1,
        le=3,
        description="iterations per seed: round k mines the tube of round k-1's controller (paper: 1)",
    )
    workers: int = Field(2, ge=0)


def _error(traj: Any) -> tuple[float, float]:
    """Mean |CTE error| [m] and |HE error| [deg] over every step the controller saw a frame."""
    est, x = traj.estimates[:, :-1], traj.states[:, :-1]
    ok = np.isfinite(est).all(axis=-1)
    return float(np.abs(est[..., 0] - x[..., 0])[ok].mean()), float(
        np.abs(est[..., 1] - x[..., 2])[ok].mean()
    )


def run_retrain(cfg: RetrainStageConfig, ctx: Context) -> StageResult:
    """Mine failures from the tube, retrain (over ``repeats`` seeds), and compare tubes, trajectories and errors."""
    from airsim.taxinet import load
    from reachability import PolicySamples, Tube, verify

    old_path = ctx.artifact("controller", "model")
    old_tube = Tube.load(ctx.artifact("tube", "tube"))
    samples = PolicySamples.load(ctx.artifact("policy", "samples"))
    runs = [
        r for i in range(cfg.repeats) for r in _one_seed(cfg, ctx, cfg.seed + i, old_path, samples, old_tube)
    ]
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
        mined=int(rows_info["mined"]),
        training_rows=int(rows_info["total"]),
        mined_share=round(float(rows_info["mined_share"]), 3),
        seeds=cfg.repeats,
        rounds=cfg.rounds,
    )
    _tube_table(res, cfg.conditions, old_tube, first.tube, samples, first.samples, ver)
    _tube_figures(res, ctx, conds, old_tube, first.tube)
    errors = _trajectory_table(res, cfg, ctx, samples, old_path, [r.model for r in runs])
    _seeds_table(res, cfg, old_tube, runs, conds, errors)
    return res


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


def trajectory_starts(runway: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` shared starts (n, 3) uniform over the initially safe box of ``runway``: |px| < B, py 100-250 m, theta +-30."""
    from airsim.runway_specs import runway as runway_spec

    B = runway_spec(runway).half_width_m
    return rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], size=(n, 3))


def trajectory_errors(
    model: str | Path, runway: str, condition: str, starts: np.ndarray, horizon: float, workers: int = 0
) -> tuple[Any, float]:
    """The saved controller's closed loop from ``starts`` (n, 3) and its mean |CTE error| [m] along the paths.

    More starts than one chunk go to ``workers`` processes (``airsim.rollout_jobs.run_many``: the same
    paths for any number of workers); fewer fly in this process, sparing the workers' start-up.
    """
    from airsim import rollout
    from airsim.rollout_jobs import CHUNK, run_many
    from airsim.taxinet import load

    if workers and len(starts) > CHUNK:
        traj = run_many(str(model), runway, condition, starts, horizon=horizon, workers=workers)
    else:
        traj = rollout.run(load(model), runway, condition, starts, horizon=horizon)
    return traj, _error(traj)[0]


def trajectory_comparison(
    models: list[Path],
    runways: tuple[str, ...],
    conditions: tuple[str, ...],
    n: int,
    seed: int,
    horizon: float,
    workers: int = 0,
) -> dict[tuple[str, str], list[tuple[Any, float]]]:
    """Every model from the same ``n`` starts per runway (drawn with ``seed + 7``), per condition:
    (runway, condition) -> [(trajectories, mean |CTE error| [m]) per model, in ``models`` order]."""
    rng = np.random.default_rng(seed + 7)
    out: dict[tuple[str, str], list[tuple[Any, float]]] = {}
    for rw in runways:
        starts = trajectory_starts(rw, n, rng)
        for c in conditions:
            out[(rw, c)] = [trajectory_errors(m, rw, c, starts, horizon, workers) for m in models]
    return out


def _trajectory_table(
    res: StageResult,
    cfg: RetrainStageConfig,
    ctx: Context,
    samples: PolicySamples,
    old: Path,
    news: list[Path],
) -> dict[tuple[str, str], tuple[float, list[float]]]:
    """Original and retrained controllers from the same starts on the training and the test runway.

    The table shows the first seed's controller (failures, mean |CTE error|, paths); returns, per
    (runway, condition), the original's error [m] and every seed's, for the table over seeds.
    """
    flown = trajectory_comparison(
        [old, *news],
        (samples.domain.runway, cfg.test_runway),
        cfg.conditions,
        cfg.trajectories,
        cfg.seed,
        samples.domain.horizon_s,
        cfg.workers,
    )
    traj_rows = []
    errors: dict[tuple[str, str], tuple[float, list[float]]] = {}
    for (rw, c), runs in flown.items():
        (t0, e0), (t1, e1) = runs[0], runs[1]
        change = 100 * (e1 - e0) / e0 if e0 > 0 else float("nan")
        failed = [int(t0.failed.sum()), round(e0, 2), int(t1.failed.sum()), round(e1, 2)]
        traj_rows.append([rw, c, cfg.trajectories, *failed, round(change, 1)])
        res.metrics[f"trajectory_cte_error_change_pct[{rw}][{c}]"] = round(change, 1)
        errors[(rw, c)] = (e0, [e for _, e in runs[1:]])
        if c == cfg.conditions[-1]:
            for name, traj in (("original", t0), ("retrained", t1)):
                fig = top_view_png(traj, ctx.stage_dir / f"paths_{rw}_{name}.png")
                res.figures.append(
                    (f"{rw} {c}: the {name} controller from shared starts (Fig. 11)", _rel(fig, ctx))
                )
    res.tables.append(
        (
            "closed loop from the same starts, original against retrained (the first seed): failures and mean "
            "|CTE error| along the trajectories (paper: -10% prediction error on a test runway)",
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
    return errors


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
    old_tube: Tube,
    runs: list[_Retrained],
    conds: list[str],
    errors: dict[tuple[str, str], tuple[float, list[float]]],
) -> None:
    """Over the seeds, per round: the tube's change on mined and unmined conditions (forgetting) and the |CTE
    error| change, against the original controller. ``errors`` lists the retrained controllers in ``runs`` order."""
    rows: list[list[Any]] = []
    for k in sorted({r.round for r in runs}):
        mine = [i for i, r in enumerate(runs) if r.round == k]
        tag = "" if k == 1 else f"_round{k}"
        label = f"round {k}: " if len({r.round for r in runs}) > 1 else ""
        for c in conds:
            vb = old_tube.volume_safe_start(c)
            changes = [
                100 * (runs[i].tube.volume_safe_start(c) - vb) / vb if vb > 0 else float("nan") for i in mine
            ]
            rows.append(
                [
                    f"{label}tube volume (safe starts)",
                    c,
                    "mined" if c in cfg.conditions else "unmined",
                    round(100 * vb, 2),
                    _spread(changes),
                ]
            )
            res.metrics[f"tube_change_pct_mean{tag}[{c}]"] = round(float(np.mean(changes)), 1)
            res.metrics[f"tube_change_pct_std{tag}[{c}]"] = (
                round(float(np.std(changes, ddof=1)), 1) if len(changes) > 1 else 0.0
            )
        for (rw, c), (e0, es) in errors.items():
            changes = [100 * (es[i] - e0) / e0 if e0 > 0 else float("nan") for i in mine]
            where = "test runway" if rw == cfg.test_runway else "training runway"
            rows.append(
                [
                    f"{label}|CTE error| along {cfg.trajectories} trajectories",
                    f"{rw} {c}",
                    where,
                    round(e0, 2),
                    _spread(changes),
                ]
            )
            res.metrics[f"cte_error_change_pct_mean{tag}[{rw}][{c}]"] = round(float(np.mean(changes)), 1)
    seeds = sorted({r.seed for r in runs})
    res.tables.append(
        (
            f"retraining over {len(seeds)} seeds ({', '.join(map(str, seeds))}: mined states, fine-tuning, NRT): "
            "change in % against the original, mean ± sample std (min to max); unmined conditions and the test "
            "runway show forgetting (paper, one run: tube -20%, KATL prediction error -10% over 125 trajectories)",
            ["measure", "where", "", "original", "change % over seeds"],
            rows,
        )
    )


def _rel(path: Path, ctx: Context) -> str:
    return str(Path(path).relative_to(ctx.run_dir))


STAGE = Stage("retrain", RetrainStageConfig, ("policy", "tube", "controller"), run_retrain)
