"""Ray throughput over 1 and 2 worker nodes: dataset rendering, policy sampling and truth rollouts on a cluster.

A cluster is started on this machine as a user would (``tools.bench.ray_cluster``: a head with no
CPUs, worker nodes of one CPU each) and each of the three jobs runs on it with ``executor="ray"``
and its address, the same calls as ``--executor ray --address HOST:PORT``. Each job runs once to
warm the nodes (imports, a sensor each), then is timed; the speed-up is 2 nodes against 1. On a
2-core machine two nodes are the whole machine, and Mesa's llvmpipe renders one frame on every
core it finds, so one node alone would render on both: each node is held to one core for
rendering (``LP_NUM_THREADS=1`` in its environment) to stand for a one-core machine.
Writes ``runs/bench/ray_scaling.json``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench.common import report

RESOLUTION = (360, 200)
CONDITIONS = ["morning-clear", "night-clear"]
ONE_CORE = {"LP_NUM_THREADS": "1"}  # llvmpipe's render threads: one node, one core


def _render(address: str, tmp: Path, quick: bool) -> int:
    from airsim.datasets import DatasetConfig, StatesSpec, render_dataset

    n = 256 if quick else 1024
    cfg = DatasetConfig(
        runways=("KMWH",),
        conditions=tuple(CONDITIONS),
        states=StatesSpec(n=n // 2),
        resolution=RESOLUTION,
        unit_size=32,
    )
    out = Path(tempfile.mkdtemp(dir=tmp))
    render_dataset(cfg, out, executor="ray", address=address, progress=False)
    return n


def _policy(address: str, tmp: Path, quick: bool, controller: Path) -> int:
    from reachability.vision_samples import sample_policy

    grid = (
        (8, 4, 8) if quick else (16, 4, 16)
    )  # 256 or 1,024 states, under two conditions: 1 or 4 blocks of 512
    s = sample_policy(
        controller,
        "KMWH",
        CONDITIONS,
        Path(tempfile.mkdtemp(dir=tmp)),
        grid=grid,
        resolution=RESOLUTION,
        executor="ray",
        address=address,
        progress=False,
    )
    return len(s)


def _rollouts(address: str, quick: bool, controller: Path) -> int:
    from airsim.loop.jobs import CHUNK, run_conditions

    n = CHUNK if quick else 2 * CHUNK  # per condition: 2 or 4 chunks in all
    rng = np.random.default_rng(0)
    starts = {
        c: np.c_[rng.uniform(-5, 5, n), rng.uniform(100, 200, n), rng.uniform(-10, 10, n)] for c in CONDITIONS
    }
    runs = run_conditions(str(controller), "KMWH", starts, horizon=2.0, executor="ray", address=address)
    return int(
        sum(t.states.shape[0] * (t.states.shape[1] - 1) for t in runs.values())
    )  # aircraft-steps rendered


def _timed(fn: Any) -> float:
    fn()  # warm: each node imports, builds its sensor and loads the controller once
    t0 = time.perf_counter()
    n = fn()
    return n / (time.perf_counter() - t0)


def run(quick: bool = False) -> None:
    from tools.bench.common import trained_controller
    from tools.bench.ray_cluster import LocalCluster

    controller = trained_controller()
    rates: dict[str, list[float]] = {"render": [], "policy": [], "rollouts": []}
    with tempfile.TemporaryDirectory(prefix="ray-bench-") as d:
        tmp = Path(d)
        for nodes in (1, 2):
            with LocalCluster(workers=nodes, node_env=ONE_CORE) as c:
                rates["render"].append(_timed(lambda c=c: _render(c.address, tmp, quick)))
                rates["policy"].append(_timed(lambda c=c: _policy(c.address, tmp, quick, controller)))
                rates["rollouts"].append(_timed(lambda c=c: _rollouts(c.address, quick, controller)))
    units = {"render": "renders/s", "policy": "samples/s", "rollouts": "aircraft-steps/s"}
    rows = [
        [job, units[job], round(r[0], 1), round(r[1], 1), round(r[1] / r[0], 2)] for job, r in rates.items()
    ]
    report(
        "ray_scaling", ["job", "unit", "1 worker node", "2 worker nodes", "speed-up"], rows, {"quick": quick}
    )
