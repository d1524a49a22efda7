"""Two study runs' ``metrics.json`` side by side: which figures changed, apart from wall times and the machine.

A refactor should change no figure: ``workbench results RUN --diff OTHER`` flattens every value of both
files (stage metrics and every table cell) and sorts the differences into timing-like ones (wall times,
memory peaks, disk sizes, rates in Hz, the run's commit and date, which move between any two runs) and
the rest, which are the figures.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airsim.infra.errors import MissingInput
from airsim.infra.provenance import read_json

# keys whose values move between two runs of the same code: wall times, memory, disk, rates, provenance
TIMING = re.compile(
    r"(seconds|_s$|_s\]|_s\[|peak_rss|disk_mb|size_mb|_hz|rate_ratio|img_per_s|renders_per_s|ms_per|score_ms"
    r"|per_second|control rate|/run/)"
)
RATE_TEXT = re.compile(r"\bHz\b")  # a table cell that quotes a measured rate


@dataclass(frozen=True)
class MetricsDiff:
    """How many values two runs share unchanged, and the differences: (key, before, after), timing-like apart
    (a key only one run holds is a figure, its missing side None)."""

    n_before: int
    n_after: int
    same: int
    timing: list[tuple[str, Any, Any]]
    figures: list[tuple[str, Any, Any]]


def flatten(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf of nested dicts and lists as (``/key/sub[i]``, value)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from flatten(v, f"{prefix}/{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, value


def _metrics(run: str | Path) -> dict[str, Any]:
    path = Path(run) / "metrics.json"
    if not path.is_file():
        raise MissingInput(f"`run` must be a finished study run folder (holding metrics.json); got {run}.")
    return read_json(path, "metrics file")


def _timing(key: str, a: Any, b: Any) -> bool:
    return bool(TIMING.search(key)) or (
        isinstance(a, str) and isinstance(b, str) and bool(RATE_TEXT.search(a))
    )


def diff_runs(before: str | Path, after: str | Path) -> MetricsDiff:
    """The differences between two runs' ``metrics.json`` (a key only one of them has counts as a figure)."""
    a, b = dict(flatten(_metrics(before))), dict(flatten(_metrics(after)))
    diffs = [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    timing = [d for d in diffs if d[0] in a and d[0] in b and _timing(*d)]
    figures = [d for d in diffs if d not in timing]
    same = sum(1 for k in set(a) & set(b) if a[k] == b[k])
    return MetricsDiff(len(a), len(b), same, timing, figures)
