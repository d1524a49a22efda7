"""What the camera sees, measured: image statistics per condition and the dusk sweep (lamps, exposure).

``image_statistics`` gives, per condition, the mean brightness of the image and the contrast
of the centreline against the pavement beside it within 30 m ahead (Michelson contrast of the
luminance at projected points), over seeded random states. ``dusk_sweep`` renders one state
from sun hour 17 to 21 in 0.25 h steps, clear and overcast, and plots the mean brightness, the
exposure gain and the lit pool's size (the share of ground pixels lit mostly by the lamps).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from airsim.camera.config import CameraConfig, project
from airsim.world.conditions import Condition
from airsim.world.painter import centreline_stripes
from tools.figures.common import _plt, _save

SWEEP_HOURS = tuple(float(h) for h in np.arange(17.0, 21.0 + 1e-9, 0.25))
SWEEP_CLOUDS = (0.0, 0.9)
SWEEP_STATE = (0.0, 150.0, 0.0)
CONTRAST_AHEAD_M = (4.0, 30.0)
PAVEMENT_OFFSET_M = 2.0  # the pavement sample beside each centreline point


def _luma(img: np.ndarray) -> np.ndarray:
    return img.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)


def centreline_contrast(
    img: np.ndarray, camera: CameraConfig, state: tuple[float, float, float], spec: Any
) -> float:
    """Michelson contrast of centreline paint against the pavement 2 m beside it, 4-30 m ahead; NaN if none is seen."""
    _, py, _ = state
    marks = [y for a, b in centreline_stripes(spec) for y in np.arange(a + 0.5, b - 0.5, 1.0)]
    ys = np.array([y for y in marks if CONTRAST_AHEAD_M[0] <= y - py <= CONTRAST_AHEAD_M[1]])
    if not len(ys):
        return float("nan")
    lum = _luma(img)
    h, w = lum.shape

    def sample(x: float) -> np.ndarray:
        pix = project(camera, state, np.column_stack([np.full(len(ys), x), ys, np.zeros(len(ys))]))
        ok = np.isfinite(pix).all(axis=1)
        c, r = np.round(pix[ok]).astype(int).T if ok.any() else (np.zeros(0, int), np.zeros(0, int))
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        out = np.full(len(ys), np.nan)
        out[np.flatnonzero(ok)[inside]] = lum[r[inside], c[inside]]
        return out

    line = sample(0.0)
    pave = (sample(PAVEMENT_OFFSET_M) + sample(-PAVEMENT_OFFSET_M)) / 2
    ok = np.isfinite(line) & np.isfinite(pave)
    if not ok.any():
        return float("nan")
    a, b = float(line[ok].mean()), float(pave[ok].mean())
    return (a - b) / max(a + b, 1e-6)


def image_statistics(
    runway: str, conditions: list[str], camera: CameraConfig | None = None, n: int = 24, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Per condition: mean brightness [0-255], centreline contrast within 30 m, exposure gain; over n seeded states."""
    from airsim.camera.sensor import Sensor
    from airsim.world.runways import runway as get_runway

    camera = camera or CameraConfig()
    spec = get_runway(runway)
    rng = np.random.default_rng(seed)
    states = np.column_stack([rng.uniform(-6, 6, n), rng.uniform(100, 250, n), rng.uniform(-15, 15, n)])
    out: dict[str, dict[str, float]] = {}
    with Sensor(spec, camera=camera) as sensor:
        for cond in conditions:
            imgs = sensor.render_batch(states, cond)
            contrast = [
                centreline_contrast(im, camera, tuple(s), spec) for im, s in zip(imgs, states, strict=True)
            ]
            out[cond] = {
                "mean_brightness": float(imgs.mean()),
                "centreline_contrast": float(np.nanmean(contrast)),
                "gain": sensor.gain,
                "taxi_light": sensor.lamp_levels["taxi"],
            }
    return out


