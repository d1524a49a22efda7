"""What the camera does with the light: exposure (metering, gain limits), a tone curve, clipping, noise.

``auto`` exposure, the default, works like a camera's auto-exposure locked per condition:
1. Metering. At the reference view (``METER_STATE``: on the centreline, 150 m down, heading
   straight) the camera finds the gain ``g`` that brings the mean of the tone-mapped ground
   seen ``METER_RANGE_M`` (6 to 60 m) ahead to ``target`` (0.45 of full scale), within
   ``gain_range`` (0.25 to 32). The gain is then kept for every state of that condition, so
   an image depends only on its state and condition, never on what was rendered before.
2. Tone curve and clipping: a pixel is ``min(1, g * x) ** (1 / gamma)`` of the linear
   radiance ``x``, ``gamma = 2.2`` (the sRGB-like curve of a real camera); what exceeds full
   scale clips. The curve and the gain are folded into the scene's lights and textures (a
   power law separates over products), so they cost nothing per frame; that is exact on the
   flat ground and approximate on the aircraft and the light fixtures.
3. Noise: Gaussian, drawn in the tone-mapped image, where a constant spread is the
   sqrt(signal) spread of shot noise; its spread in 8-bit levels is
   ``noise * sqrt((1.5^2) * g + (0.8 * g)^2)`` (shot and read terms, both growing with the
   gain). The realisation is seeded by the image's state (to 1 mm and 0.001 deg, so that a
   float32 copy of a state or a batched rollout's last-bit rounding draws the same), its
   condition and the dataset's seed: it picks one of ``NOISE_FRAMES`` fields made from the
   seed and an offset into it, so every render stays reproducible pixel for pixel.

The night: the fixed look's night ambient (6% of a high sun's, so that a linear camera sees
something) is 20x what a night is beside the aircraft's lamps. Under auto exposure the night's
ambient light, sky and haze are scaled by ``1 - night * (1 - NIGHT_DARKNESS)`` (0.05 at full
night), and the exposure finds the lamps' pool.

``fixed`` exposure is today's look: gain 1, linear (gamma 1); with ``noise = 0`` and the
aircraft's lights off it renders exactly what the camera rendered before this model (the
lamps barely show there: they are made for the darker night of auto exposure).
"""

from __future__ import annotations

import hashlib
import struct
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from airsim.infra.errors import InputError

SENSOR_VERSION = 2  # bump when a state and condition render differently (2: lamps, exposure, noise)
METER_STATE = (0.0, 150.0, 0.0)
METER_RANGE_M = (6.0, 60.0)
NIGHT_DARKNESS = 0.05  # auto exposure: the night's ambient, sky and haze are this share of the fixed look's
NOISE_FRAMES = 8
NOISE_BYTES = 64 << 20  # at most this much float noise per sensor (8 fields at 360x200 take 9 MB)
NOISE_MARGIN_PX = 32  # fields are this much larger than the image: the room for the offsets
SHOT_LEVELS, READ_LEVELS = 1.5, 0.8  # noise spreads at gain 1 [8-bit levels]


class Imaging(BaseModel):
    """The camera's exposure, tone curve and noise (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    exposure: Literal["auto", "fixed"] = Field(
        "auto", description="auto: metered per condition; fixed: gain 1, linear"
    )
    target: float = Field(0.45, gt=0, lt=1, description="auto: tone-mapped mean of the metered ground")
    gain_range: tuple[float, float] = Field((0.25, 32.0), description="auto: the lowest and highest gain")
    gamma: float = Field(
        2.2, ge=1, le=3, description="auto: the tone curve's exponent, pixel = (g x)^(1/gamma)"
    )
    noise: float = Field(
        1.0, ge=0, le=20, description="sensor noise, in units of the default level; 0 = none"
    )

    @field_validator("gain_range")
    @classmethod
    def _gains_ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        if not (0 < lo <= hi <= 64):
            raise InputError(
                f"`gain_range` must be (low, high) with 0 < low <= high <= 64; got ({lo:g}, {hi:g})"
            )
        return v

    @property
    def tone_gamma(self) -> float:
        """The tone curve's exponent actually applied: 1 for fixed exposure."""
        return self.gamma if self.exposure == "auto" else 1.0

    def night_scale(self, night: float) -> float:
        """The factor on the night's ambient light, sky and haze (1 for fixed exposure)."""
        return 1.0 if self.exposure == "fixed" else 1.0 - night * (1.0 - NIGHT_DARKNESS)

    def noise_levels(self, gain: float) -> float:
        """The noise's spread [8-bit levels] at ``gain``."""
        return self.noise * float(np.sqrt(SHOT_LEVELS**2 * gain + (READ_LEVELS * gain) ** 2))


