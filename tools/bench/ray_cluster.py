"""A Ray cluster on this machine, started with `ray start` as a user would: a head and worker nodes, stopped by pid.

The head has no CPUs, so every task runs on a worker node (one CPU each by default); every port is
chosen free, so two clusters on one machine (two test runs, another user's) do not meet. Each
node is one ``ray start --block`` process in its own session; stopping the cluster ends those
sessions only (``ray stop`` would end every Ray process on the machine).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

RAY = str(Path(sys.executable).with_name("ray"))
START_TIMEOUT_S = 60.0


def free_port() -> int:
    """A TCP port nothing listens on now (the OS's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ports() -> list[str]:
    names = [
        "node-manager-port",
        "object-manager-port",
        "metrics-export-port",
        "dashboard-agent-listen-port",
        "dashboard-agent-grpc-port",
        "runtime-env-agent-port",
    ]
    return [f"--{n}={free_port()}" for n in names]


class LocalCluster:
    """``with LocalCluster(workers=2) as c:`` runs a head and ``workers`` nodes; ``c.address`` is ``HOST:PORT``.

    ``node_env`` is added to every node's environment (its workers inherit it).
    """

    def __init__(
        self, workers: int = 2, cpus_per_worker: int = 1, node_env: dict[str, str] | None = None
    ) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.temp = Path(f"/tmp/rayc{self.port}")  # short: Ray's socket paths must fit 107 bytes
        self.env = {
            **os.environ,
            "RAY_USAGE_STATS_ENABLED": "0",
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
        }
        self.n_workers, self.cpus = workers, cpus_per_worker
        self.head: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []

    def _start(self, *args: str) -> subprocess.Popen[bytes]:
        common = [
            "--block",
            "--node-ip-address=127.0.0.1",
            "--disable-usage-stats",
            f"--temp-dir={self.temp}",
        ]
        return subprocess.Popen(
            [RAY, "start", *common, *args],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # a process group of its own: stopped as one
        )

    def __enter__(self) -> LocalCluster:
        self.head = self._start(
            "--head", f"--port={self.port}", "--num-cpus=0", "--include-dashboard=false", *_ports()
        )
        try:
            self._wait(lambda: _reachable(self.port), "the head")
            for _ in range(self.n_workers):
                self.add_worker()
        except BaseException:
            self.stop()
            raise
        return self

    def add_worker(self) -> subprocess.Popen[bytes]:
        """Start one more worker node and wait until the cluster counts it."""
        want = len(self.workers) + 1
        self.workers.append(self._start(f"--address={self.address}", f"--num-cpus={self.cpus}", *_ports()))
        self._wait(lambda: self.alive_cpus() >= want * self.cpus, f"worker node {want}")
        return self.workers[-1]

    def alive_cpus(self) -> int:
        """CPUs of the alive nodes, as the cluster sees them (this process joins it as a driver, as the executor would)."""
        import logging

        import ray

        if not ray.is_initialized():
            ray.init(address=self.address, logging_level=logging.ERROR, log_to_driver=False)
        return int(ray.cluster_resources().get("CPU", 0))

    def _wait(self, ready: Any, what: str) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not ready():
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"{what} of the Ray cluster at {self.address} did not start in {START_TIMEOUT_S:.0f} s"
                )
            time.sleep(0.2)

    def task_processes(self) -> list[Any]:
        """The worker nodes' processes running a task now (Ray titles them ``ray::<function>``)."""
        import psutil

        procs = []
        for node in self.workers:
            try:
                procs += psutil.Process(node.pid).children(recursive=True)
            except psutil.NoSuchProcess:
                continue
        out = []
        for p in procs:
            try:
                title = (p.cmdline() or [""])[0]
            except psutil.Error:
                continue
            if title.startswith("ray::") and "IDLE" not in title and "DashboardAgent" not in title:
                out.append(p)
        return out

    def stop(self) -> None:
        """End the worker nodes, then the head: each one's process group, by its id; then remove the temp dir."""
        try:
            import ray

            if ray.is_initialized():
                ray.shutdown()
        except ImportError:
            pass
        for p in [*self.workers, *([self.head] if self.head else [])]:
            _end_group(p)
        shutil.rmtree(self.temp, ignore_errors=True)

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _reachable(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
    except OSError:
        return False
    return True


def _end_group(proc: subprocess.Popen[bytes], grace_s: float = 10.0) -> None:
    """SIGKILL the process group ``proc`` leads: its node's raylet, object store, agents and workers.

    (SIGTERM makes ``ray start --block`` drain its node first, which waits up to 30 s.)"""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(grace_s)
