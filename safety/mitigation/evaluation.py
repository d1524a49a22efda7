"""The safety pipeline (detector + fallback) against the VBC: the workflow behind `workbench mitigation eval`.

* The GPS pipeline's tube: the VBC's policy samples with ``u`` replaced by the fallback's on the
  images the detector flags, trained with the same NRT machinery and verified by vision-in-the-loop
  rollouts of the pipeline (paper Fig. 10e-f), and its union over the GPS noise.
* The speed pipeline's tube, speed as a fourth state (``reachability.speed.pipeline``): its exact reference
  and its NRT over ``(px, py, theta, v)``, at the start speed beside the VBC's tube (the paper's
  25.75% -> 14.83%), verified by rollouts of the speed pipeline.
* Rollouts of the VBC and of both pipelines from the same starts: failures, and paths (Fig. 10g-h).
* The control rate of the VBC alone and of the pipeline, timed side by side (paper: 33 vs 25 Hz).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from airsim.infra import defaults
from safety.mitigation.config import PipelineEvalConfig
from safety.mitigation.failures import compare_failures, saved_paths, shared_starts
from safety.mitigation.fallback import SpeedFallback, fallback
from safety.mitigation.gps_tube import gps_tube_rows, train_gps_tube, union_rows
from safety.mitigation.pipeline import SafetyPipeline
from safety.mitigation.rate import control_rate
from safety.mitigation.results import GPSTubeRow, PipelineEvaluation, SpeedTubes, UnionRow
from safety.mitigation.speed_tube import speed_tubes, train_speed_tubes

if TYPE_CHECKING:
    from airsim import Sensor
    from reachability import PolicySamples, SpeedTube, Tube

POLICIES = ("VBC", "pipeline, GPS fallback", "pipeline, speed fallback")  # the rollouts' policies, in order


@dataclass
class _Inputs:
    """What the evaluation reads: the VBC, the detector, the VBC's tube, its policy samples and the flags on their renders."""

    controller: Any
    detector: Any
    base: Tube
    samples: PolicySamples
    flags: np.ndarray  # (N,) bool: the detector's flags on the samples' renders
    images_digest: str  # the digest of those renders' dataset config


def _load(
    controller: str | Path,
    detector: str | Path,
    vbc_tube: str | Path,
    samples_dir: str | Path,
    workers: int,
) -> _Inputs:
    from airsim.taxinet import load
    from reachability import PolicySamples, Tube
    from safety.detector import FailureDetector
    from safety.mitigation.render_flags import policy_flags

    sdir = Path(samples_dir)
    samples = PolicySamples.load(sdir / "samples" if (sdir / "samples").is_dir() else sdir)
    flags, digest = policy_flags(sdir, detector, workers=workers)  # renders not kept are rendered again
    det = FailureDetector.load(detector)
    return _Inputs(load(controller), det, Tube.load(vbc_tube), samples, flags, digest)


