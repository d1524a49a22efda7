"""Stage `mitigation` (also `workbench safety eval`): the safety pipeline (detector + fallback) against the VBC.

* The pipeline's tube (GPS fallback): the VBC's policy samples with ``u`` replaced by the
  fallback's on the images the detector flags, trained with the same NRT machinery and
  verified by vision-in-the-loop rollouts of the pipeline (paper Fig. 10e-f).
* The speed pipeline's tube, speed as a fourth state (``reachability.speed``): its exact
  reference and its NRT over ``(px, py, theta, v)``, at the start speed beside the VBC's
  tube (the paper's 25.75% -> 14.83%), verified by rollouts of the speed pipeline.
* Rollouts of the VBC and of both pipelines from the same starts: failure rates, and paths
  from above, the speed pipeline's coloured by speed (Fig. 10g-h).
* The control rate of the VBC alone and of the pipeline, timed side by side (paper: 33 vs 25 Hz).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from reachability.domain import SLICE_PY_M
from reachability.sets import starts_between
from safety.fallback import DECEL_MPS2, GPSFallback, SpeedFallback, fallback
from tools.figures.trajectories import top_view_png
from tools.report import StageResult
from tools.stages.base import Context, Stage

if TYPE_CHECKING:
    from airsim import Sensor
    from airsim.datasets import Dataset
    from reachability import PolicySamples, SpeedFlowBRT, SpeedPolicy, SpeedTube, Tube, Verification
    from reachability.sets import ReachableSet
    from reachability.stochastic_gps import StochasticGPSBRT
    from reachability.verify import Calibration
    from safety.detector import FailureDetector


class MitigationStageConfig(BaseModel):
    """The pipeline tube's NRT (as the VBC's), its verification, and the rollouts from shared starts."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    hidden: int | None = Field(None, ge=8, description="the pipeline tube's NRT (default: the VBC tube's)")
    iterations: int | None = Field(None, ge=1, description="its Adam steps (default: the VBC tube's)")
    lr: float | None = Field(None, gt=0, description="its learning rate (default: the VBC tube's)")
    verify_n: int = Field(40, ge=1, description="pipeline rollouts per condition checking its tube")
    calibrate_n: int = Field(
        0,
        ge=0,
        description="M: tube-safe GPS-pipeline rollouts per condition choosing its tube's level, then verify_n "
        "fresh ones from {V > level} checking it (0: no calibration; the summary then has no GPS tube row)",
    )
    rollouts_n: int = Field(40, ge=1, description="starts shared by the VBC and both pipelines")
    rate_frames: int = Field(150, ge=10, description="control steps per timing of the control rate")
    decel_mps2: float = Field(
        DECEL_MPS2, ge=0, description="the speed fallback's deceleration (paper: 0.01 m/s per frame at 25 Hz)"
    )
    speed_verify_n: int = Field(
        40,
        ge=1,
        description="N: speed-pipeline rollouts per condition from the speed tube's safe set checking it",
    )
    speed_calibrate_n: int = Field(
        0,
        ge=0,
        description="M: tube-safe speed-pipeline rollouts per condition choosing its level first (0: level 0)",
    )
    gps_draws: int = Field(8, ge=1, description="K: noisy runs per start of the GPS pipeline's union tube")
    seed: int = 0


def run_mitigation(cfg: MitigationStageConfig, ctx: Context) -> StageResult:
    """The pipeline's tube with the GPS fallback, rollouts with both fallbacks, the control rate."""
    res = evaluate_pipeline(
        ctx.artifact("controller", "model"),
        ctx.artifact("detector", "detector"),
        ctx.artifact("tube", "tube"),
        ctx.artifact("policy", "samples").parent,
        ctx.stage_dir,
        vbc_levels=_vbc_levels(ctx),
        iterations=cfg.iterations,
        hidden=cfg.hidden,
        lr=cfg.lr,
        verify_n=cfg.verify_n,
        calibrate_n=cfg.calibrate_n,
        rollouts_n=cfg.rollouts_n,
        seed=cfg.seed,
        rate_frames=cfg.rate_frames,
        decel_mps2=cfg.decel_mps2,
        speed_verify_n=cfg.speed_verify_n,
        speed_calibrate_n=cfg.speed_calibrate_n,
        gps_draws=cfg.gps_draws,
    )
    res.figures = [(t, str(Path(f).relative_to(ctx.run_dir))) for t, f in res.figures]
    res.artifacts["pipeline_tube"] = str((ctx.stage_dir / "pipeline_tube").relative_to(ctx.run_dir))
    res.artifacts["speed_tube"] = str((ctx.stage_dir / "speed_tube").relative_to(ctx.run_dir))
    return res


