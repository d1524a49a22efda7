"""Failure-detector benchmark: Table I at the default size, training time, and inference latency.

Builds what the paper's split needs with the default controller: policy samples and an NRT
per runway over its six conditions (21 x 5 x 21 grid, 3 x 128 NRT, 1,000 steps), the
default FD data (train KMWH, KATL, PAEI by morning and night; test all five runways at
evening; in-distribution calibration failures), the detector, its conformal threshold,
Table I, and the baselines at equal recall. Also the detector's latency per image on one
core and its share of a control step (render + VBC + detector).

Needs ``runs/controller/controller/model`` (``workbench study studies/controller.toml``) or
``WORKBENCH_CONTROLLER=PATH``. Everything is kept in ``runs/bench/fd/`` and resumed.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from airsim.environment import PRESETS

CONDITIONS = tuple(PRESETS)  # all six: morning, evening, night x clear, overcast
# the paper's figures quoted in the issue (its Table I itself is not reproduced here: no copy of its values)
PAPER_NOTE = "paper: 240K/40K/120K images; recall guaranteed >= 1 - alpha in distribution; see README"


def _latency(det: Any, ctrl: Any) -> dict[str, float]:
    import torch

    from airsim import Sensor

    torch.set_num_threads(1)
    sensor = Sensor("KMWH")
    try:
        x = np.array([[1.0, 120.0, 3.0]])
        img = sensor.render_batch(x, "evening-clear")
        for fn in (
            lambda: sensor.render_batch(x, "evening-clear"),
            lambda: ctrl.act(x, img),
            lambda: det.flag(img),
        ):
            fn()
        out = {}
        for name, fn in (
            ("render_ms", lambda: sensor.render_batch(x, "evening-clear")),
            ("vbc_ms", lambda: ctrl.act(x, img)),
            ("detector_ms", lambda: det.flag(img)),
        ):
            t0 = time.perf_counter()
            for _ in range(200):
                fn()
            out[name] = 1e3 * (time.perf_counter() - t0) / 200
    finally:
        sensor.close()
    out["detector_share_of_step"] = out["detector_ms"] / (
        out["render_ms"] + out["vbc_ms"] + out["detector_ms"]
    )
    return out


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run) as one protocol read top-down, each step used once
    (long on purpose: the module docstring lists the steps); returns the JSON it writes."""
    import torch

    from airsim.taxinet import load
    from reachability import TrainConfig, train
    from reachability.vision_samples import sample_policy
    from safety.baselines import fit_baselines
    from safety.detector import FailureDetector, FDTrainConfig
    from safety.fd_data import ALL_RUNWAYS, FDDataConfig, SplitSpec, build_fd_data
    from safety.fd_fit import calibrate_fd, train_fd
    from tools.bench.common import RESULTS, report, trained_controller
    from tools.stages.detector import evaluate_fd

    model = trained_controller()
    root = RESULTS / "fd"
    grid = (11, 3, 11) if quick else (21, 5, 21)
    iters = 300 if quick else 1000
    timings: dict[str, float] = {}
    tubes = []
    t0 = time.perf_counter()
    for r in ALL_RUNWAYS:
        sample_policy(
            str(model), r, list(CONDITIONS), root / "policy" / r, grid=grid, workers=2, overwrite=True
        )
    timings["policy_sampling_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        from reachability import PolicySamples

        for r in ALL_RUNWAYS:
            s = PolicySamples.load(root / "policy" / r / "samples")
            train(
                s,
                TrainConfig(hidden=128, lr=1e-3, iterations=iters),  # the fast NRT: tubes for labels
                out=root / "tubes" / r,
                resume=True,
                stale="restart",
                progress=False,
            )
            tubes.append(root / "tubes" / r)
    finally:
        torch.set_num_threads(threads)
    timings["nrt_training_s"] = time.perf_counter() - t0
    cfg = FDDataConfig()
    if quick:
        cfg = FDDataConfig(
            train=SplitSpec(runways=cfg.train.runways, conditions=cfg.train.conditions, n=150),
            calib=SplitSpec(runways=cfg.calib.runways, conditions=cfg.calib.conditions, n=60),
            test=SplitSpec(runways=cfg.test.runways, conditions=cfg.test.conditions, n=60),
        )
    t0 = time.perf_counter()
    data = build_fd_data(tubes, root / "data", cfg, workers=2, overwrite=True)
    timings["fd_data_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    path, _ = train_fd(data.path, root / "detector", FDTrainConfig())
    timings["fd_training_s"] = time.perf_counter() - t0
    _, th = calibrate_fd(path, data.path, 0.05)
    t0 = time.perf_counter()
    base = fit_baselines(model, root / "baselines", ensemble_epochs=5 if quick else None)
    timings["baselines_fit_s"] = time.perf_counter() - t0
    res = evaluate_fd(
        path,
        data.path,
        root / "eval",
        0.05,
        controller=model,
        baselines=base,
        label_map=("KATL", "evening-clear"),
    )
    lat = _latency(FailureDetector.load(path), load(model))
    table = next(t for t in res.tables if t[0].startswith("Table I"))
    rows = [list(r) for r in table[2]]
    report(
        "fd",
        list(table[1]),
        rows,
        extra={
            "timings_s": timings,
            "latency": lat,
            "threshold": th.to_json(),
            "metrics": res.metrics,
            "comparison": next((t for t in res.tables if t[0].startswith("detectors at equal recall")), None),
            "sizes": {k: v for k, v in data.manifest["counts"].items()},
            "paper": PAPER_NOTE,
            "quick": quick,
        },
    )
    summary = [
        ["policy sampling (5 runways x 6 conditions)", round(timings["policy_sampling_s"], 1)],
        ["NRT training (5 tubes)", round(timings["nrt_training_s"], 1)],
        ["FD data rendering", round(timings["fd_data_s"], 1)],
        ["FD training", round(timings["fd_training_s"], 1)],
        ["baselines (ensemble + SCOD)", round(timings["baselines_fit_s"], 1)],
        ["detector latency [ms / image, 1 core]", round(lat["detector_ms"], 3)],
        ["VBC latency [ms / image]", round(lat["vbc_ms"], 3)],
        ["render [ms / image]", round(lat["render_ms"], 3)],
        ["detector share of a control step", round(lat["detector_share_of_step"], 3)],
        ["AUROC (test)", res.metrics["auroc"]],
        ["recall offline CP (test)", res.metrics["recall_offline_cp"]],
        ["false alarm offline CP (test)", res.metrics["false_alarm_offline_cp"]],
    ]
    report("fd_summary", ["measure", "value"], summary)
    return {"timings": timings, "latency": lat, "metrics": res.metrics}
