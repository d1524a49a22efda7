"""Failure-detector output as a recording: each image beside its score sigma(I) and its flag."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from airsim.infra.errors import InputError
from tools.rerun_log import blueprints
from tools.rerun_log import entities as E
from tools.rerun_log._recording import (
    FAILED_RGB,
    TIMELINE,
    check_jpeg_quality,
    image_archetype,
    recording,
)

FRAME_TIMELINE = "frame"
"""Sequence timeline used when the images carry no times (e.g. a test set)."""
SCORE_RGB = (31, 119, 180)


def log_detector(
    images: np.ndarray,
    scores: np.ndarray,
    flags: np.ndarray,
    out_path: str | Path,
    *,
    times_s: np.ndarray | None = None,
    threshold: float | None = None,
    jpeg_quality: int | None = None,
) -> Path:
    """Write FD scores and flags as time series beside the images to the ``.rrd`` at ``out_path``.

    ``images`` (T, H, W, 3) uint8, ``scores`` (T,) in [0, 1], ``flags`` (T,) bool. With ``times_s``
    (T,) [s] the data lie on the "time" timeline (as in trajectories), else on the "frame"
    sequence. ``threshold`` (1 - qhat) is drawn beside the scores. Returns the path.
    """
    import rerun as rr

    check_jpeg_quality(jpeg_quality)
    imgs = np.asarray(images)
    s = np.asarray(scores, np.float64).reshape(-1)
    f = np.asarray(flags).reshape(-1)
    n = len(imgs)
    if imgs.ndim != 4 or imgs.shape[-1] != 3 or imgs.dtype != np.uint8:
        raise InputError(f"`images` must be a (T, H, W, 3) uint8 array; got {imgs.shape} {imgs.dtype}.")
    if s.shape != (n,) or f.shape != (n,):
        raise InputError(
            f"`scores` and `flags` must have {n} entries (one per image); got {s.shape}, {f.shape}."
        )
    f = f.astype(bool)
    if times_s is not None:
        t = np.asarray(times_s, np.float64).reshape(-1)
        if t.shape != (n,) or not (np.diff(t) >= 0).all():
            raise InputError(f"`times_s` must be {n} non-decreasing times [s]; got shape {t.shape}.")
        timeline, index = TIMELINE, rr.TimeColumn(TIMELINE, duration=t)
    else:
        t = np.arange(n, dtype=np.float64)
        timeline, index = FRAME_TIMELINE, rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(n))

    h, w = imgs.shape[1:3]
    name = f"failure detector: {int(f.sum())}/{n} flagged"
    with recording(out_path, "detector", blueprints.detector(timeline), name) as rec:
        rec.log(E.DETECTOR_SCORE, rr.SeriesLines(colors=SCORE_RGB, names="sigma(I)"), static=True)
        rec.send_columns(E.DETECTOR_SCORE, indexes=[index], columns=rr.Scalars.columns(scalars=s))
        rec.log(
            E.DETECTOR_FLAG,
            rr.SeriesLines(colors=FAILED_RGB, names="flag", interpolation_mode="stepafter"),
            static=True,
        )
        rec.send_columns(
            E.DETECTOR_FLAG, indexes=[index], columns=rr.Scalars.columns(scalars=f.astype(float))
        )
        if threshold is not None:
            rec.log(E.DETECTOR_THRESHOLD, rr.SeriesLines(colors=FAILED_RGB, names="1 - qhat"), static=True)
            rec.send_columns(
                E.DETECTOR_THRESHOLD,
                indexes=[index],
                columns=rr.Scalars.columns(scalars=np.full(n, float(threshold))),
            )
        box = rr.Boxes2D(mins=[0, 0], sizes=[w, h], colors=FAILED_RGB, radii=max(1.0, 0.01 * w))
        for k in range(n):
            if times_s is None:
                rec.set_time(FRAME_TIMELINE, sequence=k)
            else:
                rec.set_time(TIMELINE, duration=float(t[k]))
            rec.log(E.DETECTOR_CAMERA, image_archetype(imgs[k], jpeg_quality))
            if f[k]:
                rec.log(f"{E.DETECTOR_CAMERA}/flag", box)
            elif k and f[k - 1]:
                rec.log(f"{E.DETECTOR_CAMERA}/flag", rr.Clear(recursive=False))
    return Path(out_path)