def _vbc_levels(ctx: Context) -> dict[str, float] | None:
    """The VBC tube's calibrated levels [m] per condition, as the tube stage chose them (None: it calibrated none)."""
    m = ctx.upstream["tube"].metrics
    levels = {k[len("level_m[") : -1]: float(v) for k, v in m.items() if k.startswith("level_m[")}
    return levels or None


def evaluate_pipeline(
    controller: str | Path,
    detector: str | Path,
    vbc_tube: str | Path,
    samples_dir: str | Path,
    out: str | Path,
    *,
    conditions: Sequence[str] | None = None,
    vbc_levels: Mapping[str, float] | None = None,
    iterations: int | None = None,
    hidden: int | None = None,
    lr: float | None = None,
    verify_n: int = 40,
    calibrate_n: int = 0,
    rollouts_n: int = 40,
    seed: int = 0,
    rate_frames: int = 150,
    decel_mps2: float = DECEL_MPS2,
    speed_verify_n: int = 40,
    speed_calibrate_n: int = 0,
    gps_draws: int = 8,
) -> StageResult:
    """Tubes, rollouts, figures and the control rate of the pipeline against the VBC; files go into ``out``.

    ``samples_dir`` is a policy-samples folder of the VBC (``OUT/samples`` beside ``OUT/images``,
    as ``workbench policy sample`` writes it); ``vbc_tube`` the VBC's tube of those samples. The
    pipeline's NRT is trained as the VBC's was (its card), but for the ``iterations``, ``hidden``
    and ``lr`` given, so that the two tubes differ by the policy only. ``vbc_levels`` are the VBC tube's
    calibrated levels (the tube stage's); ``calibrate_n`` > 0 calibrates the GPS pipeline's tube as well
    (that many tube-safe rollouts choose its level, ``verify_n`` fresh ones check it). Every tube's figure
    is reported raw and, where calibrated, at its checked level beside it.
    """

    from airsim import Sensor
    from airsim.datasets import Dataset
    from airsim.taxinet import load
    from reachability import PolicyField, PolicySamples, SpeedPolicy, Tube, verify
    from reachability.speed import flag_field
    from reachability.stochastic_gps import StochasticGPSBRT
    from reachability.verify import calibrate_and_verify
    from safety.detector import FailureDetector
    from safety.pipeline import SafetyPipeline, sample_flags

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ctrl = load(controller)
    det = FailureDetector.load(detector)
    base = Tube.load(vbc_tube)
    sdir = Path(samples_dir)
    samples = PolicySamples.load(sdir / "samples" if (sdir / "samples").is_dir() else sdir)
    images = Dataset(sdir / "images" if (sdir / "images").is_dir() else Path(samples.config["images"]))
    conds = list(conditions or samples.condition_names)
    runway = samples.domain.runway
    res = StageResult()

    # the pipeline's tube (GPS fallback), by the same machinery as the VBC's
    psamples, ptube, train_s = _train_pipeline_tube(
        samples, images, det, base, out, seed=seed, hidden=hidden, iterations=iterations, lr=lr
    )
    # one renderer for every rollout of the stage (building one costs about a second)
    with Sensor(runway) as sensor:
        gps = SafetyPipeline(ctrl, det, fallback("gps", seed))
        ver = verify(ptube, gps, conditions=conds, n=verify_n, seed=seed, sensor=sensor)
        gcal = None
        if calibrate_n:
            gcal = calibrate_and_verify(
                ptube, gps, conds, calibrate_n, verify_n, seed=seed + 3, sensor=sensor
            )
            gcal.verified_by.save(out / "pipeline_verification")
        flagged = psamples.config.get("n_flagged", 0)
        res.metrics.update(
            pipeline_tube_train_seconds=round(train_s, 1),
            samples_flagged=int(flagged),
            samples=len(psamples),
            threshold=round(det.threshold, 4),
        )
        vbc_cal = base.at_level(dict(vbc_levels)) if vbc_levels else None
        _tube_table(res, base, ptube, ver, samples, psamples, conds, vbc_cal, gcal)
        flags = sample_flags(samples, images, det)  # (N,) the detector on the VBC's sample renders
        _gps_union_table(
            res,
            base,
            ptube,
            StochasticGPSBRT(
                PolicyField.from_samples(samples), flag_field(samples, flags), draws=gps_draws, seed=seed
            ),
            ver,
            conds,
        )

        # the speed pipeline's tube: speed as a fourth state
        slow = SpeedFallback(decel_mps2=decel_mps2)
        speed = SafetyPipeline(ctrl, det, slow)
        nrt = {"seed": seed, "hidden": hidden, "iterations": iterations, "lr": lr}
        sp = SpeedPolicy.from_samples(samples, flags, slow.decel_mps2, slow.v0)
        stube, sref, scal = _speed_tubes(
            sp, base, speed, out, conds, speed_calibrate_n, speed_verify_n, nrt, sensor
        )
        _speed_table(res, base, ptube, stube, sref, scal, speed_calibrate_n, conds)
        _calibrated_table(res, conds)
        _slices_figure(res, base, ptube, stube, conds, out)

        # rollouts from the same starts: the VBC, the GPS pipeline, the speed pipeline
        starts = _shared_starts(base, rollouts_n, seed)
        policies: dict[str, Any] = {
            "VBC": ctrl,
            "pipeline, GPS fallback": gps,
            "pipeline, speed fallback": speed,
        }
        _failures_table(res, policies, sensor, conds, starts, base.domain.horizon_s)
        _saved_paths(res, policies, base, ptube, sensor, conds[-1], seed, out)
    _control_rate_table(res, ctrl, det, runway, conds[0], rate_frames)
    _paper_table(res, conds)
    return res


