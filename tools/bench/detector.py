"""Failure-detector benchmark at the paper's sizes: Table I beside the paper's, training time, latency.

The steps, each resumed from ``runs/bench/detector/`` when the run is stopped and started again (a
folder of the benchmark's old name, ``runs/bench/fd/``, is read when the new one is absent):

1. tubes: policy samples of the default controller on the default 31 x 21 x 31 grid and the
   default NRT (3 x 256, 2,000 steps, rollout supervision), per runway over its six conditions;
   the grid renders (~19 GB per runway) are dropped once sampled;
2. data: ``detector dataset --paper``: 240K train / 40K calibration / 120K test images, states on the
   runway (|px| < B), rendered at 360 x 200 and stored at 180 x 100;
3. the detector, its conformal threshold at alpha = 0.005, Table I beside the paper's, and the
   baselines at equal recall on the same on-runway frames;
4. latency: render, VBC and detector per frame on one core; the pipeline's rate beside the VBC's measured on
   the closed loop (``safety.mitigation.control_rate``), the one from summed latencies kept only as an estimate.

Needs ``runs/controller/controller/model`` (``workbench study studies/controller.toml``) or
``WORKBENCH_CONTROLLER=PATH``. ``--quick``: a smoke run (small grid, 300 NRT steps, 1/100 of the data, 1/10 of the calibration split).
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.outputs import CARD
from airsim.world.conditions import PRESETS

CONDITIONS = tuple(PRESETS)  # all six: morning, evening, night x clear, overcast


def _step_name(name: str) -> str:
    """A step's name; a folder written before the rename says ``fd_data_s`` for ``detector_data_s``."""
    return "detector_" + name[3:] if name.startswith("fd_") else name


class _Clock:
    """Wall time per step, summed over every run that worked on it: a killed run's part is kept.

    ``timings.json`` holds the seconds, ``done.json`` the steps that finished; a finished step
    is not timed again when a later run finds it done. A step that starts over when killed
    (``resumes=False``) keeps only its last run's time.
    """

    def __init__(self, root: Path) -> None:
        self.file, self.done_file = root / "timings.json", root / "done.json"
        timings = json.loads(self.file.read_text()) if self.file.is_file() else {}
        done = json.loads(self.done_file.read_text()) if self.done_file.is_file() else []
        self.timings: dict[str, float] = {_step_name(k): v for k, v in timings.items()}
        self.done: list[str] = [_step_name(k) for k in done]

    @contextmanager
    def step(self, name: str, resumes: bool = True) -> Iterator[None]:
        if not resumes and name not in self.done:
            self.timings.pop(name, None)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if name not in self.done:
                self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
                self.file.write_text(json.dumps(self.timings, indent=1))
        if name not in self.done:
            self.done.append(name)
            self.done_file.write_text(json.dumps(self.done))


def bench_root(quick: bool) -> Path:
    """The benchmark's folder, ``runs/bench/detector[-quick]``; the old ``fd[-quick]`` one while only it exists."""
    from tools.bench.common import work_folder

    suffix = "-quick" if quick else ""
    return work_folder(f"detector{suffix}", f"fd{suffix}")


def _stop_on_term(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # a ``kill`` unwinds like Ctrl-C, so the step's time so far is kept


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
            lambda: det.score(img),
        ):
            fn()
        out = {}
        for name, fn in (
            ("render_ms", lambda: sensor.render_batch(x, "evening-clear")),
            ("vbc_ms", lambda: ctrl.act(x, img)),
            ("detector_ms", lambda: det.score(img)),
        ):
            t0 = time.perf_counter()
            for _ in range(200):
                fn()
            out[name] = 1e3 * (time.perf_counter() - t0) / 200
    finally:
        sensor.close()
    step = out["render_ms"] + out["vbc_ms"]
    out["detector_share_of_step"] = out["detector_ms"] / (step + out["detector_ms"])
    out["summed_rate_ratio"] = step / (step + out["detector_ms"])  # an estimate from summed latencies only
    from safety.mitigation import control_rate

    loop = control_rate(ctrl, det, "KMWH", "evening-clear")  # the closed loop, measured: the figure reported
    out.update(loop_vbc_hz=loop["vbc_hz"], loop_pipeline_hz=loop["pipeline_hz"], rate_ratio=loop["ratio"])
    return out


