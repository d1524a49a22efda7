"""The image-space finish of the wing camera's render: the lamps' light pool, the bulbs' glow and the haze.

The camera and the lamps are rigid on the aircraft and the ground is flat, so the pool's
irradiance at each pixel is one map per camera: the scene is drawn lit as at the pool's
brightest and each pixel darkened to its own irradiance (which keeps 8-bit precision where
the pool is). Haze blends each ground row toward the haze colour by its ground distance.
Under auto exposure both are one multiply and one add of per-pixel uint8 maps (``_Fused``).
``airsim.camera.sensor`` sets a condition's maps here and calls ``apply`` on every drawn image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from airsim.camera import aircraft_lights, imaging
from airsim.camera.config import CameraConfig
from airsim.world.conditions import Lighting

BULB_LEVEL = 245  # while lamps light the ground, only emissive bulbs reach this level in the drawn image
LIT_CAP = (
    0.96  # ... because the ground is drawn at most this bright then (white paint stays under BULB_LEVEL)
)


@dataclass(frozen=True)
class _Fused:
    """The image-space finish of a condition under auto exposure: rows, per-pixel maps (uint8)."""

    rows: slice  # the band that is multiplied (ground rows with lamps, else the haze rows)
    haze_rows: slice
    haze_in_band: slice  # the haze rows within the band
    mult: np.ndarray  # (R, W, 3): 255 * lamp darkening * (1 - haze weight)
    add: np.ndarray  # (Rh, W, 3): 255 * haze weight * haze colour
    cap: np.ndarray | None  # (Rh, W, 3): a glowing bulb seen through the haze; None without bulbs


def _glow(band: np.ndarray) -> np.ndarray:
    """255 on the channels of ``band`` (R, W, 3) that reach BULB_LEVEL (the bulbs), 0 elsewhere."""
    flat = band.reshape(band.shape[0], -1)  # one channel: a scalar compares every value
    return cv2.compare(flat, BULB_LEVEL, cv2.CMP_GE).reshape(band.shape)  # type: ignore[call-overload,no-any-return]


def camera_value(im: imaging.Imaging, linear: np.ndarray | float, gain: float) -> np.ndarray:
    """What the camera makes of linear light at ``gain``: tone-mapped (auto) or scaled (fixed)."""
    if im.exposure == "auto":
        return imaging.tone(im, linear, gain)
    return gain * np.asarray(linear, np.float64)


class Finish:
    """The per-camera maps (ground seen by each pixel, lamp irradiance) and a condition's pool and haze."""

    def __init__(self, camera: CameraConfig) -> None:
        self.camera = camera
        h = camera.resolution[1]
        self.ground_xy, self.sees_ground = aircraft_lights.ground_points(camera)  # (H, W, 2), (H, W)
        self.lamp_maps = {
            "taxi": self._lamp_map(camera.lights.taxi_lamp),
            "landing": self._lamp_map(camera.lights.landing_lamp),
        }
        rows = np.nonzero(self.sees_ground.any(axis=1))[0]
        self.ground_rows = slice(int(rows.min()), h) if len(rows) else slice(h, h)
        self.pool: np.ndarray | None = None  # (R, W, 3) uint8 darkening of the ground rows, 255 = none
        self.bulbs = False
        self.lit_pool_fraction = 0.0  # of the ground pixels, those lit mostly by the lamps
        self._haze_key: tuple[float, float] | None = None
        self.haze_rows = slice(0, 0)
        self.haze_weight = np.zeros((0, 1, 1), np.float32)
        self.fog_color = np.zeros(3, np.float32)
        self._fused: _Fused | None = None

    def _lamp_map(self, lamp: aircraft_lights.Lamp) -> np.ndarray:
        """The lamp's irradiance at full brightness on the ground each pixel sees (H, W); 0 off the ground."""
        e = aircraft_lights.ground_irradiance(lamp, self.ground_xy)
        return np.where(self.sees_ground, e, 0.0).astype(np.float32)

    def lamp_irradiance(self, levels: dict[str, float]) -> np.ndarray | None:
        """The lamps' irradiance on the ground each pixel sees (H, W), or None when all are off."""
        on = [level * self.lamp_maps[name] for name, level in levels.items() if level > 0]
        return np.sum(on, axis=0) if on else None

    # -- a condition's maps -----------------------------------------------------------------
    def set_condition(
        self, L: Lighting, lit: float, lamps: np.ndarray | None, drawn: float, gain: float
    ) -> None:
        """The pool (from the drawn ground level ``drawn`` to each pixel's own), the haze and their fused maps."""
        self._set_pool(lit, lamps, drawn, gain)
        self.bulbs = self.pool is not None and L.night > 0.01
        self._set_haze(L, gain)
        self._set_fused()

    def _set_pool(self, lit: float, lamps: np.ndarray | None, drawn: float, gain: float) -> None:
        """The per-pixel darkening from the drawn ground level to each pixel's own lamp-lit level, and the pool's size."""
        self.pool, self.lit_pool_fraction = None, 0.0
        if lamps is None:
            return
        own = camera_value(self.camera.imaging, lit + lamps, gain)
        dark = np.where(self.sees_ground, np.minimum(1.0, own / drawn), 1.0)[self.ground_rows]
        self.pool = np.repeat(np.rint(dark * 255)[..., None], 3, axis=2).astype(np.uint8)
        share = (lamps / (lit + lamps))[self.sees_ground]
        self.lit_pool_fraction = float(np.mean(share >= 0.5))  # ground pixels lit mostly by the lamps

    def _set_haze(self, L: Lighting, gain: float) -> None:
        """The haze's rows, weights (by ground distance) and colour (as the camera sees it) for a condition."""
        key = (L.fog_start_m, L.fog_end_m)
        if key != self._haze_key:
            dist = self._row_ground_distance()
            f = np.clip((dist - L.fog_start_m) / (L.fog_end_m - L.fog_start_m), 0.0, 1.0) ** 0.8  # (H,)
            f[~np.isfinite(dist)] = 0.0  # sky rows: the skybox has its own horizon haze
            rows = np.nonzero(f * 255 >= 1)[0]
            self.haze_rows = slice(int(rows.min()), int(rows.max()) + 1) if len(rows) else slice(0, 0)
            self.haze_weight = f[self.haze_rows, None, None].astype(np.float32)  # (R, 1, 1)
            self._haze_key = key
        im = self.camera.imaging
        fog = np.asarray(L.fog_rgb, np.float64)
        if im.exposure == "auto":
            fog = imaging.tone(im, fog * im.night_scale(L.night), gain)
        self.fog_color = fog.astype(np.float32)

    def _set_fused(self) -> None:
        """Auto exposure: pool and haze as one multiply and one add of per-pixel uint8 maps (cheaper than floats)."""
        self._fused = None
        if self.camera.imaging.exposure != "auto":
            return
        w = self.camera.resolution[0]
        h0, h1 = self.haze_rows.start, self.haze_rows.stop
        rows = self.ground_rows if self.pool is not None else self.haze_rows
        if rows.start > h0 and h1 > h0:
            rows = slice(h0, rows.stop)
        n = rows.stop - rows.start
        keep = np.ones((n, w, 3), np.float32)
        if self.pool is not None:
            p0 = self.ground_rows.start - rows.start
            keep[p0 : p0 + self.pool.shape[0]] = self.pool / 255.0
        hz = slice(h0 - rows.start, h1 - rows.start)
        weight = self.haze_weight  # (R, 1, 1)
        keep[hz] *= 1 - weight
        add = np.broadcast_to(weight * self.fog_color * 255.0, (h1 - h0, w, 3))
        cap = (1 - weight) * 255.0 + add  # a full-glow bulb, hazed
        self._fused = _Fused(
            rows=rows,
            haze_rows=self.haze_rows,
            haze_in_band=hz,
            mult=np.rint(keep * 255).astype(np.uint8),
            add=np.ascontiguousarray(np.rint(add).astype(np.uint8)),
            cap=np.ascontiguousarray(np.rint(cap).astype(np.uint8)) if self.bulbs else None,
        )

    def _row_ground_distance(self) -> np.ndarray:
        """Distance [m] from the camera to the ground seen at each image row (inf at and above the horizon)."""
        cam = self.camera
        _, h = cam.resolution
        tan_half = math.tan(math.radians(cam.fovy_deg) / 2)
        rows = (np.arange(h) + 0.5 - h / 2) / (h / 2)  # -1 top .. +1 bottom
        below_deg = cam.pitch_down_deg + np.degrees(np.arctan(rows * tan_half))  # angle below the horizon
        with np.errstate(divide="ignore"):
            dist = np.where(
                below_deg > 0.05, cam.height_m / np.sin(np.radians(np.maximum(below_deg, 0.05))), np.inf
            )
        return dist

    # -- every image ------------------------------------------------------------------------
    def apply(self, img: np.ndarray) -> None:
        """The image-space part of the camera, in place: the lamps' pool, the bulbs' glow and the haze."""
        f = self._fused
        if f is None:  # fixed exposure: the pool, then the haze exactly as before the camera model
            if self.pool is not None:
                self._light_pool(img)
            self._haze(img)
            return
        band, hazed = img[f.rows], img[f.haze_rows]
        if not band.size:  # a tiny image may see no ground far enough for haze, and no lamps
            return
        glow = _glow(band) if f.cap is not None else None
        cv2.multiply(band, f.mult, band, scale=1 / 255)  # pool and haze darkening, one multiply
        if hazed.size:
            cv2.add(hazed, f.add, hazed)  # the haze's own light
        if glow is not None and f.cap is not None:
            if hazed.size:
                far = glow[f.haze_in_band]
                cv2.min(far, f.cap, far)  # bulbs in the haze are hazed too
            cv2.max(band, glow, band)

    def _light_pool(self, img: np.ndarray) -> None:
        """Darken each ground pixel from the drawn brightness to its own lamp-lit one; bulbs keep their glow."""
        assert self.pool is not None
        band = img[self.ground_rows]
        glow = _glow(band) if self.bulbs else None
        cv2.multiply(band, self.pool, band, scale=1 / 255)
        if glow is not None:
            cv2.max(band, glow, band)

    def _haze(self, img: np.ndarray) -> np.ndarray:
        """Aerial perspective on the flat ground: blend each row toward the haze colour by its ground distance.

        Exact for a camera at fixed height and pitch over flat ground, which is what this sensor is;
        MuJoCo's own fog is not used because it blackens the skybox.
        """
        band = img[self.haze_rows]
        if band.size:
            color = self.fog_color * 255.0
            band[:] = (band + self.haze_weight * (color - band) + 0.5).astype(np.uint8)
        return img
