"""The day as a curve: a tube's failure share and vision-caused share of the safe starts against the sun hour."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tools.figures.common import _plt, _save

_COLOURS = ("tab:orange", "tab:blue", "tab:green", "tab:purple")


def day_png(
    curve: dict[str, Any],
    truth: Sequence[dict[str, Any]],
    out: str | Path,
    threshold: float | None = None,
    crossing: dict[str, float | None] | None = None,
    title: str = "",
) -> Path:
    """Two panels over the hour (failure share, vision-caused share), one line per cloud cover (``DayCurve.to_json``),
    truth points (``TruthPoint.to_json``) with their 95% intervals, the threshold and the tube's crossing hours."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    hours = curve["hours"]
    keys = (
        ("failure_share", "failed_share", "failed_ci95"),
        ("vision_caused_share", "vision_caused_share", "vision_caused_ci95"),
    )
    labels = ("failure share of safe starts (tube volume)", "vision-caused share of safe starts")
    for ax, (curve_key, point_key, ci_key), label in zip(axes, keys, labels, strict=True):
        for i, (cloud, share) in enumerate(curve[curve_key].items()):
            col = _COLOURS[i % len(_COLOURS)]
            ax.plot(hours, [100 * s for s in share], color=col, lw=1.6, label=f"tube, cloud {cloud}")
            pts = [p for p in truth if f"{p['cloud']:g}" == cloud]
            if pts:
                y = [100 * p[point_key] for p in pts]
                lo = [100 * (p[point_key] - p[ci_key][0]) for p in pts]
                hi = [100 * (p[ci_key][1] - p[point_key]) for p in pts]
                ax.errorbar(
                    [p["hour"] + 0.12 * (i - 0.5) for p in pts],
                    y,
                    yerr=[lo, hi],
                    fmt="o",
                    color=col,
                    capsize=3,
                    ms=4,
                    label=f"rollouts, cloud {cloud} (95% CI)",
                )
        ax.set_xlabel("sun hour [h]")
        ax.set_ylabel("%")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    if threshold is not None:
        axes[0].axhline(100 * threshold, color="k", ls="--", lw=0.8, label=f"threshold {100 * threshold:g}%")
    for i, h in enumerate((crossing or {}).values()):
        if h is not None:
            axes[0].axvline(h, color=_COLOURS[i % len(_COLOURS)], ls=":", lw=1.2)
    axes[0].legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out)
