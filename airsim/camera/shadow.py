"""The aircraft's shadow on the flat ground, as geometry: no shadow map needed.

Each convex piece of the aircraft is projected along the sun's direction onto ``z = 0``,
``p' = p - (p_z / s_z) s``; the union of the projected hulls is triangulated and drawn as
one flat, black, semi-transparent mesh (alpha = 1 - shadowed/lit brightness), so
overlapping pieces do not darken twice. A shadow map costs 2-3x per frame on llvmpipe;
this costs one small mesh upload when the heading or the sun changes.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import shapely

from airsim.camera import aircraft

LIFT_M = 0.012  # above the ground, against z-fighting


def _yaw_matrix(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@lru_cache(maxsize=4096)
def triangles(yaw_centideg: int, sun_dir: tuple[float, float, float]) -> np.ndarray:
    """Shadow triangles (T, 3, 3) relative to the aircraft's ground point, for a yaw in 0.01 deg and a sun direction."""
    s = np.asarray(sun_dir, np.float64)
    if s[2] >= -1e-3:
        return np.zeros((0, 3, 3))
    rot = _yaw_matrix(np.deg2rad(yaw_centideg / 100.0))
    hulls = []
    for piece in aircraft.shadow_hulls():
        p = piece @ rot.T  # (V, 3) world-aligned, relative to the aircraft
        q = p - (p[:, 2:3] / s[2]) * s  # onto z = 0
        hulls.append(shapely.MultiPoint(q[:, :2]).convex_hull)
    union = shapely.union_all(hulls)
    tris = shapely.constrained_delaunay_triangles(union)
    coords = [np.asarray(t.exterior.coords)[:3] for t in shapely.get_parts(tris)]
    if not coords:
        return np.zeros((0, 3, 3))
    xy = np.stack(coords)  # (T, 3, 2)
    e1, e2 = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    xy[cw] = xy[cw][:, ::-1]  # counter-clockwise seen from above, or the face is culled
    return np.concatenate([xy, np.full((*xy.shape[:2], 1), LIFT_M)], axis=2)