def _tubes(model: Path, root: Path, quick: bool, clock: _Clock) -> list[Path]:
    """The default NRT of every runway (sampled and trained unless already there); returns their folders."""
    import torch

    from reachability import PolicySamples, TrainConfig, train
    from reachability.vision_samples import sample_policy
    from safety.detector.data import ALL_RUNWAYS
    from tools.bench.common import made_from, stamp_weights

    grid = (11, 3, 11) if quick else (31, 21, 31)
    cfg = TrainConfig(iterations=300) if quick else TrainConfig()
    out = []
    for r in ALL_RUNWAYS:
        pol, tube = root / "policy" / r, root / "tubes" / r
        out.append(tube)
        card = tube / CARD
        same = card.is_file() and json.loads(card.read_text())["training"]["config"] == asdict(cfg)
        if same and made_from(tube, model):  # keyed on the controller's weights, not its path
            continue
        if not ((pol / "samples" / "samples.npz").is_file() and made_from(pol, model)):
            with clock.step(f"policy_sampling_s[{r}]"):
                sample_policy(str(model), r, list(CONDITIONS), pol, grid=grid, workers=2)
                shutil.rmtree(pol / "images")  # the samples keep what the NRT needs
                stamp_weights(pol, model)
        threads = torch.get_num_threads()
        torch.set_num_threads(2)
        try:
            with clock.step(f"nrt_training_s[{r}]"):
                train(
                    PolicySamples.load(pol / "samples"),
                    cfg,
                    out=tube,
                    resume=True,
                    stale="restart",
                    progress=False,
                )
            stamp_weights(tube, model)
        finally:
            torch.set_num_threads(threads)
    return out


def _trained_on(det_path: Path) -> str | None:
    """The digest of the data a saved detector was trained on (None when its card does not say)."""
    from safety.detector import FailureDetector

    return FailureDetector.load(det_path).card.get("training_data", {}).get("digest")  # type: ignore[no-any-return]


def _data_config(quick: bool) -> Any:
    from safety.detector.data import PAPER_SIZES, SplitSpec

    if not quick:
        return PAPER_SIZES
    # 1/100 of the images, but 1/10 of the calibration split: alpha = 0.005 needs 199 on-runway failures
    shrink = {"train": 100, "calib": 10, "test": 100}
    update = {}
    for k, d in shrink.items():
        v = getattr(PAPER_SIZES, k)
        update[k] = SplitSpec(runways=v.runways, conditions=v.conditions, n=v.n // d)
    return PAPER_SIZES.model_copy(update=update)


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run); returns the JSON it writes."""
    from airsim.taxinet import load
    from safety.detector import (
        DetectorConfig,
        DetectorTrainConfig,
        FailureDetector,
        build_detector_data,
        calibrate_from_data,
        evaluate_detector,
        fit_baselines,
        train_from_data,
    )
    from tools.bench.common import report, trained_controller
    from tools.costs import disk_bytes
    from tools.detector_report import detector_report

    model = trained_controller()
    root = bench_root(quick)
    root.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, _stop_on_term)
    clock = _Clock(root)
    tubes = _tubes(model, root, quick, clock)
    cfg = DetectorConfig(label_map=("KATL", "evening-clear"))
    with clock.step("detector_data_s"):
        data = build_detector_data(tubes, root / "data", _data_config(quick), workers=2, controller=model)
    det_path = root / "detector" / "detector.pt"
    if not det_path.is_file() or _trained_on(det_path) != data.digest:  # labels of other tubes: train again
        with clock.step("detector_training_s", resumes=False):
            train_from_data(data.path, det_path, DetectorTrainConfig(), overwrite=True)  # the benchmark's own
    _, th = calibrate_from_data(det_path, data.path, cfg.alpha)
    with clock.step("baselines_fit_s"):
        base = fit_baselines(model, root / "baselines", ensemble_epochs=5 if quick else None, overwrite=True)
    timings = clock.timings
    ev = evaluate_detector(det_path, data.path, cfg, controller=model, baselines=base)
    res = detector_report(ev, root / "eval")
    lat = _latency(FailureDetector.load(det_path), load(model))
    table = next(t for t in res.tables if t[0].startswith("Table I"))
    extra = {
        "timings_s": timings,
        "latency": lat,
        "threshold": th.to_json(),
        "metrics": res.metrics,
        "tables": res.tables,
        "sizes": data.manifest["counts"],
        "disk_gb": round(disk_bytes(root / "data") / 1e9, 2),
        "quick": quick,
    }
    report(
        "detector-quick" if quick else "detector", list(table[1]), [list(r) for r in table[2]], extra=extra
    )
    summary = [[k, round(v, 1)] for k, v in timings.items()]
    summary += [
        ["detector data on disk [GB]", extra["disk_gb"]],
        ["detector latency [ms / frame, 1 core]", round(lat["detector_ms"], 3)],
        ["VBC latency [ms / frame]", round(lat["vbc_ms"], 3)],
        ["render [ms / frame]", round(lat["render_ms"], 3)],
        ["pipeline rate / VBC rate, measured closed loop", round(lat["rate_ratio"], 3)],
        ["(the same from summed latencies, an estimate)", round(lat["summed_rate_ratio"], 3)],
        ["AUROC (test, on runway)", res.metrics["auroc"]],
        ["AUROC, mean over the runway x cloud groups", table[2][-1][-1]],
        ["recall offline CP (test, on runway)", res.metrics["recall_offline_cp"]],
        ["false alarm offline CP (test, on runway)", res.metrics["false_alarm_offline_cp"]],
    ]
    report("detector_summary-quick" if quick else "detector_summary", ["measure", "value"], summary)
    return extra
