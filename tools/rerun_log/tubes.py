"""Tubes as a recording: value slices over (px, theta) per condition as images, the surface V = 0 as a mesh, and
for a tube over the continuum of conditions its slices through the day on a ``sun_hour`` timeline to scrub."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from airsim.infra.errors import InputError
from tools.rerun_log import blueprints
from tools.rerun_log import entities as E
from tools.rerun_log._recording import DAY_TIMELINE, SAFE_RGB, UNSAFE_RGB, entity_part, recording
from tools.rerun_log.surface import vertex_normals

Mesh = tuple[np.ndarray, np.ndarray]  # (vertices (V, 3), faces (F, 3))
# label (e.g. "cloud=0") -> (hour, slice) pairs in hour order
DaySweep = Mapping[str, Sequence[tuple[float, np.ndarray]]]
SURFACE_RGB = (214, 39, 40)
_LIGHT = np.array([245.0, 245.0, 245.0])


def value_image(values: np.ndarray, scale: float | None = None) -> np.ndarray:
    """RGB image (n_theta, n_px, 3) uint8 of a value slice ``values[i, j]`` at (theta_i, px_j), theta up.

    Red where ``V <= 0`` (unsafe, inside the tube), green where ``V > 0``; the shade deepens with
    ``|V| / scale`` (``scale`` defaults to max |V|), so the boundary V = 0 is where the hue flips.
    Row 0 of the image is the largest theta, so theta grows upward as in a plot.
    """
    v = np.asarray(values, np.float64)[::-1]  # (n_theta, n_px), largest theta first
    s = float(np.nanmax(np.abs(v))) if scale is None else float(scale)
    depth = np.clip(np.abs(v) / (s if s > 0 else 1.0), 0.0, 1.0)[..., None]  # (H, W, 1)
    depth = 0.35 + 0.65 * depth  # never white: every pixel shows its side of the boundary
    hue = np.where((v <= 0)[..., None], np.array(UNSAFE_RGB, float), np.array(SAFE_RGB, float))
    img = _LIGHT + depth * (hue - _LIGHT)
    img[~np.isfinite(v)] = 0.0
    return np.round(img).astype(np.uint8)


def _check_extent(extent: Sequence[float]) -> tuple[float, float, float, float]:
    e = tuple(float(x) for x in extent)
    if len(e) != 4 or not (e[0] < e[1] and e[2] < e[3]):
        raise InputError(
            f"`extent` must be (px_min, px_max, theta_min, theta_max) with min < max; got {tuple(extent)}."
        )
    return e  # type: ignore[return-value]


def _check_mesh(mesh: Mesh, what: str) -> Mesh:
    v, f = np.asarray(mesh[0], np.float64), np.asarray(mesh[1])
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"`{what}` must be (vertices (V, 3), faces (F, 3)); got {v.shape}, {f.shape}.")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(
            f"`{what}` faces must index its {len(v)} vertices; got indices {f.min()}..{f.max()}."
        )
    return v, f.astype(np.int64)


def _check_day(day: DaySweep) -> dict[str, list[tuple[float, np.ndarray]]]:
    out = {}
    for label, series in day.items():
        pairs = [(float(h), np.asarray(v)) for h, v in series]
        hours = [h for h, _ in pairs]
        if not pairs or hours != sorted(hours) or not all(0 <= h < 24 for h in hours):
            raise InputError(
                f"`day[{label!r}]` must be (hour, slice) pairs, hours rising in [0, 24); got {hours}."
            )
        if any(v.ndim != 2 or min(v.shape) < 2 for _, v in pairs):
            raise InputError(f"`day[{label!r}]` slices must be (n_theta, n_px) maps.")
        out[str(label)] = pairs
    return out


def _legend(extent: tuple[float, float, float, float], where: str, scale: float, day: list[str]) -> str:
    """The recording's legend: the slices' axes and colours, the surface, and the day views' timeline."""
    px0, px1, th0, th1 = extent
    text = (
        f"Value V over cross-track px in [{px0:g}, {px1:g}] m (left to right) and heading "
        f"theta in [{th0:g}, {th1:g}] deg (bottom to top){where}.\n\n"
        f"Red: V <= 0, the aircraft leaves the runway within the horizon (inside the tube); "
        f"green: V > 0. The shade deepens with |V| (full at |V| = {scale:.3g}).\n\n"
        "Surface: V = 0 in (px [m], py [m], theta [deg])."
    )
    if day:
        text += (
            f"\n\nDay: the tube's slice at each hour (timeline `{DAY_TIMELINE}`: drag the time panel "
            f"to scrub the day), one view per {', '.join(day)}."
        )
    return text


