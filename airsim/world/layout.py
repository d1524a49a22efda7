"""The airfield's geometry from a runway spec: taxiway axes, lead-on curves, holding positions, crossings.

Shared by the painter (pavement and lines) and the runway lights, so a light sits on the line it marks.
Metric world frame: x to the right, y down-track, the threshold at y = 0 and the runway along x = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airsim.world.runways import Crossing, RunwaySpec, Taxiway

Array = np.ndarray
MAP_HALF_M = 80.0  # as airsim.world.painter.LATERAL_HALF_M: nothing is laid out beyond the painted map
BEFORE_M = 60.0  # as airsim.world.painter.BEFORE_THRESHOLD_M
KNEE_M = 25.0  # a merging taxiway turns onto the runway within this distance of the runway edge
LEAD_ON_GAP_M = 0.9  # a lead-on line runs parallel to the runway centreline marking, 3 ft beside it
LINE_W_M = 0.3  # taxiway centreline width (6 in, painted as 12 in with its black outline's contrast)


@dataclass(frozen=True)
class Strip:
    """A straight paved strip: its axis from ``p0`` to ``p1`` and its width."""

    p0: Array
    p1: Array
    width: float

    @property
    def direction(self) -> Array:
        d = self.p1 - self.p0
        return d / np.linalg.norm(d)

    @property
    def normal(self) -> Array:
        d = self.direction
        return np.array([-d[1], d[0]])

    def polygon(self) -> Array:
        """The strip's four corners (4, 2)."""
        n = self.normal * self.width / 2
        return np.array([self.p0 + n, self.p1 + n, self.p1 - n, self.p0 - n])


@dataclass(frozen=True)
class TaxiwayLayout:
    """One taxiway: its pavement, its centreline (a polyline: lead-on curve then straight) and holding position."""

    taxiway: Taxiway
    strip: Strip
    centreline: Array  # (N, 2)
    curve_points: int  # the first ``curve_points`` of ``centreline`` are the lead-on curve (0: none)
    hold: tuple[Array, Array] | None  # (point, unit tangent away from the runway) of the holding position


def _sign(side: str) -> float:
    return 1.0 if side == "right" else -1.0


def _merging(spec: RunwaySpec, t: Taxiway) -> TaxiwayLayout:
    """A taxiway leaving the runway edge at ``at_m``, running ahead and outward; its line leads onto the runway."""
    s, B = _sign(t.side), spec.half_width_m
    a = np.deg2rad(t.angle_deg)
    d = np.array([s * np.sin(a), np.cos(a)])
    p0 = np.array([s * B * 0.6, t.at_m])
    p1 = p0 + t.length_m * d
    knee = p0 + (B * 0.4 / max(np.sin(a), 1e-6) + KNEE_M) * d  # KNEE_M outside the runway edge
    x_lead = s * (spec.markings.centreline_width_m / 2 + LEAD_ON_GAP_M + LINE_W_M / 2)
    # quadratic Bezier tangent to the runway (x = x_lead) behind the knee and to the taxiway at the knee
    ctrl = knee - ((knee[0] - x_lead) / d[0]) * d
    start = ctrl - np.array([0.0, 0.8 * np.linalg.norm(knee - ctrl)])
    u = np.linspace(0, 1, 24)[:, None]
    curve = (1 - u) ** 2 * start + 2 * u * (1 - u) * ctrl + u**2 * knee
    line = np.vstack([curve, p1[None]])
    return TaxiwayLayout(t, Strip(p0, p1, t.width_m), line, len(curve), _hold(line, t.hold_m))


def _parallel(spec: RunwaySpec, t: Taxiway) -> TaxiwayLayout:
    xc = _sign(t.side) * (spec.half_width_m + t.offset_m + t.width_m / 2)
    p0 = np.array([xc, max(t.at_m, -BEFORE_M)])
    p1 = np.array([xc, min(t.at_m + t.length_m, spec.length_m)])
    return TaxiwayLayout(t, Strip(p0, p1, t.width_m), np.array([p0, p1]), 0, None)


def _hold(line: Array, hold_m: float) -> tuple[Array, Array] | None:
    """Where the polyline ``line`` first reaches ``hold_m`` from the runway centreline, and its tangent there."""
    if hold_m <= 0:
        return None
    ax = np.abs(line[:, 0])
    for i in range(len(line) - 1):
        if ax[i] < hold_m <= ax[i + 1]:
            f = (hold_m - ax[i]) / (ax[i + 1] - ax[i])
            tangent = (line[i + 1] - line[i]) / np.linalg.norm(line[i + 1] - line[i])
            return line[i] + f * (line[i + 1] - line[i]), tangent
    return None


def taxiways(spec: RunwaySpec) -> list[TaxiwayLayout]:
    """The layout of every taxiway of ``spec``, in the spec's order."""
    return [
        _merging(spec, t) if t.kind == "merging" else _parallel(spec, t) for t in spec.surroundings.taxiways
    ]


def crossing_strip(c: Crossing) -> Strip:
    """The crossing runway's pavement, across the whole painted map."""
    a = np.deg2rad(c.angle_deg)
    d = np.array([np.sin(a), np.cos(a)])
    half = (MAP_HALF_M + c.width_m) / np.sin(a)
    centre = np.array([0.0, c.at_m])
    return Strip(centre - half * d, centre + half * d, c.width_m)


def crossing_span(c: Crossing, x: float) -> tuple[float, float]:
    """The down-track interval [m] that the crossing's pavement covers along the line x = const."""
    a = np.deg2rad(c.angle_deg)
    yc = c.at_m + x / np.tan(a)
    half = c.width_m / (2 * np.sin(a))
    return (yc - half, yc + half)


def clip_outside(p0: Array, p1: Array, x_abs: float) -> tuple[Array, Array] | None:
    """The part of segment p0 -> p1 with |x| >= x_abs, assuming it crosses that line at most once; None if none."""
    a0, a1 = abs(p0[0]) >= x_abs, abs(p1[0]) >= x_abs
    if a0 and a1:
        return p0, p1
    if not a0 and not a1:
        return None
    s = np.sign(p1[0] if a1 else p0[0])
    f = (s * x_abs - p0[0]) / (p1[0] - p0[0])
    cut = p0 + f * (p1 - p0)
    return (cut, p1) if a1 else (p0, cut)


def clip_to_map(p0: Array, p1: Array, margin_m: float = 1.0) -> tuple[Array, Array] | None:
    """The part of segment p0 -> p1 with |x| <= MAP_HALF_M - margin_m (on the painted map); None if none."""
    lim = MAP_HALF_M - margin_m
    if abs(p0[0]) > lim and abs(p1[0]) > lim and np.sign(p0[0]) == np.sign(p1[0]):
        return None
    out = []
    for q, other in ((p0, p1), (p1, p0)):
        if abs(q[0]) > lim:
            f = (np.sign(q[0]) * lim - other[0]) / (q[0] - other[0])
            q = other + f * (q - other)
        out.append(q)
    return out[0], out[1]


def subtract(span: tuple[float, float], holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The interval ``span`` less the intervals ``holes``, as sorted disjoint pieces."""
    pieces = [span]
    for h0, h1 in holes:
        pieces = [q for a, b in pieces for q in ((a, min(b, h0)), (max(a, h1), b)) if q[1] > q[0]]
    return sorted(pieces)
