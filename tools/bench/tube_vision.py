"""Reachability of the vision controller, judged against the real closed loop: KMWH x six conditions.

The headline is the truth by rollouts: ``N_TRUTH`` (1,000) vision-in-the-loop rollouts per
condition from uniform initially safe starts (``|px| < B``, ``py`` in [100, 250] m, ``theta``
in [-30, 30] deg, seed 0, on two worker processes), and on those same rollouts, side by side:
the exact reference of the policy samples (``flow_brt``: the sampled policy's closed loop,
so its error is policy sampling's alone), the exact reference of an independent sampling on
interleaved nodes (``INDEPENDENT_GRID``), the grid reference, the residual-only NRT (DeepReach
as the paper, ``supervise_points=0``) and the shipped, rollout-supervised NRT; per tube and
condition the IoU with the failed starts and the false-safe and false-unsafe rates with
two-sided 95% Clopper-Pearson intervals (``tube_vision_truth``).

Beside it, over the scored cells (py in [100, 250]): the NRTs against both exact references
and the grid (``tube_vision``), and the cost and accuracy against the number of rendered
policy samples, for the NRT and the grid given the same renders, scored against the densest
sampling's exact reference and against the rollouts (``tube_vision_cost``).

Needs a trained controller: ``runs/controller/controller/model`` (from
``workbench study studies/controller.toml``) or ``WORKBENCH_CONTROLLER=PATH``. Renders and the
truth rollouts are kept in ``runs/bench/tube_vision/`` and reused by the next run of the
same controller weights (keyed on their SHA-256, not on the path).
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

RUNWAY = "KMWH"
CONDITIONS = (
    "morning-clear",
    "morning-overcast",
    "evening-clear",
    "evening-overcast",
    "night-clear",
    "night-overcast",
)
GRIDS = ((11, 3, 11), (21, 5, 21), (31, 11, 31), (31, 21, 31))
INDEPENDENT_GRID = (30, 20, 30)  # one node fewer per axis than the densest: interleaved, corners shared only
NRT_DIR = "nrt-31x21x31"  # the densest grid's NRT, kept for tube_vision_calibrated
N_TRUTH = 1000
WORKERS = 2
COST_COLUMNS = [
    "sampling grid",
    "renders",
    "sample s",
    "NRT train s",
    "grid s",
    "exact ref s",
    "NRT IoU vs densest exact",
    "grid IoU vs densest exact",
    "NRT IoU vs rollouts",
    "NRT false-safe on rollouts",
    "grid IoU vs rollouts",
    "grid false-safe on rollouts",
]
COLUMNS = [
    "condition",
    "NRT tube % of safe starts",
    "residual-only tube %",
    "exact tube %",
    "NRT IoU vs exact",
    "NRT false-safe vs exact %",
    "NRT IoU vs independent exact",
    "residual-only IoU vs exact",
    "residual-only false-safe vs exact %",
    "residual-only IoU vs independent exact",
    "independent exact IoU vs exact",
    "NRT IoU vs grid",
    "grid IoU vs exact",
]


def truth_rollouts(tube: Any, model: Path, n: int, folder: Path) -> Any:
    """The truth rollouts of ``model`` (n per condition, seed 0) scored against ``tube``: loaded from
    ``folder`` when a run of the same weights (by hash) and n left them there, else rolled out and saved."""
    from reachability import verify
    from reachability.verify import Verification
    from tools.bench.common import made_from, stamp_weights

    doc = folder / "verification.json"
    if doc.exists() and made_from(folder, model):
        meta = json.loads(doc.read_text()).get("meta", {})
        if meta.get("n_per_condition") == n:
            return Verification.load(folder, tube)
    ver = verify(tube, str(model), conditions=list(CONDITIONS), n=n, seed=0, workers=WORKERS)
    ver.save(folder)
    stamp_weights(folder, model)
    return ver


def grid_name(grid: tuple[int, ...]) -> str:
    """A sampling grid's folder name, ``31x21x31``: where its policy samples are kept."""
    return "x".join(map(str, grid))


