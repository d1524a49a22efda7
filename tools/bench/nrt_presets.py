"""NRT presets by accuracy per CPU-minute: which width, points per step and steps a CPU needs.

Protocol (KMWH, six conditions, the default controller, two cores):

1. Policy samples of the controller on ``GRID`` per condition (kept, keyed on its weights).
2. ``N_TRUTH`` vision-in-the-loop rollouts per condition from uniform safe starts (seed 0; kept).
3. Each candidate of ``CANDIDATES`` trained on the same samples, timed, and scored on the same
   rollouts: IoU with the failed starts (mean and worst over the conditions) and false-safe
   starts with the one-sided 95% upper bound. Beside them, the samples' exact reference: what
   any network fitted to these samples approaches, the ceiling the candidates are judged by.
4. The choice (``choose``): the cheapest candidate whose mean IoU is within ``TOLERANCE`` of the
   best candidate's and of the exact reference's, and whose pooled false-safe rate's one-sided 95%
   bound meets the tube's target (``FALSE_SAFE_UPPER``). It is ``reachability.PRESETS["paper-cpu"]``.

The paper's preset (3 x 512, 65,536 + 65,536 points, 100,000 steps) is not trained here: at 10-15 s
a step on this CPU it would take 12-17 days. Each candidate's result is saved as it finishes
(``runs/bench/nrt_presets/<name>.json``), so a cut run resumes where it stopped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

# the six conditions, as the truth rollouts reused from tube_vision roll them
from tools.bench.tube_vision import CONDITIONS, RUNWAY

GRID = (31, 11, 31)
N_TRUTH = 300
WORKERS = 2
TOLERANCE = 0.02  # within 0.02 mean IoU of the best
FALSE_SAFE_UPPER = 0.02  # the tube's target: false-safe rate's one-sided 95% bound <= 2%
# name -> TrainConfig.preset("fast" | "cpu", **changes); cheapest first
CANDIDATES: dict[str, tuple[str, dict[str, Any]]] = {
    "fast (3x128, 1k steps, 8k pts)": ("fast", {}),
    "3x128, 2k steps, 8k pts": ("fast", {"iterations": 2000}),
    "3x128, 2k steps, 16k pts": ("fast", {"iterations": 2000, "points": 16384, "supervise_points": 16384}),
    "cpu (3x256, 2k steps, 8k pts)": ("cpu", {}),
    "3x256, 4k steps, 8k pts": ("cpu", {"iterations": 4000}),
}
QUICK = {"fast (3x128, 1k steps, 8k pts)": ("fast", {"iterations": 30})}
COLUMNS = [
    "candidate",
    "train s (2 cores)",
    "CPU-min",
    "mean IoU",
    "worst IoU",
    "false-safe",
    "95% upper %",
    "mean IoU / CPU-min",
]


def _samples(model: Path, folder: Path, grid: tuple[int, int, int]) -> Any:
    """The controller's policy samples on ``grid``: loaded when made from the same weights and grid."""
    from reachability import PolicySamples
    from reachability.vision_samples import sample_policy
    from tools.bench.common import made_from, stamp_weights

    stamp = folder / "samples_grid.json"
    if made_from(folder, model) and stamp.is_file() and json.loads(stamp.read_text()) == list(grid):
        return PolicySamples.load(folder / "samples")
    samples = sample_policy(
        str(model), RUNWAY, list(CONDITIONS), folder, grid=grid, workers=WORKERS, overwrite=True
    )
    stamp_weights(folder, model)
    stamp.write_text(json.dumps(list(grid)))
    return samples


