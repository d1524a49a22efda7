"""The NRT of the day against the preset NRT at the same number of policy samples: accuracy and training time.

``tube_day`` trains one NRT on a Sobol design of conditions over the day. The workbench's usual NRT is
trained on the six named presets instead. This benchmark gives the preset NRT the same total of
policy samples (``PRESET_GRID`` per preset: 6 x 3,703 against the design's 16 x 1,445), trains it as
the day's NRT is trained (the "fast" preset, the same steps and points; both trained afresh, one after the
other, so their times compare), and scores both on the same
vision-in-the-loop rollouts:

* at ``tube_day``'s held-out conditions (its kept rollouts, ``TUBE_DAY_TRUTH_N`` a condition): where
  neither sampled (the presets' NRT answering between its six points, ``Tube.anywhere``: its network's
  interpolation; 7.5 h lies before its first preset, 8.5 h, so it answers at nine of the ten);
* at the presets inside both tubes' condition boxes (the mornings and evenings: the night, 22.5 h, lies
  past the design's 22 h), ``PRESET_TRUTH_N`` rollouts each (kept in ``runs/bench/tube_day_truth/``).

Per NRT: the samples, the training time on two threads (the issue's target: the day's NRT at most 2x the
preset NRT's), and the mean IoU with the failed starts at each set of conditions. Needs a trained
controller (``WORKBENCH_CONTROLLER``). Writes ``tube_day_presets.json``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from airsim.world.conditions import PRESETS as CONDITION_PRESETS
from tools.bench.tube_day import HELD_OUT, RUNWAY, WORKERS

PRESETS = tuple(CONDITION_PRESETS)  # all six: morning, evening, night x clear, overcast
PRESET_GRID = (23, 7, 23)  # 3,703 a preset: 22,218 in all, against the day design's 16 x 17 x 5 x 17 = 23,120
PRESET_TRUTH_N = int(os.environ.get("TUBE_DAY_PRESET_TRUTH_N", "100"))
COLUMNS = [
    "NRT",
    "conditions sampled",
    "policy samples",
    "training [s]",
    "mean IoU at held-out (sampled by neither)",
    "mean IoU at presets (mornings, evenings)",
]


def _preset_samples(model: Path, folder: Path, quick: bool) -> Any:
    """The six presets' policy samples on ``PRESET_GRID`` (kept per controller)."""
    from reachability import PolicySamples
    from reachability.vision_samples import sample_policy
    from tools.bench.tube_day import _keep, _kept

    grid = (9, 3, 9) if quick else PRESET_GRID
    key = {"presets": list(PRESETS), "grid": list(grid)}
    if _kept(folder, model, key):
        return PolicySamples.load(folder / "samples")
    samples = sample_policy(
        str(model), RUNWAY, list(PRESETS), folder, grid=grid, workers=WORKERS, overwrite=True
    )
    _keep(folder, model, key)
    return samples


def _trained(samples: Any, out: Path, quick: bool) -> tuple[Any, float]:
    """The "fast" NRT of ``samples`` trained afresh into ``out``, and its wall time: both NRTs are timed in one run."""
    from reachability import TrainConfig, train

    cfg = TrainConfig.preset("fast", iterations=100 if quick else None)
    t0 = time.perf_counter()
    tube = train(samples, cfg, out=out, resume=False, progress=False, stale="restart")
    return tube, time.perf_counter() - t0


def inside(tube: Any, conditions: list[str]) -> list[str]:
    """The conditions whose parameters lie in ``tube``'s condition box (where it answers)."""
    from airsim.infra.errors import InputError

    out = []
    for c in conditions:
        try:
            tube.check_condition(c)
        except InputError:
            continue
        out.append(c)
    return out


def mean_iou(tube: Any, truth: Any, conditions: list[str]) -> tuple[float, dict[str, float]]:
    """``tube`` scored on ``truth``'s rollouts at ``conditions``: the mean IoU with the failed starts and each."""
    from reachability.verdicts import score

    ver = score(tube, {c: truth.states[c] for c in conditions}, {c: truth.failed[c] for c in conditions})
    each = {c: float(ver.checks[c].iou) for c in conditions}
    return float(np.nanmean(list(each.values()))), each


def run(quick: bool = False) -> dict[str, Any]:
    import torch

    from reachability.day import hour_name
    from tools.bench.common import RESULTS, report, trained_controller, work_folder
    from tools.bench.tube_day import (
        DEFAULT_TRUTH_N,
        N_TRUTH,
        _samples_and_tube,
        held_out_truth,
        kept_rollouts,
    )

    torch.set_num_threads(2)
    model = trained_controller()
    folder = RESULTS / ("tube_day_presets" + ("-quick" if quick else ""))
    day_samples = _samples_and_tube(model, work_folder("tube_day", "reach_day"), quick)[0]
    pre_samples = _preset_samples(model, folder, quick)
    day_tube, day_train_s = _trained(day_samples, folder / "nrt-day", quick)
    pre_tube, pre_train_s = _trained(pre_samples, folder / "nrt-presets", quick)
    names = [hour_name(h, c) for h, c in HELD_OUT]
    held = held_out_truth(day_tube, model, names, 6 if quick else N_TRUTH)
    both = inside(day_tube, inside(pre_tube, list(PRESETS)))
    n_presets = 6 if quick else PRESET_TRUTH_N
    presets = kept_rollouts(day_tube, model, both, n_presets, name=f"presets-n{n_presets}", seed=1)
    rows, per = [], {}
    for label, samples, tube, train_s in (
        ("the day's (Sobol design)", day_samples, day_tube, day_train_s),
        ("the presets'", pre_samples, pre_tube, pre_train_s),
    ):
        between = (
            tube if tube.continuous else tube.anywhere()
        )  # the presets' NRT interpolating between its six
        at_held = inside(between, names)
        h_mean, h_each = mean_iou(between, held, at_held)
        p_mean, p_each = mean_iou(tube, presets, both)
        per[label] = {"held_out": h_each, "presets": p_each, "train_s": train_s, "samples": len(samples)}
        rows.append(
            [
                label,
                len(samples.condition_names),
                len(samples),
                f"{train_s:.0f}",
                f"{h_mean:.3f} ({len(at_held)} of {len(names)})",
                f"{p_mean:.3f} ({len(both)})",
            ]
        )
    ratio = day_train_s / pre_train_s
    extra = {
        "per_nrt": per,
        "train_ratio_day_over_presets": ratio,
        "held_out_truth_n": N_TRUTH if not quick else 6,
        "preset_truth_n": PRESET_TRUTH_N if not quick else 6,
        "held_out_default_truth_n": DEFAULT_TRUTH_N,
        "quick": quick,
    }
    report("tube_day_presets" + ("-quick" if quick else ""), COLUMNS, rows, extra=extra)
    print(f"training time, the day's NRT over the presets': {ratio:.2f}x (target <= 2x)")
    return extra
