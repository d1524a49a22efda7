"""Models run on a grid dataset's renders in memory, block by block: no image reaches the disk.

A block is ``BLOCK`` consecutive rows of the grid dataset's row order (condition-major, then px,
py, theta), rendered by a worker (``airsim.datasets.writer.render_unit``, the dataset render's own
code, unit by unit) and shown at once to each reader: the controller (``Estimates``: policy
samples), several controllers (retrained ones, one render for all), or a failure detector's
scores (``safety.mitigation``). Blocks start at multiples of ``BLOCK``, a multiple of the
controller's and the detector's batches over a stored dataset, so the outputs equal the
image-keeping path's bit for bit. Each finished block goes to ``PARTIAL/<block>.npy``
(atomically); a killed run resumes with the blocks not there yet, as a dataset render resumes its units.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from airsim.datasets import DatasetConfig
from airsim.datasets.config import Plan
from airsim.infra import defaults
from airsim.infra.provenance import read_json, write_json_atomic

BLOCK = 512  # rows per block: 8 dataset units of 64; the controller's batch (VisionController.batch_size)
PARTIAL = "samples.partial"  # the finished blocks of a run in progress, beside OUT/samples
_WORKER: dict[Any, Any] = {}  # per worker process: plans and models by their key


class Reader(Protocol):
    """A model run on a block's renders in a worker: ``reader(images (rows, H, W, 3) uint8) -> (rows, k) float64``.

    It must pickle by value (a frozen dataclass of paths) and name its weights in ``digest()``, so a
    resumed run never mixes another model's blocks with its own. ``width`` is its ``k``.
    """

    width: int

    def __call__(self, images: np.ndarray) -> np.ndarray: ...

    def digest(self) -> str: ...


Job = tuple[
    int, str, tuple[Reader, ...], int, int
]  # (block, dataset config JSON, readers, first row, end row)


def worker_model(key: Any, load: Callable[[], Any]) -> Any:
    """``load()`` once per process under ``key``; in a pool's worker with one torch thread (the cores are the others')."""
    if key not in _WORKER:
        import multiprocessing as mp

        if mp.parent_process() is not None:
            import torch

            torch.set_num_threads(1)
        _WORKER[key] = load()
    return _WORKER[key]


def _plan(config_json: str) -> Plan:
    return worker_model(("plan", config_json), lambda: Plan(DatasetConfig.model_validate_json(config_json)))  # type: ignore[no-any-return]


@dataclass(frozen=True)
class Estimates:
    """A saved controller's estimates (rows, 2) [m, deg] on the renders: the policy samples' reader."""

    controller: str
    width = 2

    def __call__(self, images: np.ndarray) -> np.ndarray:
        from airsim.taxinet import load

        ctrl = worker_model(("controller", self.controller), lambda: load(self.controller))
        return np.asarray(ctrl.estimate(images), np.float64)  # (rows, 2)

    def digest(self) -> str:
        return controller_digest(self.controller)


def estimate_block(job: Job) -> np.ndarray:
    """Every reader's output on rows [start, stop), rendered here and dropped: (rows, sum of k) float64."""
    from airsim.datasets.writer import render_unit

    _, config_json, readers, start, stop = job
    plan = _plan(config_json)
    size = plan.config.unit_size
    assert start % size == 0, "blocks start on a unit"
    units = range(start // size, math.ceil(stop / size))
    images = np.concatenate([render_unit(plan, u)[0] for u in units])  # (rows, H, W, 3) uint8
    return np.hstack([np.asarray(r(images), np.float64).reshape(len(images), -1) for r in readers])


def controller_digest(controller: str | Path) -> str:
    """SHA-256 of a saved controller's weights and card: the blocks of another controller are not this run's."""
    from airsim.infra.model_files import pair_paths

    h = hashlib.sha256()
    for p in pair_paths(controller):
        h.update(p.read_bytes())
    return h.hexdigest()


def _prepare(partial: Path, identity: dict[str, Any]) -> set[int]:
    """The blocks already done in ``partial`` for ``identity``; another run's blocks are removed first."""
    manifest = partial / "manifest.json"
    if partial.is_dir() and (not manifest.is_file() or read_json(manifest, "blocks manifest") != identity):
        shutil.rmtree(partial)  # only ever written by this module: block files and their manifest
    partial.mkdir(parents=True, exist_ok=True)
    write_json_atomic(manifest, identity)
    return {int(p.stem) for p in partial.glob("[0-9]*.npy")}


def _save_block(partial: Path, block: int, est: np.ndarray) -> None:
    tmp = partial / f".{block}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        np.save(f, est)
    os.replace(tmp, partial / f"{block}.npy")


def read_grid(
    config: DatasetConfig,
    readers: Sequence[Reader],
    partial: str | Path,
    *,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    label: str = "policy",
) -> tuple[list[np.ndarray], float]:
    """Each reader's output (N, k) on every row of ``config``'s dataset, rendered once and unstored; (outputs, seconds).

    Finished blocks are kept in ``partial`` until the caller has saved what it made of them (then it removes them).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from airsim.infra.executors import WorkerDied, WorkerDiedOn, make_executor

    ex = make_executor(executor, workers=workers, address=address)
    ex.connect()
    plan, partial, readers = Plan(config), Path(partial), tuple(readers)
    n, config_json = plan.n_rows, config.model_dump_json()
    identity = {
        "dataset_digest": plan.digest(),
        "readers": [r.digest() for r in readers],
        "block": BLOCK,
        "rows": n,
    }
    done = _prepare(partial, identity)
    blocks = range(math.ceil(n / BLOCK))
    jobs: list[Job] = [
        (b, config_json, readers, b * BLOCK, min(n, (b + 1) * BLOCK)) for b in blocks if b not in done
    ]
    columns = (
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
    )
    t0, seen = time.perf_counter(), 0
    with Progress(*columns, TimeRemainingColumn(), disable=not progress) as bar:
        task = bar.add_task(label, total=n, completed=n - sum(j[4] - j[3] for j in jobs), rate="")

        def on_result(job: Job, out: np.ndarray) -> None:
            nonlocal seen
            _save_block(partial, job[0], out)
            seen += len(out)
            bar.update(
                task, advance=len(out), rate=f"{seen / max(time.perf_counter() - t0, 1e-9):.0f} renders/s"
            )

        try:
            ex.run(estimate_block, jobs, on_result)
        except WorkerDiedOn as err:
            raise WorkerDied(
                f"a worker died twice on {label} block(s) {', '.join(map(str, err.keys))}; the finished "
                f"blocks are kept in {partial}; run again to retry."
            ) from None
    out = np.concatenate([np.load(partial / f"{b}.npy", allow_pickle=False) for b in blocks])  # (N, sum k)
    cuts = np.cumsum([r.width for r in readers])[:-1]
    assert out.shape[1] == sum(r.width for r in readers), "each reader gives its stated width"
    return np.split(out, cuts, axis=1), time.perf_counter() - t0


def estimate_grid(
    config: DatasetConfig,
    controller: str | Path,
    partial: str | Path,
    *,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> tuple[np.ndarray, float]:
    """Estimates (N, 2) of ``controller`` on every row of ``config``'s dataset, unstored; (estimates, seconds)."""
    run = {"workers": workers, "executor": executor, "address": address, "progress": progress}
    outs, secs = read_grid(config, [Estimates(str(controller))], partial, **run)  # type: ignore[arg-type]
    return outs[0], secs
