"""Shared helpers of the benchmarks: timing, a rich table, and the JSON record with the machine."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from rich.console import Console
from rich.table import Table

from airsim.infra.errors import MissingInput
from airsim.infra.provenance import sha256_file

RESULTS = Path(os.environ.get("WORKBENCH_BENCH_OUT", "runs/bench"))

T = TypeVar("T")


def machine() -> dict[str, Any]:
    """Where a benchmark ran: CPU count, model name, Python, platform."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpus": os.cpu_count(),
        "cpu": cpu,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def controller_path() -> Path:
    """The default controller of the benchmarks: ``WORKBENCH_CONTROLLER``, else the controller study's."""
    return Path(os.environ.get("WORKBENCH_CONTROLLER", "runs/controller/controller/model"))


def trained_controller() -> Path:
    """``controller_path()``, which must exist: a one-line error says how to make it."""
    model = controller_path()
    if not model.with_suffix(".pt").exists():
        raise MissingInput(
            f"no controller at {model}: run `workbench study studies/controller.toml` first "
            "or set WORKBENCH_CONTROLLER."
        )
    return model


WEIGHTS_STAMP = "controller.sha256"  # in a cache folder: the digest of the weights it was made from


def weights_digest(model: Path) -> str:
    """SHA-256 of a controller's weights file (``NAME.pt``): a path can be retrained in place, its bytes not."""
    return sha256_file(Path(model).with_suffix(".pt"))


def made_from(folder: Path, model: Path) -> bool:
    """Whether the cache ``folder`` (rollouts, samples, a tube) was made from ``model``'s current weights."""
    stamp = Path(folder) / WEIGHTS_STAMP
    return stamp.is_file() and stamp.read_text().strip() == weights_digest(model)


def stamp_weights(folder: Path, model: Path) -> None:
    """Record in ``folder`` the digest of the weights its contents were made from (``made_from`` reads it)."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    (Path(folder) / WEIGHTS_STAMP).write_text(weights_digest(model) + "\n")


def study_stage(run: Path, stage: str) -> dict[str, Any]:
    """The record (``stage.json``: config, result) of a finished study run's stage; a one-line error if missing."""
    record = run / stage / "stage.json"
    if not record.is_file():
        raise MissingInput(
            f"no finished study at {run} (its `{stage}` stage is missing): run `make demo` first "
            "or set WORKBENCH_RUN to a study run that has it."
        )
    doc: dict[str, Any] = json.loads(record.read_text())
    return doc


def study_artifacts(run: Path, want: dict[str, str]) -> dict[str, Path]:
    """Artifact paths of a finished study run: ``want`` maps a stage to the name of one of its artifacts."""
    return {s: run / study_stage(run, s)["result"]["artifacts"][name] for s, name in want.items()}


def rate(fn: Callable[[], int], min_seconds: float = 1.0) -> float:
    """Items per second of ``fn`` (which returns how many items it did), repeated for at least ``min_seconds``."""
    done, start = 0, time.perf_counter()
    while True:
        done += fn()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return done / elapsed


def timed(fn: Callable[[], T]) -> tuple[T, float]:
    """``fn()`` and the wall seconds it took: one measured step of a benchmark, called once."""
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def work_folder(name: str, old: str) -> Path:
    """A benchmark's cache folder ``runs/bench/<name>``; the one of its old name while only that exists (its renders
    and rollouts are hours of work, not to be stranded by a rename)."""
    new, was = RESULTS / name, RESULTS / old
    if was.is_dir() and not new.exists():
        print(f"reading {was}, the benchmark's folder under its old name (rename it {new.name} to move on)")
        return was
    return new


def print_table(title: str, columns: list[str], rows: list[list[Any]]) -> None:
    """Print one table as every benchmark does (floats to 3 significant digits)."""
    table = Table(title=title)
    for c in columns:
        table.add_column(str(c))
    for r in rows:
        table.add_row(*[f"{v:.3g}" if isinstance(v, float) else str(v) for v in r])
    Console(width=None if sys.stdout.isatty() else 240).print(table)  # a log file gets whole columns, not 80


def report(name: str, columns: list[str], rows: list[list[Any]], extra: dict[str, Any] | None = None) -> Path:
    """Print ``rows`` as a table and write them, with the machine and date, to ``runs/bench/<name>.json``."""
    print_table(f"benchmark: {name}", columns, rows)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{name}.json"
    record = {
        "benchmark": name,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "columns": columns,
        "rows": rows,
        **(extra or {}),
    }
    out.write_text(json.dumps(record, indent=2))
    Console().print(f"wrote {out}")
    return out