def _speed_tubes(
    sp: SpeedPolicy,
    base: Tube,
    pipeline: Any,
    out: Path,
    conds: list[str],
    m: int,
    n: int,
    nrt: dict[str, Any],
    sensor: Sensor,
) -> tuple[SpeedTube, SpeedFlowBRT, Calibration]:
    """The speed pipeline's NRT over four states (trained as the VBC's, with the ``nrt`` changes that are not
    None), its exact reference, and its check by rollouts of the speed pipeline from the tube's safe set.

    With ``m`` > 0, ``m`` tube-safe rollouts per condition first choose each level (deepreach-verification,
    as the tube stage's calibration) and ``n`` fresh ones check ``{V > level}``; with ``m`` = 0 the ``n``
    check the NRT's own zero level. Every check's rollout goes to the false-safe rate (``sampling="tube-safe"``).
    """
    from dataclasses import replace

    from reachability import SpeedFlowBRT, train_speed, verify
    from reachability.nrt_config import config_of
    from reachability.verify import Calibration, calibrate_and_verify

    cfg = replace(config_of(base, **nrt), focus_fraction=0.0, form="exact")
    stube = train_speed(sp, cfg, out=out / "speed_tube")
    seed = int(nrt["seed"]) + 7
    if m:
        cal = calibrate_and_verify(stube, pipeline, conds, m, n, seed=seed, sensor=sensor)
    else:
        ver = verify(stube, pipeline, conditions=conds, n=n, seed=seed, sampling="tube-safe", sensor=sensor)
        cal = Calibration(dict.fromkeys(conds, 0.0), stube.at_level(0.0), ver, ver)
    cal.verified_by.save(out / "speed_verification")
    return stube, SpeedFlowBRT(sp), cal


UNION_CELLS = (60, 6, 60)  # cells of the GPS union's volumes: K noisy runs per start cost K flows


