"""Every painted marking of a runway spec, as metric polygons in paint order (FAA AC 150/5340-1).

Each ``Mark`` names its kind and the scene element it belongs to (``airsim.camera.elements``; None
for markings no counterfactual removes: threshold, designation, touchdown zone, aiming point), so
the painter can leave an element out and the tests can find every marking in the texture and camera.
Lateral sizes are scaled to the modelled width (the paper's B); lengths are the FAA's.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from airsim.world import layout
from airsim.world.runways import RunwaySpec

Array = np.ndarray
WHITE = np.array([0.93, 0.93, 0.91], np.float32)
YELLOW = np.array([0.93, 0.72, 0.12], np.float32)
DESIGNATION_Y0_M = 57.0
TDZ_BARS = {
    150.0: 3,
    450.0: 2,
    600.0: 2,
    750.0: 1,
    900.0: 1,
}  # bars per side at 500 ft steps; 1,000 ft: aiming point
HOLD_LINE_M = (
    0.3  # holding position marking: four 12 in lines, 12 in apart, the dashes 3 ft long with 3 ft gaps
)


@dataclass(frozen=True)
class Mark:
    """One painted polygon: what it is, its scene element (None: always painted), where, its colour."""

    kind: str
    element: str | None
    polygon: Array  # (N, 2) metric (x, y)
    colour: Array
    strength: float = 1.0
    text: str = ""  # a designation's characters: ``polygon`` is then their bounding box


def rect(x0: float, x1: float, y0: float, y1: float) -> Array:
    """An axis-aligned rectangle (4, 2), corners in any order."""
    xa, xb, ya, yb = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
    return np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]], np.float64)


def strip(p0: Array, p1: Array, width: float) -> Array:
    """A rectangle of ``width`` around the segment p0 -> p1 (metric)."""
    return layout.Strip(np.asarray(p0, float), np.asarray(p1, float), width).polygon()


def designation_end(text: str) -> float:
    """Down-track end [m] of the designation (digits 18 m tall, a letter 12 m, 6 m apart)."""
    if not text:
        return DESIGNATION_Y0_M
    has_letter = text[-1] in "LRC"
    return DESIGNATION_Y0_M + 18.0 + (12.0 + 6.0 if has_letter else 0.0)


def centreline_stripes(spec: RunwaySpec) -> list[tuple[float, float]]:
    """Down-track extents [m] of the centreline stripes: from 12 m past the designation to 30 m before the end."""
    m, L = spec.markings, spec.length_m
    y, out = designation_end(m.designation) + 12.0, []
    while y < L - 30:
        out.append((y, min(y + m.centreline_stripe_m, L - 30)))
        y += m.centreline_stripe_m + m.centreline_gap_m
    return out


def paint_colour(spec: RunwaySpec) -> Array:
    """White paint faded toward the pavement by the spec's ``paint_fade``."""
    pave = np.array([0.2, 0.2, 0.21] if spec.pavement.kind == "asphalt" else [0.56, 0.55, 0.52], np.float32)
    f = 0.55 * spec.markings.paint_fade
    return (WHITE * (1 - f) + pave * f).astype(np.float32)


