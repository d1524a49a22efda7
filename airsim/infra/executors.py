"""Where work units run: a local process pool (spawn start method; the default) or a Ray cluster.

Both call a module-level function on picklable items and hand each result back to the caller
as it arrives, in completion order; the caller's bookkeeping makes the final output
independent of that order. A worker that dies is retried once per item before it is given up.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NoReturn, Protocol

from airsim.infra.errors import InputError, MissingExtra, WorkbenchError

log = logging.getLogger(__name__)

MAX_ATTEMPTS = 2  # first try and one retry
STOP_GRACE_S = 5.0  # how long an interrupted pool's workers get to leave before they are killed
Fn = Callable[[Any], Any]
OnResult = Callable[[Any, Any], None]
Split = Callable[[Any], list[Any]]  # a multi-part item -> its unfinished parts, each an item


class WorkerDied(WorkbenchError, RuntimeError):
    """A worker died on the same item twice: the item is given up, finished work is kept."""


class WorkerDiedOn(WorkerDied):
    """`WorkerDied` carrying the keys of the items given up."""

    def __init__(self, message: str, keys: list[int]) -> None:
        super().__init__(message)
        self.keys = keys


class Executor(Protocol):
    def connect(self) -> None: ...

    def run(self, fn: Fn, items: Iterable[Any], on_result: OnResult, split: Split | None = None) -> None: ...


def id_of(item: Any) -> int:
    """The key of an item (items are (key, ...) tuples or carry `.index`)."""
    if isinstance(item, tuple):
        return int(item[0])
    return int(getattr(item, "index", id(item)))


def _given_up(failed: list[int], who: str = "a worker") -> WorkerDiedOn:
    keys = ", ".join(map(str, failed))
    return WorkerDiedOn(f"{who} died twice on unit(s) {keys}; the other units are kept.", failed)


class InProcess:
    """Runs items one by one in this process (``--workers 0``): for debugging and tiny jobs."""

    def connect(self) -> None:
        """Nothing to connect to."""

    def run(self, fn: Fn, items: Iterable[Any], on_result: OnResult, split: Split | None = None) -> None:
        for item in items:
            on_result(item, fn(item))


class LocalPool:
    """A pool of ``workers`` spawned processes; at most two items in flight per worker."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise InputError(f"`workers` must be >= 1 for a process pool; got {workers}.")
        self.workers = workers

    def connect(self) -> None:
        """Nothing to connect to: workers start with the first item."""

    def _pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=worker_setup,
            initargs=(os.getpid(),),
        )

    @staticmethod
    def _stop(pool: ProcessPoolExecutor, grace_s: float = STOP_GRACE_S) -> None:
        """End the pool now (finished units are on disk; a unit in flight is redone).

        Each worker is asked to leave (SIGTERM: it runs multiprocessing's exit finalizers, which
        release the semaphores it registered, then exits); one still there after ``grace_s`` is killed.
        """
        procs = list(getattr(pool, "_processes", {}).values())
        for proc in procs:
            proc.terminate()
        deadline = time.monotonic() + grace_s
        for proc in procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)

    def run(self, fn: Fn, items: Iterable[Any], on_result: OnResult, split: Split | None = None) -> None:
        """Run every item. When a worker dies, the items it may have held are re-run one at a time
        (``split`` first breaks a multi-part item into its unfinished parts), so the one that kills
        its worker is found; that one is tried once more, then given up. The other items still run,
        and the run ends with ``WorkerDiedOn`` naming the items given up."""
        queue = list(items)
        suspects: list[Any] = []  # in flight when a worker died: re-run alone
        deaths: dict[int, int] = {}
        failed: list[int] = []
        pool = self._pool()
        inflight: dict[Future[Any], Any] = {}
        try:
            while queue or suspects or inflight:
                if suspects and not inflight:
                    item = suspects.pop(0)
                    inflight[pool.submit(fn, item)] = item
                elif not suspects:
                    while queue and len(inflight) < 2 * self.workers:
                        item = queue.pop(0)
                        inflight[pool.submit(fn, item)] = item
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                died = False
                for fut in done:
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        died = True
                        continue
                    on_result(inflight.pop(fut), result)
                if not died:
                    continue
                held = list(inflight.values())
                inflight.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = self._pool()
                parts = [p for item in held for p in split(item)] if split else held
                if len(held) > 1 or len(parts) > 1:
                    suspects = parts + suspects  # not yet known which one killed the worker
                    continue
                if not parts:
                    continue
                key = id_of(parts[0])
                deaths[key] = deaths.get(key, 1) + 1  # its first death was in the batch that broke
                if deaths[key] > MAX_ATTEMPTS:
                    log.error("a worker died on unit %s again; giving it up", key)
                    failed.append(key)
                else:
                    log.warning("a worker died while on unit %s; retrying it once", key)
                    suspects.insert(0, parts[0])
        except BaseException:  # Ctrl-C, SIGTERM or an error: do not wait for the workers' current items
            self._stop(pool)
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        if failed:
            raise _given_up(failed)


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A ``HOST:PORT`` address must accept a TCP connection (Ray itself would retry for minutes)."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # 'auto' and the like: Ray resolves them itself, and fails fast
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise InputError(
            f"`--address` must reach a running Ray cluster (`ray start --head` prints its address); "
            f"got {address!r}: {err.strerror or err}."
        ) from None


