"""The aircraft's own lights: a taxi light on the nose gear and a landing light in the left wing root.

Each lamp is an elliptical Gaussian beam aimed along the heading and a little down; its
irradiance on the flat ground falls off with the beam angle, the incidence and 1/d^2, so it
lights a pool ahead of the aircraft that moves and turns with it. A lamp's ``range_m`` is the
distance straight ahead at which its irradiance on the ground falls to the night's ambient
light under auto exposure (``NIGHT_AMBIENT``, 0.3% of a high sun's): beyond it the pool fades
into the dark. The lamps are weak beside daylight (the taxi light's pool is a few percent of
the ground's light when the sun is at 8 deg), so they matter only as the sun goes.

Switch-on rule (``auto``): a lamp is off while the sun is above ``on_below_elevation_deg``
(8 deg, about 40 minutes before sunset) and fades in linearly to full as the sun sinks
``fade_deg`` (10 deg) further, to 2 deg below the horizon, so a dusk sweep never jumps. ``on`` and ``off`` force it; a condition string can too
(``night-clear,taxi=off``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:  # the camera's config holds the lights: no import at run time
    from airsim.camera.config import CameraConfig

NIGHT_AMBIENT = (
    0.003  # the night's ambient light under auto exposure (airsim.camera.imaging), the range's reference
)
LampMode = Literal["auto", "on", "off"]


class Lamp(BaseModel):
    """One lamp: where it sits on the aircraft (x right, y forward, z up), where it aims, how wide, how far."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_m: tuple[float, float, float]
    down_deg: float = Field(..., ge=0, le=45, description="aim below the horizontal [deg]")
    half_width_deg: float = Field(..., gt=0, le=90, description="1/e half-width across [deg]")
    half_height_deg: float = Field(..., gt=0, le=45, description="1/e half-height, vertically [deg]")
    range_m: float = Field(
        ..., gt=0, le=2000, description="ground distance ahead where it falls to the night ambient"
    )


TAXI = Lamp(position_m=(0.0, 3.8, 1.0), down_deg=4.0, half_width_deg=22.0, half_height_deg=6.0, range_m=60.0)
LANDING = Lamp(
    position_m=(-1.2, 1.0, 3.0), down_deg=1.5, half_width_deg=7.0, half_height_deg=3.0, range_m=250.0
)


class AircraftLights(BaseModel):
    """Which lamps shine and when; see the module docstring for the switch-on rule."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    taxi: LampMode = "auto"
    landing: LampMode = "off"
    taxi_lamp: Lamp = TAXI
    landing_lamp: Lamp = LANDING
    on_below_elevation_deg: float = Field(8.0, ge=-20, le=60, description="auto lamps start here [deg]")
    fade_deg: float = Field(10.0, gt=0, le=30, description="auto lamps reach full this far lower [deg]")

    def level(self, mode: LampMode, sun_elevation_deg: float) -> float:
        """Brightness in [0, 1] of a lamp in ``mode`` for a sun at ``sun_elevation_deg``."""
        if mode == "on":
            return 1.0
        if mode == "off":
            return 0.0
        return float(np.clip((self.on_below_elevation_deg - sun_elevation_deg) / self.fade_deg, 0.0, 1.0))


def _beam(lamp: Lamp, rel: np.ndarray) -> np.ndarray:
    """Relative intensity of ``lamp`` toward directions ``rel`` (..., 3) from the lamp, aircraft frame."""
    horiz = np.hypot(rel[..., 0], rel[..., 1])
    across = np.degrees(np.arctan2(rel[..., 0], rel[..., 1]))
    below = np.degrees(np.arctan2(-rel[..., 2], horiz))
    return np.exp(
        -((across / lamp.half_width_deg) ** 2) - ((below - lamp.down_deg) / lamp.half_height_deg) ** 2
    )


def _unit_irradiance(lamp: Lamp, ground_xy: np.ndarray) -> np.ndarray:
    """Irradiance on the ground at (x, y) (..., 2), aircraft frame, of the lamp at unit intensity."""
    p = np.asarray(lamp.position_m)
    rel = np.concatenate([ground_xy, np.zeros_like(ground_xy[..., :1])], axis=-1) - p
    d2 = (rel**2).sum(axis=-1)
    cos_inc = p[2] / np.sqrt(d2)  # the ground's normal is up; the lamp is p_z above it
    return _beam(lamp, rel) * cos_inc / d2


def intensity(lamp: Lamp) -> float:
    """The lamp's intensity that puts ``NIGHT_AMBIENT`` on the ground ``range_m`` straight ahead of it."""
    x, y, _ = lamp.position_m
    at_range = _unit_irradiance(lamp, np.array([x, y + lamp.range_m]))
    return float(NIGHT_AMBIENT / at_range)


def ground_irradiance(lamp: Lamp, ground_xy: np.ndarray) -> np.ndarray:
    """Irradiance of the lamp at full brightness on ground points (..., 2) of the aircraft frame."""
    return intensity(lamp) * _unit_irradiance(lamp, ground_xy)


def ground_points(camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel, the ground point it sees in the aircraft frame (H, W, 2) and a mask of pixels that see ground.

    The camera is rigid on the aircraft and the ground is flat, so this does not depend on the state.
    """
    w, h = camera.resolution
    f = (h / 2) / math.tan(math.radians(camera.fovy_deg) / 2)
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ax = np.asarray(camera.xyaxes()).reshape(2, 3)
    right, up = ax[0], ax[1]
    back = np.cross(right, up)
    ray = (cols[..., None] - w / 2) / f * right + (h / 2 - rows[..., None]) / f * up - back  # (H, W, 3)
    sees = ray[..., 2] < -1e-6
    t = np.where(sees, camera.height_m / np.maximum(-ray[..., 2], 1e-6), 0.0)
    origin = np.array([camera.right_m, camera.forward_m])
    xy = origin + t[..., None] * ray[..., :2]
    return xy, sees
