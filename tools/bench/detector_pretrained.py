"""Pretrained detector benchmark: the compact detector, the ImageNet EfficientNet-Lite0 one and its compact student.

It reads a finished study run (``WORKBENCH_RUN``, default ``runs/quickstart``: its controller, its KMWH
tube and its detector data: train 6,000 frames by morning and night, calib 18,000, test 800 at the
unseen evening) and adds, in ``runs/bench/detector_pretrained/``, the runways no detector trained on:
KEWR, KSFO and KBOS (the sixth runway, made for it) at ``evening-clear``, each with its own tube (policy samples on a 21 x 5 x 21 grid and
the quickstart's NRT) and ``UNSEEN_N`` uniform on-runway frames labelled by it. Both detectors are
trained on the same train split, calibrated at alpha = 0.005 on the same failures, and scored on
the same frames. The student is a compact detector fitted to the EfficientNet's scores over the train
split and ``EXTRA_N`` unlabelled frames per runway of KATL and PAEI under four conditions (no tube
needed), then calibrated itself. Per detector: Table I on the evening test, AUROC pooled and per
group, the unseen runways' own Table I (the same offline threshold), training time, latency per
frame (one core) and the closed-loop control rate against the VBC's. Needs the ``[pretrained]``
extra. ``--quick``: a fifth of the frames, 1 epoch.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

UNSEEN = ("KEWR", "KSFO", "KBOS")  # KBOS: the sixth runway, made for this table (no stage trains on it)
UNSEEN_CONDITION = "evening-clear"
UNSEEN_N = 400  # on-runway frames per unseen runway
GRID = (21, 5, 21)  # the quickstart's policy grid
ALPHA = 0.005
EXTRA_RUNWAYS = (
    "KATL",
    "PAEI",
)  # the student's unlabelled renders: runways with no tube (KEWR, KSFO, KBOS stay unseen)
EXTRA_CONDITIONS = ("morning-clear", "evening-clear", "evening-overcast", "night-clear")
EXTRA_N = 400  # unlabelled states per extra runway, each under every extra condition
EFFNET_EPOCHS = 4  # of the cached-feature fine-tuning (the compact detector: its 8)
SUMMARY_COLUMNS = [
    "detector",
    "training [s]",
    "AUROC KMWH evening",
    "AUROC unseen (pooled)",
    *[f"AUROC {r}" for r in UNSEEN],
    "ms / frame (1 core)",
    "pipeline / VBC rate (closed loop)",
]


def runway_tubes(
    controller: Path, root: Path, runways: tuple[str, ...], conditions: tuple[str, ...]
) -> list[Path]:
    """The NRT of each of ``runways`` over ``conditions``, as the quickstart trains its own (policy samples on
    ``GRID``, 600 steps of the fast preset), in ``root/tubes/<runway>``; kept when made from the same weights."""
    import torch

    from reachability import PolicySamples, TrainConfig, train
    from reachability.vision_samples import sample_policy
    from tools.bench.common import made_from, stamp_weights

    out = []
    for r in runways:
        pol, tube = root / "policy" / r, root / "tubes" / r
        out.append(tube)
        if made_from(tube, controller):
            continue
        if not made_from(pol, controller):
            sample_policy(str(controller), r, list(conditions), pol, grid=GRID, workers=2, overwrite=True)
            stamp_weights(pol, controller)
        torch.set_num_threads(2)
        cfg = TrainConfig.preset("fast", iterations=600, points=2048, supervise_points=2048)
        train(
            PolicySamples.load(pol / "samples"), cfg, out=tube, resume=True, stale="restart", progress=False
        )
        stamp_weights(tube, controller)
    return out


def _unseen_tubes(controller: Path, root: Path) -> list[Path]:
    """The NRT of each unseen runway at ``UNSEEN_CONDITION``, as the quickstart trains its own (kept when made)."""
    return runway_tubes(controller, root, UNSEEN, (UNSEEN_CONDITION,))


def _unseen_frames(tubes: list[Path], root: Path, n: int) -> Any:
    """Uniform on-runway frames of the unseen runways at ``UNSEEN_CONDITION``, with their tube labels."""
    from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
    from safety.detector.data import Split, label_rows, load_tubes

    cfg = DatasetConfig(
        runways=UNSEEN,
        conditions=(UNSEEN_CONDITION,),
        states=StatesSpec(mode="uniform", n=n, px_extent="runway"),
        seed=7,
    )
    render_dataset(cfg, root / f"unseen-{n}", workers=2, overwrite=True, progress=False)
    ds = Dataset(root / f"unseen-{n}")
    values, labels = label_rows(ds, load_tubes(tubes))
    return Split("unseen", ds, labels, values)


def fit(name: str, cfg: Any, data: Any, rows: np.ndarray, out: Path) -> tuple[Path, float]:
    """Train ``cfg`` on the train split's ``rows``, calibrate it on the calib failures; (its path, training seconds)."""
    from safety.detector import calibrate_from_data, train_detector
    from safety.detector.data import dataset_inputs

    tr = data.split("train")
    t0 = time.perf_counter()
    x = dataset_inputs(tr.dataset, rows, size=cfg.input_size)
    det, _ = train_detector(x, tr.labels[rows], cfg, progress=False)
    seconds = time.perf_counter() - t0
    det.card["training_data"] = {"path": str(data.path.resolve()), "digest": data.digest, "rows": len(rows)}
    path = det.save(out / name, overwrite=True)
    calibrate_from_data(path, data.path, ALPHA)
    return path, seconds


