"""Static report figures of tubes (matplotlib): slices per condition, overlays, and the paper's Fig. 4."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reachability.domain import SLICE_PY_M
from tools.figures.common import _plt, _save


def slices_png(
    sets: dict[str, Any], conditions: Sequence[str], out: str | Path, py: float = SLICE_PY_M
) -> Path:
    """V over (px, theta) at ``py`` for each condition (columns) and each set (rows: NRT, grid, ...); red = in the tube."""
    plt = _plt()
    fig, axes = plt.subplots(
        len(sets),
        len(conditions),
        figsize=(3.4 * len(conditions), 2.9 * len(sets)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    for r, (name, s) in enumerate(sets.items()):
        B = s.domain.half_width_m
        for c, cond in enumerate(conditions):
            ax = axes[r, c]
            v, ext = s.slice(cond, py=py)
            lim = max(float(np.abs(v).max()), 1e-6)
            ax.imshow(v, origin="lower", extent=ext, aspect="auto", cmap="RdYlGn", vmin=-lim, vmax=lim)
            ax.contour(
                np.linspace(ext[0], ext[1], v.shape[1]),
                np.linspace(ext[2], ext[3], v.shape[0]),
                v,
                levels=[0.0],
                colors="k",
                linewidths=1.2,
            )
            for sgn in (-1, 1):
                ax.axvline(sgn * B, color="k", ls=":", lw=0.8)
            ax.set_title(
                f"{name}: {cond}\ntube {100 * s.volume_safe_start(cond):.1f}% of safe starts", fontsize=8
            )
            if r == len(sets) - 1:
                ax.set_xlabel("px [m] (left +)")
            if c == 0:
                ax.set_ylabel("theta [deg]")
    fig.suptitle(
        f"reachable tube slices at py = {py:g} m (inside the black contour: leaves the runway within T)",
        fontsize=9,
    )
    fig.tight_layout()
    return _save(fig, out)


def overlay_png(s: Any, base: str, over: str, out: str | Path, py: float = SLICE_PY_M) -> Path:
    """Two conditions' tubes on one slice: ``over`` (e.g. night) drawn over ``base`` (e.g. morning)."""
    return overlays_png({f"{over} over {base}": [(base, s, base), (over, s, over)]}, out, py=py)


def overlays_png(
    panels: dict[str, Sequence[tuple[str, Any, str]]], out: str | Path, py: float = SLICE_PY_M
) -> Path:
    """Tubes overlaid on slices at ``py``: per panel (title -> [(label, tube, condition), ...]) the first
    layer in blue, the second in red, and so on; shaded inside, outlined at ``V = 0``."""
    plt = _plt()
    colors = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    fig, axes = plt.subplots(
        1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False, sharex=True, sharey=True
    )
    for ax, (title, layers) in zip(axes[0], panels.items(), strict=True):
        for (label, s, cond), color in zip(layers, colors, strict=False):
            v, ext = s.slice(cond, py=py)
            xs, ys = np.linspace(ext[0], ext[1], v.shape[1]), np.linspace(ext[2], ext[3], v.shape[0])
            ax.contourf(xs, ys, (v <= 0).astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.35)
            ax.contour(xs, ys, v, levels=[0.0], colors=[color], linewidths=1.5)
            ax.plot(
                [],
                [],
                color=color,
                lw=6,
                alpha=0.6,
                label=f"{label} ({100 * s.volume_safe_start(cond):.1f}% of safe starts)",
            )
            B = s.domain.half_width_m
        for sgn in (-1, 1):
            ax.axvline(sgn * B, color="k", ls=":", lw=0.8)
        ax.set_xlabel("px [m] (left +)")
        ax.set_ylabel("theta [deg]")
        ax.set_title(f"{title} at py = {py:g} m", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _save(fig, out)