def leave(code: int) -> NoReturn:
    """End this worker now, cleanly: multiprocessing's exit finalizers run first, then ``os._exit``.

    The finalizers unregister the semaphores this process made (numcodecs' blosc makes one on its
    first chunk) from the resource tracker, which otherwise warns of "leaked semaphore objects"
    after an interrupted run; nothing else of the worker's (its unit in flight) is waited for.
    """
    from multiprocessing import util

    try:
        # the priority-0 finalizers: each SemLock's unlink and unregister
        util._run_finalizers(0)  # type: ignore[attr-defined]
    finally:
        os._exit(code)


def one_thread() -> None:
    """Give this worker one torch (and OpenCV) thread: the other cores are the other workers'.

    With torch's default (one thread per core) two workers on two cores oversubscribe them:
    16 vision-in-the-loop rollouts took 15.3 s on 2 workers against 6.1 s in one process.
    A worker that has not imported torch gets ``OMP_NUM_THREADS=1`` for when it does, so a
    rendering worker does not pay torch's import (~1 s) for nothing.
    """
    import cv2

    cv2.setNumThreads(1)
    os.environ["OMP_NUM_THREADS"] = "1"  # read by torch when it is first imported here
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def worker_setup(parent_pid: int) -> None:
    """Worker initializer: one thread, Ctrl-C is the driver's to handle, SIGTERM leaves cleanly, an orphan exits."""
    one_thread()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver stops the pool (Ctrl-C reaches the whole group)
    signal.signal(signal.SIGTERM, lambda signum, frame: leave(128 + signum))
    watch_parent(parent_pid)


def watch_parent(parent_pid: int, period_s: float = 0.5) -> None:
    """Exit as soon as the process that started this worker is gone.

    A killed ``workbench`` (``kill -9``) cannot stop its workers; each notices within
    ``period_s`` that it has been re-parented and ends itself, so none renders on as an orphan.
    """

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid:
                leave(0)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def _ray_call(fn: Fn, item: Any) -> Any:
    """A Ray task: ``fn(item)`` in a worker given one thread first (``one_thread``; Ray reuses its workers)."""
    one_thread()
    return fn(item)


class RayExecutor:
    """Tasks on a Ray cluster (``--executor ray --address ADDR``); the ``ray`` extra must be installed."""

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise MissingExtra(
                "the Ray executor needs the ray extra: pip install 'runway-workbench[ray]'."
            ) from None
        self.ray = ray
        self.address = address
        self.workers = workers

    def connect(self) -> None:
        """Start or join the Ray cluster; an unreachable ``address`` is a one-line ``InputError``."""
        ray = self.ray
        if ray.is_initialized():
            return
        if self.address:
            _check_reachable(self.address)
        kwargs: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
        if self.address:
            kwargs["address"] = self.address
        elif self.workers:
            kwargs["num_cpus"] = self.workers
        try:
            ray.init(**kwargs)
        except Exception as err:  # ConnectionError, a timeout, a malformed address: ray's own types vary
            first = (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
            raise InputError(
                f"`--address` must reach a running Ray cluster (`ray start --head` prints one); "
                f"got {self.address!r}: {first}"
            ) from None

    def run(self, fn: Fn, items: Iterable[Any], on_result: OnResult, split: Split | None = None) -> None:
        """Ray retries a task whose worker died once (``max_retries``); a second death gives it up."""
        ray = self.ray
        self.connect()
        task = ray.remote(max_retries=MAX_ATTEMPTS - 1, num_cpus=1)(_ray_call)
        pending = {task.remote(fn, item): item for item in items}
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
            raise _given_up(failed, "a Ray worker")


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None) -> Executor:
    """``local`` (a process pool, or this process when ``workers == 0``) or ``ray``."""
    if kind == "local":
        return InProcess() if workers == 0 else LocalPool(workers)
    if kind == "ray":
        return RayExecutor(address=address, workers=workers or None)
    raise InputError(f"`executor` must be 'local' or 'ray'; got {kind!r}.")
