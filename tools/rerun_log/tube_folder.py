"""A rerun recording of a tube: slices per condition as images, the tube surface as a mesh per condition, and for
a tube trained over the continuum of conditions its slice through the day (a timeline over the sun hour)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reachability.domain import SLICE_PY_M

TUBE_RRD = "tube.rrd"
DAY_STEP_H = 0.25  # the day sweep's hour step (the bench's day curve's)


def day_sweep(tube: Any, py: float, step_h: float = DAY_STEP_H) -> dict[str, list[tuple[float, np.ndarray]]]:
    """A continuous tube's slice at ``py`` every ``step_h`` over its box's hours, at the box's lowest and highest
    cloud cover: ``{"cloud=C": [(hour, values), ...]}`` (``log_slices``'s ``day``)."""
    (h0, h1), (c0, c1) = tube.condition_box()[:2]
    hours = np.arange(h0, h1 + 1e-9, step_h)
    return {
        f"cloud={c:g}": [(float(h), tube.slice(f"hour={h:g},cloud={c:g}", py=py)[0]) for h in hours]
        for c in dict.fromkeys((c0, c1))
    }


def tube_recording(
    tube_dir: str | Path,
    out: str | Path | None = None,
    py: float = SLICE_PY_M,
    cells: tuple[int, int, int] = (61, 9, 61),
) -> Path:
    """Write ``<tube>/tube.rrd`` (or ``out``): V slices at ``py`` and the V = 0 surface over (px, py, theta); for a
    tube over the continuum of conditions, also its slices through the day on the ``sun_hour`` timeline."""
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
    day = day_sweep(tube, py) if tube.continuous else None
    return log_slices(
        slices,
        extent,
        Path(out) if out else Path(tube_dir) / TUBE_RRD,
        surface=surfaces or None,
        py_m=py,
        day=day,
    )