def student(
    teacher: Path,
    data: Any,
    rows: np.ndarray,
    root: Path,
    n_extra: int,
    extra_runways: tuple[str, ...] = EXTRA_RUNWAYS,
) -> tuple[Path, float]:
    """A compact student of the teacher's scores over the train split's ``rows`` and ``n_extra`` unlabelled frames per
    ``extra_runways`` x ``EXTRA_CONDITIONS``, calibrated itself; (its path, seconds of scoring and training)."""
    from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
    from safety.detector.distil import student_from_data

    cfg = DatasetConfig(
        runways=extra_runways,
        conditions=EXTRA_CONDITIONS,
        states=StatesSpec(mode="uniform", n=n_extra, px_extent="runway"),
        seed=11,
    )
    render_dataset(cfg, root / f"unlabelled-{n_extra}", workers=2, overwrite=True, progress=False)
    extra = Dataset(root / f"unlabelled-{n_extra}")
    return student_from_data(
        teacher, data.path, root / "student", rows=rows, extra=extra, alpha=ALPHA, overwrite=True
    )


def _latency(det: Any, ctrl: Any) -> dict[str, float]:
    """The detector's scoring time of one camera frame on one core, and the measured closed-loop control rates."""
    import torch

    from airsim import Sensor
    from safety.mitigation import control_rate

    torch.set_num_threads(1)
    sensor = Sensor("KMWH")
    try:
        img = sensor.render_batch(np.array([[1.0, 120.0, 3.0]]), UNSEEN_CONDITION)
    finally:
        sensor.close()
    det.score(img)
    t0 = time.perf_counter()
    for _ in range(50):
        det.score(img)
    ms = 1e3 * (time.perf_counter() - t0) / 50
    loop = control_rate(ctrl, det, "KMWH", UNSEEN_CONDITION, frames=100)
    torch.set_num_threads(2)
    return {
        "detector_ms": ms,
        "vbc_hz": loop["vbc_hz"],
        "pipeline_hz": loop["pipeline_hz"],
        "rate_ratio": loop["ratio"],
    }


def _unseen_table(det: Any, unseen: Any, calib_failures: np.ndarray) -> Any:
    """Table I of the unseen runways' frames, at the offline threshold of the same calibration failures."""
    from safety.detector.data import score_rows
    from safety.detector.table_one import table_one

    scores = score_rows(det.score, unseen.dataset, np.arange(len(unseen.labels)))
    return table_one(scores, unseen.labels, unseen.groups(), calib_failures, ALPHA, repeats=1)


