"""One tube over the whole day: the NRT trained on a continuum of conditions, checked where it never sampled.

Protocol (KMWH, the default controller, two worker processes):

1. Policy samples on a seeded scrambled Sobol design of ``DESIGN.n`` conditions over sun hours
   6-22 h and cloud covers 0-1 (``reachability.condition_design``), a ``GRID`` per condition.
2. The "fast" 3 x 128 NRT trained on them, its condition input normalised over the box.
3. Held-out truth: ``N_TRUTH`` vision-in-the-loop rollouts from uniform safe starts at each of the
   ``HELD_OUT`` conditions (none sampled): the NRT's IoU with the failed starts, false-safe and
   false-unsafe with two-sided 95% Clopper-Pearson intervals; on the same rollouts two baselines,
   the exact reference of the nearest sampled condition and the linear blend of the two nearest.
4. The day as a curve: the NRT's failure and vision-caused shares of the safe starts over
   ``DAY_HOURS`` for clear and overcast, ``DAY_TRUTH_N`` rollouts at ``DAY_TRUTH_HOURS`` as truth
   points, the hour the failure share first reaches ``THRESHOLD`` after noon, and ``CONFIRM_N``
   rollouts half an hour either side of it.

Needs a trained controller (``WORKBENCH_CONTROLLER``, or the controller study's). Samples and the
tube are kept in ``runs/bench/tube_day/`` and reused by a later run of the same weights.
Writes ``tube_day.json`` (the held-out table), ``tube_day_curve.json`` and ``tube_day.png``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra import defaults
from airsim.infra.outputs import CARD
from reachability.condition_design import ConditionRange, parse_range

RUNWAY = defaults.RUNWAY
# TUBE_DAY_DESIGN="hour=6-22,cloud=0-1,n=32" tries another design (its samples and tube in their own folder;
# "...,n=16,focus=17-20,focus_n=16" adds 16 points at dusk); TUBE_DAY_TRUTH_N=300 scores on 300 rollouts a
# held-out condition (its tables as tube_day-truth300). The held-out rollouts are kept per size and reused
# by every design (their starts depend on the runway's box only)
DESIGN = parse_range(os.environ.get("TUBE_DAY_DESIGN", "hour=6-22,cloud=0-1,n=16,seed=0"))
GRID = (17, 5, 17)  # per design condition: px every 1.9 m, py every 50 m, theta every 3.75 deg
HELD_OUT = (*((h, c) for c in (0.0, 0.3, 0.7) for h in (18.3, 18.8, 19.4)), (7.5, 0.5))
DEFAULT_TRUTH_N = 40  # rollouts per held-out condition (300, the size: ~7-11 min on 2 cores)
N_TRUTH = int(os.environ.get("TUBE_DAY_TRUTH_N", str(DEFAULT_TRUTH_N)))
DAY_HOURS = tuple(float(h) for h in np.arange(6.0, 22.01, 0.25))
DAY_CLOUDS = (0.0, 0.9)
DAY_TRUTH_HOURS = (7.0, 12.0, 17.0, 21.0)
DAY_TRUTH_N = 20
THRESHOLD = 0.10  # failure share of the safe starts
SCAN_FROM_H = 12.0
CONFIRM_N = 30
WORKERS = 2


def _samples_and_tube(model: Path, folder: Path, quick: bool) -> tuple[Any, Any, float, float]:
    """The design's policy samples and its NRT: loaded from ``folder`` when made from the same weights."""
    from reachability import PolicySamples, TrainConfig, Tube, train
    from reachability.vision_samples import sample_policy

    design = replace(DESIGN, n=8, focus_n=min(DESIGN.focus_n, 4)) if quick else DESIGN
    grid = (9, 3, 9) if quick else GRID
    key = {"design": design.to_json(), "grid": list(grid)}
    if _kept(folder, model, key) and (folder / "nrt" / CARD).is_file():
        tube = Tube.load(folder / "nrt")
        meta = json.loads((folder / "times.json").read_text())
        return PolicySamples.load(folder / "samples"), tube, meta["sample_s"], meta["train_s"]
    t0 = time.perf_counter()
    samples = sample_policy(
        str(model), RUNWAY, [], folder, grid=grid, condition_range=design, workers=WORKERS, overwrite=True
    )
    sample_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cfg = TrainConfig.preset("fast", iterations=100 if quick else None)
    tube = train(samples, cfg, out=folder / "nrt", resume=False, progress=False, stale="restart")
    train_s = time.perf_counter() - t0
    _keep(folder, model, key)
    (folder / "times.json").write_text(json.dumps({"sample_s": sample_s, "train_s": train_s}))
    return samples, tube, sample_s, train_s


