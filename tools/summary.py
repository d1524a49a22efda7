"""The summary a study report opens with: each stage's headline beside the paper's figure, and where to look.

The headlines are the stage records' (``Stage.headline``, written in ``tools.headlines``); a stage
that did not run, or a metric it did not report, leaves its row out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tools.report import StageResult

if TYPE_CHECKING:
    from tools.headlines import Headline


def headlines() -> dict[str, Headline]:
    """Stage name -> its headline, in run order, from the stage records (stages without one left out)."""
    from tools.stages import STAGES

    return {s.name: s.headline for s in STAGES if s.headline is not None}


def headline_rows(results: dict[str, StageResult]) -> list[tuple[str, str, str, str]]:
    """Every stage's headline rows in run order: (stage, finding, ours, paper)."""
    rows: list[tuple[str, str, str, str]] = []
    for stage, headline in headlines().items():
        if stage in results:
            rows += [(stage, *r) for r in headline.rows(results[stage].metrics)]
    return rows


def summary_markdown(results: dict[str, StageResult]) -> list[str]:
    """Markdown lines of the summary: one table of headlines (ours beside the paper's), then the figures."""
    rows = headline_rows(results)
    lines = ["## Summary", ""]
    if rows:
        lines += ["| stage | finding | ours | paper |", "|---|---|---|---|"]
        lines += [f"| [{s}](#{s}) | {f} | {o} | {p} |" for s, f, o, p in rows]
        lines.append("")
    figures = [(s, t, rel) for s, r in results.items() for t, rel in r.figures[:1]]
    if figures:
        lines += ["Figures, one per stage (all of them are in the stage sections below):", ""]
        lines += [f"- {s}: [{t}]({rel})" for s, t, rel in figures]
        lines.append("")
    return lines
