"""The wing camera: pose on the aircraft, field of view and image size, in one config.

Defaults (the paper is silent on them): under the right wing, 3.4 m right of the fuselage
axis, 0.9 m ahead of the main gear, 2.85 m above the ground, looking straight ahead and
12 deg down, 45 deg vertical field of view, 360x200 pixels (the paper's capture size).
The config also holds what the camera does with the light (``imaging``: auto exposure, a
tone curve, noise) and the aircraft's lamps that light the ground it sees (``lights``).
Because the camera sits right of the axis, the centreline appears left of the image
centre when px = 0.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from airsim.camera.aircraft_lights import AircraftLights
from airsim.camera.imaging import Imaging
from airsim.infra import defaults
from airsim.infra.errors import InputError

MAX_SIDE_PX = 4096  # the offscreen framebuffer is allocated at the image size, up to this


class CameraConfig(BaseModel):
    """Pose of the camera in the aircraft frame (x right, y forward, z up) and its image."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    right_m: float = Field(3.4, description="offset to the right of the fuselage axis [m]")
    forward_m: float = Field(0.9, description="offset ahead of the main gear [m]")
    height_m: float = Field(2.85, gt=0, description="height above the ground [m]")
    pitch_down_deg: float = Field(12.0, ge=-30, le=80, description="tilt below the horizontal [deg]")
    yaw_left_deg: float = Field(
        0.0, ge=-45, le=45, description="rotation to the left of straight ahead [deg]"
    )
    fovy_deg: float = Field(45.0, gt=5, lt=150, description="vertical field of view [deg]")
    resolution: tuple[int, int] = Field(defaults.RESOLUTION, description="image (width, height) [px]")
    imaging: Imaging = Field(Imaging(), description="exposure, tone curve and noise (airsim.camera.imaging)")
    lights: AircraftLights = Field(
        AircraftLights(), description="the aircraft's lamps (airsim.camera.aircraft_lights)"
    )

    @field_validator("resolution")
    @classmethod
    def _resolution_fits(cls, v: tuple[int, int]) -> tuple[int, int]:
        w, h = v
        if not (8 <= w <= MAX_SIDE_PX and 8 <= h <= MAX_SIDE_PX):
            raise InputError(
                f"`resolution` must be WxH with both sides in [8, {MAX_SIDE_PX}] px; got {w}x{h}"
            )
        return v

    def xyaxes(self) -> list[float]:
        """MuJoCo camera axes in the aircraft frame: image right (x) and image up (y); it looks along -z."""
        p, y = math.radians(self.pitch_down_deg), math.radians(self.yaw_left_deg)
        right = (math.cos(y), math.sin(y), 0.0)
        up = (-math.sin(y) * math.sin(p), math.cos(y) * math.sin(p), math.cos(p))
        return [*right, *up]


def parse_resolution(text: str) -> tuple[int, int]:
    """'360x200' -> (360, 200), with a one-line error for anything else."""
    try:
        w, h = (int(s) for s in text.lower().split("x"))
    except ValueError:
        raise InputError(f"resolution must be WxH, e.g. 360x200; got {text!r}.") from None
    CameraConfig(resolution=(w, h))
    return w, h


def project(camera: CameraConfig, state: tuple[float, float, float], points: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of world points (N, 3) seen from the wing camera at ``state``; NaN behind it.

    World frame: x to the right of the centreline (x = -px), y down the runway, z up. A pinhole
    model with MuJoCo's conventions: vertical field of view ``fovy_deg``, square pixels, row 0 at the top.
    """
    px, py, theta_deg = state
    yaw = math.radians(theta_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # aircraft -> world (yaw left positive)
    ax = np.asarray(camera.xyaxes()).reshape(2, 3)
    right, up = rot @ ax[0], rot @ ax[1]
    back = np.cross(right, up)  # the camera looks along -back
    origin = np.array([-px, py, 0.0]) + rot @ np.array([camera.right_m, camera.forward_m, camera.height_m])
    rel = np.asarray(points, np.float64) - origin  # (N, 3)
    depth = -(rel @ back)
    w, h = camera.resolution
    f = (h / 2) / math.tan(math.radians(camera.fovy_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = w / 2 + f * (rel @ right) / depth
        row = h / 2 - f * (rel @ up) / depth
    out = np.stack([col, row], axis=1)
    out[depth <= 0] = np.nan
    return out