def _sample_and_fit(model: Path, g: tuple[int, int, int], work: Path, train_config: Any) -> dict[str, Any]:
    """One sampling grid: its policy samples, the NRT trained on them, the grid and exact references, each
    timed; the exact reference's volumes are computed in its timing (one pass over the cells)."""
    from reachability import flow_brt, grid_brt, train
    from reachability.vision_samples import sample_policy
    from tools.bench.common import stamp_weights, timed

    folder = work / grid_name(g)
    samples, sample_s = timed(
        lambda: sample_policy(str(model), RUNWAY, list(CONDITIONS), folder, grid=g, workers=2, progress=False)
    )
    stamp_weights(folder, model)  # tube_vision_calibrated reuses these samples
    nrt, train_s = timed(lambda: train(samples, train_config, progress=False))
    ref, grid_s = timed(lambda: grid_brt(samples))

    def exact_and_volumes() -> tuple[Any, dict[str, float]]:
        exact = flow_brt(samples)
        return exact, {c: exact.volume_safe_start(c) for c in CONDITIONS}

    (exact, exact_volumes), flow_s = timed(exact_and_volumes)
    return {
        "grid": g,
        "renders": len(samples),
        "sample_s": sample_s,
        "train_s": train_s,
        "grid_s": grid_s,
        "flow_s": flow_s,
        "samples": samples,
        "nrt": nrt,
        "ref": ref,
        "exact": exact,
        "exact_volumes": exact_volumes,
    }


def _independent_exact(model: Path, work: Path, grid: tuple[int, int, int]) -> tuple[Any, float]:
    """The exact reference of an independent sampling on ``grid``, and the seconds its sampling took."""
    from reachability import flow_brt
    from reachability.vision_samples import sample_policy
    from tools.bench.common import timed

    other, sample_s = timed(
        lambda: sample_policy(
            str(model),
            RUNWAY,
            list(CONDITIONS),
            work / ("independent-" + grid_name(grid)),
            grid=grid,
            workers=2,
            progress=False,
        )
    )
    return flow_brt(other), sample_s


def _cost_rows(runs: list[dict[str, Any]], best: dict[str, Any], truth: Any) -> list[list[Any]]:
    """Per sampling grid: its costs, and the NRT's and the grid's IoU against the densest exact reference
    and, with their false-safe counts, against the rollouts."""
    from reachability.verify import rescore

    rows_cost = []
    for r in runs:
        on_truth = rescore(r["nrt"], truth)
        grid_truth = rescore(r["ref"], truth)
        # per condition, NRT then grid against the same exact cells: the exact reference simulates them once
        pairs = [
            (r["nrt"].compare(best["exact"], c)["iou"], r["ref"].compare(best["exact"], c)["iou"])
            for c in CONDITIONS
        ]
        rows_cost.append(
            [
                grid_name(r["grid"]),
                r["renders"],
                round(r["sample_s"], 1),
                round(r["train_s"], 1),
                round(r["grid_s"], 1),
                round(r["flow_s"], 1),
                round(float(np.mean([p[0] for p in pairs])), 3),
                round(float(np.mean([p[1] for p in pairs])), 3),
                round(float(np.mean([on_truth.checks[c].iou for c in CONDITIONS])), 3),
                sum(on_truth.checks[c].false_safe for c in CONDITIONS),
                round(float(np.mean([grid_truth.checks[c].iou for c in CONDITIONS])), 3),
                sum(grid_truth.checks[c].false_safe for c in CONDITIONS),
            ]
        )
    return rows_cost


def _comparison_rows(best: dict[str, Any], residual: Any, independent: Any) -> list[list[Any]]:
    """Per condition over the scored cells: the tubes' volumes, and the supervised and residual-only NRTs
    against both exact references and the grid."""
    rows = []
    for c in CONDITIONS:
        cmp = best["nrt"].compare(best["exact"], c)
        res = residual.compare(best["exact"], c)
        rows.append(
            [
                c,
                round(100 * best["nrt"].volume_safe_start(c), 1),
                round(100 * residual.volume_safe_start(c), 1),
                round(100 * best["exact_volumes"][c], 1),
                round(cmp["iou"], 3),
                round(100 * cmp["false_safe"], 2),
                round(best["nrt"].compare(independent, c)["iou"], 3),
                round(res["iou"], 3),
                round(100 * res["false_safe"], 2),
                round(residual.compare(independent, c)["iou"], 3),
                round(independent.compare(best["exact"], c)["iou"], 3),
                round(best["nrt"].compare(best["ref"], c)["iou"], 3),
                round(best["ref"].compare(best["exact"], c)["iou"], 3),
            ]
        )
    return rows