def score_row(name: str, train_s: float, ver: Any) -> dict[str, Any]:
    """One tube's scores on the rollouts: mean and worst IoU, the false-safe count and its bound."""
    from reachability.stats import clopper_pearson_upper

    checks = [ver.checks[c] for c in CONDITIONS if c in ver.checks]
    ious = [c.iou for c in checks]
    fs = sum(c.false_safe for c in checks)
    tube_safe = sum(c.n_tube_safe for c in checks)
    upper = clopper_pearson_upper(fs, tube_safe) if tube_safe else 1.0  # one-sided 95%
    return {
        "candidate": name,
        "train_s": round(train_s, 1),
        "cpu_min": round(2 * train_s / 60, 2),
        "mean_iou": float(np.mean(ious)),
        "worst_iou": float(np.min(ious)),
        "false_safe": f"{fs}/{tube_safe}",
        "false_safe_upper": float(upper),
        "iou_per_cpu_min": float(np.mean(ious)) / (2 * train_s / 60) if train_s > 0 else None,
        "iou": dict(zip([c.condition for c in checks], ious, strict=True)),
    }


def choose(rows: list[dict[str, Any]], ceiling: float, tolerance: float = TOLERANCE) -> str | None:
    """The cheapest candidate within ``tolerance`` mean IoU of the best candidate and of ``ceiling``
    (the exact reference's), whose false-safe bound meets ``FALSE_SAFE_UPPER``; None if none does."""
    if not rows:
        return None
    best = max(rows, key=lambda r: r["mean_iou"])
    ok = [
        r
        for r in rows
        if r["mean_iou"] >= max(best["mean_iou"], ceiling) - tolerance
        and r["false_safe_upper"] <= FALSE_SAFE_UPPER
    ]
    return min(ok, key=lambda r: r["cpu_min"])["candidate"] if ok else None


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: smoke size); returns the summary it writes."""
    import torch

    from reachability import TrainConfig, flow_brt, train
    from reachability.verify import rescore
    from tools.bench.common import RESULTS, made_from, report, stamp_weights, trained_controller
    from tools.bench.tube_vision import truth_rollouts

    torch.set_num_threads(2)
    model = trained_controller()
    folder = RESULTS / ("nrt_presets_quick" if quick else "nrt_presets")
    folder.mkdir(parents=True, exist_ok=True)
    grid, n, candidates = ((9, 3, 9), 6, QUICK) if quick else (GRID, N_TRUTH, CANDIDATES)
    samples = _samples(model, folder, grid)
    exact = flow_brt(samples)
    truth = truth_rollouts(exact, model, n, folder / f"truth-n{n}")
    rows = []
    for i, (name, (preset, changes)) in enumerate(candidates.items()):
        doc = folder / f"candidate-{i}.json"
        cfg = TrainConfig.preset(preset, **changes)
        key = {"name": name, "config": {k: str(v) for k, v in vars(cfg).items()}, "grid": list(grid)}
        if doc.is_file() and made_from(folder, model) and json.loads(doc.read_text()).get("key") == key:
            rows.append(json.loads(doc.read_text())["row"])
            continue
        t0 = time.perf_counter()
        nrt = train(samples, cfg, progress=True)
        row = score_row(name, time.perf_counter() - t0, rescore(nrt, truth))
        stamp_weights(folder, model)
        doc.write_text(json.dumps({"key": key, "row": row}, indent=1))
        rows.append(row)
        print(f"{name}: mean IoU {row['mean_iou']:.3f} in {row['train_s']:.0f} s", flush=True)
    ceiling = score_row("exact reference of the samples", 0.0, rescore(exact, truth))
    chosen = choose(rows, ceiling["mean_iou"])
    table = [
        [
            r["candidate"],
            r["train_s"],
            r["cpu_min"],
            round(r["mean_iou"], 3),
            round(r["worst_iou"], 3),
            r["false_safe"],
            round(100 * r["false_safe_upper"], 2),
            "-" if r["iou_per_cpu_min"] is None else round(r["iou_per_cpu_min"], 3),
        ]
        for r in [*rows, ceiling]
    ]
    summary = {
        "controller": str(model),
        "grid": list(grid),
        "samples": len(samples),
        "n_truth_per_condition": n,
        "tolerance": TOLERANCE,
        "rows": rows,
        "exact_reference": ceiling,
        "chosen": chosen,
    }
    report("nrt_presets_quick" if quick else "nrt_presets", COLUMNS, table, extra={"summary": summary})
    print(f"chosen: {chosen}")
    return summary


if __name__ == "__main__":
    run()
