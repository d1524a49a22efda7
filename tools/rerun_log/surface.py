"""Level surfaces of gridded values as triangle meshes (marching tetrahedra), e.g. the tube boundary V = 0.

Each grid cell is cut into six tetrahedra around its main diagonal (the Kuhn subdivision, whose
face diagonals agree between neighbouring cells, so the mesh has no cracks). In a tetrahedron
whose corners straddle the level, the surface crosses each straddling edge (a, b) at
``p = p_a + t (p_b - p_a)`` with ``t = (level - v_a) / (v_b - v_a)``: one triangle when one
corner is on its own side, a quad (two triangles) when two are. Vertices on shared edges are
merged (also those that meet at a grid point lying on the level), and each triangle is wound so that its normal points toward increasing value (out of
the set ``{v <= level}``, the unsafe set of a tube). Pure numpy: no scikit-image needed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from airsim.infra.errors import InputError

# cube corners (i, j, k) offsets, and the six tetrahedra sharing the diagonal 0-6
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
_TETS = np.array([[0, 5, 1, 6], [0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6]])


def _case_table() -> list[list[list[tuple[int, int]]]]:
    """For each inside-mask code (bit c set: corner c has v <= level), the triangles as edge triples."""
    table: list[list[list[tuple[int, int]]]] = []
    for code in range(16):
        inside = [c for c in range(4) if code >> c & 1]
        outside = [c for c in range(4) if not code >> c & 1]
        if len(inside) in (1, 3):
            a = inside[0] if len(inside) == 1 else outside[0]
            rest = [c for c in range(4) if c != a]
            table.append([[(a, rest[0]), (a, rest[1]), (a, rest[2])]])
        elif len(inside) == 2:
            (a, b), (c, d) = inside, outside
            table.append([[(a, c), (a, d), (b, d)], [(a, c), (b, d), (b, c)]])
        else:
            table.append([])
    return table


_CASES = _case_table()


def surface_from_grid(
    values: np.ndarray, axes: Sequence[np.ndarray], level: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The surface ``{values = level}`` of a (n0, n1, n2) grid as ``(vertices (V, 3), faces (F, 3))``.

    ``axes`` are the three increasing coordinate vectors of the grid (lengths n0, n1, n2); vertex
    coordinates are in their units, e.g. (px [m], py [m], theta [deg]) for a tube. Faces index
    ``vertices`` and are wound with normals toward increasing value.
    """
    v = np.asarray(values, np.float64)
    if v.ndim != 3 or min(v.shape) < 2:
        raise InputError(f"`values` must be a 3D grid with >= 2 points per axis; got shape {v.shape}.")
    if len(axes) != 3:
        raise InputError(f"`axes` must hold 3 coordinate vectors; got {len(axes)}.")
    ax = [np.asarray(a, np.float64) for a in axes]
    for i, a in enumerate(ax):
        if a.shape != (v.shape[i],) or not (np.diff(a) > 0).all():
            raise InputError(f"`axes[{i}]` must be {v.shape[i]} increasing coordinates; got shape {a.shape}.")
    if not np.isfinite(v).all():
        raise InputError("`values` must be finite everywhere.")

    n0, n1, n2 = v.shape
    flat = v.ravel()
    ii, jj, kk = np.meshgrid(np.arange(n0 - 1), np.arange(n1 - 1), np.arange(n2 - 1), indexing="ij")
    base = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], -1)  # (C, 3) cell origins
    corner = base[:, None, :] + _CORNERS[None]  # (C, 8, 3)
    gid = np.ravel_multi_index((corner[..., 0], corner[..., 1], corner[..., 2]), v.shape)  # (C, 8)
    tets = gid[:, _TETS].reshape(-1, 4)  # (6C, 4) grid-point ids
    tv = flat[tets]  # (6C, 4)
    code = ((tv <= level) * (1 << np.arange(4))).sum(axis=1)  # (6C,)

    edges: list[np.ndarray] = []  # (M, 3, 2) grid-point id pairs, one row per triangle
    for c in np.unique(code):
        for tri in _CASES[int(c)]:
            sel = tets[code == c]  # (m, 4)
            edges.append(np.stack([np.stack([sel[:, a], sel[:, b]], -1) for a, b in tri], 1))
    if not edges:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    e = np.concatenate(edges)  # (F, 3, 2)
    key = np.sort(e, axis=-1).reshape(-1, 2)  # (3F, 2) undirected edges
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3).astype(np.int64)  # (F, 3)

    va, vb = flat[uniq[:, 0]], flat[uniq[:, 1]]  # (V,)
    t = (level - va) / (vb - va)  # straddling edges only: va != vb
    ia = np.stack(np.unravel_index(uniq[:, 0], v.shape), -1).astype(np.float64)  # (V, 3)
    ib = np.stack(np.unravel_index(uniq[:, 1], v.shape), -1).astype(np.float64)
    idx = ia + t[:, None] * (ib - ia)  # (V, 3) fractional grid indices
    verts = np.stack([np.interp(idx[:, d], np.arange(len(ax[d])), ax[d]) for d in range(3)], -1)

    # wind each triangle so its normal follows the value gradient along its first edge
    p = verts[faces]  # (F, 3, 3)
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # (F, 3)
    lo_hi = np.where(
        (flat[e[:, 0, 0]] <= level)[:, None], e[:, 0], e[:, 0, ::-1]
    )  # (F, 2): inside -> outside
    at = [np.unravel_index(lo_hi[:, s], v.shape) for s in (0, 1)]
    up = np.stack([ax[d][at[1][d]] - ax[d][at[0][d]] for d in range(3)], -1)  # (F, 3) toward larger values
    flip = (normal * up).sum(-1) < 0
    faces[flip] = faces[flip][:, ::-1]

    # grid points exactly at the level give several vertices at one position: weld them, and drop
    # the triangles that collapse to a segment or a point
    verts, weld = np.unique(verts, axis=0, return_inverse=True)
    faces = weld.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return verts, faces[keep]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) of a triangle mesh, for smooth shading."""
    p = vertices[faces]  # (F, 3, 3)
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # (F, 3), length = 2 area
    n = np.zeros_like(vertices, dtype=np.float64)
    for c in range(3):
        np.add.at(n, faces[:, c], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)