def _gps_union_table(
    res: StageResult, base: Tube, ptube: Tube, union: StochasticGPSBRT, ver: Verification, conds: list[str]
) -> None:
    """The GPS pipeline over its noise: the NRT of one frozen draw against the union over K per-frame draws,
    both scored on the same stochastic rollouts of the rendered pipeline, into ``res``."""
    from reachability import rescore

    uver = rescore(union, ver)
    rows = []
    for c in conds:
        chk, uchk = ver.checks[c], uver.checks[c]
        vu = union.volume_safe_start(c, UNION_CELLS)
        rows.append(
            [
                c,
                round(100 * base.volume_safe_start(c, UNION_CELLS), 2),
                round(100 * ptube.volume_safe_start(c, UNION_CELLS), 2),
                round(100 * vu, 2),
                chk.n,
                chk.n_failed,
                f"{chk.false_safe} ({chk.false_safe_upper:.3f})",
                f"{uchk.false_safe} ({uchk.false_safe_upper:.3f})",
            ]
        )
        res.metrics[f"gps_union_volume_safe_pct[{c}]"] = round(100 * vu, 2)
        res.metrics[f"gps_union_false_safe[{c}]"] = f"{uchk.false_safe}/{uchk.n}"
    res.tables.append(
        (
            f"the GPS pipeline over its noise: the NRT of one frozen noise draw per grid node against the union "
            f"over K = {union.draws} runs with a fresh GPS reading every frame (reachability.stochastic_gps), in % "
            "of the safe starts (cells of 0.33 m x 25 m x 1 deg); both scored on the same rollouts of the rendered "
            "stochastic pipeline (false-safe count, 95% upper bound)",
            [
                "condition",
                "VBC",
                "GPS NRT (one draw)",
                f"GPS union (K = {union.draws})",
                "rollouts",
                "failed",
                "false-safe NRT",
                "false-safe union",
            ],
            rows,
        )
    )


def _speed_table(
    res: StageResult,
    base: Tube,
    gps_tube: Tube,
    stube: SpeedTube,
    sref: SpeedFlowBRT,
    cal: Calibration,
    m: int,
    conds: list[str],
) -> None:
    """Per condition, the tube of the VBC against the speed pipeline's (NRT, NRT at its checked level, exact
    reference) and the GPS pipeline's, over the safe starts, with the check by rollouts of the speed pipeline
    from the checked tube's safe set (the reference scored on the same rollouts; ``m`` chose the level, 0:
    none did), into ``res``."""
    from reachability import rescore

    sver = cal.verified_by
    rver = rescore(sref, sver)
    rows = []
    for c in conds:
        vb = base.volume_safe_start(c)
        vs, vr, vg = stube.volume_safe_start(c), sref.volume_safe_start(c), gps_tube.volume_safe_start(c)
        vc = cal.tube.volume_safe_start(c)
        chk, rchk = sver.checks[c], rver.checks[c]
        rows.append(
            [
                c,
                round(100 * vb, 2),
                round(100 * vs, 2),
                round(cal.levels[c], 3),
                round(100 * vc, 2),
                round(100 * vr, 2),
                round(100 * (vs - vb) / vb, 1) if vb > 0 else float("nan"),
                round(100 * vg, 2),
                round(100 * (vg - vb) / vb, 1) if vb > 0 else float("nan"),
                chk.n,
                f"{chk.false_safe} ({chk.false_safe_upper:.3f})",
                f"{rchk.false_safe} of {rchk.n_tube_safe} ({rchk.false_safe_upper:.3f})",
            ]
        )
        res.metrics[f"speed_tube_volume_pct[{c}]"] = round(100 * stube.volume(c), 2)
        res.metrics[f"speed_tube_safe_start_pct[{c}]"] = round(100 * vs, 2)
        if m:  # a level chosen by rollouts: the calibrated tube, checked by fresh ones
            res.metrics[f"speed_tube_calibrated_safe_start_pct[{c}]"] = round(100 * vc, 2)
        res.metrics[f"speed_tube_checked_volume_pct[{c}]"] = round(100 * cal.tube.volume(c), 2)
        res.metrics[f"speed_level_m[{c}]"] = round(cal.levels[c], 3)
        res.metrics[f"speed_reference_volume_pct[{c}]"] = round(100 * sref.volume(c), 2)
        res.metrics[f"speed_false_safe[{c}]"] = f"{chk.false_safe}/{chk.n}"
        res.metrics[f"speed_false_safe_upper95[{c}]"] = round(chk.false_safe_upper, 4)
    res.metrics["speed_tube_train_seconds"] = stube.card.get("training", {}).get("train_time_s")
    how = (
        f"{m} tube-safe rollouts per condition chose the level (the largest V of a failed start), "
        f"then {sver.checks[conds[0]].n} fresh ones from {{V > level}} checked it"
        if m
        else f"{sver.checks[conds[0]].n} rollouts per condition from the NRT's safe set {{V > 0}} checked it"
    )
    res.tables.append(
        (
            "the VBC's tube against the speed pipeline's (speed a 4th state, at the 5 m/s start: NRT, NRT at its "
            "checked level, exact reference) and the GPS pipeline's, in % of the safe starts |px| < B, "
            f"py 100-250 m; {how}, rolling out the speed pipeline (false-safe count, 95% upper bound; the exact "
            "reference scored on the same rollouts, among those it calls safe)",
            [
                "condition",
                "VBC",
                "speed NRT",
                "level m",
                "speed NRT at level",
                "speed exact ref.",
                "speed change %",
                "GPS NRT",
                "GPS change %",
                "speed rollouts",
                "false-safe NRT at level",
                "false-safe ref.",
            ],
            rows,
        )
    )


