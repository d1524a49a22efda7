"""The gallery of day vision-caused failures: each failure's frame where the estimate first goes wrong.

Reads the ``day_failures`` benchmark's saved cells (``runs/bench/day_failures/<RUNWAY>.json`` and
``.npz``): per runway and condition, the frames where each examined failure's CTE estimate first
errs by more than 2 m, captioned with the state, the estimate and the elements whose removal
saves the start. ``python -m tools.figures.day_failures [--folder DIR] [--per-cell K]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

PER_CELL = 2  # frames drawn per runway and condition (the first failures in start order)


def caption(runway: str, condition: str, s: dict[str, Any]) -> str:
    """One failure's caption: where, what the network read, what saves it."""
    x = s.get("error_state") or s["start"]
    est = s.get("error_estimate")
    read = f"; read {est[0]:+.1f}, {est[1]:+.0f}" if est else ""
    saved = ", ".join(s["saved_by"]) or "unexplained"
    return f"{runway} {condition}\npx {x[0]:+.1f} m, th {x[2]:+.0f} deg{read}\nsaved by: {saved}"


def gallery(folder: str | Path, per_cell: int = PER_CELL) -> tuple[np.ndarray, list[str]]:
    """The frames (k, H, W, 3) and captions of up to ``per_cell`` reproduced failures per runway and condition."""
    images: list[np.ndarray] = []
    captions: list[str] = []
    for doc in sorted(Path(folder).glob("*.json")):
        frames_file = doc.with_suffix(".npz")
        if not frames_file.is_file():
            continue
        cells = json.loads(doc.read_text()).get("cells", [])
        frames = np.load(frames_file)
        for c in cells:
            att = c.get("attribution")
            if not att:
                continue
            shown = [(i, s) for i, s in enumerate(att["starts"]) if s["failed"]][:per_cell]
            for i, s in shown:
                images.append(frames[c["condition"]][i])
                captions.append(caption(c["runway"], c["condition"], s))
    return np.asarray(images), captions


def day_failures_png(folder: str | Path, out: str | Path, per_cell: int = PER_CELL) -> Path:
    """The gallery as one PNG, six frames a row."""
    from tools.figures.detector import gallery_png

    images, captions = gallery(folder, per_cell)
    title = "day vision-caused failures: the frame where the CTE estimate first errs by > 2 m"
    return gallery_png(images, captions, out, title, cols=min(6, max(len(images), 1)))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tools.figures.day_failures", description=__doc__)
    parser.add_argument("--folder", default="runs/bench/day_failures")
    parser.add_argument("--out", default="docs/figures/day_failures.png")
    parser.add_argument("--per-cell", type=int, default=PER_CELL)
    args = parser.parse_args(argv)
    print(day_failures_png(args.folder, args.out, args.per_cell))


if __name__ == "__main__":
    main()
