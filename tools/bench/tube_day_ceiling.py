"""What a tube over the day could reach, and how near a sample must be: the exact reference at and around held-out hours.

``tube_day`` scores tubes trained on a design of conditions at held-out conditions none of them
sampled. This benchmark asks two questions of the same held-out rollouts (``tube_day``'s, kept per
size in ``runs/bench/tube_day_truth/``):

1. **The ceiling.** The policy sampled *at* each held-out condition itself, on ``tube_day``'s grid
   and on the paper's finer one, and its exact reference (``flow_brt``) scored on the rollouts: what
   any tube built on samples of that grid could reach if it had sampled there.
2. **The coherence.** At ``TARGETS`` (dusk hours, clear), the exact references of samples at hours
   ``OFFSETS_H`` away, scored on the target's rollouts: how near in hour a sampled condition must be
   for its failure set to stand for the target's.

Needs a trained controller (``WORKBENCH_CONTROLLER``, or the controller study's). ``TUBE_DAY_TRUTH_N``
picks the rollouts' size as in ``tube_day`` (300 here by default: the issue's). Writes
``tube_day_ceiling.json`` (both tables).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench.tube_day import GRID, HELD_OUT, RUNWAY

PAPER_GRID = (31, 11, 31)  # the nrt_presets benchmark's grid (px every 1 m, py every 15 m, theta every 2 deg)
TARGETS = ((18.3, 0.0), (18.8, 0.0))  # dusk, clear: where the held-out failure sets move the most
OFFSETS_H = (-0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3)
N_TRUTH = int(os.environ.get("TUBE_DAY_TRUTH_N", "300"))
COLUMNS = ["question", "samples at", "grid", "scored on", "IoU with failed", "false-safe", "failed starts"]


def held_out_rollouts(
    model: Path, names: list[str], n: int, quick: bool
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(states, failed) per held-out condition: ``tube_day``'s kept rollouts (run and kept when missing)."""
    from reachability import flow_brt
    from reachability.vision_samples import sample_policy
    from tools.bench.common import RESULTS
    from tools.bench.tube_day import held_out_truth

    # any tube of the runway's domain that answers at the held-out conditions starts (or reloads) the rollouts
    probe = sample_policy(
        str(model),
        RUNWAY,
        names,
        RESULTS / "tube_day_ceiling" / "probe",
        grid=(3, 2, 3),
        workers=2,
        overwrite=True,
        progress=False,
    )
    ver = held_out_truth(flow_brt(probe), model, names, 6 if quick else n)
    return {c: (ver.states[c], ver.failed[c]) for c in names}


def scored(ref: Any, condition: str, rollouts: tuple[np.ndarray, np.ndarray]) -> dict[str, Any]:
    """``ref``'s failure set at ``condition`` scored on ``rollouts`` (of that condition or a neighbour's):
    IoU with the failed starts, false-safe of those it calls safe, and how many failed."""
    from reachability.verdicts import check

    states, failed = rollouts
    on_runway = np.abs(states[:, 0]) < ref.domain.half_width_m
    k = check(ref.value(states, condition), failed, on_runway, condition)
    return {
        "iou": round(float(k.iou), 3),
        "false_safe": f"{k.false_safe}/{k.n_tube_safe}",
        "failed": f"{k.n_failed}/{k.n}",
    }


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: two held-out conditions, the small grid, 6 rollouts); returns what it writes."""
    import torch

    from reachability import flow_brt
    from reachability.day import hour_name
    from reachability.vision_samples import sample_policy
    from tools.bench.common import RESULTS, report, trained_controller

    t0 = time.perf_counter()
    torch.set_num_threads(2)
    model = trained_controller()
    held = HELD_OUT[:2] if quick else HELD_OUT
    names = [hour_name(h, c) for h, c in held]
    rollouts = held_out_rollouts(model, [hour_name(h, c) for h, c in HELD_OUT], N_TRUTH, quick)
    rows: list[list[Any]] = []
    ceiling: dict[str, dict[str, Any]] = {}
    for grid in (GRID,) if quick else (GRID, PAPER_GRID):
        label = "x".join(map(str, grid))
        folder = RESULTS / "tube_day_ceiling" / f"at-{label}"
        ref = flow_brt(sample_policy(str(model), RUNWAY, names, folder, grid=grid, workers=2, overwrite=True))
        per = {c: scored(ref, c, rollouts[c]) for c in names}
        ceiling[label] = {"mean_iou": float(np.mean([p["iou"] for p in per.values()])), "per_condition": per}
        rows += [["ceiling", c, label, c, p["iou"], p["false_safe"], p["failed"]] for c, p in per.items()]
    coherence: dict[str, dict[str, Any]] = {}
    for hour, cloud in TARGETS[:1] if quick else TARGETS:
        target = hour_name(hour, cloud)
        if target not in rollouts:
            continue
        near = [hour_name(round(hour + d, 3), cloud) for d in OFFSETS_H]
        folder = RESULTS / "tube_day_ceiling" / f"near-{target}"
        ref = flow_brt(sample_policy(str(model), RUNWAY, near, folder, grid=GRID, workers=2, overwrite=True))
        per = {c: scored(ref, c, rollouts[target]) for c in near}
        coherence[target] = {f"{d:+g} h": per[c] for d, c in zip(OFFSETS_H, near, strict=True)}
        rows += [
            ["coherence", c, "x".join(map(str, GRID)), target, p["iou"], p["false_safe"], p["failed"]]
            for c, p in per.items()
        ]
    extra = {
        "ceiling": ceiling,
        "coherence": coherence,
        "n_truth_per_condition": 6 if quick else N_TRUTH,
        "total_s": round(time.perf_counter() - t0, 1),
    }
    report("tube_day_ceiling" + ("-quick" if quick else ""), COLUMNS, rows, extra=extra)
    return extra


if __name__ == "__main__":
    run()