def _paper_table(res: StageResult, conds: list[str]) -> None:
    """The paper's mitigation figures beside ours (tube volumes over every condition here, calibrated where the
    stage calibrated them with the raw NRT's beside; control rates, measured), into ``res``."""
    m = res.metrics

    def mean(key: str) -> float | None:
        if any(f"{key}[{c}]" not in m for c in conds):
            return None
        return round(float(np.mean([float(m[f"{key}[{c}]"]) for c in conds])), 2)

    def pair(pipe: str) -> str:
        vbc, p = mean("vbc_tube_safe_start_pct"), mean(f"{pipe}_safe_start_pct")
        text = f"raw NRTs {vbc}% -> {p}% ({_change(vbc, p)})"
        vc, pc = mean("vbc_tube_calibrated_safe_start_pct"), mean(f"{pipe}_calibrated_safe_start_pct")
        if vc is not None and pc is not None:
            return f"calibrated {vc}% -> {pc}% ({_change(vc, pc)}); {text}"
        return f"not calibrated; {text}"

    rows = [
        ["tube volume, VBC -> speed pipeline", "25.75% -> 14.83% (-42%)", pair("speed_tube")],
        ["tube volume, VBC -> GPS pipeline", "'significant' (figure only)", pair("pipeline_tube")],
        [
            "control rate, VBC -> pipeline (measured closed loop)",
            "33 -> 25 Hz (0.76x)",
            f"{m['vbc_hz']} -> {m['pipeline_hz']} Hz ({m['rate_ratio']}x)",
        ],
    ]
    res.tables.append(
        (
            f"mitigation beside the paper (volumes in % of the safe starts |px| < B, py 100-250 m, the mean over "
            f"{', '.join(conds)}; the paper's domain and conditions are its own)",
            ["", "paper", "ours"],
            rows,
        )
    )


def _change(a: float | None, b: float | None) -> str:
    return f"{100 * (b - a) / a:+.0f}%" if a and b is not None else "n/a"


def _train_pipeline_tube(
    samples: PolicySamples,
    images: Dataset,
    det: FailureDetector,
    base: Tube,
    out: Path,
    *,
    seed: int,
    hidden: int | None,
    iterations: int | None,
    lr: float | None,
) -> tuple[PolicySamples, Tube, float]:
    """The pipeline's samples (GPS fallback on flagged images) and its NRT, trained as the VBC's; (samples, tube, s)."""
    from reachability import train
    from reachability.nrt_config import config_of
    from safety.pipeline import pipeline_samples

    psamples = pipeline_samples(samples, images, det, GPSFallback(seed=seed))
    psamples.save(out / "pipeline_samples")
    t0 = time.perf_counter()
    cfg = config_of(base, seed=seed, hidden=hidden, iterations=iterations, lr=lr)
    ptube = train(psamples, cfg, out=out / "pipeline_tube", resume=True, stale="restart")
    return psamples, ptube, time.perf_counter() - t0