def evaluate_pipeline(
    controller: str | Path,
    detector: str | Path,
    vbc_tube: str | Path,
    samples_dir: str | Path,
    out: str | Path,
    config: PipelineEvalConfig | None = None,
    *,
    conditions: Sequence[str] | None = None,
    vbc_levels: Mapping[str, float] | None = None,
    workers: int = defaults.WORKERS,
) -> PipelineEvaluation:
    """Tubes, rollouts and the control rate of both pipelines against the VBC; files go into ``out``.

    ``samples_dir`` is a policy-samples folder of the VBC (``OUT/samples``, as ``workbench policy
    sample`` writes it): its renders are read from ``OUT/images`` where every one was kept, else
    rendered again from the states on ``workers`` processes (the flags are the same bit for bit); ``vbc_tube`` the VBC's tube of those samples. The pipelines'
    NRTs are trained as the VBC's was (its card), but for the config's ``iterations``, ``hidden`` and
    ``lr``, so that the tubes differ by the policy only. ``vbc_levels`` are the VBC tube's calibrated
    levels (the tube stage's); ``calibrate_n`` > 0 calibrates the GPS pipeline's tube as well.
    """
    from airsim import Sensor

    cfg = PipelineEvalConfig() if config is None else config
    inp = _load(
        controller, detector, vbc_tube, samples_dir, workers
    )  # every input read before anything is written
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    conds = list(conditions or inp.samples.condition_names)
    runway = inp.samples.domain.runway
    psamples, ptube, train_s = train_gps_tube(
        inp.samples, inp.flags, inp.images_digest, inp.detector, inp.base, out, cfg
    )
    with Sensor(runway) as sensor:  # one renderer for every rollout (building one costs about a second)
        gps = SafetyPipeline(inp.controller, inp.detector, fallback("gps", cfg.seed))
        flags = inp.flags  # (N,) on the VBC's sample renders
        rows, union = _gps_figures(inp, flags, psamples, ptube, gps, conds, cfg, vbc_levels, out, sensor)
        speed = SafetyPipeline(inp.controller, inp.detector, SpeedFallback(decel_mps2=cfg.decel_mps2))
        stube, speed_rows = _speed_figures(inp, speed, flags, ptube, conds, cfg, out, sensor)
        policies = dict(zip(POLICIES, (inp.controller, gps, speed), strict=True))
        starts = shared_starts(inp.base.domain.half_width_m, cfg.rollouts_n, cfg.seed)
        failures = compare_failures(policies, sensor, conds, starts, inp.base.domain.horizon_s)
        paths = saved_paths(policies, inp.base, ptube, sensor, conds[-1], cfg.seed, out)
    rate = control_rate(inp.controller, inp.detector, runway, conds[0], frames=cfg.rate_frames)
    return PipelineEvaluation(
        conditions=conds,
        out=out,
        samples=len(psamples),
        samples_flagged=int(psamples.config.get("n_flagged", 0)),
        threshold=float(inp.detector.threshold),
        gps_train_seconds=train_s,
        gps=rows,
        union_draws=cfg.gps_draws,
        union=union,
        speed=speed_rows,
        failures=failures,
        paths=paths,
        rate=rate,
        tubes={"vbc": inp.base, "gps": ptube, "speed": stube},
    )


def _gps_figures(
    inp: _Inputs,
    flags: np.ndarray,
    psamples: PolicySamples,
    ptube: Tube,
    gps: SafetyPipeline,
    conds: list[str],
    cfg: PipelineEvalConfig,
    vbc_levels: Mapping[str, float] | None,
    out: Path,
    sensor: Sensor,
) -> tuple[list[GPSTubeRow], list[UnionRow]]:
    """The GPS pipeline's tube checked (and calibrated, with ``calibrate_n``) by its rollouts, beside the VBC's,
    and its union over the noise (``flags``: the detector's on the VBC's sample renders) scored on the same
    rollouts: (tube rows, union rows)."""
    from reachability import PolicyField, verify
    from reachability.speed.pipeline import flag_field
    from reachability.stochastic_gps import StochasticGPSBRT
    from reachability.verify import calibrate_and_verify

    ver = verify(ptube, gps, conditions=conds, n=cfg.verify_n, seed=cfg.seed, sensor=sensor)
    gcal = None
    if cfg.calibrate_n:
        gcal = calibrate_and_verify(
            ptube, gps, conds, cfg.calibrate_n, cfg.verify_n, seed=cfg.seed + 3, sensor=sensor
        )
        gcal.verified_by.save(out / "pipeline_verification")
    vbc_cal = inp.base.at_level(dict(vbc_levels)) if vbc_levels else None
    rows = gps_tube_rows(inp.base, ptube, ver, inp.samples, psamples, conds, vbc_cal, gcal)
    field = PolicyField.from_samples(inp.samples)
    union = StochasticGPSBRT(field, flag_field(inp.samples, flags), draws=cfg.gps_draws, seed=cfg.seed)
    return rows, union_rows(inp.base, ptube, union, ver, conds)


def _speed_figures(
    inp: _Inputs,
    speed: SafetyPipeline,
    flags: np.ndarray,
    ptube: Tube,
    conds: list[str],
    cfg: PipelineEvalConfig,
    out: Path,
    sensor: Sensor,
) -> tuple[SpeedTube, SpeedTubes]:
    """The speed pipeline's tube (speed a 4th state), its reference and its check by rollouts: (tube, rows)."""
    from reachability import SpeedPolicy

    slow = speed.fallback
    assert isinstance(slow, SpeedFallback)
    sp = SpeedPolicy.from_samples(inp.samples, flags, slow.decel_mps2, slow.v0)
    stube, sref, scal = train_speed_tubes(sp, inp.base, speed, out, conds, cfg, sensor)
    return stube, speed_tubes(inp.base, ptube, stube, sref, scal, cfg.speed_calibrate_n, conds)
