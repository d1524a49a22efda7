"""The cost model of a study: each stage's time and disk from its config's counts times unit costs measured here.

A stage's time is the sum of its parts (renders, trainings, NRT steps, rollouts), each a count the
study's config gives times one unit cost (``UNITS``), timed by ``python -m tools.bench paper_scale``
on this machine; a stage's disk is its stored images (pixels x bytes a pixel) and samples. Nothing
else is counted (start-ups, figures, evaluations), so a small study's stages come out short: the
model's error on measured runs (``prediction_errors`` against a run's ``metrics.json``) is reported
beside every prediction. ``preview`` and ``explain`` are not modelled (seconds at any size).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

UNITS = {  # what each unit cost is; the benchmark measures each one
    "render_ips": "renders/s to disk, 2 workers, past their start-up",
    "sample_ips": "renders/s in memory with a network run over them (policy samples), 2 workers",
    "loop_steps_per_s": "closed-loop steps/s, the camera in the loop, one process",
    "nrt_step_s[P]": "seconds of one full-horizon NRT step of preset P",
    "controller_s_per_image": "controller training: seconds an image once (its features)",
    "controller_s_per_image_epoch": "controller training: seconds an image and epoch",
    "detector_s_per_image": "detector training: seconds an image once",
    "detector_s_per_image_epoch": "detector training: seconds an image and epoch",
    "image_bytes_per_pixel": "stored bytes of a render per pixel (compressed)",
    "sample_bytes": "stored bytes of a policy sample without its render",
}
STAGES = ("render", "controller", "rollouts", "policy", "tube", "detector", "mitigation", "retrain")
_PART_STAGE = {"policy samples": "policy"}  # a part is named "<stage>: <what>", or by its stage alone


def stage_of(part: str) -> str:
    """The study stage a row of ``stage_costs`` belongs to."""
    name = part.split(":")[0]
    return _PART_STAGE.get(name, name)


def _policy_cost(pol: Any, conds: int, unit: Mapping[str, float]) -> tuple[int, int, bool, float]:
    """(main grid renders, all renders, whether renders are kept, seconds) of the policy stage."""
    main_grid = int(np.prod(pol.grid)) * conds  # a retrained controller is sampled on these renders
    grid = main_grid + (int(np.prod(pol.independent_grid)) * conds if pol.independent_grid else 0)
    kept = pol.images == "all"  # renders to disk; else in memory, and rendered again where needed
    if kept:
        return main_grid, grid, kept, main_grid / unit["render_ips"] + (grid - main_grid) / unit["sample_ips"]
    return main_grid, grid, kept, grid / unit["sample_ips"]


def _rollout_counts(tube: Any, mit: Any, conds: int) -> tuple[int, int]:
    """Trajectories of the tube's verification and of the mitigation stage (with the GPS tube's calibration)."""
    tube_n = conds * (tube.verify_n + tube.calibrate_n + (tube.calibrate_verify_n or tube.calibrate_n))
    mit_n = conds * (mit.verify_n + mit.speed_calibrate_n + mit.speed_verify_n + 3 * mit.rollouts_n)
    return tube_n, mit_n + (conds * (mit.calibrate_n + mit.verify_n) if mit.calibrate_n else 0)


def stage_costs(study: Mapping[str, Any], unit: Mapping[str, float]) -> list[list[Any]]:
    """Rows (stage, size, seconds, how) of a study's configs at the ``unit`` costs; the last row the total.

    ``unit["nrt_step_s[P]"]`` is one NRT step of preset ``P`` (the tube's, which the mitigation's
    and the retraining's NRTs share).
    """
    from airsim.taxinet.recipe import recipe

    r, ctrl, pol, tube = study["render"], study["controller"], study["policy"], study["tube"]
    det, mit, ret = study["detector"], study["mitigation"], study["retrain"]
    conds = len(pol.conditions)
    steps = 100  # control steps of a 10 s rollout
    iters = _nrt_config(tube).iterations
    step_s = unit[f"nrt_step_s[{tube.preset}]"]
    cfg, base = _nrt_config(tube), _nrt_config(tube, preset_only=True)
    per_point = step_s / (
        base.points + base.supervise_points
    )  # a step's cost is its points' (measured at the preset's)
    nrt = iters * per_point * (cfg.points + cfg.supervise_points)
    twins = 2 if tube.residual_only and cfg.supervise_points > 0 else 1
    twin = iters * per_point * cfg.points  # the residual-only twin: its collocation points alone
    epochs = ctrl.epochs or recipe(ctrl.arch).epochs
    images = len(r.runways) * len(r.conditions) * r.states.n
    n_ctrl = len(r.runways) * len(ctrl.train_conditions) * r.states.n * 0.8  # less the validation fifth
    ctrl_s = n_ctrl * (unit["controller_s_per_image"] + epochs * unit["controller_s_per_image_epoch"])
    main_grid, grid, kept, policy_s = _policy_cost(pol, conds, unit)
    tube_rollouts, mit_rollouts = _rollout_counts(tube, mit, conds)
    loop = steps / unit["loop_steps_per_s"]  # seconds per trajectory
    rows = [
        ["render", f"{images:,} images", images / unit["render_ips"], "measured rate x count"],
        ["controller", f"{n_ctrl:,.0f} images x {epochs} epochs", ctrl_s, "measured per image-epoch x count"],
        [
            "rollouts",
            f"{conds} x {study['rollouts'].n:,} trajectories",
            conds * study["rollouts"].n * loop,
            "measured steps/s x count",
        ],
        [
            "policy samples",
            f"{grid:,} renders" + (" (main grid kept)" if kept else " (in memory)"),
            policy_s,
            "render rate x count",
        ],
        [
            "tube: NRT" + (" and its residual-only twin" if twins == 2 else ""),
            f"{twins} x {iters:,} steps",
            nrt + (twin if twins == 2 else 0.0),
            f"{step_s:.2f} s a step" + (", extrapolated" if iters > 5000 else ""),
        ],
        [
            "tube: verification rollouts",
            f"{tube_rollouts:,} trajectories",
            tube_rollouts * loop,
            "measured steps/s x count",
        ],
        *_detector_rows(det, unit, n_ctrl, epochs),
        ["mitigation: two NRTs (GPS, speed)", f"2 x {iters:,} steps", 2 * nrt, "NRT step x count"],
        [
            "mitigation: the detector on the policy renders",
            f"{main_grid:,} renders" + (" read back" if kept else " made again"),
            main_grid * unit["controller_s_per_image"] if kept else main_grid / unit["sample_ips"],
            "measured rate x count",
        ],
        [
            "mitigation: rollouts",
            f"{mit_rollouts:,} trajectories",
            mit_rollouts * loop,
            "measured steps/s x count",
        ],
        *_retrain_rows(ret, unit, conds, n_ctrl, epochs, main_grid, nrt, loop, kept),
    ]
    rows.append(["all stages", "", sum(float(row[2]) for row in rows), ""])
    return rows


def _detector_rows(det: Any, unit: Mapping[str, float], n_ctrl: float, epochs: int) -> list[list[Any]]:
    """The detector stage's rows of ``stage_costs``: its data, its training, the ensemble baseline."""
    images = sum(len(s.runways) * len(s.conditions) * s.n for s in (det.train, det.calib, det.test))
    train = len(det.train.runways) * len(det.train.conditions) * det.train.n
    return [
        ["detector: data", f"{images:,} renders", images / unit["render_ips"], "render rate x count"],
        [
            "detector: training",
            f"{train:,} images x {det.epochs} epochs",
            train * (unit["detector_s_per_image"] + det.epochs * unit["detector_s_per_image_epoch"]),
            "measured per image-epoch x count",
        ],
        [
            "detector: ensemble baseline",
            f"5 controllers x {n_ctrl:,.0f} images x {det.ensemble_epochs or epochs} epochs",
            5 * n_ctrl * (det.ensemble_epochs or epochs) * unit["controller_s_per_image_epoch"]
            + n_ctrl * unit["controller_s_per_image"],
            "measured per image-epoch x count",
        ],
    ]


def _retrain_rows(
    ret: Any,
    unit: Mapping[str, float],
    conds: int,
    n_ctrl: float,
    epochs: int,
    main_grid: int,
    nrt: float,
    loop: float,
    kept: bool,
) -> list[list[Any]]:
    """The retrain stage's rows of ``stage_costs``: its renders, fits and NRTs, then its trajectories."""
    fits = ret.repeats * ret.rounds
    mined = fits * len(ret.conditions) * ret.n
    baselines = ret.repeats - 1  # the original's NRT with every seed but the tube stage's own
    traj = 2 * len(ret.conditions) * (1 + fits) * ret.trajectories + conds * ret.verify_n
    traj += 2 * len(ret.conditions) * ret.error_trajectories  # true-state paths: the common frames
    return [
        [
            "retrain: mined renders, fine-tuning, policy samples, NRTs",
            f"{fits} fits: {mined:,} renders, {fits} x {ret.epochs or epochs} epochs, {fits if kept else ret.rounds} x {main_grid:,} grid frames{'' if kept else ' made again'}, {fits + baselines} NRTs (with {baselines} of the original)",
            mined / unit["render_ips"]
            + fits
            * (n_ctrl / (1 - ret.share))
            * (ret.epochs or epochs)
            * unit["controller_s_per_image_epoch"]
            + (  # the retrained controllers on the policy grid: its kept renders read per fit, or made again per round
                fits * main_grid * unit["controller_s_per_image"]
                if kept
                else ret.rounds * main_grid / unit["sample_ips"]
            )
            + (fits + baselines) * nrt * _pairs(ret.workers),
            "measured units x count",
        ],
        [
            "retrain: trajectories and checks",
            f"{traj:,} trajectories",
            traj * loop,
            "measured steps/s x count",
        ],
    ]


def _pairs(workers: int) -> float:
    """Wall time of NRTs trained two at a time on ``workers`` processes of one thread, per NRT, in NRT times at two
    threads (one at one thread takes 1.26x one at two: 29 s against 23 s on 2 cores, ``safety.retraining.seeds``)."""
    return 1.26 / 2 if workers >= 2 else 1.0


def _nrt_config(tube: Any, preset_only: bool = False) -> Any:
    """The tube stage's NRT config: its preset with the stage's changes on top (``preset_only``: the preset's own)."""
    from reachability.nrt_config import TrainConfig

    if preset_only:
        return TrainConfig.preset(tube.preset)
    changes = {
        "iterations": tube.iterations,
        "points": tube.points,
        "supervise_points": tube.supervise_points,
    }
    return TrainConfig.preset(tube.preset, **changes)


def stage_seconds(rows: list[list[Any]]) -> dict[str, float]:
    """Seconds per study stage: the sum of its rows of ``stage_costs`` (the total row left out)."""
    out = dict.fromkeys(STAGES, 0.0)
    for part, _, seconds, *_ in rows:
        if part != "all stages":
            out[stage_of(part)] += float(seconds)
    return out


def stage_disk_bytes(study: Mapping[str, Any], unit: Mapping[str, float]) -> dict[str, float]:
    """Bytes per study stage: its stored renders (pixels x ``image_bytes_per_pixel``) and policy samples."""
    bpp = unit["image_bytes_per_pixel"]
    r, pol, det, ret = study["render"], study["policy"], study["detector"], study["retrain"]
    px = int(np.prod(r.resolution))
    conds = len(pol.conditions)
    main = int(np.prod(pol.grid)) * conds
    other = int(np.prod(pol.independent_grid)) * conds if pol.independent_grid else 0
    det_px = int(np.prod(det.store_size)) if det.store_size else int(np.prod(pol.resolution))
    det_n = sum(len(s.runways) * len(s.conditions) * s.n for s in (det.train, det.calib, det.test))
    out = dict.fromkeys(STAGES, 0.0)
    out["render"] = len(r.runways) * len(r.conditions) * r.states.n * px * bpp
    kept = main * int(np.prod(pol.resolution)) * bpp if pol.images == "all" else 0.0
    out["policy"] = kept + (main + other) * unit["sample_bytes"]
    out["detector"] = det_n * det_px * bpp
    out["retrain"] = (
        ret.repeats * ret.rounds * len(ret.conditions) * ret.n * int(np.prod(pol.resolution)) * bpp
    )
    return out


def measured_stages(metrics: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """(seconds, disk bytes) per stage of a study run's ``metrics.json`` (``seconds``, ``disk_mb`` of each stage)."""
    out = {}
    for stage in STAGES:
        m = metrics.get(stage, {})
        m = m.get("metrics", m)
        if "seconds" in m:
            out[stage] = (float(m["seconds"]), float(m.get("disk_mb", 0.0)) * 1e6)
    return out


def prediction_errors(predicted: Mapping[str, float], measured: Mapping[str, float]) -> dict[str, float]:
    """(predicted - measured) / measured per stage both name, and ``"all"`` over those stages summed."""
    both = [s for s in STAGES if s in predicted and s in measured and measured[s] > 0]
    out = {s: (predicted[s] - measured[s]) / measured[s] for s in both}
    total = sum(measured[s] for s in both)
    if total > 0:
        out["all"] = (sum(predicted[s] for s in both) - total) / total
    return out
