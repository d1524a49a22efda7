"""Where work units run: a local process pool (spawn start method; the default) or a Ray cluster.

Both call a module-level function on picklable items and hand each result back to the caller
as it arrives, in completion order; the caller's bookkeeping makes the final output
independent of that order. A worker that dies is retried once per item before the run stops.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

log = logging.getLogger(__name__)

MAX_ATTEMPTS = 2  # first try and one retry


class WorkerDied(RuntimeError):
    """A worker died on the same item twice: the run stops, finished items are kept."""


class Executor(Protocol):
    def run(
        self, fn: Callable[[Any], Any], items: Iterable[Any], on_result: Callable[[Any, Any], None]
    ) -> None: ...


class InProcess:
    """Runs items one by one in this process (``--workers 0``): for debugging and tiny jobs."""

    def run(
        self, fn: Callable[[Any], Any], items: Iterable[Any], on_result: Callable[[Any, Any], None]
    ) -> None:
        for item in items:
            on_result(item, fn(item))


class LocalPool:
    """A pool of ``workers`` spawned processes; at most two items in flight per worker."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"`workers` must be >= 1 for a process pool; got {workers}.")
        self.workers = workers

    def _pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"))

    def run(
        self, fn: Callable[[Any], Any], items: Iterable[Any], on_result: Callable[[Any, Any], None]
    ) -> None:
        """Run every item; when a worker dies, the items it may have held are re-run one at a time, so
        the one that kills its worker is found; it is tried once more, then given up. The other items
        still run, and the run ends with ``WorkerDied`` naming the items given up."""
        queue = list(items)
        suspects: list[Any] = []  # in flight when a worker died: re-run alone
        deaths: dict[int, int] = {}
        failed: list[int] = []
        pool = self._pool()
        inflight: dict[Future[Any], Any] = {}
        try:
            while queue or suspects or inflight:
                if not inflight:
                    source, limit = (suspects, 1) if suspects else (queue, 2 * self.workers)
                    while source and len(inflight) < limit:
                        item = source.pop(0)
                        inflight[pool.submit(fn, item)] = item
                elif not suspects:
                    while queue and len(inflight) < 2 * self.workers:
                        item = queue.pop(0)
                        inflight[pool.submit(fn, item)] = item
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                died = False
                for fut in done:
                    item = inflight.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        died = True
                        inflight[fut] = item  # handled below with the rest in flight
                        continue
                    on_result(item, result)
                if not died:
                    continue
                held = list(inflight.values())
                inflight.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = self._pool()
                if len(held) > 1:
                    suspects = held + suspects
                    continue
                key = id_of(held[0])
                deaths[key] = deaths.get(key, 1) + 1  # its first death was in the batch that broke
                if deaths[key] > MAX_ATTEMPTS:
                    log.error("a worker died on unit %s again; giving it up", key)
                    failed.append(key)
                else:
                    log.warning("a worker died while on unit %s; retrying it once", key)
                    suspects.insert(0, held[0])
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if failed:
            raise WorkerDied(
                f"a worker died twice on unit(s) {', '.join(map(str, failed))}; the other units are kept."
            )


def id_of(item: Any) -> int:
    """The unit index of an item (items are (unit index, ...) tuples or carry `.index`)."""
    if isinstance(item, tuple):
        return int(item[0])
    return int(getattr(item, "index", id(item)))


class RayExecutor:
    """Tasks on a Ray cluster (``--executor ray --address ADDR``); the ``ray`` extra must be installed."""

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(
                "the Ray executor needs the ray extra: pip install 'runway-workbench[ray]'."
            ) from None
        self.ray = ray
        self.address = address
        self.workers = workers

    def run(
        self, fn: Callable[[Any], Any], items: Iterable[Any], on_result: Callable[[Any, Any], None]
    ) -> None:
        ray = self.ray
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
            if self.address:
                kwargs["address"] = self.address
            elif self.workers:
                kwargs["num_cpus"] = self.workers
            ray.init(**kwargs)
        task = ray.remote(max_retries=MAX_ATTEMPTS - 1, num_cpus=1)(fn)
        pending = {task.remote(item): item for item in items}
        failed: list[int] = []
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    item = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.WorkerCrashedError:
                        failed.append(id_of(item))
                        continue
                    on_result(item, result)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
        if failed:
            raise WorkerDied(
                f"a Ray worker died twice on unit(s) {', '.join(map(str, failed))}; the other units are kept."
            )


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None) -> Executor:
    """``local`` (a process pool, or this process when ``workers == 0``) or ``ray``."""
    if kind == "local":
        return InProcess() if workers == 0 else LocalPool(workers)
    if kind == "ray":
        return RayExecutor(address=address, workers=workers or None)
    raise ValueError(f"`executor` must be 'local' or 'ray'; got {kind!r}.")
