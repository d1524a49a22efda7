"""Dataset benchmark: images/s end to end (render -> zarr on disk) with 1 and 2 workers, beside the
sensor's bare render rate of the same number of processes measured in the same run, and peak memory
against N.

The bare rate of W workers is W processes rendering the same dataset between them, as its
workers render it (``writer.render_unit``: the same states, camera and sensors) and keeping
nothing, timed together past each one's first unit. (Until 2026-12-18 it rendered fresh random
states, not the dataset's, and took the plain mean of the conditions' rates: the dataset's own
units, rendered without writing, ran 10-25% faster than that bare rate, so its ratios flattered
the write path.) The dataset's rate is taken three ways: steady, from the first unit's
done-marker to the last (rendering, compression, checksums and writing: the rate a large
dataset runs at); over the render itself (the command's summary, with the pool's start-up:
imports and a sensor per worker); and over the command's whole wall time.
Target (2 cores): the steady rate >= 0.85x the bare rate of the same number of processes; peak
memory flat in N.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from tools.bench.common import report


def _bare_share(config: dict[str, Any], share: int, of: int, start: Any = None) -> tuple[int, float]:
    """(images, seconds) of one process rendering its share of a dataset's units as the dataset's workers
    do (``writer.render_unit``: the same states, camera and sensors), keeping nothing.

    Its first unit is rendered untimed (the sensor built and warm, as the dataset's steady rate
    starts after its first unit); ``start``, a barrier, makes the processes start timing together.
    """
    from airsim.datasets.config import DatasetConfig, Plan
    from airsim.datasets.writer import render_unit

    plan = Plan(DatasetConfig.model_validate(config))
    render_unit(plan, 0)
    units = [u.index for u in plan.units[1:]][share::of]
    if start is not None:
        start.wait()
    t = time.perf_counter()
    n = sum(len(render_unit(plan, i)[0]) for i in units)
    return n, time.perf_counter() - t


def _bare_rates(workers: int, out: Path) -> float:
    """The bare rate of ``workers`` processes (spawned, as the pool's) rendering the dataset at ``out``
    between them: its images over the slowest process's seconds."""
    import json
    import multiprocessing as mp

    config = json.loads((out / "manifest.json").read_text())["config"]
    if workers == 1:
        n, secs = _bare_share(config, 0, 1)
        return n / secs
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager, ctx.Pool(workers) as pool:
        start = manager.Barrier(workers)
        done = pool.starmap(_bare_share, [(config, k, workers, start) for k in range(workers)])
    return sum(n for n, _ in done) / max(secs for _, secs in done)


_WRAPPER = """
import resource, subprocess, sys
rc = subprocess.run(sys.argv[1:], capture_output=True).returncode
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, rc)
"""


def _render(n: int, workers: int, out: Path, resolution: str, conditions: str) -> dict[str, float]:
    """Run `workbench render` under a fresh wrapper process: its wall seconds, the render's own seconds and
    images (its summary line), MB on disk, and the peak RSS MB of its largest process.

    The wrapper's RUSAGE_CHILDREN covers the render's driver and its pool workers and nothing else.
    """
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        sys.executable,
        "-m",
        "tools.cli",
        "render",
        "--runway",
        "KMWH",
        "--conditions",
        conditions,
        "--n",
        str(n),
        "--resolution",
        resolution,
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", _WRAPPER, *cmd], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t
    peak_kb, rc = res.stdout.split()
    if rc != "0":
        raise RuntimeError(f"render failed: {' '.join(cmd)}")
    return {"wall_s": wall, "peak_mb": int(peak_kb) / 1024.0}


def _steady_rate(out: Path) -> float:
    """Images/s between the first and the last unit's done-marker: the render's rate past the pool's
    start-up (imports, a sensor per worker) and its first unit, the rate a large dataset runs at."""
    import json

    marks = sorted((out / "done").glob("*.json"), key=lambda p: p.stat().st_mtime)
    times = [p.stat().st_mtime for p in marks]
    if len(times) < 2 or times[-1] <= times[0]:
        return float("nan")  # one unit, or all landed at once: no steady rate to see
    rows = [json.loads(p.read_text())["rows"] for p in marks[1:]]
    return sum(b - a for a, b in rows) / (times[-1] - times[0])


def _summary(out: Path) -> tuple[int, float, float]:
    """(images, render seconds, MB on disk) of the dataset at ``out``, from its run record."""
    import json

    from tools.costs import disk_bytes

    run = json.loads((out / "run.json").read_text())
    return int(run["rendered"]), float(run["seconds"]), disk_bytes(out / "images") / 1e6


TARGET = 0.85  # the render's steady rate over the bare rate of as many processes
ROUNDS = 3  # (dataset, bare) pairs per worker count: the machine's rate moves 10-20% between minutes


def _row(label: str, out: Path, timed: dict[str, float], bare: float) -> tuple[list[Any], dict[str, Any]]:
    """A table row and the JSON record of one render."""
    images, secs, mb = _summary(out)
    steady, ips, wall_ips = _steady_rate(out), images / secs, images / timed["wall_s"]
    rec: dict[str, Any] = {
        "bare_ips": bare,
        "steady_ips": steady,
        "render_ips": ips,
        "wall_ips": wall_ips,
        "ratio": steady / bare,
        "render_ratio": ips / bare,
        "wall_ratio": wall_ips / bare,
        "startup_s": secs - images / steady,
        "mb_per_1000": 1000 * mb / images,
        "peak_mb": timed["peak_mb"],
    }
    row = [
        label,
        images,
        f"{secs:.1f} ({timed['wall_s']:.1f})",
        f"{steady:.0f} / {ips:.0f} ({wall_ips:.0f})",
        f"{bare:.0f}",
        f"{rec['ratio']:.2f} / {rec['render_ratio']:.2f} ({rec['wall_ratio']:.2f})",
        f"{rec['mb_per_1000']:.0f}",
        f"{timed['peak_mb']:.0f}",
    ]
    return row, rec


def run(quick: bool = False) -> dict[str, Any]:
    conditions = "morning-clear,night-clear"
    tmp = Path(tempfile.mkdtemp(prefix="bench-datasets-"))
    rows: list[list[Any]] = []
    n_rate = 1000 if quick else 3000
    results: dict[str, Any] = {"target": TARGET}
    rounds = 1 if quick else ROUNDS
    for workers in (1, 2):
        recs = []
        for r in range(rounds):  # the dataset, then its bare rate, in turn: each ratio from one moment
            out = tmp / f"w{workers}-{r}"
            timed = _render(n_rate, workers, out, "360x200", conditions)
            recs.append(_row(f"throughput, {workers} worker(s)", out, timed, _bare_rates(workers, out)))
            shutil.rmtree(out, ignore_errors=True)
        recs.sort(key=lambda rr: rr[1]["ratio"])
        row, rec = recs[len(recs) // 2]  # the round of the median ratio
        ratios = [float(rr[1]["ratio"]) for rr in recs]
        rec["ratios"] = ratios
        rows.append([*row, " ".join(f"{x:.2f}" for x in ratios)])
        results[f"workers_{workers}"] = rec
    for n in (1000, 10000) if not quick else (500, 2000):
        out = tmp / f"m{n}"
        timed = _render(n, 2, out, "360x200", conditions)
        row, rec = _row(f"memory, N = {2 * n}", out, timed, _bare_rates(2, out))
        rows.append([*row, ""])
        results[f"peak_mb_{2 * n}"] = timed["peak_mb"]
        results[f"n_{2 * n}"] = rec
        shutil.rmtree(out, ignore_errors=True)
    best = max(results["workers_1"]["steady_ips"], results["workers_2"]["steady_ips"])
    results["paper_scale_hours"] = 1e6 / best / 3600
    results["paper_scale_gb"] = 1e6 * results["workers_2"]["mb_per_1000"] / 1e6
    shutil.rmtree(tmp, ignore_errors=True)
    report(
        "datasets",
        [
            "run",
            "images",
            "render s (wall s)",
            "img/s to disk: steady / render (wall)",
            "bare img/s, as many processes",
            "ratio: steady / render (wall)",
            "MB per 1,000",
            "peak RSS MB (any process)",
            "steady ratio of each round",
        ],
        rows,
        extra={"summary": results},
    )
    from rich.console import Console

    Console().print(
        f"10^6 images at 360x200 on this machine: {results['paper_scale_hours']:.1f} h at {best:.0f} img/s, "
        f"{results['paper_scale_gb']:.0f} GB"
    )
    return results
