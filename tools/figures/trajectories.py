"""Static report figures of trajectories: paths over the runway from above, and the paper's Fig. 4
(one start under two conditions, with the frames the camera saw)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from airsim.loop.rollout import Trajectories
from airsim.world import runways as runway_specs
from airsim.world.runways import RunwaySpec
from tools.figures.common import _plt, _save, figure_path


def top_view_png(
    traj: Trajectories, path: str | Path, runway_spec: RunwaySpec | None = None, color_by: str = "outcome"
) -> Path:
    """Trajectories over the runway seen from above (down-track to the right, left of the centreline up).

    ``color_by``: ``outcome`` (blue safe, red failed) or ``speed`` (each step's segment by the
    speed held over it, e.g. a speed-fallback pipeline's paths; needs ``speeds``). Flagged
    samples, where recorded, are marked with small orange dots.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    if color_by not in ("outcome", "speed"):
        raise InputError(f"`color_by` must be 'outcome' or 'speed'; got {color_by!r}.")
    if color_by == "speed" and traj.speeds is None:
        raise InputError("`color_by='speed'` needs per-step `speeds`; these trajectories have none.")

    spec = runway_spec or runway_specs.runway(traj.runway)
    B, X = spec.half_width_m, spec.domain_half_width_m
    px, py = traj.states[..., 0], traj.states[..., 1]  # (N, T)
    y0, y1 = float(np.nanmin(py)), float(np.nanmax(py))
    pad = 0.03 * max(y1 - y0, 1.0)
    y0, y1 = y0 - pad, y1 + pad
    lim = 1.15 * max(X, float(np.nanmax(np.abs(px))))
    fig = Figure(figsize=(10, 4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.axhspan(-lim, lim, color="#c8d6a0", zorder=0)  # grass
    ax.axhspan(-B, B, color="#b5b5b0", zorder=1)  # pavement
    for s in (-1, 1):
        ax.axhline(s * B, color="k", lw=1.2, zorder=2)
        ax.axhline(s * X, color="k", lw=0.8, ls=":", zorder=2)
    ax.axhline(0.0, color="w", lw=1.2, ls=(0, (8, 5)), zorder=2)
    if color_by == "speed":
        assert traj.speeds is not None
        seg = np.stack([np.stack([py[:, :-1], px[:, :-1]], -1), np.stack([py[:, 1:], px[:, 1:]], -1)], 2)
        v = traj.speeds[:, :-1]  # (N, T - 1) speed over each segment
        keep = np.isfinite(seg).all(axis=(2, 3)) & np.isfinite(v)  # (N, T - 1)
        vmax = max(float(np.nanmax(traj.speed_mps)), float(np.nanmax(v)) if keep.any() else 0.0, 1e-6)
        lines = LineCollection(seg[keep], array=v[keep], cmap="viridis", lw=1.6, zorder=3)
        lines.set_clim(0.0, vmax)
        ax.add_collection(lines)
        fig.colorbar(lines, ax=ax, label="speed [m/s]", pad=0.01)
    else:
        for n in range(len(traj)):
            color = "#c0392b" if traj.failed[n] else "#1f4e9c"
            ax.plot(py[n], px[n], color=color, lw=1.0, alpha=0.85, zorder=3)
    if traj.flags is not None and traj.flags.any():
        ax.plot(py[traj.flags], px[traj.flags], ".", ms=2.5, color="#e67e22", zorder=4, label="flagged")
    ax.plot(py[:, 0], px[:, 0], "o", ms=3, color="k", zorder=4, label="start")
    if traj.failed.any():
        end = traj.final_states[traj.failed]
        ax.plot(end[:, 1], end[:, 0], "x", ms=7, mew=2, color="#c0392b", zorder=5, label="failure")
    ax.set_xlim(y0, y1)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("down-track py [m]")
    ax.set_ylabel("cross-track px [m] (left +)")
    ax.set_title(
        f"{traj.runway} {traj.condition}: {int(traj.failed.sum())}/{len(traj)} failed"
        + (f", {int(traj.flags.sum())} flagged frames" if traj.flags is not None else "")
        + f" (edges +-{B:g} m, domain +-{X:g} m)"
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = figure_path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def fig4_png(trajs: dict[str, Any], out: str | Path, n_frames: int = 4) -> Path:
    """The same start under two conditions: both paths from above, and the frames the camera saw."""
    plt = _plt()
    conds = list(trajs)
    fig = plt.figure(figsize=(10, 2.2 + 1.6 * len(conds)))
    gs = fig.add_gridspec(1 + len(conds), n_frames, height_ratios=[2.2] + [1.6] * len(conds))
    ax = fig.add_subplot(gs[0, :])
    first = trajs[conds[0]]
    from airsim.world.runways import runway

    B = runway(first.runway).half_width_m
    ax.axhspan(-B, B, color="#b5b5b0")
    for (cond, tr), color in zip(trajs.items(), ("#1f4e9c", "#c0392b", "#2ca02c"), strict=False):
        st = tr.states[0]
        ok = np.isfinite(st[:, 0])
        ax.plot(
            st[ok, 1],
            st[ok, 0],
            color=color,
            lw=2,
            label=f"{cond}: {'left the runway' if tr.failed[0] else 'stayed on'}",
        )
    ax.axhline(0, color="w", ls="--")
    ax.set_ylim(-1.3 * B, 1.3 * B)
    ax.set_xlabel("py [m]")
    ax.set_ylabel("px [m]")
    ax.legend(fontsize=8)
    for r, (cond, tr) in enumerate(trajs.items(), start=1):
        last = int(tr.last_index[0])
        for j, k in enumerate(np.linspace(0, max(last - 1, 0), n_frames).astype(int)):
            a = fig.add_subplot(gs[r, j])
            a.imshow(tr.frames[0, k])
            a.set_xticks([])
            a.set_yticks([])
            a.set_title(f"{cond} t={tr.times[k]:.1f}s", fontsize=7)
    fig.tight_layout()
    return _save(fig, out)
