"""The three-runway detector figure: AUROC per test runway at evening, trained on three runways or on KMWH alone.

Reads the ``detector_runways`` benchmark's JSON (``runs/bench/detector_runways.json``); every seed a dot.
``python -m tools.figures.detector_runways [--bench FILE] [--out PNG]``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from tools.figures.common import bench_figure_main, save_figure

COLOURS = {"compact": "#8c8c8c", "effnet-lite0": "#4c72b0", "student": "#dd8452"}


def auroc_by_runway(
    bench: dict[str, Any], runways: list[str]
) -> dict[str, dict[str, dict[str, list[float]]]]:
    """protocol -> detector -> runway -> AUROC of each seed, from the benchmark's ``per_detector`` record."""
    out: dict[str, dict[str, dict[str, list[float]]]] = {}
    for key, rec in bench["per_detector"].items():
        protocol, name, _seed = key.split("/")
        per = out.setdefault(protocol, {}).setdefault(name, {r: [] for r in runways})
        for r in runways:
            per[r].append(float(rec[r]))
    return out


def draw(bench_file: str | Path, out: str | Path) -> Path:
    """One panel per protocol: a bar per detector and runway at the mean, dots at the seeds; chance at 0.5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.bench.detector_pretrained import UNSEEN
    from tools.bench.detector_runways import PROTOCOLS, TRAIN_RUNWAYS

    runways = [*TRAIN_RUNWAYS, *UNSEEN]
    data = auroc_by_runway(json.loads(Path(bench_file).read_text()), runways)
    fig, axes = plt.subplots(1, len(data), figsize=(10.0, 3.8), dpi=130, sharey=True, squeeze=False)
    for ax, (protocol, per) in zip(axes[0], data.items(), strict=True):
        width = 0.8 / len(per)
        for k, (name, by_runway) in enumerate(per.items()):
            for i, r in enumerate(runways):
                x, vals = i + (k - (len(per) - 1) / 2) * width, np.array(by_runway[r])
                ax.bar(x, vals.mean(), width * 0.9, color=COLOURS.get(name, "C0"), alpha=0.7,
                       label=name if i == 0 else None)  # fmt: skip
                ax.scatter(np.full(len(vals), x), vals, s=8, color="black", zorder=3)
        ax.axhline(0.5, color="grey", lw=0.8, ls="--")
        seen = PROTOCOLS.get(protocol, TRAIN_RUNWAYS)
        ax.axvline(len(seen) - 0.5, color="black", lw=0.6)  # the protocol's training runways come first
        ax.set_xticks(range(len(runways)), [r if r in seen else f"{r}\n(unseen)" for r in runways])
        ax.set_title(f"trained on {protocol}", fontsize=9)
        ax.set_ylim(0.0, 1.0)
    axes[0][0].set_ylabel("AUROC at evening-clear (on-runway frames)")
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> None:
    bench_figure_main("detector_runways", __doc__, draw, argv)


if __name__ == "__main__":
    main()
