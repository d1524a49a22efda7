"""A real Ray cluster on this machine: a head and a worker node started with `ray start`, the CLI
pointed at it with `--executor ray --address`, and a worker node killed mid-run."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from airsim.datasets import render_dataset
from tests.airsim.test_datasets import RENDER_ARGS, TINY, _assert_same, _cli

pytest.importorskip("ray", reason="the ray extra is installed by `make venv`")
pytestmark = pytest.mark.cluster
RAY = str(Path(sys.executable).with_name("ray"))
WORKER_NM_PORT = 52765  # the worker node's raylet, found by this port to kill it


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray(*args: str, env: dict[str, str]) -> None:
    res = subprocess.run([RAY, *args], env=env, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """``HOST:PORT`` of a two-node cluster (one CPU each) on this machine; stopped afterwards."""
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    port = _free_port()
    temp = Path(f"/tmp/rayc{port}")  # short: Ray's socket paths must fit 107 bytes
    common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", "--disable-usage-stats"]
    _ray(
        "start",
        "--head",
        f"--port={port}",
        "--include-dashboard=false",
        f"--temp-dir={temp}",
        *common,
        env=env,
    )
    try:
        _ray(
            "start", f"--address=127.0.0.1:{port}", f"--node-manager-port={WORKER_NM_PORT}", *common, env=env
        )
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([RAY, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


def _alive_nodes(address: str) -> int:
    code = (
        "import ray; ray.init(address=%r, logging_level='ERROR'); print(sum(n['Alive'] for n in ray.nodes()))"
    )
    res = subprocess.run([sys.executable, "-c", code % address], capture_output=True, text=True, timeout=120)
    return int(res.stdout.strip().splitlines()[-1])


def test_a_render_across_two_nodes_gives_the_local_pools_store(cluster: str, tmp_path: Path) -> None:
    assert _alive_nodes(cluster) == 2
    render_dataset(TINY, tmp_path / "pool", workers=2, progress=False)
    proc = _cli(
        "render", "--runway", "KMWH", "--runway", "KSFO", "--conditions", "morning-clear,night-overcast", "--n", "20",
        "--resolution", "48x27", "--unit-size", "8", "--seed", "3", "--workers", "2",
        "--executor", "ray", "--address", cluster, "--out", str(tmp_path / "ray"),
    )  # fmt: skip
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    _assert_same(tmp_path / "pool", tmp_path / "ray")


def test_a_worker_node_killed_mid_run_loses_nothing(cluster: str, tmp_path: Path) -> None:
    args = [*RENDER_ARGS, "--executor", "ray", "--address", cluster]
    args[args.index("--workers") + 1] = "2"
    killed = tmp_path / "killed"
    proc = _cli(*args, "--out", str(killed))
    deadline = time.time() + 180
    while proc.poll() is None and time.time() < deadline and len(list(killed.glob("done/*.json"))) < 5:
        time.sleep(0.05)
    raylet = subprocess.run(
        ["pgrep", "-f", f"raylet.*node_manager_port={WORKER_NM_PORT}"], capture_output=True, text=True
    ).stdout.split()
    assert raylet, "the worker node's raylet was not found"
    for pid in raylet:
        os.kill(int(pid), signal.SIGKILL)  # the node and, with it, the tasks it ran
    _, err = proc.communicate(timeout=600)
    if proc.returncode != 0:  # Ray gave a task up: the same command resumes what is left
        assert "died" in err, err
        again = _cli(*args, "--out", str(killed))
        _, err = again.communicate(timeout=600)
        assert again.returncode == 0, err
    whole = tmp_path / "whole"
    local = _cli(*RENDER_ARGS, "--out", str(whole))
    assert local.wait(timeout=300) == 0
    _assert_same(killed, whole)
    assert list(killed.rglob("*.partial")) == []