def _crossings(spec: RunwaySpec) -> Iterator[Mark]:
    """A crossing runway's side stripes and centreline, outside our pavement (ours continue across it)."""
    col, B = paint_colour(spec), spec.half_width_m
    for c in spec.surroundings.crossings:
        st = layout.crossing_strip(c)
        for side in (-1, 1):
            off = st.normal * side * (c.width_m / 2 - 0.3 - 0.45)
            for part in _outside(st.p0 + off, st.p1 + off, B):
                yield Mark("crossing_side_stripe", "side_stripes", strip(*part, 0.9), col)
        period = spec.markings.centreline_stripe_m + spec.markings.centreline_gap_m
        n = int(np.linalg.norm(st.p1 - st.p0) // period)
        for k in range(n + 1):
            q0 = st.p0 + k * period * st.direction
            q1 = q0 + spec.markings.centreline_stripe_m * st.direction
            for part in _outside(q0, q1, B):
                yield Mark("crossing_centreline", "centreline_paint", strip(*part, 0.9), col)


def _outside(p0: Array, p1: Array, x_abs: float) -> list[tuple[Array, Array]]:
    """The parts of segment p0 -> p1 outside |x| < x_abs (a segment crossing the runway has two)."""
    if (abs(p0[0]) >= x_abs) == (abs(p1[0]) >= x_abs) and np.sign(p0[0]) != np.sign(p1[0]):
        mid = p0 + (0.0 - p0[0]) / (p1[0] - p0[0]) * (p1 - p0)  # split at x = 0, then clip each half
        halves = [(p0, mid), (mid, p1)]
    else:
        halves = [(p0, p1)]
    out = []
    for a, b in halves:
        part = layout.clip_outside(a, b, x_abs)
        part = layout.clip_to_map(*part) if part is not None else None
        if part is not None and np.linalg.norm(part[1] - part[0]) > 0.5:
            out.append(part)
    return out


def _runway(spec: RunwaySpec) -> Iterator[Mark]:
    m, B, L = spec.markings, spec.half_width_m, spec.length_m
    col = paint_colour(spec)
    if m.side_stripes:
        for sign in (-1, 1):
            x_out, x_in = sign * (B - 0.3), sign * (B - 0.3 - m.side_stripe_width_m)
            holes = [layout.crossing_span(c, x_out) for c in spec.surroundings.crossings]
            for y0, y1 in layout.subtract((0.0, L), holes):
                yield Mark("side_stripe", "side_stripes", rect(x_in, x_out, y0, y1), col)
    yield Mark("threshold", None, rect(-B + 0.3, B - 0.3, 0.0, 1.0), col)
    n = m.threshold_bars // 2
    if n:
        bw = min(1.75, (B - 0.5 - 1.75) / (2 * n - 1))  # per side, outside the central gap
        for sign in (-1, 1):
            for i in range(n):
                xa = 1.75 + i * 2 * bw
                yield Mark("threshold", None, rect(sign * xa, sign * (xa + bw), 6.0, 51.0), col)
    if m.designation:
        w = 0.33 * 18.0 * len(m.designation)
        box = rect(-w, w, DESIGNATION_Y0_M, designation_end(m.designation))
        yield Mark("designation", None, box, col, text=m.designation)
    w2 = m.centreline_width_m / 2
    for y0, y1 in centreline_stripes(spec):
        yield Mark("centreline", "centreline_paint", rect(-w2, w2, y0, y1), col)
    inner = 0.33 * B
    if m.aiming_point:
        aw = min(9.0, 0.3 * B)
        for sign in (-1, 1):
            yield Mark(
                "aiming_point", "touchdown_bars", rect(sign * inner, sign * (inner + aw), 305.0, 350.0), col
            )
    if m.touchdown_zone:
        bw = min(1.8, 0.09 * B)
        for y0, k in TDZ_BARS.items():
            if y0 + 22.5 > L - 100:
                continue
            for sign in (-1, 1):
                for i in range(k):
                    xa = inner + i * 1.7 * bw
                    yield Mark(
                        "touchdown_zone",
                        "touchdown_bars",
                        rect(sign * xa, sign * (xa + bw), y0, y0 + 22.5),
                        col,
                    )


def _taxiways(spec: RunwaySpec) -> Iterator[Mark]:
    """Taxiway edge lines (outside the runway), centrelines and lead-on lines, and holding position bars."""
    B = spec.half_width_m
    for tx in layout.taxiways(spec):
        t, st = tx.taxiway, tx.strip
        if t.edge_lines:
            for side in (-1, 1):
                off = st.normal * side * (t.width_m / 2 - 0.5)
                part = layout.clip_outside(st.p0 + off, st.p1 + off, B)
                for q0, q1 in _off_crossings(spec, np.array(part) if part is not None else np.zeros((0, 2))):
                    yield Mark("taxiway_edge", "taxiway_lines", strip(q0, q1, 0.3), YELLOW, 0.9)
        if t.centreline != "none":
            colour = YELLOW if t.centreline == "yellow" else WHITE
            kind = "lead_on" if tx.curve_points else "taxiway_centreline"
            for q0, q1 in _off_crossings(spec, tx.centreline):
                yield Mark(kind, "taxiway_lines", strip(q0, q1, layout.LINE_W_M), colour, 0.95)
        if tx.hold is not None:
            yield from _hold_bars(*tx.hold, t.width_m)


def _off_crossings(spec: RunwaySpec, line: Array) -> Iterator[tuple[Array, Array]]:
    """The segments of the polyline ``line``; an along-track one less where a crossing runway covers it."""
    for q0, q1 in itertools.pairwise(line):
        if abs(q1[0] - q0[0]) > 1e-9 or not spec.surroundings.crossings:
            yield q0, q1
            continue
        holes = [layout.crossing_span(c, float(q0[0])) for c in spec.surroundings.crossings]
        for y0, y1 in layout.subtract((min(q0[1], q1[1]), max(q0[1], q1[1])), holes):
            yield np.array([q0[0], y0]), np.array([q0[0], y1])


def _hold_bars(point: Array, tangent: Array, width: float) -> Iterator[Mark]:
    """Two solid lines on the holding side and two dashed ones on the runway side, across the taxiway."""
    normal = np.array([-tangent[1], tangent[0]])
    w = HOLD_LINE_M
    for i in range(4):  # i = 0, 1 dashed (nearer the runway), 2, 3 solid
        c = point + tangent * (i - 1.5) * 2 * w
        a, b = c - normal * width / 2, c + normal * width / 2
        if i >= 2:
            yield Mark("hold_bar", "taxiway_lines", strip(a, b, w), YELLOW)
            continue
        for k in range(int(width // 1.8) + 1):  # 0.9 m dashes, 0.9 m gaps
            d0 = a + normal * k * 1.8
            d1 = d0 + normal * min(0.9, np.linalg.norm(b - d0))
            if np.linalg.norm(d1 - d0) > 0.2:
                yield Mark("hold_bar", "taxiway_lines", strip(d0, d1, w), YELLOW)


def _yellow_lines(spec: RunwaySpec) -> Iterator[Mark]:
    for ln in spec.surroundings.yellow_lines:
        sign = 1.0 if ln.side == "right" else -1.0
        for off in [0.0, 2 * ln.width_m] if ln.double else [0.0]:
            xa = sign * (spec.half_width_m + ln.offset_m + off)
            xc = xa + sign * ln.width_m / 2
            axis = np.array([[xc, ln.start_m], [xc, min(ln.end_m, spec.length_m)]])
            for q0, q1 in _off_crossings(spec, axis):
                yield Mark(
                    "yellow_line",
                    "taxiway_lines",
                    rect(xa, xa + sign * ln.width_m, q0[1], q1[1]),
                    YELLOW,
                    0.95,
                )


def marks(spec: RunwaySpec) -> list[Mark]:
    """Every marking of ``spec`` in paint order: crossings, the runway's own, then the taxiways' yellow paint.

    A mark reaching beyond the painted map (|x| > airsim.world.layout.MAP_HALF_M) is left out: the world ends there.
    """
    every = [*_crossings(spec), *_runway(spec), *_taxiways(spec), *_yellow_lines(spec)]
    return [m for m in every if np.abs(m.polygon[:, 0]).max() <= layout.MAP_HALF_M]
