"""Procedural runway texture painter: a runway spec -> one RGB map of the airfield.

The map covers ``x in [-LATERAL_HALF_M, LATERAL_HALF_M]`` (right positive, world frame) and
``y in [-BEFORE_THRESHOLD_M, length]`` (down-track, threshold at 0). Row 0 is the far end,
column 0 the left edge, like a map with the runway pointing up. Sampling is anisotropic
(finer across the track than along it) so that 0.9 m stripes stay sharp at the camera's
distance while the whole runway fits one texture. Painted maps are cached by spec digest.
"""

from __future__ import annotations

import itertools
import logging
import os
from dataclasses import dataclass

import cv2
import numpy as np

from airsim.paths import cache_dir
from airsim.runway_specs import RunwaySpec

log = logging.getLogger(__name__)

PX_PER_M_X = 12.0  # across the track
PX_PER_M_Y = 4.0  # along the track
LATERAL_HALF_M = 80.0
BEFORE_THRESHOLD_M = 60.0
PAINTER_VERSION = 1  # bump when the painting code changes, to invalidate cached maps

WHITE = np.array([0.93, 0.93, 0.91], np.float32)
YELLOW = np.array([0.93, 0.72, 0.12], np.float32)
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


def _span(a: float, b: float) -> tuple[float, float]:
    return (min(a, b), max(a, b))


def _rect(x0: float, x1: float, y0: float, y1: float) -> Array:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)


def _strip(p0: Array, p1: Array, width: float) -> Array:
    """A rectangle of ``width`` around the segment p0 -> p1 (metric)."""
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-d[1], d[0]]) * width / 2
    return np.array([p0 + n, p1 + n, p1 - n, p0 - n])


def _pavement_color(kind: str) -> Array:
    return np.array([0.2, 0.2, 0.21] if kind == "asphalt" else [0.56, 0.55, 0.52], np.float32)


DESIGNATION_Y0_M = 57.0


def _designation_end(text: str) -> float:
    """Down-track end [m] of the designation (digits 18 m tall, a letter 12 m, 6 m apart)."""
    if not text:
        return DESIGNATION_Y0_M
    has_letter = text[-1] in "LRC"
    return DESIGNATION_Y0_M + 18.0 + (12.0 + 6.0 if has_letter else 0.0)


def centreline_stripes(spec: RunwaySpec) -> list[tuple[float, float]]:
    """Down-track extents [m] of the centreline stripes: from 12 m past the designation to 30 m before the end."""
    m, L = spec.markings, spec.length_m
    y, out = _designation_end(m.designation) + 12.0, []
    while y < L - 30:
        out.append((y, min(y + m.centreline_stripe_m, L - 30)))
        y += m.centreline_stripe_m + m.centreline_gap_m
    return out


