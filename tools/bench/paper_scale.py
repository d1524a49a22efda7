"""Paper-scale cost: every stage of ``studies/paper.toml`` at its sizes, from unit costs timed here.

Nothing here runs at the paper's scale (on 2 cores its NRTs alone would take weeks): each unit
cost is measured in a short run on this machine, then multiplied by the counts the paper study's
config gives (every row says which). The unit costs:

* renders to disk, images/s: two 2-worker ``render_dataset`` runs (256 and 1,536 images), their
  difference (the pool's start-up left out);
* renders in memory with a network over them, samples/s: two 2-worker ``sample_policy`` runs
  (256 and 1,536 samples), their difference; and the stored bytes of a sample and of a pixel;
* vision-in-the-loop steps/s: 64 aircraft for 2 s with the CNN controller, one process;
* one NRT step of each preset the studies use (the paper's: 3 x 512, 65,536 collocation +
  65,536 supervised points): the difference of two short runs after a warm-up, so setup is
  not counted;
* controller training, s per image once (features) and per epoch: the studies' arch's recipe on the 1,536
  renders for 1 and 3 epochs;
* detector training, likewise: ``train_detector`` on the same renders.

Writes ``runs/bench/paper_scale.json`` and, with the model's error on the measured runs
(``WORKBENCH_RUN``, default ``runs/quickstart``, and the paper-cpu run's documented costs),
``runs/bench/cost_model_error.json``. The paper's own times (one GPU workstation) come from its
compute table (docs/paper.md).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench.common import report
from tools.cost_model import (
    STAGES,
    measured_stages,
    prediction_errors,
    stage_costs,
    stage_disk_bytes,
    stage_seconds,
)

ROOT = Path(__file__).resolve().parents[2]
N_RENDER = 1536  # images of the larger render (the training measurements use it) ...
N_SMALL = 256  # ... and of the smaller one: their difference excludes the pool's start-up


def _render_rate(tmp: Path) -> float:
    """Images/s of a 2-worker ``render_dataset`` past its start-up: the difference of two sizes."""
    from airsim.datasets import DatasetConfig, StatesSpec, render_dataset

    def timed(n: int) -> float:
        cfg = DatasetConfig(
            runways=("KMWH",),
            conditions=("morning-clear", "night-clear"),
            states=StatesSpec(n=n // 2),
            resolution=(360, 200),
            seed=0,
        )
        return render_dataset(cfg, tmp / f"data{n}", workers=2, progress=False).seconds

    return (N_RENDER - N_SMALL) / (timed(N_RENDER) - timed(N_SMALL))


def _loop_rate() -> float:
    import torch

    import airsim
    from airsim.loop import rollout
    from airsim.taxinet import VisionController, build

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(-8, 8, 64), rng.uniform(100, 200, 64), rng.uniform(-15, 15, 64)])
    ctrl = VisionController(build("cnn"))
    with airsim.Sensor("KMWH") as sensor:
        rollout.run(ctrl, "KMWH", "morning-clear", starts[:4], horizon=0.3, sensor=sensor)
        t = time.perf_counter()
        traj = rollout.run(ctrl, "KMWH", "morning-clear", starts, horizon=2.0, sensor=sensor)
        return int(np.isfinite(traj.controls).sum()) / (time.perf_counter() - t)


def _nrt_step(preset: Any, device: str = "cpu") -> float:
    """Seconds of one full-horizon NRT step of ``preset``: the difference of two short runs after a
    warm-up run (a process's first training pays a one-time cost of seconds, which inflated the
    step three-fold when it fell into the longer run), over 3 steps of the paper's size, 20 else."""
    from airsim.taxinet import TrueStateController
    from reachability import sample_state_policy, train
    from reachability.nrt_config import TrainConfig

    samples = sample_state_policy(
        TrueStateController(), "KMWH", ["morning-clear", "night-clear"], grid=(21, 5, 21)
    )
    cfg = replace(
        TrainConfig(**preset), pretrain_fraction=0.0, device=device
    )  # every step a full-horizon one
    span = 3 if cfg.hidden >= 512 else 20

    def timed(k: int) -> float:
        t = time.perf_counter()
        train(samples, cfg, progress=False, stop_at=k)
        return time.perf_counter() - t

    timed(1)  # the warm-up
    short = timed(2)
    return (timed(2 + span) - short) / span


