"""The paper's Fig. 4, regenerated from the truth sets: one start that fails under one condition and not another.

One PNG per start: its paths under both conditions (and the true-state loop's) over the runway
from above, and a strip of the camera frames along each path with the network's estimate
beside the true state, so the frame where the estimate goes wrong can be read off.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from airsim.loop.rollout import Trajectories
from airsim.world import runways as runway_specs
from tools.figures.common import _plt, _save

COLORS = ("#1f4e9c", "#7b2d8e")  # the condition that fails, the one that holds
TRUE_COLOR = "#555555"


def _path_axis(ax: Any, trajs: dict[str, Trajectories], true: Trajectories | None, B: float) -> None:
    """Both conditions' paths (and the true-state loop's, dashed) over the pavement, down-track to the right."""
    ax.axhspan(-1.4 * B, 1.4 * B, color="#c8d6a0", zorder=0)
    ax.axhspan(-B, B, color="#b5b5b0", zorder=1)
    ax.axhline(0, color="w", ls=(0, (8, 5)), lw=1.2, zorder=2)
    runs = list(trajs.items())
    if true is not None:
        runs.append(("true state", true))
    for i, (name, tr) in enumerate(runs):
        st = tr.states[0]
        ok = np.isfinite(st[:, 0])
        color = TRUE_COLOR if tr is true else COLORS[i % len(COLORS)]
        verdict = "left the runway" if tr.failed[0] else "stayed on"
        ax.plot(
            st[ok, 1],
            st[ok, 0],
            color=color,
            lw=2,
            ls="--" if tr is true else "-",
            label=f"{name}: {verdict}",
            zorder=3,
        )
        if tr.failed[0]:
            end = tr.final_states[0]
            ax.plot(end[1], end[0], "x", ms=9, mew=2.5, color="#c0392b", zorder=5)
    x0 = runs[0][1].states[0, 0]
    ax.plot(x0[1], x0[0], "o", ms=6, color="k", zorder=5, label="start")
    ax.set_ylim(-1.4 * B, 1.4 * B)
    ax.set_xlabel("down-track py [m]")
    ax.set_ylabel("cross-track px [m] (left +)")
    ax.legend(fontsize=8, loc="upper right")


def fig4_pair_png(
    trajs: dict[str, Trajectories],
    out: str | Path,
    *,
    true: Trajectories | None = None,
    title: str = "",
    n_frames: int = 5,
) -> Path:
    """One start under two conditions (``trajs``: condition -> a run of one aircraft with its frames).

    Top: the paths from above (``true``, the true-state loop from the same start, dashed).
    Below, one row per condition: ``n_frames`` camera frames evenly along the path, each titled
    with its time and the estimated against the true cross-track error and heading.
    """
    if not trajs or any(len(t) != 1 or t.frames is None for t in trajs.values()):
        raise InputError("`trajs` must map each condition to a run of one aircraft kept with its frames.")
    if n_frames < 1:
        raise InputError(f"`n_frames` must be >= 1; got {n_frames}.")
    plt = _plt()
    first = next(iter(trajs.values()))
    B = runway_specs.runway(first.runway).half_width_m
    rows = len(trajs)
    fig = plt.figure(figsize=(2.3 * n_frames, 2.6 + 1.55 * rows))
    gs = fig.add_gridspec(1 + rows, n_frames, height_ratios=[2.6] + [1.55] * rows)
    _path_axis(fig.add_subplot(gs[0, :]), trajs, true, B)
    for r, (cond, tr) in enumerate(trajs.items(), start=1):
        assert tr.frames is not None
        last = int(tr.last_index[0])
        for j, k in enumerate(np.linspace(0, max(last - 1, 0), n_frames).astype(int)):
            ax = fig.add_subplot(gs[r, j])
            ax.imshow(tr.frames[0, k])
            ax.set_xticks([])
            ax.set_yticks([])
            px, _, th = tr.states[0, k]
            est = tr.estimates[0, k]
            ax.set_title(
                f"{cond} t={tr.times[k]:.1f}s\npx {px:+.1f} (est {est[0]:+.1f}) m, "
                f"th {th:+.0f} (est {est[1]:+.0f})",
                fontsize=6.5,
                color=COLORS[(r - 1) % len(COLORS)],
            )
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, out)