def _trained(
    name: str, cfgs: dict[str, Any], quick: bool, data: Any, rows: np.ndarray, root: Path
) -> tuple[Any, Path, float]:
    """The detector ``name`` (one of ``cfgs``, or the student of the effnet-lite0 teacher trained before it)
    trained and calibrated; (its training config, its path, training seconds)."""
    from safety.detector import DetectorTrainConfig

    if name == "student":  # of the effnet-lite0 teacher just trained
        path, train_s = student(root / "effnet-lite0", data, rows, root, EXTRA_N // (5 if quick else 1))
        return DetectorTrainConfig.preset("compact"), path, train_s
    path, train_s = fit(name, cfgs[name], data, rows, root)
    return cfgs[name], path, train_s


def _scored(path: Path, data: Any, unseen: Any, ctrl: Any) -> tuple[Any, Any, dict[str, float]]:
    """A calibrated detector on the evening test (its evaluation), on the unseen runways (Table I) and in the
    closed loop (its latency and control rates)."""
    from safety.detector import DetectorConfig, FailureDetector, evaluate_detector

    ev = evaluate_detector(path, data.path, DetectorConfig(alpha=ALPHA))
    det = FailureDetector.load(path)
    uns = _unseen_table(det, unseen, ev.scores.calib_failures)
    return ev, uns, _latency(det, ctrl)


def _summary_row(name: str, train_s: float, ev: Any, uns: Any, lat: dict[str, float]) -> list[Any]:
    """The summary table's row of one detector (``SUMMARY_COLUMNS``)."""
    return [
        name,
        round(train_s, 1),
        ev.table.summary["auroc"],
        uns.summary["auroc"],
        *[r["auroc"] for r in uns.rows],
        round(lat["detector_ms"], 2),
        round(lat["rate_ratio"], 3),
    ]


def bench_setup(name: str, quick: bool, stage: str, artifact: str) -> tuple[Path, dict[str, Path], Path]:
    """What a pretrained-detector benchmark starts from: the ``[pretrained]`` extra (or its one-line error before any
    work), two threads, the study run's (``WORKBENCH_RUN``) controller and ``stage``'s ``artifact``; returns the
    controller, the artifacts and the benchmark's folder (made)."""
    import torch

    from safety.detector.efficientnet_lite import weights_path
    from tools.bench.common import RESULTS, study_artifacts

    weights_path()
    torch.set_num_threads(2)
    run_dir = Path(os.environ.get("WORKBENCH_RUN", "runs/quickstart"))
    art = study_artifacts(run_dir, {"controller": "model", stage: artifact})
    root = RESULTS / (name + ("-quick" if quick else ""))
    root.mkdir(parents=True, exist_ok=True)
    return art["controller"].with_suffix(""), art, root


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run); returns the JSON it writes."""

    from airsim.taxinet import load
    from safety.detector import DetectorData, DetectorTrainConfig
    from safety.detector.table_one import TableOne
    from tools.bench.common import report, timed

    controller, art, root = bench_setup("detector_pretrained", quick, "detector", "data")
    unseen, unseen_s = timed(
        lambda: _unseen_frames(_unseen_tubes(controller, root), root, UNSEEN_N // (5 if quick else 1))
    )
    data = DetectorData(art["detector"])
    rows = np.arange(0, len(data.split("train").labels), 5 if quick else 1)
    ctrl = load(controller)
    cfgs = {
        "compact": DetectorTrainConfig.preset("compact", epochs=1 if quick else None),
        "effnet-lite0": DetectorTrainConfig.preset("effnet-lite0", epochs=1 if quick else EFFNET_EPOCHS),
    }
    seen_rows, unseen_rows, summary, per = [], [], [], {}
    for name in (*cfgs, "student"):
        cfg, path, train_s = _trained(name, cfgs, quick, data, rows, root)
        ev, uns, lat = _scored(path, data, unseen, ctrl)
        seen_rows += [[name, *r] for r in ev.table.table()]
        unseen_rows += [[name, *r] for r in uns.table()]
        per[name] = {
            "config": cfg.model_dump(mode="json"),
            "train_s": train_s,
            "latency": lat,
            "seen": ev.table.summary,
            "unseen": uns.summary,
            "threshold": ev.table.offline.to_json(),
        }
        summary.append(_summary_row(name, train_s, ev, uns, lat))
    extra = {"per_detector": per, "unseen_s": unseen_s, "train_rows": len(rows), "quick": quick}
    suffix = "-quick" if quick else ""
    cols = ["detector", *TableOne.COLUMNS]
    report(f"detector_pretrained{suffix}", cols, seen_rows, extra=extra)
    report(f"detector_pretrained_unseen{suffix}", cols, unseen_rows)
    report(f"detector_pretrained_summary{suffix}", SUMMARY_COLUMNS, summary)
    return extra