def _per_image_epoch(fit: Any, n: int, epochs: int = 5) -> tuple[float, float]:
    """Seconds per image of ``fit(epochs)`` on ``n`` images: (once, per epoch), from 1 and ``epochs`` epochs after a
    warm-up fit (a process's first training pays one-time costs that would make the longer fit look cheap)."""
    fit(1)  # the warm-up
    t = time.perf_counter()
    fit(1)
    one = time.perf_counter() - t
    t = time.perf_counter()
    fit(epochs)
    per_epoch = max((time.perf_counter() - t - one) / ((epochs - 1) * n), 0.0)
    return max(one / n - per_epoch, 0.0), per_epoch


def _controller_cost(
    data: Path, out: Path, device: str = "cpu", arch: str = "taxinet"
) -> tuple[float, float]:
    from airsim.taxinet.recipe import recipe, train_from_dataset

    def fit(epochs: int) -> None:
        cfg = replace(recipe(arch, epochs=epochs), device=device)
        train_from_dataset(data, out / f"c{epochs}", cfg, progress=False, overwrite=True)  # a timing scratch

    return _per_image_epoch(fit, N_RENDER)


def _detector_cost(data: Path, device: str = "cpu") -> tuple[float, float]:
    from airsim.datasets import Dataset
    from safety.detector import DetectorTrainConfig, detector_inputs, train_detector

    x = detector_inputs(Dataset(data).images[:])
    y = (np.arange(len(x)) % 3 == 0).astype(np.int8)  # labels do not change the cost

    def fit(epochs: int) -> None:
        train_detector(x, y, DetectorTrainConfig(epochs=epochs, device=device), progress=False)

    return _per_image_epoch(fit, len(x))


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds < 48 * 3600 else f"{seconds / 86400:.0f} days"


def _sample_rate(tmp: Path) -> tuple[float, float]:
    """Policy samples/s in memory (2 workers, an untrained CNN over the renders) past the start-up, and bytes a sample."""
    import torch

    from airsim.taxinet import build, save
    from reachability.vision_samples import sample_policy
    from tools.costs import disk_bytes

    torch.manual_seed(0)
    model = save(build("cnn"), tmp / "cnn")

    def timed(grid: tuple[int, int, int]) -> tuple[float, int, float]:
        t = time.perf_counter()
        out = tmp / "samples{}".format("x".join(map(str, grid)))
        n = len(
            sample_policy(model, "KMWH", ["morning-clear", "night-clear"], out, grid=grid, progress=False)
        )
        return time.perf_counter() - t, n, disk_bytes(out / "samples") / n

    t_small, n_small, _ = timed((8, 2, 8))  # 256 samples
    t_big, n_big, per = timed((16, 4, 12))  # 1,536
    return (n_big - n_small) / (t_big - t_small), per


# the paper-cpu run's measured stages (docs/paper-scale.md, 2026-12-17, 2-core AMD EPYC, images kept):
# seconds and bytes of its report's cost table
PAPER_CPU_MEASURED = {
    "render": (97.0, 5.4e9),
    "controller": (132.0, 0.0),
    "rollouts": (144.0, 0.0),
    "policy": (168.0, 8.0e9),
    "tube": (876.0, 0.0),
    "detector": (1860.0, 14.6e9),
    "mitigation": (750.0, 0.0),
    "retrain": (1338.0, 1.4e9),
}
# the NRT preset that run trained with (the study's is "paper-cpu" since 2026-12-25)
PAPER_CPU_MEASURED_PRESET = "fast"


def _with_preset(study: dict[str, Any], preset: str) -> dict[str, Any]:
    """``study`` with its tube (and so every later NRT) trained at ``preset``."""
    return {**study, "tube": study["tube"].model_copy(update={"preset": preset})}


def _kept(study: dict[str, Any]) -> dict[str, Any]:
    """``study`` with every policy render kept, as the measured runs of 2026-12-17/18 had it."""
    return {**study, "policy": study["policy"].model_copy(update={"images": "all"})}


