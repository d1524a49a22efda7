"""The GPS pipeline's tube: its samples and NRT (trained as the VBC's), and its figures against the VBC's.

The pipeline's policy samples are the VBC's with ``u`` replaced by the GPS fallback's on the
images the detector flags (``pipeline_samples``); its NRT is trained by the VBC tube's recipe
(its card), so the two tubes differ by the policy only (paper Fig. 10e-f). Over its noise, the
union over K per-frame draws (``reachability.stochastic_gps``) is scored on the same rollouts.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from safety.mitigation.config import PipelineEvalConfig
from safety.mitigation.fallback import GPSFallback
from safety.mitigation.pipeline import Detector, flagged_samples
from safety.mitigation.results import GPSTubeRow, UnionRow

if TYPE_CHECKING:
    from reachability import PolicySamples, Tube, Verification
    from reachability.sets import ReachableSet
    from reachability.stochastic_gps import StochasticGPSBRT
    from reachability.verify import Calibration

UNION_CELLS = (60, 6, 60)  # cells of the GPS union's volumes: K noisy runs per start cost K flows


def train_gps_tube(
    samples: PolicySamples,
    flags: np.ndarray,
    images_digest: str,
    det: Detector,
    base: Tube,
    out: Path,
    cfg: PipelineEvalConfig,
) -> tuple[PolicySamples, Tube, float]:
    """The pipeline's samples (GPS fallback where ``flags`` (N,), the detector's on the samples' renders, are set)
    and its NRT, trained as the VBC's; (samples, tube, seconds). Both are saved under ``out``
    (``pipeline_samples``, ``pipeline_tube``)."""
    from reachability import train
    from reachability.nrt_config import config_of

    threshold = getattr(det, "threshold", None)
    psamples = flagged_samples(samples, flags, GPSFallback(seed=cfg.seed), images_digest, threshold)
    psamples.save(out / "pipeline_samples")
    t0 = time.perf_counter()
    nrt = config_of(base, seed=cfg.seed, hidden=cfg.hidden, iterations=cfg.iterations, lr=cfg.lr)
    ptube = train(psamples, nrt, out=out / "pipeline_tube", resume=True, stale="restart")
    return psamples, ptube, time.perf_counter() - t0


def gps_tube_rows(
    base: Tube,
    ptube: Tube,
    ver: Verification,
    samples: PolicySamples,
    psamples: PolicySamples,
    conds: list[str],
    vbc_cal: ReachableSet | None = None,
    gcal: Calibration | None = None,
) -> list[GPSTubeRow]:
    """Per condition, the VBC's tube against the pipeline's (volumes, fallback share, rollout check); with their
    calibrated tubes (``vbc_cal``: the tube stage's levels; ``gcal``: the GPS pipeline's) where given."""
    rows = []
    for c in conds:
        sel = psamples.condition_index == psamples.condition_names.index(c)
        rows.append(
            GPSTubeRow(
                condition=c,
                vbc_volume=base.volume(c),
                pipeline_volume=ptube.volume(c),
                vbc_safe_start=base.volume_safe_start(c),
                pipeline_safe_start=ptube.volume_safe_start(c),
                fallback_share=float((psamples.u[sel] != samples.u[sel]).mean()),
                check=ver.checks[c],
                vbc_calibrated_safe_start=None if vbc_cal is None else vbc_cal.volume_safe_start(c),
                level_m=None if gcal is None else gcal.levels[c],
                calibrated_safe_start=None if gcal is None else gcal.tube.volume_safe_start(c),
                calibrated_check=None if gcal is None else gcal.verified_by.checks[c],
            )
        )
    return rows


def union_rows(
    base: Tube, ptube: Tube, union: StochasticGPSBRT, ver: Verification, conds: list[str]
) -> list[UnionRow]:
    """The GPS pipeline over its noise: the NRT of one frozen draw against the union over K per-frame draws,
    both scored on the same stochastic rollouts of the rendered pipeline (volumes on ``UNION_CELLS``)."""
    from reachability import rescore

    uver = rescore(union, ver)
    return [
        UnionRow(
            condition=c,
            vbc_safe_start=base.volume_safe_start(c, UNION_CELLS),
            nrt_safe_start=ptube.volume_safe_start(c, UNION_CELLS),
            union_safe_start=union.volume_safe_start(c, UNION_CELLS),
            check=ver.checks[c],
            union_check=uver.checks[c],
        )
        for c in conds
    ]