def _held_out(tube: Any, samples: Any, model: Path, n: int) -> tuple[dict[str, Any], list[str]]:
    """The NRT and both baselines scored on the same held-out rollouts."""
    from reachability import flow_brt
    from reachability.day import hour_name
    from reachability.references.nearest_condition import NearestCondition
    from reachability.verify import rescore

    names = [hour_name(h, c) for h, c in HELD_OUT]
    sampled = {tuple(np.round(p, 3)) for p in samples.table.params.astype(np.float64)}
    assert not sampled & {tuple(np.round(p, 3)) for p in HELD_OUT}, "held-out conditions must not be sampled"
    truth = held_out_truth(tube, model, names, n)
    exact = flow_brt(samples)
    scored = {
        "NRT on the continuum": truth,
        "exact reference, nearest sampled condition": rescore(
            NearestCondition(exact, "nearest", tube.condition_box()), truth
        ),
        "exact reference, blend of the two nearest": rescore(
            NearestCondition(exact, "blend", tube.condition_box()), truth
        ),
    }
    return scored, names


def held_out_truth(tube: Any, model: Path, names: list[str], n: int) -> Any:
    """The held-out rollouts, ``n`` a condition from uniform safe starts (seed 0), scored on ``tube``: run once
    per controller and size into ``runs/bench/tube_day_truth/n<n>/``, then rescored for every design."""
    return kept_rollouts(tube, model, names, n, name=f"n{n}", seed=0)


def kept_rollouts(tube: Any, model: Path, names: list[str], n: int, *, name: str, seed: int) -> Any:
    """``n`` vision rollouts a condition of ``names`` from uniform safe starts, scored on ``tube``: run once per
    controller, conditions, size and seed into ``runs/bench/tube_day_truth/<name>/``, then loaded."""
    from reachability import verify
    from reachability.verdicts import Verification
    from tools.bench.common import RESULTS

    folder = RESULTS / "tube_day_truth" / name
    key = {"runway": RUNWAY, "held_out": names, "n": n, "seed": seed, "domain": tube.domain.to_json()}
    if _kept(folder, model, key):
        return Verification.load(folder, tube)
    truth = verify(tube, str(model), conditions=names, n=n, seed=seed, workers=WORKERS)
    truth.save(folder)
    _keep(folder, model, key)
    return truth


def _kept(folder: Path, model: Path, key: dict[str, Any]) -> bool:
    """Whether ``folder``'s cache was made from ``model``'s weights under ``key`` (its ``key.json``)."""
    from tools.bench.common import made_from

    stamp = folder / "key.json"
    return made_from(folder, model) and stamp.is_file() and json.loads(stamp.read_text()) == key


def _keep(folder: Path, model: Path, key: dict[str, Any]) -> None:
    """Stamp ``folder``'s cache with ``model``'s weights and ``key`` (``_kept`` reads them)."""
    from tools.bench.common import stamp_weights

    stamp_weights(folder, model)
    (folder / "key.json").write_text(json.dumps(key))


