"""What a stage cost (wall time, the peak memory of the process and its workers, its disk) and on what machine.

The study runner wraps every stage in a ``StageMeter``, so each report lists its stages' costs
(the README quotes them for the quickstart and the CPU-sized paper study). Memory is the
resident set of this process plus all its descendants (render and sampling workers), sampled
every quarter second by a daemon thread: a peak shorter than that can be missed, and pages the
processes share (libraries) count once per process, so the figure is an upper bound.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import psutil

SAMPLE_S = 0.25


def tree_rss_bytes(proc: psutil.Process | None = None) -> int:
    """The resident memory of ``proc`` (this process by default) and every process below it."""
    proc = proc or psutil.Process()
    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue  # a worker that ended between the listing and the read
    return total


def disk_bytes(path: Path) -> int:
    """The bytes of every file under ``path`` (0 when it does not exist)."""
    if not path.exists():
        return 0
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file() and not f.is_symlink())


class StageMeter:
    """Time, peak tree memory and (on exit) the disk of ``folder``; read ``metrics()`` after the block."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.peak = 0
        self.seconds = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="stage-meter", daemon=True)
        self._t0 = 0.0
        self.disk = 0

    def _sample(self) -> None:
        proc = psutil.Process()
        while not self._stop.is_set():
            self.peak = max(self.peak, tree_rss_bytes(proc))
            self._stop.wait(SAMPLE_S)

    def __enter__(self) -> StageMeter:
        self._t0 = time.perf_counter()
        self.peak = tree_rss_bytes()
        self._thread.start()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.seconds = time.perf_counter() - self._t0
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, tree_rss_bytes())
        self.disk = disk_bytes(self.folder)

    def metrics(self) -> dict[str, float]:
        """``seconds``, ``peak_rss_mb`` and ``disk_mb`` of the block."""
        return {
            "seconds": round(self.seconds, 2),
            "peak_rss_mb": round(self.peak / 1e6, 1),
            "disk_mb": round(self.disk / 1e6, 1),
        }


def size_text(mb: float) -> str:
    """``'312 MB'`` or ``'4.21 GB'``."""
    return f"{mb:.0f} MB" if mb < 1000 else f"{mb / 1000:.2f} GB"


def machine() -> dict[str, Any]:
    """Where a run ran, recorded beside its costs: CPU model, CPU count, memory, Python and platform."""
    from tools.bench.common import machine as bench_machine

    return {**bench_machine(), "memory_gb": round(psutil.virtual_memory().total / 1e9, 1)}