def _targets(shipped: Any) -> dict[str, Any]:
    """Per condition, the shipped NRT on the rollouts against the targets (IoU >= 0.90, false-safe <= 1%,
    its one-sided 95% bound <= 2%)."""
    return {
        c: {
            "iou": shipped.checks[c].iou,
            "false_safe_rate": shipped.checks[c].false_safe_rate,
            "false_safe_upper95_two_sided": shipped.checks[c].false_safe_interval[1],
            "false_safe_upper95_one_sided": shipped.checks[c].false_safe_upper,
            "met": shipped.checks[c].iou >= 0.90
            and shipped.checks[c].false_safe_rate <= 0.01
            and shipped.checks[c].false_safe_upper <= 0.02,
        }
        for c in CONDITIONS
    }


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run), the steps of the module docstring in order; returns the
    JSON it writes."""
    import torch

    from reachability import TrainConfig, train
    from reachability.verify import rescore
    from tools.bench.common import report, stamp_weights, timed, trained_controller, work_folder
    from tools.truth import HEADERS, truth_rows

    model = trained_controller()
    independent_grid = (10, 2, 10) if quick else INDEPENDENT_GRID
    n_truth = 60 if quick else N_TRUTH
    train_config = TrainConfig(iterations=300) if quick else TrainConfig()  # the CPU default
    work = (
        work_folder("tube_vision_quick", "reach_vision_quick")
        if quick
        else work_folder("tube_vision", "reach_vision")
    )
    torch.set_num_threads(2)  # the two cores: 3 x 256 trains 1.7x faster on two threads than on one
    runs = [_sample_and_fit(model, g, work, train_config) for g in (GRIDS[:2] if quick else GRIDS)]
    best = runs[-1]
    independent, independent_sample_s = _independent_exact(model, work, independent_grid)
    # side by side on the densest samples: the same NRT without rollout supervision (HJB-VI only)
    residual, residual_s = timed(
        lambda: train(best["samples"], replace(train_config, supervise_points=0), progress=False)
    )
    if not quick:  # tube_vision_calibrated calibrates this NRT
        best["nrt"].save(work / NRT_DIR)
        stamp_weights(work / NRT_DIR, model)
    truth = truth_rollouts(best["nrt"], model, n_truth, work / f"truth-n{n_truth}")
    tubes = {
        "exact reference": best["exact"],
        "exact reference, independent sampling": independent,
        "grid reference": best["ref"],
        "NRT, residual only (DeepReach)": residual,
        "NRT, supervised (shipped)": best["nrt"],
    }
    scored = {name: rescore(tube, truth) for name, tube in tubes.items()}
    rows_truth = truth_rows(scored, CONDITIONS)
    rows_cost = _cost_rows(runs, best, truth)
    rows = _comparison_rows(best, residual, independent)
    summary = {
        "controller": str(model),
        "truth_n_per_condition": n_truth,
        "truth_rollout_s": truth.meta.get("rollout_s"),
        "truth_workers": truth.meta.get("workers"),
        "truth_rollouts_per_second": truth.rollouts_per_second(),
        "train_config": asdict(train_config),
        "train_s": {"supervised": best["train_s"], "residual_only": residual_s},
        "independent_grid": list(independent_grid),
        "independent_sample_s": independent_sample_s,
        "targets": _targets(scored["NRT, supervised (shipped)"]),
        "truth": {name: v.to_json()["conditions"] for name, v in scored.items()},
    }
    report("tube_vision_truth", HEADERS, rows_truth, extra={"summary": summary})
    report("tube_vision_cost", COST_COLUMNS, rows_cost, extra={"truth_rollouts": n_truth * len(CONDITIONS)})
    report("tube_vision", COLUMNS, rows)
    return summary