def _design_name(design: ConditionRange) -> str:
    """The tables' name of a design other than the default: its point count, and its focus band if any."""
    name = f"tube_day-n{design.n}"
    if design.focus_hours is not None and design.focus_n:
        name += f"-focus{design.focus_hours[0]:g}-{design.focus_hours[1]:g}x{design.focus_n}"
    return name


def _day(tube: Any, model: Path, quick: bool) -> dict[str, Any]:
    """The curve, its truth points, the crossing hours and their confirmation."""
    from reachability.day import confirm_crossing, crossing_hour, day_curve, day_truth, true_state_tube

    curve = day_curve(tube, DAY_HOURS, DAY_CLOUDS, true_state_tube(RUNWAY))
    points = [(h, c) for c in DAY_CLOUDS for h in DAY_TRUTH_HOURS]
    n = 4 if quick else DAY_TRUTH_N
    t0 = time.perf_counter()
    truth, _ = day_truth(tube, str(model), points, n, seed=2, workers=WORKERS)
    crossing = {
        c: crossing_hour(curve.hours, curve.failure[c], THRESHOLD, scan_from=SCAN_FROM_H) for c in DAY_CLOUDS
    }
    confirm = confirm_crossing(
        tube, str(model), crossing, 4 if quick else CONFIRM_N, workers=WORKERS, hours_range=DESIGN.hours
    )
    return {
        "curve": curve.to_json(),
        "truth": [p.to_json() for p in truth],
        "threshold": THRESHOLD,
        "scan_from_h": SCAN_FROM_H,
        "crossing_hour": {f"{c:g}": h for c, h in crossing.items()},
        "confirm": confirm,
        "rollout_s": time.perf_counter() - t0,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: smoke size); returns the summary it writes."""
    import torch

    from tools.bench.common import RESULTS, report, trained_controller, work_folder
    from tools.figures.day import day_png
    from tools.truth import HEADERS, truth_rows

    t_start = time.perf_counter()
    torch.set_num_threads(2)
    model = trained_controller()
    name = "tube_day" if "TUBE_DAY_DESIGN" not in os.environ else _design_name(DESIGN)
    # the samples and the NRT, whatever the truth's size; the tables apart for another size
    folder = work_folder(name, name.replace("tube_", "reach_"))
    name += "" if N_TRUTH == DEFAULT_TRUTH_N else f"-truth{N_TRUTH}"
    samples, tube, sample_s, train_s = _samples_and_tube(model, folder, quick)
    n = 6 if quick else N_TRUTH
    scored, names = _held_out(tube, samples, model, n)
    means = {k: float(np.nanmean([v.checks[c].iou for c in names])) for k, v in scored.items()}
    day = _day(tube, model, quick)
    fig = day_png(
        day["curve"],
        day["truth"],
        RESULTS / f"{name}.png",
        threshold=THRESHOLD,
        crossing={k: v for k, v in day["crossing_hour"].items()},
        title=f"NRT on {len(samples.condition_names)} Sobol conditions over {DESIGN.text()} (KMWH)",
    )
    summary = {
        "controller": str(model),
        "design": DESIGN.to_json() if not quick else "quick",
        "grid": list(samples.grid_shape or ()),
        "samples": len(samples),
        "sample_s": round(sample_s, 1),
        "train_s": round(train_s, 1),
        "train_config": tube.card.get("training", {}).get("config"),
        "held_out": names,
        "n_truth_per_condition": n,
        "mean_iou": means,
        "truth": {k: v.to_json()["conditions"] for k, v in scored.items()},
        "figure": str(fig),
        "total_s": round(time.perf_counter() - t_start, 1),
    }
    (RESULTS / f"{name}_curve.json").write_text(json.dumps(day, indent=2))
    report(name, HEADERS, truth_rows(scored, names), extra={"summary": summary})
    print(
        json.dumps({"mean_iou": means, "crossing_hour": day["crossing_hour"], "total_s": summary["total_s"]})
    )
    return summary


if __name__ == "__main__":
    run()