def metered_gain(imaging: Imaging, albedo: np.ndarray, irradiance: np.ndarray) -> float:
    """The gain that brings the mean of ``min(1, g * albedo * irradiance) ** (1/gamma)`` to the target.

    ``albedo`` and ``irradiance`` are samples (N,) of the metered ground at the reference view.
    Gain 1 for fixed exposure; bisection on log g otherwise (the mean rises with g).
    """
    if imaging.exposure == "fixed":
        return 1.0
    x = np.asarray(albedo, np.float64) * np.asarray(irradiance, np.float64)
    lo, hi = np.log(imaging.gain_range[0]), np.log(imaging.gain_range[1])

    def mean(logg: float) -> float:
        return float(np.mean(np.minimum(1.0, np.exp(logg) * x) ** (1 / imaging.gamma)))

    if mean(hi) <= imaging.target:
        return float(np.exp(hi))
    if mean(lo) >= imaging.target:
        return float(np.exp(lo))
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if mean(mid) < imaging.target else (lo, mid)
    return float(np.exp((lo + hi) / 2))


def tone(imaging: Imaging, linear: np.ndarray | float, gain: float) -> np.ndarray:
    """The tone-mapped value in [0, 1] of linear radiance (clipped at full scale)."""
    return np.minimum(1.0, gain * np.asarray(linear, np.float64)) ** (1 / imaging.tone_gamma)


def encode_texture(imaging: Imaging, img: np.ndarray) -> np.ndarray:
    """A uint8 texture of albedos re-encoded for the tone curve: a -> a ** (1/gamma) (identity when linear)."""
    g = imaging.tone_gamma
    if g == 1.0:
        return img
    lut = np.clip(255.0 * (np.arange(256) / 255.0) ** (1 / g) + 0.5, 0, 255).astype(np.uint8)
    return cv2.LUT(np.ascontiguousarray(img), lut)


class NoiseBank:
    """Seeded noise fields for one image size and one seed, split into a positive and a negative uint8 part.

    Adding one and subtracting the other is two saturating uint8 operations per frame (clipping
    at 0 and 255 as a sensor does); ``scale`` rebuilds the parts for a new spread.
    """

    def __init__(self, resolution: tuple[int, int], seed: int) -> None:
        w, h = resolution
        m = NOISE_MARGIN_PX
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5E4501]))
        frames = int(
            np.clip(NOISE_BYTES // ((h + m) * (w + m) * 3 * 4), 1, NOISE_FRAMES)
        )  # big images: fewer
        self.frames = frames
        self._unit = rng.standard_normal((frames, h + m, w + m, 3), dtype=np.float32)
        self._size = (h, w)
        self._key = seed.to_bytes(8, "little")
        self._cond: np.ndarray | None = None
        self._cond_bytes = b""
        self.levels = -1.0
        self._pos = self._neg = np.zeros((0,), np.uint8)

    def scale(self, levels: float) -> None:
        """Set the spread [8-bit levels] of the noise added by ``apply``."""
        if levels == self.levels:
            return
        n = np.rint(self._unit * levels)
        self._pos = np.clip(n, 0, 255).astype(np.uint8)
        self._neg = np.clip(-n, 0, 255).astype(np.uint8)
        self.levels = levels

    def pick(self, state: tuple[float, float, float], cond_vector: np.ndarray) -> tuple[int, int, int]:
        """(field, row offset, column offset) of the image at ``state`` under a condition: a hash of both and the seed."""
        if cond_vector is not self._cond:
            self._cond, self._cond_bytes = cond_vector, struct.pack("<2f", *cond_vector.tolist())
        px, py, th = (round(v * 1000) for v in state)  # mm and millidegrees: float rounding picks the same
        key = struct.pack("<3q", px, py, th) + self._cond_bytes
        digest = hashlib.blake2b(key, digest_size=8, key=self._key).digest()
        v = int.from_bytes(digest, "little")
        m = NOISE_MARGIN_PX
        return v % self.frames, (v >> 8) % m, (v >> 16) % m

    def apply(self, img: np.ndarray, pick: tuple[int, int, int]) -> np.ndarray:
        """Add the picked noise to ``img`` (H, W, 3) uint8 in place."""
        if self.levels <= 0:
            return img
        k, dy, dx = pick
        h, w = self._size
        cv2.add(img, self._pos[k, dy : dy + h, dx : dx + w], img)
        cv2.subtract(img, self._neg[k, dy : dy + h, dx : dx + w], img)
        return img


def check_seed(seed: int) -> int:
    if not isinstance(seed, int) or seed < 0:
        raise InputError(f"the sensor's noise seed must be an integer >= 0; got {seed!r}")
    return seed