def sweep(runway: str = "KMWH", camera: CameraConfig | None = None) -> dict[str, Any]:
    """Frames and measures of the dusk sweep: hours x clouds at one state."""
    from airsim.camera.sensor import Sensor

    camera = camera or CameraConfig()
    frames: dict[float, list[np.ndarray]] = {c: [] for c in SWEEP_CLOUDS}
    rows: list[dict[str, float]] = []
    with Sensor(runway, camera=camera) as sensor:
        for cloud in SWEEP_CLOUDS:
            for hour in SWEEP_HOURS:
                img = sensor.render(SWEEP_STATE, Condition(sun_hour=hour, cloud_cover=cloud))
                frames[cloud].append(img)
                rows.append(
                    {
                        "hour": hour,
                        "cloud": cloud,
                        "mean_brightness": float(img.mean()),
                        "gain": sensor.gain,
                        "taxi_light": sensor.lamp_levels["taxi"],
                        "lit_pool_fraction": sensor.lit_pool_fraction,
                    }
                )
    return {"frames": frames, "rows": rows}


def largest_step(rows: list[dict[str, float]], key: str) -> float:
    """The largest change of ``key`` between neighbouring hours of one cloud cover, over its range."""
    worst = 0.0
    for cloud in SWEEP_CLOUDS:
        v = np.array([r[key] for r in rows if r["cloud"] == cloud])
        span = float(v.max() - v.min())
        if len(v) > 1 and span > 0:
            worst = max(worst, float(np.abs(np.diff(v)).max()) / span)
    return worst


def dusk_sweep_png(
    out: str | Path, runway: str = "KMWH", camera: CameraConfig | None = None
) -> dict[str, Any]:
    """The README's dusk sweep: frames every 0.5 h (clear, overcast) over curves of brightness, gain and pool."""
    plt = _plt()
    data = sweep(runway, camera)
    rows = data["rows"]
    show = [i for i, h in enumerate(SWEEP_HOURS) if abs(h * 2 - round(h * 2)) < 1e-9]
    fig = plt.figure(figsize=(13, 5.6))
    grid = fig.add_gridspec(3, len(show), height_ratios=[0.8, 0.8, 2.2], hspace=0.25, wspace=0.04)
    for r, cloud in enumerate(SWEEP_CLOUDS):
        for k, i in enumerate(show):
            ax = fig.add_subplot(grid[r, k])
            ax.imshow(data["frames"][cloud][i])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"{SWEEP_HOURS[i]:g} h", fontsize=9)
            if k == 0:
                ax.set_ylabel("clear" if cloud == 0 else "overcast", fontsize=9)
    ax = fig.add_subplot(grid[2, :])
    ax2 = ax.twinx()
    for cloud, style in zip(SWEEP_CLOUDS, ("-", "--"), strict=True):
        sel = [x for x in rows if x["cloud"] == cloud]
        hours = [x["hour"] for x in sel]
        label = "clear" if cloud == 0 else "overcast"
        ax.plot(hours, [x["mean_brightness"] for x in sel], "k" + style, label=f"mean brightness, {label}")
        ax2.plot(
            hours, [100 * x["lit_pool_fraction"] for x in sel], "C1" + style, label=f"lit pool %, {label}"
        )
        ax2.plot(
            hours,
            [100 * x["taxi_light"] for x in sel],
            "C0" + style,
            alpha=0.6,
            label=f"taxi light %, {label}",
        )
    ax.set_xlabel("sun hour [h] (sunset 19 h)")
    ax.set_ylabel("mean brightness [0-255]")
    ax2.set_ylabel("% (lit pool of the ground; taxi light level)")
    ax.set_ylim(0, 255)
    ax2.set_ylim(0, 105)
    lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    labels = ax.get_legend_handles_labels()[1] + ax2.get_legend_handles_labels()[1]
    ax.legend(lines, labels, fontsize=7, ncol=3, loc="lower left")
    ax.grid(alpha=0.3)
    fig.suptitle(f"{runway} at dusk, state (px, py, theta) = {SWEEP_STATE}: lamps fade in, exposure follows")
    path = _save(fig, out)
    return {
        "png": str(path),
        "rows": rows,
        "largest_step_brightness": largest_step(rows, "mean_brightness"),
        "largest_step_pool": largest_step(rows, "lit_pool_fraction"),
    }