def _tube_table(
    res: StageResult,
    base: Tube,
    ptube: Tube,
    ver: Verification,
    samples: PolicySamples,
    psamples: PolicySamples,
    conds: list[str],
    vbc_cal: ReachableSet | None = None,
    gcal: Calibration | None = None,
) -> None:
    """Per condition, the VBC's tube against the pipeline's (volumes, fallback share, rollout check) into ``res``;
    with their calibrated tubes (``vbc_cal``: the tube stage's levels; ``gcal``: the GPS pipeline's), those too."""
    rows = []
    for c in conds:
        vb, vp = base.volume_safe_start(c), ptube.volume_safe_start(c)
        chk = ver.checks[c]
        sel = psamples.condition_index == psamples.condition_names.index(c)
        rows.append(
            [
                c,
                round(100 * base.volume(c), 2),
                round(100 * ptube.volume(c), 2),
                round(100 * vb, 2),
                round(100 * vp, 2),
                round(100 * (vp - vb) / vb, 1) if vb > 0 else float("nan"),
                round(float((psamples.u[sel] != samples.u[sel]).mean()), 3),
                chk.n,
                chk.false_safe,
                round(chk.false_safe_upper, 4),
            ]
        )
        res.metrics[f"vbc_tube_volume_pct[{c}]"] = round(100 * base.volume(c), 2)
        res.metrics[f"pipeline_tube_volume_pct[{c}]"] = round(100 * ptube.volume(c), 2)
        res.metrics[f"vbc_tube_safe_start_pct[{c}]"] = round(100 * vb, 2)
        res.metrics[f"pipeline_tube_safe_start_pct[{c}]"] = round(100 * vp, 2)
        if vbc_cal is not None:
            res.metrics[f"vbc_tube_calibrated_safe_start_pct[{c}]"] = round(
                100 * vbc_cal.volume_safe_start(c), 2
            )
        if gcal is not None:
            k = gcal.verified_by.checks[c]
            res.metrics[f"pipeline_level_m[{c}]"] = round(gcal.levels[c], 3)
            res.metrics[f"pipeline_tube_calibrated_safe_start_pct[{c}]"] = round(
                100 * gcal.tube.volume_safe_start(c), 2
            )
            res.metrics[f"pipeline_calibrated_false_safe[{c}]"] = f"{k.false_safe}/{k.n}"
            res.metrics[f"pipeline_calibrated_false_safe_upper95[{c}]"] = round(k.false_safe_upper, 4)
    res.tables.append(
        (
            "tube of the VBC against the tube of the pipeline with the GPS fallback, both NRTs at level 0 (volumes "
            "in % of the domain and of the safe starts |px| < B; the pipeline tube verified by rollouts of the "
            "pipeline; the calibrated tubes are in the table 'every tube raw and calibrated')",
            [
                "condition",
                "VBC volume",
                "pipeline volume",
                "VBC (safe starts)",
                "pipeline (safe starts)",
                "change %",
                "grid nodes on fallback",
                "rollouts",
                "false-safe",
                "upper 95%",
            ],
            rows,
        )
    )


def _calibrated_table(res: StageResult, conds: list[str]) -> None:
    """Per condition, every tube of the stage raw (NRT at level 0) and calibrated (at its checked level), in % of
    the safe starts, from the metrics the tables wrote, into ``res``; '-' where a tube was not calibrated."""
    m = res.metrics
    rows = []
    for c in conds:
        row: list[Any] = [c]
        for key in ("vbc_tube", "pipeline_tube", "speed_tube"):
            row += [m.get(f"{key}_safe_start_pct[{c}]"), m.get(f"{key}_calibrated_safe_start_pct[{c}]", "-")]
        rows.append(row)
    res.tables.append(
        (
            "every tube raw (the NRT at level 0) and calibrated (at the level its own tube-safe rollouts chose, "
            "checked by fresh ones), in % of the safe starts |px| < B: the calibrated figure is the headline",
            [
                "condition",
                "VBC raw",
                "VBC calibrated",
                "GPS pipeline raw",
                "GPS pipeline calibrated",
                "speed pipeline raw",
                "speed pipeline calibrated",
            ],
            rows,
        )
    )


def _slices_figure(
    res: StageResult, base: Tube, ptube: Tube, stube: SpeedTube, conds: list[str], out: Path
) -> None:
    """Slices of the tubes at py = SLICE_PY_M: the VBC's, the GPS pipeline's, the speed pipeline's (Fig. 10e-f)."""
    from tools.figures import slices_png

    tubes = {"VBC": base, "pipeline (GPS fallback)": ptube, "pipeline (speed fallback, 5 m/s)": stube}
    fig = slices_png(tubes, conds, out / "pipeline_slices.png")
    res.figures.append(
        (
            f"slices at py = {SLICE_PY_M:g} m: the VBC's tube, the GPS pipeline's, the speed pipeline's at its "
            "start speed (paper Fig. 10e-f)",
            str(fig),
        )
    )


