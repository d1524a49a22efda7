"""Dataset benchmark: images/s end to end (render -> zarr on disk) with 1 and 2 workers, beside the
sensor's bare render rate measured in the same run, and peak memory against N.

Targets (2 cores): >= 0.85x the bare rate per worker; peak memory flat in N.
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


def _bare_rate(resolution: tuple[int, int], conditions: list[str]) -> float:
    import airsim

    rng = np.random.default_rng(0)
    states = np.column_stack(
        [rng.uniform(-15, 15, 200), rng.uniform(100, 250, 200), rng.uniform(-30, 30, 200)]
    )
    with airsim.Sensor("KMWH", resolution=resolution) as s:
        rates = []
        for c in conditions:
            s.render_batch(states[:5], c)
            rates.append(rate(lambda: len(s.render_batch(states, c)), 2.0))  # noqa: B023
    return float(np.mean(rates))


_WRAPPER = """
import resource, subprocess, sys
rc = subprocess.run(sys.argv[1:], capture_output=True).returncode
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, rc)
"""


def _render(n: int, workers: int, out: Path, resolution: str, conditions: str) -> tuple[float, float]:
    """Run `workbench render` under a fresh wrapper process; returns (seconds, peak RSS MB of its largest process).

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
    seconds = time.perf_counter() - t
    peak_kb, rc = res.stdout.split()
    if rc != "0":
        raise RuntimeError(f"render failed: {' '.join(cmd)}")
    return seconds, int(peak_kb) / 1024.0


def run(quick: bool = False) -> dict[str, Any]:
    conditions = "morning-clear,night-clear"
    bare = _bare_rate((360, 200), conditions.split(","))
    tmp = Path(tempfile.mkdtemp(prefix="bench-datasets-"))
    rows: list[list[Any]] = []
    n_rate = 1000 if quick else 3000
    results: dict[str, Any] = {"bare_ips": bare}
    for workers in (1, 2):
        secs, peak = _render(n_rate, workers, tmp / f"w{workers}", "360x200", conditions)
        ips = 2 * n_rate / secs
        results[f"workers_{workers}_ips"] = ips
        rows.append(
            [
                f"throughput, {workers} worker(s)",
                2 * n_rate,
                f"{secs:.1f}",
                ips,
                bare,
                ips / (workers * bare),
                peak,
            ]
        )
    for n in (1000, 10000) if not quick else (500, 2000):
        secs, peak = _render(n, 2, tmp / f"m{n}", "360x200", conditions)
        rows.append(
            [
                f"memory, N = {2 * n}",
                2 * n,
                f"{secs:.1f}",
                2 * n / secs,
                bare,
                2 * n / secs / (2 * bare),
                peak,
            ]
        )
        results[f"peak_mb_{2 * n}"] = peak
    best = max(results["workers_1_ips"], results["workers_2_ips"])
    results["paper_scale_hours"] = 1e6 / best / 3600
    shutil.rmtree(tmp, ignore_errors=True)
    report(
        "datasets",
        [
            "run",
            "images",
            "seconds",
            "img/s (to disk)",
            "bare img/s (1 process)",
            "per-worker ratio",
            "peak RSS MB (any process)",
        ],
        rows,
        extra={"summary": results},
    )
    from rich.console import Console

    Console().print(
        f"10^6 images at 360x200 on this machine: {results['paper_scale_hours']:.1f} h at {best:.0f} img/s"
    )
    return results