def log_slices(
    slices: Mapping[str, np.ndarray],
    extent: Sequence[float],
    out_path: str | Path,
    *,
    surface: Mesh | Mapping[str, Mesh] | None = None,
    py_m: float | None = None,
    day: DaySweep | None = None,
) -> Path:
    """Write tube slices and, optionally, the tube surface to the ``.rrd`` at ``out_path``; returns the path.

    ``slices`` maps a condition name to its value map (n_theta, n_px): ``V[i, j]`` at heading
    theta_i [deg] and cross-track px_j [m], both increasing, spanning ``extent = (px_min, px_max,
    theta_min, theta_max)``, at down-track ``py_m``. Each is an image at ``tube/slices/<condition>``
    (red: V <= 0, unsafe). ``surface`` is one mesh or one per condition, in (px, py, theta) units.
    ``day`` maps a label to (hour, slice) pairs: each label's images at ``tube/day/<label>``, one per hour
    on the ``sun_hour`` timeline, so the time panel scrubs the day (one shade scale for all).
    """
    import rerun as rr

    if not slices:
        raise InputError("`slices` must hold at least one condition; got none.")
    px0, px1, th0, th1 = _check_extent(extent)
    maps = {}
    for cond, values in slices.items():
        v = np.asarray(values)
        if v.ndim != 2 or min(v.shape) < 2:
            raise InputError(f"`slices[{cond!r}]` must be a (n_theta, n_px) map; got shape {v.shape}.")
        maps[cond] = v
    sweeps = _check_day(day or {})
    scale = max(
        float(np.nanmax(np.abs(v))) for v in [*maps.values(), *(v for s in sweeps.values() for _, v in s)]
    )
    entities = {cond: f"{E.SLICES}/{entity_part(cond)}" for cond in maps}
    meshes: dict[str, Mesh] = {}
    if isinstance(surface, Mapping):
        meshes = {
            f"{E.SURFACE}/{entity_part(c)}": _check_mesh(m, f"surface[{c!r}]") for c, m in surface.items()
        }
    elif surface is not None:
        meshes = {E.SURFACE: _check_mesh(surface, "surface")}
    days = {label: f"{E.DAY}/{entity_part(label)}" for label in sweeps}
    layout = blueprints.tubes(list(entities.values()), surface=bool(meshes), day=list(days.values()))
    where = f" at py = {py_m:g} m" if py_m is not None else ""

    with recording(out_path, "tubes", layout, f"tube slices{where}") as rec:
        for cond, v in maps.items():
            rec.log(entities[cond], rr.Image(value_image(v, scale)), static=True)
        legend = _legend((px0, px1, th0, th1), where, scale, list(sweeps))
        rec.log(E.LEGEND, rr.TextDocument(legend, media_type=rr.MediaType.MARKDOWN), static=True)
        for label, series in sweeps.items():
            for hour, v in series:
                rec.set_time(DAY_TIMELINE, duration=hour * 3600.0)
                rec.log(days[label], rr.Image(value_image(v, scale)))
        for entity, (verts, faces) in meshes.items():
            rec.log(
                entity,
                rr.Mesh3D(
                    vertex_positions=verts,
                    triangle_indices=faces,
                    vertex_normals=vertex_normals(verts, faces) if len(faces) else None,
                    albedo_factor=SURFACE_RGB,
                    face_rendering="DoubleSided",
                ),
                static=True,
            )
    return Path(out_path)
