"""Report figures of the failure detector: qhat against alpha, ROC, galleries of flagged and missed images, label maps."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from safety.detector.conformal import qhat_curve
from safety.detector.metrics import auroc, roc
from tools.figures.common import _plt, _save


def qhat_alpha_png(failure_scores: np.ndarray, out: str | Path, alpha: float | None = None) -> Path:
    """``qhat`` of the conformal threshold against ``alpha`` (paper Fig. 6 left); NaN where too few failures."""
    plt = _plt()
    alphas = np.geomspace(1e-3, 0.5, 60)
    q = qhat_curve(failure_scores, alphas)
    fig, ax = plt.subplots(figsize=(4.2, 3.2))
    ax.plot(alphas, q, "-", color="C0")
    ax.set_xscale("log")
    ax.set_xlabel("alpha (1 - target recall)")
    ax.set_ylabel("qhat (flag when sigma >= 1 - qhat)")
    if alpha is not None:
        ax.axvline(alpha, color="k", ls=":", lw=0.8)
    ax.set_title(f"conformal qhat on {len(failure_scores)} calibration failures", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out)


def roc_png(curves: dict[str, tuple[np.ndarray, np.ndarray]], out: str | Path, title: str = "") -> Path:
    """ROC curves (paper Fig. 6 right): ``curves`` maps a name to ``(scores, labels)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    for name, (s, y) in curves.items():
        fpr, tpr, _ = roc(s, y)
        ax.plot(fpr, tpr, label=f"{name} (AUROC {auroc(s, y):.3f})")
    ax.plot([0, 1], [0, 1], color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("false-alarm rate")
    ax.set_ylabel("recall")
    ax.set_title(title or "ROC on the test split", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, out)


def gallery_png(
    images: np.ndarray, captions: Sequence[str], out: str | Path, title: str, cols: int = 4
) -> Path:
    """A grid of camera images with a caption each (paper Figs. 7 and 8)."""
    plt = _plt()
    n = max(len(images), 1)
    rows = (n + cols - 1) // cols
    lines = max((c.count("\n") + 1 for c in captions), default=1)  # room for the longest caption
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, (1.5 + 0.13 * lines) * rows), squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        ax.axis("off")
        if i < len(images):
            ax.imshow(images[i])
            ax.set_title(captions[i], fontsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, out)


def label_maps_png(
    maps: dict[str, np.ndarray],
    extent: tuple[float, float, float, float],
    out: str | Path,
    title: str,
    half_width_m: float | None = None,
) -> Path:
    """Binary label maps over (px, theta) side by side (paper Fig. 9): red = labelled failure."""
    plt = _plt()
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap(["#d9ead3", "#cc3333"])
    n = len(maps)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.0 * cols, 2.6 * rows), squeeze=False, sharex=True, sharey=True
    )
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, (name, m) in zip(axes.ravel(), maps.items(), strict=False):
        ax.imshow(m.astype(float), origin="lower", extent=extent, aspect="auto", cmap=cmap, vmin=0, vmax=1)
        if half_width_m is not None:
            for sgn in (-1, 1):
                ax.axvline(sgn * half_width_m, color="k", ls=":", lw=0.8)
        ax.set_title(f"{name}\n{100 * m.mean():.0f}% labelled failure", fontsize=8)
        ax.set_xlabel("px [m]")
        ax.set_ylabel("theta [deg]")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, out)
