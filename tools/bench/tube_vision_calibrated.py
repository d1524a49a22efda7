"""Calibrated tubes of the vision controller: the level per condition from rollouts, verified on fresh ones.

deepreach-verification's step on ``tube_vision``'s densest NRT (KMWH, six conditions,
31 x 21 x 31 policy samples, the CPU default training; reused from
``runs/bench/tube_vision/nrt-31x21x31`` when ``tube_vision`` left it there with the same
config and controller weights, else trained; its policy samples too, when they are of the same
weights: every cache is keyed on the weights' SHA-256, not on the controller's path): 300 rollouts per condition from the tube's safe set (seed 1) choose
each condition's level (``calibrated_levels``), and ``N_FRESH`` (600) fresh ones (seed 2) from
the calibrated tube's safe set ``{V > level}`` give its false-safe rate with a one-sided 95%
Clopper-Pearson bound (600 without a failure: 0.50%; two: 1.05%; five: 1.75%). A fresh draw
can fail above the level (by exchangeability, about one in n + 1 of the failures do), so
the bound wants more fresh rollouts than calibration ones. Both counts are constants of this
file, fixed before it runs (one look); the table is the verification of that one draw. Where
``tube_vision`` left its truth rollouts (1,000 uniform safe starts per condition), the
calibrated tube is also scored on them: IoU with the failed starts and false-safe rate.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from airsim.infra.outputs import CARD
from tools.bench.tube_vision import CONDITIONS, GRIDS, N_TRUTH, NRT_DIR, RUNWAY, grid_name

N_CAL, N_FRESH = 300, 600


def _columns(n_cal: int, n_fresh: int) -> list[str]:
    """The table's columns, which name the calibration and fresh rollout counts."""
    return [
        "condition",
        f"raw tube: false-safe of {n_cal} tube-safe starts",
        "95% upper",
        "level m",
        "raw tube %",
        "calibrated tube % of safe starts",
        "IoU vs exact",
        f"false-safe of {n_fresh} fresh starts in {{V > level}}",
        "rate",
        "95% upper",
        f"IoU with failed, {N_TRUTH} uniform safe starts",
        "false-safe on them",
    ]


def _samples(model: Path, grid: tuple[int, int, int], work: Path) -> Any:
    """The policy samples of ``grid``: ``tube_vision``'s where they are of these weights, else sampled now."""
    from reachability import PolicySamples
    from reachability.vision_samples import sample_policy
    from tools.bench.common import made_from, stamp_weights

    folder = work / grid_name(grid)
    if (folder / "samples").is_dir() and made_from(folder, model):
        return PolicySamples.load(folder / "samples")  # tube_vision's, of these weights
    samples = sample_policy(
        str(model), RUNWAY, list(CONDITIONS), folder, grid=grid, workers=2, progress=False
    )
    stamp_weights(folder, model)
    return samples


def _nrt(samples: Any, cfg: Any, model: Path, work: Path, quick: bool) -> tuple[Any, bool]:
    """``tube_vision``'s densest NRT where it is of these weights and config, else trained (and, unless
    ``quick``, saved for the next run); (the NRT, whether it was reused)."""
    from reachability import Tube, train
    from tools.bench.common import made_from, stamp_weights

    saved = work / NRT_DIR
    ours = (saved / CARD).exists() and made_from(saved, model) and not quick
    nrt = Tube.load(saved) if ours else None
    reused = nrt is not None and nrt.card["training"]["config"] == asdict(cfg)
    if nrt is None or not reused:
        nrt = train(samples, cfg, progress=False)
        if not quick:
            nrt.save(saved)  # the next run reuses it
            stamp_weights(saved, model)
    return nrt, reused


def _truth(tube: Any, model: Path, work: Path, quick: bool) -> Any:
    """``tube_vision``'s truth rollouts of the same weights scored against ``tube``; None where there are none."""
    from tools.bench.common import made_from

    truth_dir = work / f"truth-n{N_TRUTH}"
    if not quick and (truth_dir / "verification.json").exists() and made_from(truth_dir, model):
        from reachability.verify import Verification

        return Verification.load(truth_dir, tube)  # tube_vision's rollouts, of the same weights
    return None


def _rows(calibration: Any, nrt: Any, exact: Any, truth: Any) -> list[list[Any]]:
    """Per condition: the raw tube's calibration rollouts, the level, both tubes' volumes, the calibrated
    tube against the exact reference, the fresh rollouts and, where there are any, the truth rollouts."""
    cal, level, tube, fresh = (
        calibration.chosen_by,
        calibration.levels,
        calibration.tube,
        calibration.verified_by,
    )
    rows = []
    for c in CONDITIONS:
        raw, h = cal.checks[c], fresh.checks[c]
        rows.append(
            [
                c,
                raw.false_safe,
                round(raw.false_safe_upper, 4),
                round(level[c], 3),
                round(100 * nrt.volume_safe_start(c), 1),
                round(100 * tube.volume_safe_start(c), 1),
                round(tube.compare(exact, c)["iou"], 3),
                h.false_safe,
                round(h.false_safe_rate, 4),
                round(h.false_safe_upper, 4),
                None if truth is None else round(truth.checks[c].iou, 3),
                None if truth is None else f"{truth.checks[c].false_safe}/{truth.checks[c].n_tube_safe}",
            ]
        )
    return rows


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run), the steps of the module docstring in order; returns the
    JSON it writes."""
    import torch

    from airsim.taxinet import load
    from reachability import TrainConfig, flow_brt
    from reachability.verify import calibrate_and_verify
    from tools.bench.common import report, timed, trained_controller, work_folder

    model = trained_controller()
    grid = GRIDS[0] if quick else GRIDS[-1]
    n_cal, n_fresh = (30, 30) if quick else (N_CAL, N_FRESH)
    cfg = TrainConfig(iterations=300) if quick else TrainConfig()
    work = work_folder("tube_vision", "reach_vision")
    torch.set_num_threads(2)
    samples = _samples(model, grid, work)
    nrt, reused = _nrt(samples, cfg, model, work, quick)
    exact = flow_brt(samples)
    ctrl = load(model)
    calibration, rollout_s = timed(
        lambda: calibrate_and_verify(nrt, ctrl, list(CONDITIONS), n_cal, n_fresh, seed=1)
    )
    truth = _truth(calibration.tube, model, work, quick)
    rows = _rows(calibration, nrt, exact, truth)
    fresh = calibration.verified_by
    pooled = sum(fresh.checks[c].false_safe for c in CONDITIONS)
    summary = {
        "controller": str(model),
        "nrt_reused": reused,
        "train_config": asdict(cfg),
        "n_calibration": n_cal,
        "n_fresh": n_fresh,
        "rollout_s": rollout_s,
        "levels_m": calibration.levels,
        "pooled_fresh_false_safe": [pooled, n_fresh * len(CONDITIONS)],
    }
    report("tube_vision_calibrated", _columns(n_cal, n_fresh), rows, extra={"summary": summary})
    return summary