def _errors(
    study: dict[str, Any], unit: dict[str, float], measured: dict[str, tuple[float, float]]
) -> list[list[Any]]:
    """Rows (stage, predicted s, measured s, error %) of the model on a measured run of ``study``, and the total."""
    pred = stage_seconds(stage_costs(_kept(study), unit))
    meas = {k: v[0] for k, v in measured.items()}
    err = prediction_errors(pred, meas)
    rows = [[s, round(pred[s], 1), round(meas[s], 1), round(100 * err[s], 1)] for s in STAGES if s in err]
    both = [s for s in STAGES if s in err]
    rows.append(
        [
            "all",
            round(sum(pred[s] for s in both), 1),
            round(sum(meas[s] for s in both), 1),
            round(100 * err["all"], 1),
        ]
    )
    return rows


def _run(tmp: Path) -> dict[str, Any]:
    import json
    import os

    from reachability.nrt_config import PRESETS
    from tools.costs import disk_bytes
    from tools.study import load_study

    studies: dict[str, dict[str, Any]] = {
        name: dict(load_study(ROOT / "studies" / f"{name}.toml").configs)
        for name in ("paper", "paper-cpu", "quickstart")
    }
    unit = {"render_ips": _render_rate(tmp), "loop_steps_per_s": _loop_rate()}
    data = tmp / f"data{N_RENDER}"
    unit["image_bytes_per_pixel"] = disk_bytes(data) / (N_RENDER * 360 * 200)
    unit["sample_ips"], unit["sample_bytes"] = _sample_rate(tmp)
    for preset in sorted({s["tube"].preset for s in studies.values()} | {"paper"}):  # "paper": the GPU's
        unit[f"nrt_step_s[{preset}]"] = _nrt_step(PRESETS[preset])
    arch = studies["paper"]["controller"].arch  # the studies' controller (all three train the same arch)
    unit["controller_s_per_image"], unit["controller_s_per_image_epoch"] = _controller_cost(
        data, tmp, arch=arch
    )
    unit["detector_s_per_image"], unit["detector_s_per_image_epoch"] = _detector_cost(data)
    paper_rows = stage_costs(studies["paper"], unit)
    for row, theirs in zip(paper_rows, PAPER_TIMES, strict=True):
        row.append(theirs)
    disk = stage_disk_bytes(studies["paper"], unit)
    # the same study with DeepReach's NRTs, on this CPU
    paper_preset_s = stage_costs(_with_preset(studies["paper"], "paper"), unit)[-1][2]
    report(
        "paper_scale",
        ["stage", "paper study's size", "2 cores (this machine)", "how", "paper (one GPU)"],
        [[a, b, _hours(float(s)), how, paper] for a, b, s, how, paper in paper_rows],
        extra={
            "unit_costs": unit,
            "seconds": {r[0]: float(r[2]) for r in paper_rows},
            "stage_seconds": stage_seconds(paper_rows),
            "stage_disk_bytes": disk,
            "total_s_with_the_paper_preset": float(paper_preset_s),
        },
    )
    print(
        f"paper.toml: {_hours(float(paper_rows[-1][2]))} with its tube preset, {_hours(float(paper_preset_s))} with 'paper'"
    )
    run_dir = Path(os.environ.get("WORKBENCH_RUN", "runs/quickstart"))
    # each measured run costed as it ran: paper-cpu with the preset of that run
    errors = {
        "paper-cpu": _errors(
            _with_preset(studies["paper-cpu"], PAPER_CPU_MEASURED_PRESET), unit, PAPER_CPU_MEASURED
        )
    }
    if (run_dir / "metrics.json").is_file():
        measured = measured_stages(json.loads((run_dir / "metrics.json").read_text()))
        errors["quickstart"] = _errors(studies["quickstart"], unit, measured)
    report(
        "cost_model_error",
        ["study", "stage", "predicted s", "measured s", "error %"],
        [[name, *row] for name, rows in errors.items() for row in rows],
        extra={"unit_costs": unit},
    )
    return {
        "unit_costs": unit,
        "total_s": paper_rows[-1][2],
        "disk_bytes": sum(disk.values()),
        "errors": errors,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Time the unit costs in a scratch folder (removed afterwards: ~260 MB of renders), then cost the studies."""
    import shutil

    tmp = Path(tempfile.mkdtemp(prefix="bench-paper-"))
    try:
        return _run(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# the paper's own times per row of ``stage_costs`` (its compute table, docs/paper.md)
PAPER_TIMES = (
    "(X-Plane)", "", "", "~13 h", "~2 h", "", "", "~1.5 h (30 epochs, GPU)", "", "", "", "", "", "",
    "~15 h for the NRT, ~1.5 h for the detector",
)  # fmt: skip
