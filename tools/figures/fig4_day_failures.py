"""Fig. 4 regenerated from the day-failures study: a runway's starts under morning and night, one start drawn.

``python -m tools.figures.fig4_day_failures [RUNWAY]`` (default KATL) reads the morning-clear cell the
``day_failures`` benchmark saved for the runway (its starts and their vision and true-state outcomes),
rolls the same starts out at night-clear (the vision loop, on 2 workers), counts the paper's two
directions (``reachability.directions``) and draws the morning-only start nearest the centreline that
the true-state loop holds (and a night-only one, if any). Writes ``docs/figures/fig4_<runway>_*.png``
and ``runs/bench/day_failures/fig4_<runway>.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from airsim.infra.errors import MissingInput

CELLS = Path("runs/bench/day_failures")
FIGURES = Path("docs/figures")


def fig4(runway: str = "KATL") -> dict:
    """The two directions at ``runway`` (morning-clear against night-clear) and their figures."""
    from airsim.loop.jobs import run_many
    from airsim.taxinet import load
    from airsim.world.runways import runway as spec
    from reachability.directions import directions, fig4_runs
    from tools.figures.fig4 import fig4_pair_png

    saved = CELLS / f"{runway}.json"
    if not saved.exists():
        raise MissingInput(f"`{saved}` is missing; run `python -m tools.bench.day_failures {runway}` first.")
    d = json.loads(saved.read_text())
    cell = next(c for c in d["cells"] if c["condition"] == "morning-clear")
    x = np.array(cell["starts"])  # (n, 3)
    morning, true = np.array(cell["vision_failed"]), np.array(cell["true_failed"])
    night = run_many(d["controller"], runway, "night-clear", x, horizon=10.0, workers=2).failed
    a, b = directions(x, morning, night, true, ("morning-clear", "night-clear"), spec(runway).half_width_m)
    ctrl = load(d["controller"])
    out = {"runway": runway, "controller": d["controller"], "n_pool": a.n_pool, "figures": {}}
    for name, direc in (("morning_only", a), ("night_only", b)):
        out[name] = {"count": direc.count, "ci95": list(direc.ci), "starts": direc.starts.tolist()}
        if not direc.count:
            continue
        cand = direc.starts[~direc.true_failed] if (~direc.true_failed).any() else direc.starts
        start = cand[np.argmin(np.abs(cand[:, 0]))]
        trajs, true_run = fig4_runs(ctrl, runway, start, ("morning-clear", "night-clear"), 10.0)
        png = FIGURES / f"fig4_{runway.lower()}_{name}.png"
        title = f"{runway}, start px {start[0]:+.1f} m, py {start[1]:.0f} m, theta {start[2]:+.0f} deg: fails {name.replace('_', ' ')}"
        fig4_pair_png(trajs, png, true=true_run, title=title)
        out["figures"][name] = str(png)
    (CELLS / f"fig4_{runway}.json").write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    res = fig4(*(sys.argv[1:2] or ["KATL"]))
    print(
        f"{res['runway']}: morning only {res['morning_only']['count']}/{res['n_pool']}, "
        f"night only {res['night_only']['count']}/{res['n_pool']}; figures {res['figures']}"
    )
