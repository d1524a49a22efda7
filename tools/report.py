"""What a stage or a command reports (numbers, tables, figures) and its markdown: ``report.md``.

Shared by the study runner, every stage and the commands that write a report folder
(`workbench fd eval`, `workbench safety eval`), so none of them depends on another.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class StageResult:
    """What a stage reports: numbers, tables and figures (paths relative to the run folder)."""

    metrics: dict[str, Any] = field(default_factory=dict)
    tables: list[tuple[str, list[str], list[list[Any]]]] = field(default_factory=list)
    figures: list[tuple[str, str]] = field(default_factory=list)
    artifacts: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "metrics": self.metrics,
            "tables": self.tables,
            "figures": self.figures,
            "artifacts": self.artifacts,
            "notes": self.notes,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> StageResult:
        return cls(
            d.get("metrics", {}),
            [tuple(t) for t in d.get("tables", [])],  # type: ignore[misc]
            [tuple(f) for f in d.get("figures", [])],
            d.get("artifacts", {}),
            d.get("notes", []),
        )  # type: ignore[misc]


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def result_markdown(res: StageResult) -> list[str]:
    """Markdown lines of one stage's result: notes, a metrics table, its tables and figures."""
    lines: list[str] = []
    for note in res.notes:
        lines += [note, ""]
    if res.metrics:
        lines += (
            ["| metric | value |", "|---|---|"]
            + [f"| {k} | {_fmt(v)} |" for k, v in res.metrics.items()]
            + [""]
        )
    for title, cols, rows in res.tables:
        lines += [f"**{title}**", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows] + [""]
    for title, rel in res.figures:
        lines += [f"**{title}**", "", f"![{title}]({rel})", ""]
    return lines


def write_report(path: str | Path, title: str, results: dict[str, StageResult]) -> Path:
    """A standalone ``report.md`` of results outside a study (figure paths relative to its folder)."""
    lines = [f"# {title}", ""]
    for name, res in results.items():
        lines += [f"## {name}", "", *result_markdown(res)]
    out = Path(path)
    out.write_text("\n".join(lines))
    return out
