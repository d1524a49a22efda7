"""Runway and taxiway lights from the spec, with FAA AC 150/5340-30 spacings and colours.

Each ``LightSet`` is one scene element (``airsim.camera.elements.LIT``) in one colour: the scene
draws a set as one mesh of fixtures and one of glowing bulbs, so a counterfactual render leaves a
whole element out of the model. Positions are fixture centres on the ground (x right, y down-track).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from airsim.world import layout
from airsim.world.runways import RunwaySpec

Array = np.ndarray
# aviation colours (linear RGB), saturated: the camera draws a bulb lit on top of its glow, so a colour
# with no minor channels keeps its hue where the bulb clips; white and the centreline's come from the spec
YELLOW = (1.0, 0.55, 0.0)
RED = (1.0, 0.0, 0.0)
GREEN = (0.0, 1.0, 0.12)
BLUE = (0.0, 0.12, 1.0)
EDGE_OFFSET_M = 0.6  # elevated edge lights stand 2 ft outside the pavement edge (<= 10 ft)
CENTRE_OFFSET_M = 0.6  # in-pavement centreline lights sit 2 ft beside the centreline
RED_ZONE_M, ALTERNATE_ZONE_M = 300.0, 900.0  # centreline lights: red over the last 1,000 ft, red/white before
CURVE_SPACING_M = 15.0  # taxiway centreline lights on lead-on curves: 50 ft
END_LIGHT_SPACING_M = 3.0  # runway end lights across the far end: 10 ft


@dataclass(frozen=True)
class LightSet:
    """Lights of one element and one colour: elevated fixtures (edge lights) or in-pavement ones."""

    element: str
    colour_name: str
    colour: tuple[float, float, float]
    positions: Array  # (N, 2) metric (x, y)
    elevated: bool


def _along(line: Array, spacing: float, skip_inside_m: float = 0.0) -> Array:
    """Points every ``spacing`` along the polyline ``line`` (N, 2), leaving out those with |x| < skip_inside_m."""
    seg = np.diff(line, axis=0)
    length = np.r_[0.0, np.cumsum(np.linalg.norm(seg, axis=1))]
    s = np.arange(0.0, length[-1] + 1e-6, spacing)
    pts = np.column_stack([np.interp(s, length, line[:, 0]), np.interp(s, length, line[:, 1])])
    return pts[np.abs(pts[:, 0]) >= skip_inside_m]


def _runway_edge(spec: RunwaySpec) -> Iterator[LightSet]:
    """White edge lights, yellow over the caution zone, red end lights across the far end."""
    lt, B, L = spec.lights, spec.half_width_m, spec.length_m
    if lt.edge_spacing_m > 0:
        ys = np.arange(0.0, L + 1e-6, lt.edge_spacing_m)
        x = B + EDGE_OFFSET_M
        spans = [layout.crossing_span(c, s * x) for c in spec.surroundings.crossings for s in (-1, 1)]
        ys = ys[[not any(a <= y <= b for a, b in spans) for y in ys]]  # none on a crossing runway
        caution = ys > L - lt.caution_zone_m
        for name, colour, keep in (("white", lt.edge_color, ~caution), ("yellow", YELLOW, caution)):
            pts = np.array([(s * x, y) for s in (-1, 1) for y in ys[keep]]).reshape(-1, 2)
            if len(pts):
                yield LightSet("edge_lights", name, colour, pts, True)
    if lt.end_lights:
        xs = np.arange(-B, B + 1e-6, END_LIGHT_SPACING_M)
        yield LightSet("edge_lights", "red", RED, np.column_stack([xs, np.full(len(xs), L + 0.6)]), True)


def _runway_centre(spec: RunwaySpec) -> Iterator[LightSet]:
    """White centreline lights; alternating red and white from 3,000 ft before the end; red over the last 1,000 ft."""
    lt, L = spec.lights, spec.length_m
    if lt.centreline_spacing_m <= 0:
        return
    ys = np.arange(lt.centreline_spacing_m, L - 30, lt.centreline_spacing_m)
    left = L - ys
    red = (left <= RED_ZONE_M) | ((left <= ALTERNATE_ZONE_M) & (np.arange(len(ys)) % 2 == 1))
    for name, colour, keep in (("white", lt.centreline_color, ~red), ("red", RED, red)):
        if keep.any():
            pts = np.column_stack([np.full(keep.sum(), CENTRE_OFFSET_M), ys[keep]])
            yield LightSet("centreline_lights", name, colour, pts, False)


def _taxiway(spec: RunwaySpec) -> Iterator[LightSet]:
    """Blue edge lights outside the runway; green centreline lights (lead-on curves closer, green/yellow to the hold)."""
    lt, B = spec.lights, spec.half_width_m
    blue, green, yellow = [], [], []
    for tx in layout.taxiways(spec):
        if not tx.taxiway.lights:
            continue
        st = tx.strip
        if lt.taxiway_edge_spacing_m > 0:
            for side in (-1, 1):
                off = st.normal * side * (st.width / 2 + EDGE_OFFSET_M)
                part = layout.clip_outside(st.p0 + off, st.p1 + off, B + 3.0)
                if part is not None:
                    blue.append(_along(np.array(part), lt.taxiway_edge_spacing_m))
        if lt.taxiway_centreline_spacing_m > 0:
            k = tx.curve_points
            pts = np.vstack(
                [
                    _along(tx.centreline[:k], CURVE_SPACING_M) if k else np.zeros((0, 2)),
                    _along(tx.centreline[max(k - 1, 0) :], lt.taxiway_centreline_spacing_m)[1 if k else 0 :],
                ]
            )
            hold = tx.taxiway.hold_m
            lead = (
                (np.abs(pts[:, 0]) < hold) & (np.arange(len(pts)) % 2 == 1) if k else np.zeros(len(pts), bool)
            )
            green.append(pts[~lead])
            yellow.append(pts[lead])
    for name, colour, parts, elevated in (
        ("blue", BLUE, blue, True),
        ("green", GREEN, green, False),
        ("yellow", YELLOW, yellow, False),
    ):
        pts = np.vstack(parts) if parts else np.zeros((0, 2))
        if len(pts):
            yield LightSet("taxiway_lights", name, colour, pts, elevated)


def light_sets(spec: RunwaySpec, without: frozenset[str] = frozenset()) -> list[LightSet]:
    """Every light of ``spec`` by element and colour, less the elements ``without``."""
    sets = [*_runway_edge(spec), *_runway_centre(spec), *_taxiway(spec)]
    return [s for s in sets if s.element not in without]
