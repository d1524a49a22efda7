"""A Cessna 208B-like aircraft built from trimesh primitives, and its parts for the shadow.

Body frame: x to the right wing, y forward, z up; the origin is on the ground under the
main gear, which is the point whose position is the state's (px, py). Dimensions follow
the 208B (length 12.7 m, span 15.9 m, height 4.3 m).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import trimesh

WHITE = (0.9, 0.9, 0.88, 1.0)
DARK = (0.1, 0.1, 0.11, 1.0)


@dataclass(frozen=True)
class Part:
    """One rigid, single-colour piece: vertices (V, 3) and faces (F, 3) in the body frame."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


def _box(
    extents: tuple[float, float, float],
    center: tuple[float, float, float],
    yaw_deg: float = 0.0,
    roll_deg: float = 0.0,
) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    rot = trimesh.transformations.euler_matrix(0, np.deg2rad(roll_deg), np.deg2rad(yaw_deg), "sxyz")
    m.apply_transform(rot)
    m.apply_translation(center)
    return m


def _rod(p0: tuple[float, float, float], p1: tuple[float, float, float], radius: float) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1]), sections=8)


def _loft(stations: list[tuple[float, float, float, float]], n: int = 16) -> trimesh.Trimesh:
    """A closed body through super-elliptic rings; a station is (y, z_centre, half_width, half_height)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    ex = 2 / 3.0  # super-ellipse exponent: boxy cross-section like the Caravan's
    ring = np.stack([np.sign(c) * np.abs(c) ** ex, np.sign(s) * np.abs(s) ** ex], axis=1)  # (n, 2)
    verts = []
    for y, zc, hw, hh in stations:
        verts.append(np.column_stack([ring[:, 0] * hw, np.full(n, y), zc + ring[:, 1] * hh]))
    v = np.concatenate(verts)
    k = len(stations)
    faces = []
    for i in range(k - 1):
        for j in range(n):
            a, b = i * n + j, i * n + (j + 1) % n
            faces += [[a, b, b + n], [a, b + n, a + n]]
    # caps at both ends
    tip0 = len(v)
    tip1 = tip0 + 1
    y0, z0 = stations[0][0], stations[0][1]
    y1, z1 = stations[-1][0], stations[-1][1]
    v = np.vstack([v, [[0, y0, z0], [0, y1, z1]]])
    for j in range(n):
        faces.append([tip0, (j + 1) % n, j])
        a, b = (k - 1) * n + j, (k - 1) * n + (j + 1) % n
        faces.append([tip1, a, b])
    return trimesh.Trimesh(v, np.array(faces), process=True)


@cache
def parts() -> tuple[Part, ...]:
    """The aircraft's parts, grouped by colour for rendering (one mesh geom per part)."""
    fuselage = _loft(
        [  # (y, z centre, half width, half height)
            (4.75, 1.95, 0.12, 0.12),
            (4.55, 1.95, 0.45, 0.45),
            (3.6, 1.95, 0.62, 0.65),
            (2.2, 2.05, 0.82, 0.92),
            (0.0, 2.1, 0.84, 0.98),
            (-2.0, 2.15, 0.8, 0.9),
            (-4.0, 2.3, 0.55, 0.62),
            (-6.2, 2.55, 0.3, 0.35),
            (-7.9, 2.7, 0.12, 0.15),
        ]
    )
    pod = _loft(
        [(2.4, 1.0, 0.1, 0.05), (2.0, 1.0, 0.55, 0.22), (-2.8, 1.05, 0.55, 0.22), (-3.6, 1.15, 0.08, 0.05)]
    )
    wing = _box((15.9, 1.95, 0.22), (0.0, 0.2, 3.25))
    htail = _box((6.25, 1.3, 0.12), (0.0, -7.0, 2.7))
    fin = trimesh.util.concatenate(
        [_box((0.14, 1.9, 1.2), (0.0, -7.0, 3.4)), _box((0.12, 1.1, 0.9), (0.0, -7.45, 4.3))]
    )
    struts = trimesh.util.concatenate(
        [_rod((s * 0.75, 0.3, 1.35), (s * 3.4, 0.3, 3.15), 0.06) for s in (-1, 1)]
    )
    gear_legs = trimesh.util.concatenate(
        [_rod((s * 0.6, -0.1, 1.3), (s * 1.85, 0.0, 0.38), 0.06) for s in (-1, 1)]
        + [_rod((0.0, 3.7, 1.35), (0.0, 3.75, 0.35), 0.06)]
    )
    wheels = trimesh.util.concatenate(
        [
            trimesh.creation.cylinder(radius=0.38, height=0.22, sections=16)
            .apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
            .apply_translation((s * 1.85, 0.0, 0.38))
            for s in (-1, 1)
        ]
        + [
            trimesh.creation.cylinder(radius=0.3, height=0.16, sections=16)
            .apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
            .apply_translation((0.0, 3.75, 0.3))
        ]
    )
    blades = trimesh.util.concatenate(
        [
            _box((0.18, 0.04, 1.3), (0.0, 4.85, 1.95), roll_deg=0.0).apply_transform(
                trimesh.transformations.rotation_matrix(np.deg2rad(a), [0, 1, 0], point=(0, 4.85, 1.95))
            )
            for a in (20, 140, 260)
        ]
    )
    groups = [  # one mesh per colour: every extra geom is another draw call
        ("body", trimesh.util.concatenate([fuselage, wing, htail, fin, pod]), WHITE),
        ("gear", trimesh.util.concatenate([struts, gear_legs, wheels, blades]), DARK),
    ]
    return tuple(
        Part(name, np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32), rgba)  # type: ignore[attr-defined]
        for name, m, rgba in groups
    )


@cache
def shadow_hulls() -> tuple[np.ndarray, ...]:
    """Convex pieces (each (V, 3), body frame) whose ground projections union to the shadow."""
    pieces: list[np.ndarray] = []
    for p in parts():
        mesh = trimesh.Trimesh(p.vertices, p.faces, process=False)
        for sub in mesh.split(only_watertight=False):
            pieces.append(np.asarray(sub.vertices, np.float64))
    return tuple(pieces)