def _shared_starts(base: Tube, n: int, seed: int) -> np.ndarray:
    """``n`` uniform starts (n, 3) [m, m, deg] across the runway, shared by every policy's rollouts."""
    B = base.domain.half_width_m
    rng = np.random.default_rng(seed + 1)
    return rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], size=(n, 3))


def _failures_table(
    res: StageResult,
    policies: dict[str, Any],
    sensor: Sensor,
    conds: list[str],
    starts: np.ndarray,
    horizon: float,
) -> None:
    """Closed-loop failures of every policy from the same ``starts``, per condition, into ``res``."""
    from airsim import rollout

    roll_rows = []
    for c in conds:
        row: list[Any] = [c, len(starts)]
        for name, pol in policies.items():
            traj = rollout.run(pol, sensor.scene.runway.name, c, starts, horizon=horizon, sensor=sensor)
            row.append(int(traj.failed.sum()))
            res.metrics[f"failures[{name}][{c}]"] = int(traj.failed.sum())
            if traj.flags is not None and name.endswith("speed fallback"):
                row.append(round(float(traj.flags[traj.alive].mean()), 3))
        roll_rows.append(row)
    res.tables.append(
        (
            "closed-loop failures from the same uniform starts (vision in the loop)",
            [
                "condition",
                "starts",
                "VBC",
                "pipeline (GPS)",
                "pipeline (speed)",
                "frames flagged (speed run)",
            ],
            roll_rows,
        )
    )


def _saved_paths(
    res: StageResult,
    policies: dict[str, Any],
    base: Tube,
    ptube: Tube,
    sensor: Sensor,
    show: str,
    seed: int,
    out: Path,
) -> None:
    """Paths from starts the pipeline saves (inside the VBC tube, outside the pipeline's) at ``show``, or a note."""
    from airsim import rollout

    x0 = starts_between(ptube, base, show, 4, seed)
    if len(x0):
        for name, pol, color in (
            ("vbc", policies["VBC"], "outcome"),
            ("pipeline_gps", policies["pipeline, GPS fallback"], "outcome"),
            ("pipeline_speed", policies["pipeline, speed fallback"], "speed"),
        ):
            traj = rollout.run(
                pol, sensor.scene.runway.name, show, x0, horizon=base.domain.horizon_s, sensor=sensor
            )
            traj.save(out / f"paths_{name}", overwrite=True)  # the stage's own folder
            fig = top_view_png(traj, out / f"paths_{name}.png", color_by=color)
            res.figures.append(
                (f"{show}: {name.replace('_', ' ')} from starts in the VBC tube only (Fig. 10g-h)", str(fig))
            )
    else:
        res.notes.append(
            f"No start at py = {SLICE_PY_M:g} m lies in the VBC tube and outside the pipeline tube at {show}."
        )


def _control_rate_table(
    res: StageResult, ctrl: Any, det: FailureDetector, runway: str, condition: str, frames: int
) -> None:
    """The control rate [steps/s] of the VBC and of the pipeline, timed side by side, into ``res``."""
    from safety.pipeline import control_rate

    rate = control_rate(ctrl, det, runway, condition, frames=frames)
    res.metrics.update(
        vbc_hz=round(rate["vbc_hz"], 1),
        pipeline_hz=round(rate["pipeline_hz"], 1),
        rate_ratio=round(rate["ratio"], 3),
    )
    res.tables.append(
        (
            "control rate, one aircraft, render + decide per step, one torch thread (paper: 33 Hz VBC, 25 Hz pipeline)",
            ["", "VBC", "pipeline", "ratio"],
            [["steps/s", round(rate["vbc_hz"], 1), round(rate["pipeline_hz"], 1), round(rate["ratio"], 3)]],
        )
    )


STAGE = Stage(
    "mitigation", MitigationStageConfig, ("policy", "tube", "detector", "controller"), run_mitigation
)
