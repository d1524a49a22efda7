"""A real Ray cluster on this machine (`ray start`: a head and two worker nodes of one CPU each): dataset
rendering, policy sampling and truth rollouts on it equal a local run, with a worker killed mid-task."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.datasets import render_dataset
from airsim.loop.jobs import run_conditions
from airsim.taxinet import save
from airsim.taxinet.networks import build
from reachability import PolicySamples
from reachability.vision_samples import sample_policy
from tests.airsim.datasets.test_datasets import TINY, _assert_same

pytest.importorskip("ray", reason="the ray extra (`pip install 'runway-workbench[ray]'`) is not installed")
pytestmark = pytest.mark.cluster
RAY = {"executor": "ray", "progress": False}


@pytest.fixture(scope="module")
def cluster() -> Iterator[object]:
    """A head (no CPUs) and two worker nodes; every port free; stopped by pid afterwards."""
    from tools.bench.ray_cluster import LocalCluster

    with LocalCluster(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("ctrl") / "tiny"
    save(build("tiny"), path)
    return path


def _kill_first_task(cluster: object, killed: list[int]) -> threading.Thread:
    """A thread that SIGKILLs the first worker process it sees running a task on a worker node."""

    def watch() -> None:
        deadline = time.monotonic() + 30
        while not killed and time.monotonic() < deadline:
            for p in cluster.task_processes():  # type: ignore[attr-defined]
                os.kill(p.pid, signal.SIGKILL)
                killed.append(p.pid)
                return
            time.sleep(0.01)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def test_render_sampling_and_rollouts_on_two_nodes_equal_local_runs_with_a_worker_killed_mid_task(
    cluster: object, controller: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    address = cluster.address  # type: ignore[attr-defined]
    # dataset rendering: 10 units over both nodes
    render_dataset(TINY, tmp_path / "local", workers=0, progress=False)
    render_dataset(TINY, tmp_path / "ray", address=address, **RAY)  # type: ignore[arg-type]
    _assert_same(tmp_path / "local", tmp_path / "ray")
    # policy sampling: 3 blocks, the worker of the first one seen running killed mid-task (Ray retries it)
    monkeypatch.setattr("reachability.policy_blocks.BLOCK", 64)
    small = {"grid": (5, 3, 6), "resolution": (96, 54), "progress": False}
    conds = ["morning-clear", "night-clear"]
    killed: list[int] = []
    watcher = _kill_first_task(cluster, killed)
    far = sample_policy(
        controller, "KMWH", conds, tmp_path / "sray", executor="ray", address=address, **small
    )  # type: ignore[arg-type]
    watcher.join()
    assert killed, "no task was seen running on a worker node to kill"
    near = sample_policy(controller, "KMWH", conds, tmp_path / "slocal", workers=0, **small)  # type: ignore[arg-type]
    for name in ("states", "estimates", "u", "condition_index"):
        np.testing.assert_array_equal(getattr(far, name), getattr(near, name), err_msg=name)
    np.testing.assert_array_equal(PolicySamples.load(tmp_path / "sray" / "samples").u, near.u)
    # truth rollouts: 2 conditions x 2 chunks of the vision controller, rendered every step
    rng = np.random.default_rng(0)
    starts = {
        c: np.c_[rng.uniform(-5, 5, 70), rng.uniform(100, 200, 70), rng.uniform(-10, 10, 70)] for c in conds
    }
    kw = {"horizon": 1.0, "resolution": (96, 54)}
    ray_runs = run_conditions(str(controller), "KMWH", starts, executor="ray", address=address, **kw)  # type: ignore[arg-type]
    threads = torch.get_num_threads()
    torch.set_num_threads(
        1
    )  # as a pool's worker and a Ray task run the controller (float32 sums by thread count)
    try:
        local_runs = run_conditions(str(controller), "KMWH", starts, workers=0, **kw)  # type: ignore[arg-type]
    finally:
        torch.set_num_threads(threads)
    for c in conds:
        for name in ("states", "controls", "failed"):
            np.testing.assert_array_equal(
                getattr(ray_runs[c], name), getattr(local_runs[c], name), err_msg=name
            )
