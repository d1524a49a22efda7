"""Preview sheets: one runway under every condition at a few states, labelled, as one PNG."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

import airsim
from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.infra.outputs import claim_file
from airsim.world.conditions import conditions

# (label, state): centred, left of the centreline, right of it, turned left
PREVIEW_STATES: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("centre", (0.0, 120.0, 0.0)),
    ("left 6 m", (6.0, 120.0, 0.0)),
    ("right 6 m", (-6.0, 120.0, 0.0)),
    ("turned 15 deg", (0.0, 120.0, 15.0)),
)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((18, img.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def preview_sheet(
    runway: str,
    out: Path,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    camera: airsim.CameraConfig | None = None,
    *,
    overwrite: bool = False,
    option: str = "out",
) -> Path:
    """Render ``runway`` under the six conditions at the preview states and write one labelled PNG.

    An existing file at ``out`` is replaced only with ``overwrite`` (``airsim.infra.outputs.claim_file``).
    """
    out = claim_file(out, overwrite=overwrite, option=option, suffixes=(".png",))
    camera = (camera or airsim.CameraConfig()).model_copy(update={"resolution": tuple(resolution)})
    with airsim.Sensor(runway, camera=camera) as sensor:
        rows = []
        for cond in conditions():
            tiles = [
                _label(sensor.render(state, cond), f"{runway} {cond} | {label}")
                for label, state in PREVIEW_STATES
            ]
            rows.append(np.concatenate([np.pad(t, ((0, 2), (0, 2), (0, 0))) for t in tiles], axis=1))
    sheet = np.concatenate(rows, axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.png")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise InputError(f"`{option}` {out} could not be written (PNG encoder).")
    os.replace(tmp, out)
    return out