class _Painter:
    """Paints one map; methods are the layers, in order."""

    def __init__(self, spec: RunwaySpec) -> None:
        self.spec = spec
        self.frame = map_frame(spec)
        self.rng = np.random.default_rng(spec.seed)
        h, w = self.frame.shape
        self.canvas = np.empty((h, w, 3), np.float32)
        self.B = spec.half_width_m
        self.paint_color = WHITE * (1 - 0.55 * spec.markings.paint_fade) + _pavement_color(
            spec.pavement.kind
        ) * (0.55 * spec.markings.paint_fade)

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
        L = self.spec.length_m
        for t in self.spec.surroundings.taxiways:
            sign = 1.0 if t.side == "right" else -1.0
            if t.kind == "parallel":
                xc = sign * (self.B + t.offset_m + t.width_m / 2)
                p0 = np.array([xc, max(t.at_m, -BEFORE_THRESHOLD_M)])
                p1 = np.array([xc, min(t.at_m + t.length_m, L)])
            else:  # leaves the runway edge at `at_m`, running ahead and outward
                a = np.deg2rad(t.angle_deg)
                p0 = np.array([sign * self.B * 0.6, t.at_m])
                p1 = p0 + t.length_m * np.array([sign * np.sin(a), np.cos(a)])
            _blend(self.canvas, self.frame, _strip(p0, p1, t.width_m), _pavement_color("asphalt") * 1.1)
            if t.edge_lines:
                d = (p1 - p0) / np.linalg.norm(p1 - p0)
                n = np.array([-d[1], d[0]])
                for side in (-1, 1):
                    off = n * side * (t.width_m / 2 - 0.5)
                    _blend(self.canvas, self.frame, _strip(p0 + off, p1 + off, 0.3), YELLOW, 0.9)
            if t.centreline == "none":
                continue
            line = YELLOW if t.centreline == "yellow" else WHITE
            if t.kind == "parallel":
                _blend(self.canvas, self.frame, _strip(p0, p1, 0.3), line, 0.95)
                continue
            # a merging strip's centreline curves onto the runway centreline (a lead-on line)
            d = (p1 - p0) / np.linalg.norm(p1 - p0)
            knee = p0 + 25.0 * d
            _blend(self.canvas, self.frame, _strip(knee, p1, 0.3), line, 0.95)
            # quadratic Bezier tangent to the centreline behind the knee and to the strip at the knee
            ctrl = knee - (knee[0] / d[0]) * d
            start = ctrl - np.array([0.0, 0.8 * np.linalg.norm(knee - ctrl)])
            s = np.linspace(0, 1, 24)[:, None]
            path = (1 - s) ** 2 * start + 2 * s * (1 - s) * ctrl + s**2 * knee
            for q0, q1 in itertools.pairwise(path):
                _blend(self.canvas, self.frame, _strip(q0, q1, 0.3), line, 0.95)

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
                _rect(min(x_in, x_out), max(x_in, x_out), -30, self.spec.length_m),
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

    def markings(self) -> None:
        m, B, L = self.spec.markings, self.B, self.spec.length_m
        col = self.paint_color
        paint = lambda poly: _blend(self.canvas, self.frame, poly, col)  # noqa: E731
        if m.side_stripes:
            for sign in (-1, 1):
                x_out = sign * (B - 0.3)
                x_in = sign * (B - 0.3 - m.side_stripe_width_m)
                paint(_rect(min(x_in, x_out), max(x_in, x_out), 0, L))
        # threshold: a transverse line and longitudinal bars in two groups split by the centreline
        paint(_rect(-B + 0.3, B - 0.3, 0.0, 1.0))
        n = m.threshold_bars // 2
        if n:
            avail = B - 0.5 - 1.75  # per side, outside the central gap
            bw = min(1.75, avail / (2 * n - 1))
            for sign in (-1, 1):
                for i in range(n):
                    xa = 1.75 + i * 2 * bw
                    paint(_rect(*_span(sign * xa, sign * (xa + bw)), 6.0, 51.0))
        if m.designation:
            self._designation(m.designation, y0=DESIGNATION_Y0_M)
        w2 = m.centreline_width_m / 2
        for y0, y1 in centreline_stripes(self.spec):
            paint(_rect(-w2, w2, y0, y1))
        inner = 0.33 * B
        if m.aiming_point:
            aw = min(9.0, 0.3 * B)
            for sign in (-1, 1):
                paint(_rect(*_span(sign * inner, sign * (inner + aw)), 305.0, 350.0))
        if m.touchdown_zone:
            bars_at = {150.0: 3, 450.0: 2, 600.0: 2, 750.0: 1, 900.0: 1}
            bw = min(1.8, 0.09 * B)
            for y0, k in bars_at.items():
                if y0 + 22.5 > L - 100:
                    continue
                for sign in (-1, 1):
                    for i in range(k):
                        xa = inner + i * 1.7 * bw
                        paint(_rect(*_span(sign * xa, sign * (xa + bw)), y0, y0 + 22.5))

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

    def yellow_lines(self) -> None:
        for ln in self.spec.surroundings.yellow_lines:
            sign = 1.0 if ln.side == "right" else -1.0
            offsets = [0.0, 2 * ln.width_m] if ln.double else [0.0]
            for off in offsets:
                xa = sign * (self.B + ln.offset_m + off)
                xb = xa + sign * ln.width_m
                y1 = min(ln.end_m, self.spec.length_m)
                _blend(self.canvas, self.frame, _rect(min(xa, xb), max(xa, xb), ln.start_m, y1), YELLOW, 0.95)

    def paint(self) -> Array:
        self.grass()
        self.taxiways()
        self.shoulders()
        self.pavement()
        self.markings()
        self.yellow_lines()
        return (self.canvas.clip(0, 1) * 255 + 0.5).astype(np.uint8)


def paint_runway(spec: RunwaySpec, *, use_cache: bool = True) -> Array:
    """The painted map (H, W, 3) uint8 of ``spec``; cached on disk by the spec's digest."""
    path = cache_dir() / "textures" / f"{spec.name}-{spec.digest()}-v{PAINTER_VERSION}.npy"
    if use_cache and path.exists():
        try:
            return np.load(path)
        except (OSError, ValueError):
            log.warning("cached texture %s is unreadable; repainting", path)
    img = _Painter(spec).paint()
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
