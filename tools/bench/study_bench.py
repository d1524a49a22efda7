"""A benchmark that is a study file: one stage of the quickstart at a larger size, run as a study (``measure``).

``python -m tools.bench mitigation`` runs ``studies/bench-mitigation.toml`` into
``runs/bench-mitigation/`` (``--quick``: the record's ``quick`` settings laid over it, into
``runs/bench-mitigation-quick/``). The study extends the quickstart, so every stage the
quickstart's finished run did with the same config is taken from it and only the measured stage
runs. The stage's tables are printed, and written with its metrics to ``runs/bench/<name>.json``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from tools.stages.base import Bench


def stage_of(bench: Bench) -> str:
    """The stage a study benchmark measures: the one whose record lists it."""
    from tools.stages import STAGES

    return next(s.name for s in STAGES if bench in s.benches)


def measure(bench: Bench, quick: bool = False, stage: str | None = None) -> dict[str, Any]:
    """Run the benchmark's study (``quick``: its smoke size) and report ``stage`` (default: the one
    whose record lists it); returns the JSON written."""
    from tools.bench.common import RESULTS, print_table, report
    from tools.study import load_study, run_study
    from tools.study_files import study_file

    assert bench.study is not None, f"benchmark {bench.module!r} is a module, not a study"
    path = study_file(bench.study)
    changes: dict[str, Any] = {**bench.quick, "name": f"{load_study(path).name}-quick"} if quick else {}
    runs = Path(os.environ.get("WORKBENCH_RUNS", "runs"))  # where the quickstart's run is, and this one goes
    res = run_study(path, runs=runs, changes=changes)
    stage = stage or stage_of(bench)
    got = json.loads(res.metrics.read_text())[stage]
    tables = list(got["tables"].items())
    for title, t in tables[1:]:  # the first is the one `report` prints, below, with the JSON
        print_table(title, t["columns"], t["rows"])
    scalars = [[k, v] for k, v in got["metrics"].items() if isinstance(v, int | float | str)]
    fallback: dict[str, Any] = {"columns": ["metric", "value"], "rows": scalars}
    title, first = tables[0] if tables else ("metrics", fallback)
    columns: list[str] = first["columns"]
    rows: list[list[Any]] = first["rows"]
    extra = {
        "study": str(path),
        "run": str(res.run_dir),
        "ran": res.ran,
        "taken": res.skipped,
        "first_table": title,
        "metrics": got["metrics"],
        "tables": got["tables"],
        "quick": quick,
    }
    name = f"{bench.module}-quick" if quick else bench.module
    report(name, columns, rows, extra=extra)
    return json.loads((RESULTS / f"{name}.json").read_text())  # type: ignore[no-any-return]
