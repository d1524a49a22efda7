"""A rerun recording of a tube: slices per condition as images, the tube surface as a mesh per condition."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reachability.domain import SLICE_PY_M

TUBE_RRD = "tube.rrd"


def tube_recording(
    tube_dir: str | Path,
    out: str | Path | None = None,
    py: float = SLICE_PY_M,
    cells: tuple[int, int, int] = (61, 9, 61),
) -> Path:
    """Write ``<tube>/tube.rrd`` (or ``out``): V slices at ``py`` and the V = 0 surface over (px, py, theta)."""
    from reachability import Tube
    from tools.rerun_log import log_slices, surface_from_grid

    tube = Tube.load(tube_dir)
    dom = tube.domain
    slices, extent = {}, None
    surfaces = {}
    axes = (
        np.linspace(-dom.domain_half_width_m, dom.domain_half_width_m, cells[0]),
        np.linspace(*dom.py_range_m, cells[1]),
        np.linspace(*dom.theta_range_deg, cells[2]),
    )
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)  # (M, 3)
    for c in tube.table.names:
        slices[c], extent = tube.slice(c, py=py)
        values = tube.value(mesh, c).reshape(cells)
        if values.min() < 0 < values.max():
            surfaces[c] = surface_from_grid(values, axes)
    assert extent is not None
    return log_slices(
        slices, extent, Path(out) if out else Path(tube_dir) / TUBE_RRD, surface=surfaces or None, py_m=py
    )
