"""Procedural runway texture painter: a runway spec -> one RGB map of the airfield.

The map covers ``x in [-LATERAL_HALF_M, LATERAL_HALF_M]`` (right positive, world frame) and
``y in [-BEFORE_THRESHOLD_M, length]`` (down-track, threshold at 0). Row 0 is the far end,
column 0 the left edge, like a map with the runway pointing up. Sampling is anisotropic
(finer across the track than along it) so that 0.9 m stripes stay sharp at the camera's
distance while the whole runway fits one texture. Painted maps are cached by spec digest.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import cv2
import numpy as np

from airsim.camera import elements as scene_elements
from airsim.infra.errors import InputError
from airsim.infra.paths import cache_dir
from airsim.world import layout, markings
from airsim.world.runways import RunwaySpec

log = logging.getLogger(__name__)

PX_PER_M_X = 12.0  # across the track
PX_PER_M_Y = 4.0  # along the track
LATERAL_HALF_M = 80.0
BEFORE_THRESHOLD_M = 60.0
PAINTER_VERSION = 2  # bump when the painting code changes, to invalidate cached maps

WHITE, YELLOW = markings.WHITE, markings.YELLOW
centreline_stripes = markings.centreline_stripes  # the stripes' extents, for the figures and tests
Array = np.ndarray


@dataclass(frozen=True)
class MapFrame:
    """Metric extent of a painted map and its pixel scale."""

    x0: float
    x1: float
    y0: float
    y1: float

    @property
    def shape(self) -> tuple[int, int]:
        return (round((self.y1 - self.y0) * PX_PER_M_Y), round((self.x1 - self.x0) * PX_PER_M_X))

    def to_px(self, pts_m: Array) -> Array:
        """(N, 2) metric (x, y) -> (N, 2) float pixel (col, row)."""
        col = (pts_m[:, 0] - self.x0) * PX_PER_M_X
        row = (self.y1 - pts_m[:, 1]) * PX_PER_M_Y
        return np.stack([col, row], axis=1)


def map_frame(spec: RunwaySpec) -> MapFrame:
    return MapFrame(-LATERAL_HALF_M, LATERAL_HALF_M, -BEFORE_THRESHOLD_M, spec.length_m)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: tuple[float, float]) -> Array:
    """Value noise in [-1, 1]: random values on a coarse lattice, bicubically upsampled."""
    h, w = shape
    ch, cw = max(2, int(h / cell_px[0]) + 2), max(2, int(w / cell_px[1]) + 2)
    coarse = rng.uniform(-1, 1, (ch, cw)).astype(np.float32)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).clip(-1, 1)


def _blend(canvas: Array, frame: MapFrame, poly_m: Array, color: Array, strength: float = 1.0) -> None:
    """Paint the metric polygon ``poly_m`` (N, 2) onto ``canvas`` with anti-aliased edges."""
    px = frame.to_px(np.asarray(poly_m, np.float64))
    h, w = canvas.shape[:2]
    c0, r0 = np.floor(px.min(axis=0)).astype(int) - 2
    c1, r1 = np.ceil(px.max(axis=0)).astype(int) + 2
    c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, w), min(r1, h)
    if c1 <= c0 or r1 <= r0:
        return
    mask = np.zeros((r1 - r0, c1 - c0), np.uint8)
    shift = 4
    pts = np.round((px - [c0, r0]) * (1 << shift)).astype(np.int32)
    cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    a = (mask.astype(np.float32) * (strength / 255.0))[..., None]
    patch = canvas[r0:r1, c0:c1]
    patch *= 1 - a
    patch += a * color


def _pavement_color(kind: str) -> Array:
    return np.array([0.2, 0.2, 0.21] if kind == "asphalt" else [0.56, 0.55, 0.52], np.float32)


class _Painter:
    """Paints one map; methods are the layers, in order."""

    def __init__(self, spec: RunwaySpec) -> None:
        self.spec = spec
        self.frame = map_frame(spec)
        self.rng = np.random.default_rng(spec.seed)
        h, w = self.frame.shape
        self.canvas = np.empty((h, w, 3), np.float32)
        self.B = spec.half_width_m
        self.paint_color = markings.paint_colour(spec)

    def grass(self) -> None:
        s = self.spec.surroundings
        h, w = self.frame.shape
        base = np.asarray(s.grass, np.float32)
        low = _smooth_noise(self.rng, (h, w), (60, 60))
        mid = _smooth_noise(self.rng, (h, w), (8, 20))
        fine = self.rng.normal(0, 1, (h, w)).astype(np.float32)
        shade = 1 + s.grass_variation * (0.6 * low + 0.3 * mid) + 0.06 * fine
        self.canvas[:] = base * shade[..., None]
        # a slight hue shift with the low-frequency noise (patches of drier grass)
        self.canvas[..., 0] += 0.04 * s.grass_variation * low
        self.canvas[..., 2] -= 0.03 * s.grass_variation * low

    def taxiways(self) -> None:
        """The pavement of taxiways and crossing runways (their lines are marks, painted last)."""
        color = _pavement_color("asphalt") * 1.1
        for tx in layout.taxiways(self.spec):
            _blend(self.canvas, self.frame, tx.strip.polygon(), color)
        for c in self.spec.surroundings.crossings:
            strip = layout.crossing_strip(c).polygon()
            _blend(self.canvas, self.frame, strip, _pavement_color(self.spec.pavement.kind))

    def shoulders(self) -> None:
        sh = self.spec.surroundings.shoulder_m
        if sh <= 0:
            return
        color = _pavement_color("asphalt") * 1.25
        for sign in (-1, 1):
            x_in, x_out = sign * self.B, sign * (self.B + sh)
            _blend(
                self.canvas,
                self.frame,
                markings.rect(x_in, x_out, -30, self.spec.length_m),
                color,
            )

    def pavement(self) -> None:
        spec, fr = self.spec, self.frame
        p = spec.pavement
        base = _pavement_color(p.kind)
        # runway rectangle in pixels (axis-aligned: slice directly)
        c0, r1 = fr.to_px(np.array([[-self.B, 0.0]]))[0]
        c1, r0 = fr.to_px(np.array([[self.B, spec.length_m]]))[0]
        c0, c1, r0, r1 = round(c0), round(c1), round(r0), round(r1)
        h, w = r1 - r0, c1 - c0
        low = _smooth_noise(self.rng, (h, w), (40, 40))
        mid = _smooth_noise(self.rng, (h, w), (6, 12))
        grain = self.rng.normal(0, 1, (h, w)).astype(np.float32)
        shade = 1 + 0.08 * low + 0.05 * mid + 0.05 * grain
        # wear: lighter/darker patches (repairs, faded surface)
        patches = _smooth_noise(self.rng, (h, w), (25, 60))
        shade += p.wear * 0.18 * np.where(patches > 0.45, 1.0, 0.0) * (1 if p.kind == "asphalt" else -1)
        region = base * shade[..., None]
        if p.kind == "concrete" and p.slabs_m > 0:
            xs = (np.arange(w) + 0.5) / PX_PER_M_X
            ys = (np.arange(h) + 0.5) / PX_PER_M_Y
            joint_x = np.abs(((xs + 1e-3) % p.slabs_m) - p.slabs_m / 2) > p.slabs_m / 2 - 0.08
            joint_y = np.abs(((ys * 1.0) % (p.slabs_m * 1.5)) - p.slabs_m * 0.75) > p.slabs_m * 0.75 - 0.25
            joints = joint_x[None, :] | joint_y[:, None]
            region[joints] *= 0.8
        if p.rubber > 0:
            # tyre tracks: dark streaks along the track, strongest in the touchdown zone
            xs_m = (np.arange(w) + 0.5) / PX_PER_M_X - self.B
            tracks = np.zeros(w, np.float32)
            for off in (-4.0, -2.5, 2.5, 4.0):
                tracks += np.exp(-(((xs_m - off * self.B / 10) / 1.2) ** 2))
            ys_m = spec.length_m - (np.arange(h) + 0.5) / PX_PER_M_Y
            zone = np.exp(-(((ys_m - 380) / 220) ** 2))
            streak = 0.5 + 0.5 * _smooth_noise(self.rng, (h, w), (30, 2))
            dark = p.rubber * 0.55 * zone[:, None] * tracks[None, :] * streak
            region *= (1 - dark.clip(0, 0.8))[..., None]
        self.canvas[r0:r1, c0:c1] = region

    def paint_marks(self, without: frozenset[str]) -> None:
        """Every mark of the spec (airsim.world.markings) in its order, less those of the elements ``without``."""
        for mark in markings.marks(self.spec):
            if mark.element in without:
                continue
            if mark.text:
                self._designation(mark.text, y0=markings.DESIGNATION_Y0_M)
            else:
                _blend(self.canvas, self.frame, mark.polygon, mark.colour, mark.strength)

    def _designation(self, text: str, y0: float) -> float:
        """Draw the runway number (18 m tall digits) upright for an approaching aircraft; return its far edge."""
        digits = text.rstrip("LRC")
        letter = text[len(digits) :]
        rows = [digits] if not letter else [letter, digits]  # the letter sits nearer the threshold
        y = y0
        for row in rows:
            y = self._text(row, y, height_m=18.0 if row is digits else 12.0) + 6.0
        return y - 6.0

    def _text(self, text: str, y0: float, height_m: float) -> float:
        glyph_w_m, gap_m = 0.33 * height_m, 0.15 * height_m
        total_w = len(text) * glyph_w_m + (len(text) - 1) * gap_m
        hp, wp = round(height_m * PX_PER_M_Y), round(total_w * PX_PER_M_X)
        # draw on an upright canvas at a generous size, then squeeze into the anisotropic map
        big_h = 200
        scale = cv2.getFontScaleFromHeight(cv2.FONT_HERSHEY_SIMPLEX, big_h, 24)
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 24)
        pad = 20
        glyphs = np.zeros((big_h + 2 * pad, tw + 2 * pad), np.uint8)
        cv2.putText(glyphs, text, (pad, big_h + pad), cv2.FONT_HERSHEY_SIMPLEX, scale, 255, 24, cv2.LINE_AA)
        ys, xs = np.nonzero(glyphs)
        glyphs = glyphs[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
        mask = cv2.resize(glyphs, (wp, hp), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        c, r = self.frame.to_px(np.array([[-total_w / 2, y0 + height_m]]))[0]
        c, r = round(c), round(r)
        a = mask[..., None]
        patch = self.canvas[r : r + hp, c : c + wp]
        patch *= 1 - a
        patch += a * self.paint_color
        return y0 + height_m

    def paint(self, without: frozenset[str]) -> Array:
        """The layers in order: ground, then pavement (shoulders under taxiways under the runway), then paint."""
        self.grass()
        if "shoulders" not in without:  # as the ground around them (their layer draws no random numbers)
            self.shoulders()
        self.taxiways()
        self.pavement()
        self.paint_marks(without)
        return (self.canvas.clip(0, 1) * 255 + 0.5).astype(np.uint8)


def paint_runway(spec: RunwaySpec, *, use_cache: bool = True, without: frozenset[str] = frozenset()) -> Array:
    """The painted map (H, W, 3) uint8 of ``spec``, less the painted elements ``without``; cached on disk.

    ``without`` names painted scene elements (airsim.camera.elements.PAINTED) for counterfactual renders;
    the cache keys on the spec's digest, the painter's version and ``without``.
    """
    without = scene_elements.elements(without)
    unpainted = sorted(without - set(scene_elements.PAINTED))
    if unpainted:
        raise InputError(
            f"`without` of the painter takes painted elements ({', '.join(scene_elements.PAINTED)}); "
            f"got {unpainted[0]!r}"
        )
    tag = "".join(f"-no-{e}" for e in sorted(without))
    path = cache_dir() / "textures" / f"{spec.name}-{spec.digest()}-v{PAINTER_VERSION}{tag}.npy"
    if use_cache and path.exists():
        try:
            return np.load(path)
        except (OSError, ValueError):
            log.warning("cached texture %s is unreadable; repainting", path)
    img = _Painter(spec).paint(without)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        # one temporary file per process: workers painting the same runway on a cold cache must not collide
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npy")
        np.save(tmp, img)
        tmp.replace(path)
    return img


def grass_tile(spec: RunwaySpec, size: int = 256) -> Array:
    """A small grass tile (size, size, 3) uint8 for the ground beyond the painted map."""
    rng = np.random.default_rng(spec.seed + 1)
    s = spec.surroundings
    base = np.asarray(s.grass, np.float32)
    low = _smooth_noise(rng, (size, size), (32, 32))
    fine = rng.normal(0, 1, (size, size)).astype(np.float32)
    shade = 1 + s.grass_variation * 0.5 * low + 0.06 * fine
    return ((base * shade[..., None]).clip(0, 1) * 255 + 0.5).astype(np.uint8)
