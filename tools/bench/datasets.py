"""Dataset benchmark: images/s end to end (render -> zarr on disk) with 1 and 2 workers, beside the
sensor's bare render rate of the same number of processes measured in the same run, and peak memory
against N.

The bare rate of W workers is W processes rendering at once (on 2 cores they share the CPU, as
the dataset's workers do). The dataset's rate is taken twice: over the render itself (the
command's own summary: pool start-up, rendering, compression and writing, the steady rate a
large dataset runs at) and over the command's whole wall time (imports and store creation too).
Target (2 cores): the render's rate >= 0.85x the bare rate of the same number of processes;
peak memory flat in N.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench.common import rate, report


def _bare_rate(resolution: tuple[int, int], conditions: list[str], seconds: float = 3.0) -> float:
    """Images/s of one process's ``Sensor.render_batch`` (the sensor's whole image, nothing written).

    Every batch draws fresh states, as a dataset's are: a heading seen before reuses its cached
    shadow (about 1-2 ms a frame cheaper), so re-rendering the same states would overstate the rate.
    """
    import airsim

    rng = np.random.default_rng(0)

    def fresh(n: int) -> np.ndarray:
        return np.column_stack([rng.uniform(-15, 15, n), rng.uniform(100, 250, n), rng.uniform(-30, 30, n)])

    with airsim.Sensor("KMWH", resolution=resolution) as s:
        rates = []
        for c in conditions:
            s.render_batch(fresh(5), c)
            rates.append(rate(lambda: len(s.render_batch(fresh(64), c)), seconds))  # noqa: B023
    return float(np.mean(rates))


def _bare_rates(workers: int, resolution: tuple[int, int], conditions: list[str]) -> float:
    """The summed bare rate of ``workers`` processes rendering at the same time (spawned, as the pool's)."""
    import multiprocessing as mp

    if workers == 1:
        return _bare_rate(resolution, conditions)
    with mp.get_context("spawn").Pool(workers) as pool:
        return float(sum(pool.starmap(_bare_rate, [(resolution, conditions)] * workers)))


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


def _summary(out: Path) -> tuple[int, float, float]:
    """(images, render seconds, MB on disk) of the dataset at ``out``, from its run record."""
    import json

    run = json.loads((out / "run.json").read_text())
    size = sum(f.stat().st_size for f in (out / "images").rglob("*") if f.is_file())
    return int(run["rendered"]), float(run["seconds"]), size / 1e6


TARGET = 0.85  # the render's rate over the bare rate of as many processes


def run(quick: bool = False) -> dict[str, Any]:
    conditions = "morning-clear,night-clear"
    tmp = Path(tempfile.mkdtemp(prefix="bench-datasets-"))
    rows: list[list[Any]] = []
    n_rate = 1000 if quick else 3000
    results: dict[str, Any] = {"target": TARGET}
    for workers in (1, 2):
        bare = _bare_rates(workers, (360, 200), conditions.split(","))  # right before, on the same cores
        timed = _render(n_rate, workers, tmp / f"w{workers}", "360x200", conditions)
        images, secs, mb = _summary(tmp / f"w{workers}")
        ips, wall_ips = images / secs, images / timed["wall_s"]
        results[f"workers_{workers}"] = {
            "bare_ips": bare,
            "render_ips": ips,
            "wall_ips": wall_ips,
            "ratio": ips / bare,
            "wall_ratio": wall_ips / bare,
            "mb_per_1000": 1000 * mb / images,
        }
        rows.append(
            [
                f"throughput, {workers} worker(s)",
                images,
                f"{secs:.1f} ({timed['wall_s']:.1f})",
                f"{ips:.0f} ({wall_ips:.0f})",
                f"{bare:.0f}",
                f"{ips / bare:.2f} ({wall_ips / bare:.2f})",
                f"{1000 * mb / images:.0f}",
                f"{timed['peak_mb']:.0f}",
            ]
        )
    for n in (1000, 10000) if not quick else (500, 2000):
        timed = _render(n, 2, tmp / f"m{n}", "360x200", conditions)
        images, secs, mb = _summary(tmp / f"m{n}")
        bare = results["workers_2"]["bare_ips"]
        rows.append(
            [
                f"memory, N = {2 * n}",
                images,
                f"{secs:.1f} ({timed['wall_s']:.1f})",
                f"{images / secs:.0f} ({images / timed['wall_s']:.0f})",
                f"{bare:.0f}",
                f"{images / secs / bare:.2f} ({images / timed['wall_s'] / bare:.2f})",
                f"{1000 * mb / images:.0f}",
                f"{timed['peak_mb']:.0f}",
            ]
        )
        results[f"peak_mb_{2 * n}"] = timed["peak_mb"]
    best = max(results["workers_1"]["render_ips"], results["workers_2"]["render_ips"])
    results["paper_scale_hours"] = 1e6 / best / 3600
    results["paper_scale_gb"] = 1e6 * results["workers_2"]["mb_per_1000"] / 1e6
    shutil.rmtree(tmp, ignore_errors=True)
    report(
        "datasets",
        [
            "run",
            "images",
            "render s (wall s)",
            "img/s to disk (wall)",
            "bare img/s, as many processes",
            "ratio (wall)",
            "MB per 1,000",
            "peak RSS MB (any process)",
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
