"""Reachability of the vision controller: one runway x six conditions with the default controller.

Measures the time to sample the policy (rendering every grid node), to train the NRT and to
solve the references; the NRT's IoU and false-safe fraction (initially safe states) against
the exact reference (``flow_brt``: the sampled policy's closed loop simulated from every
scored state) and against the grid, the grid's own IoU against the exact reference, and the
NRT's false-safe rate against vision-in-the-loop rollouts (one-sided 95% Clopper-Pearson
bound): from uniform starts over the domain, and from starts drawn uniformly from the tube's
safe set (``sampling="tube-safe"``), where every rollout counts towards the bound
(``reach_vision_calibrated`` then calibrates the same NRT). Rendering
dominates the cost, so it also shows accuracy against the number of rendered samples, for
the NRT and for the grid reference given the same renders, both scored against the exact
reference of the densest sampling. On the densest samples the NRT is also trained without
rollout supervision (the HJB-VI residual only), side by side.

Needs a trained controller: ``runs/controller/controller/model`` (from
``workbench study studies/controller.toml``) or ``WORKBENCH_CONTROLLER=PATH``. Renders are
kept in ``runs/bench/reach_vision/`` and resumed by the next run.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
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
NRT_DIR = "nrt-31x21x31"  # the densest grid's NRT, kept for reach_vision_calibrated


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run) as one protocol read top-down, each step used once
    (long on purpose: the module docstring lists the steps); returns the JSON it writes."""
    import torch

    from airsim.taxinet import load
    from reachability import TrainConfig, flow_brt, grid_brt, train, verify
    from reachability.vision_samples import sample_policy
    from tools.bench.common import RESULTS, report, trained_controller

    model = trained_controller()
    grids = GRIDS[:2] if quick else GRIDS
    train_config = TrainConfig(iterations=300) if quick else TrainConfig()  # the CPU default
    work = RESULTS / "reach_vision"
    torch.set_num_threads(2)  # the two cores: 3 x 256 trains 1.7x faster on two threads than on one
    runs: list[dict[str, Any]] = []
    for g in grids:
        t = time.perf_counter()
        samples = sample_policy(
            str(model),
            RUNWAY,
            list(CONDITIONS),
            work / "x".join(map(str, g)),
            grid=g,
            workers=2,
            progress=False,
        )
        sample_s = time.perf_counter() - t
        t = time.perf_counter()
        nrt = train(samples, train_config, progress=False)
        train_s = time.perf_counter() - t
        t = time.perf_counter()
        ref = grid_brt(samples)
        grid_s = time.perf_counter() - t
        t = time.perf_counter()
        exact = flow_brt(samples)
        exact_volumes = {c: exact.volume_safe_start(c) for c in CONDITIONS}  # one pass over the cells, timed
        flow_s = time.perf_counter() - t
        runs.append(
            {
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
        )
    truth = runs[-1]["exact"]  # the exact reference of the densest sampling
    rows_cost = []
    for r in runs:
        iou_nrt = np.mean([r["nrt"].compare(truth, c)["iou"] for c in CONDITIONS])
        iou_grid = np.mean([r["ref"].compare(truth, c)["iou"] for c in CONDITIONS])
        rows_cost.append(
            [
                "x".join(map(str, r["grid"])),
                r["renders"],
                round(r["sample_s"], 1),
                round(r["train_s"], 1),
                round(r["grid_s"], 1),
                round(r["flow_s"], 1),
                round(float(iou_nrt), 3),
                round(float(iou_grid), 3),
            ]
        )
    best = runs[-1]
    # side by side on the densest samples: the same NRT without rollout supervision (HJB-VI only)
    t = time.perf_counter()
    hjb_only = train(best["samples"], replace(train_config, supervise_points=0), progress=False)
    hjb_only_s = time.perf_counter() - t
    ctrl = load(model)
    n = 60 if quick else 300
    t = time.perf_counter()
    ver = verify(best["nrt"], ctrl, conditions=list(CONDITIONS), n=n, seed=0)
    verify_s = time.perf_counter() - t
    n_safe = 30 if quick else 150  # 150 with no failure is a 1.98% upper bound
    safe_ver = verify(best["nrt"], ctrl, conditions=list(CONDITIONS), n=n_safe, seed=1, sampling="tube-safe")
    if not quick:  # reach_vision_calibrated calibrates this NRT
        best["nrt"].save(work / NRT_DIR)
    rows, rows_sup = [], []
    exact_safe = {}  # the exact reference's own verdicts on the same rollouts: the sampling's share
    for c in CONDITIONS:
        cmp = best["nrt"].compare(best["exact"], c)
        on_grid = best["nrt"].compare(best["ref"], c)
        grid_exact = best["ref"].compare(best["exact"], c)
        k = ver.checks[c]
        called_safe = ~best["exact"].contains(ver.states[c], c)
        exact_safe[c] = [int(called_safe.sum()), int((called_safe & ver.failed[c]).sum())]
        rows.append(
            [
                c,
                round(100 * best["nrt"].volume_safe_start(c), 1),
                round(100 * best["exact_volumes"][c], 1),
                round(cmp["iou"], 3),
                round(100 * cmp["false_safe"], 2),
                round(on_grid["iou"], 3),
                round(grid_exact["iou"], 3),
                k.n,
                k.n_tube_safe,
                k.false_safe,
                round(k.false_safe_rate, 4),
                round(k.false_safe_upper, 4),
                f"{exact_safe[c][1]}/{exact_safe[c][0]}",
                None if k.delta is None else round(k.delta, 2),
                safe_ver.checks[c].false_safe,
                round(safe_ver.checks[c].false_safe_upper, 4),
            ]
        )
        plain = hjb_only.compare(best["exact"], c)
        plain_safe = ~hjb_only.contains(ver.states[c], c)
        rows_sup.append(
            [
                c,
                round(plain["iou"], 3),
                round(cmp["iou"], 3),
                round(100 * plain["false_safe"], 2),
                round(100 * cmp["false_safe"], 2),
                f"{int((plain_safe & ver.failed[c]).sum())}/{int(plain_safe.sum())}",
                f"{k.false_safe}/{k.n_tube_safe}",
            ]
        )
    summary = {
        "controller": str(model),
        "verify_s": verify_s,
        "verify_n_per_condition": n,
        "verify_tube_safe_n_per_condition": n_safe,
        "seconds_per_vision_trajectory": verify_s / (n * len(CONDITIONS)),
        "accuracy_vs_renders": rows_cost,
        "exact_reference_false_safe": exact_safe,
        "train_config": asdict(train_config),
        "hjb_only_train_s": hjb_only_s,
    }
    report(
        "reach_vision_supervision",
        [
            "condition",
            "IoU vs exact: HJB-VI only",
            "supervised (default)",
            "false-safe vs exact %: HJB-VI only",
            "supervised",
            "uniform rollouts false-safe / tube-safe: HJB-VI only",
            "supervised",
        ],
        rows_sup,
        extra={"train_s": {"hjb_only": hjb_only_s, "supervised": best["train_s"]}},
    )
    report(
        "reach_vision_cost",
        [
            "sampling grid",
            "renders",
            "sample s",
            "NRT train s",
            "grid s",
            "exact ref s",
            "NRT IoU vs densest exact",
            "grid IoU vs densest exact",
        ],
        rows_cost,
    )
    report(
        "reach_vision",
        [
            "condition",
            "NRT tube % of safe starts",
            "exact tube %",
            "IoU vs exact",
            "false-safe vs exact %",
            "NRT IoU vs grid",
            "grid IoU vs exact",
            "rollouts",
            "tube-safe starts",
            "false-safe",
            "rate",
            "95% upper",
            "exact ref false-safe",
            "delta",
            f"false-safe of {n_safe} tube-safe starts",
            "95% upper (tube-safe)",
        ],
        rows,
        extra={"summary": summary},
    )
    return summary
