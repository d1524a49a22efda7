"""The history detector's figure: AUROC per test condition for each detector, every training seed a dot.

Reads the ``detector_history`` benchmark's JSON (``runs/bench/detector_history.json``).
``python -m tools.figures.detector_history [--bench FILE] [--out PNG]``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from tools.figures.common import bench_figure_main, save_figure

COLOURS = {"frame": "#4c72b0", "frame + history": "#dd8452", "history alone": "#8c8c8c"}


def auroc_by_condition(bench: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    """detector -> test group ("RUNWAY condition") -> AUROC of each seed, from the benchmark's rows."""
    rows = bench.get("extra", bench)["rows"]
    return {
        name: {g: [r["groups"][g]["auroc"] for r in runs] for g in runs[0]["groups"]}
        for name, runs in rows.items()
        if runs
    }


def draw(bench_file: str | Path, out: str | Path) -> Path:
    """Dots per seed and a bar at the mean, grouped by test condition; chance at 0.5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = auroc_by_condition(json.loads(Path(bench_file).read_text()))
    groups = list(next(iter(data.values())))
    width = 0.8 / len(data)
    fig, ax = plt.subplots(figsize=(7.5, 4.0), dpi=130)
    for k, (name, per) in enumerate(data.items()):
        for i, g in enumerate(groups):
            x = i + (k - (len(data) - 1) / 2) * width
            vals = np.array(per[g])
            ax.bar(x, vals.mean(), width * 0.9, color=COLOURS.get(name, "C0"), alpha=0.55,
                   label=name if i == 0 else None)  # fmt: skip
            ax.scatter(np.full(len(vals), x), vals, s=12, color="black", zorder=3)
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set_xticks(range(len(groups)), [g.replace(" ", "\n", 1) for g in groups])
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("AUROC on the test rows")
    ax.set_title(
        "frame alone, frame + the controller's last 3 estimates, the history alone (dots: seeds)", fontsize=9
    )
    ax.legend(fontsize=8, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    fig.tight_layout()
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> None:
    bench_figure_main("detector_history", __doc__, draw, argv)


if __name__ == "__main__":
    main()
