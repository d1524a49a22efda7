"""The results page (``docs/results.md``) and the README's headline table, written from a finished study run.

A study writes ``metrics.json``: each stage's metrics and tables, and a ``run`` record
(``run_record``: the study, its date, the commit of the code and the machine). `workbench results`
turns that into Markdown, so no published number is typed by hand. The headlines are the report
summary's own (``tools.summary.headlines()``, read from each stage's record) and the cost table the report's; a run made before the
record existed is dated from its ``report.md``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from airsim.infra.errors import InputError, MissingInput
from tools.report import StageResult, result_markdown
from tools.summary import headline_rows

RUN_KEY = "run"  # metrics.json's record of the run itself; every other key is a stage
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
NOT_RECORDED = "not recorded"


@dataclass(frozen=True)
class Run:
    """A finished study run as its ``metrics.json`` records it."""

    folder: Path  # as the user named it, so figure paths read ``runs/quickstart/...``
    record: dict[str, Any]  # the run record (``run_record``); partial for a run made before it
    results: dict[
        str, StageResult
    ]  # stage -> metrics, tables (and figures, notes from stage.json), run order


def commit() -> str | None:
    """``git describe --always --dirty`` of the checkout this code runs from (None outside a checkout)."""
    from airsim.infra.paths import REPO_ROOT, is_checkout

    if not is_checkout():
        return None
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def run_record(study: str, description: str, stages: list[str]) -> dict[str, Any]:
    """What a study records of its run in ``metrics.json``: study, date, code version, commit, machine, stages."""
    from airsim.infra.provenance import code_version, packages
    from tools.costs import machine

    return {
        "study": study,
        "description": description,
        "written": datetime.now(UTC).isoformat(timespec="seconds"),
        "workbench": code_version(),
        "commit": commit(),
        "machine": machine(),
        "packages": packages(),
        "stages": stages,
    }


def machine_text(m: dict[str, Any]) -> str:
    """``'AMD EPYC 7B13, 2 CPUs, 25.3 GB memory, Python 3.12.3'`` (what was not recorded says so)."""
    mem = m.get("memory_gb")
    return (
        f"{m.get('cpu') or 'CPU ' + NOT_RECORDED}, {m.get('cpus', '?')} CPUs, "
        f"{f'{mem:g} GB memory' if isinstance(mem, int | float) else 'memory ' + NOT_RECORDED}, "
        f"Python {m.get('python', '?')}"
    )


def _from_report(folder: Path) -> dict[str, Any]:
    """The run record of a run made before ``metrics.json`` held one, read from its ``report.md`` header."""
    try:
        text = (folder / "report.md").read_text()
    except (OSError, UnicodeDecodeError):
        return {}
    rec: dict[str, Any] = {"stages": re.findall(r"^## (\S+)$", text, flags=re.M)}
    if m := re.search(r"^# Study `([^`]+)`", text, flags=re.M):
        rec["study"] = m[1]
    if m := re.search(r"^- written (\S+) by runway-workbench (\S+)$", text, flags=re.M):
        rec["written"], rec["workbench"] = m[1], m[2]
        rec["commit"] = m[2].split("+", 1)[1] if "+" in m[2] else None
    if m := re.search(r"^- machine: (.+), (\d+) CPUs, Python (\S+)$", text, flags=re.M):  # before the record
        rec["machine"] = {"cpu": m[1], "cpus": int(m[2]), "python": m[3]}
    return rec


def _stage_record(folder: Path, stage: str) -> StageResult:
    """The figures and notes a stage recorded in its ``stage.json`` (empty when it is gone or unreadable)."""
    try:
        return StageResult.from_json(json.loads((folder / stage / "stage.json").read_text())["result"])
    except (OSError, ValueError, KeyError, TypeError):
        return StageResult()


def load_run(folder: str | Path) -> Run:
    """Read a finished study run folder's ``metrics.json`` (and its stages' figures and notes)."""
    from airsim.infra.provenance import read_json

    folder = Path(folder)
    path = folder / "metrics.json"
    if not path.is_file():
        raise MissingInput(
            f"`run` must be a finished study run folder (holding metrics.json); {path} does not exist: "
            "run `workbench study` first."
        )
    raw = read_json(path, "metrics file")
    record = raw.pop(RUN_KEY, None)
    if not isinstance(record, dict):
        record = _from_report(folder)
    stages = [s for s in record.get("stages", []) if s in raw]
    stages += sorted(s for s in raw if s not in stages)
    results = {}
    for s in stages:
        entry = raw[s]
        if not isinstance(entry, dict) or not isinstance(entry.get("metrics", {}), dict):
            raise InputError(f"{path} `{s}` must be a stage's {{metrics, tables}}; got {entry!r:.60}.")
        tables = entry.get("tables") or {}
        extra = _stage_record(folder, s)
        known = [t for t, _, _ in extra.tables]  # stage.json keeps the stage's order of its tables
        order = [t for t in known if t in tables] + [t for t in tables if t not in known]
        results[s] = StageResult(
            metrics=dict(entry.get("metrics") or {}),
            tables=[(t, tables[t]["columns"], tables[t]["rows"]) for t in order],
            figures=extra.figures,
            notes=extra.notes,
        )
    return Run(folder, record, results)


def _run_lines(run: Run) -> list[str]:
    from airsim.infra.provenance import packages_text

    rec = run.record
    version = rec.get("workbench")
    return [
        f"- study: `{rec.get('study', run.folder.name)}`"
        + (f": {rec['description']}" if rec.get("description") else ""),
        f"- date: {rec.get('written', NOT_RECORDED)}",
        f"- commit: {rec.get('commit') or NOT_RECORDED}"
        + (f" (runway-workbench {version})" if version else ""),
        f"- machine: {machine_text(rec.get('machine') or {})}",
        f"- packages: {packages_text(rec.get('packages') or {})}",
    ]


def _headline_table(rows: list[tuple[str, str, str, str]], link: str) -> list[str]:
    lines = ["| stage | finding | ours | paper |", "|---|---|---|---|"]
    return lines + [f"| [{s}]({link}#{s}) | {f} | {o} | {p} |" for s, f, o, p in rows]


def results_markdown(run: Run, command: str = "") -> str:
    """The results page: the run's date, commit and machine, the headlines beside the paper's, costs, and a section per stage."""
    from tools.report import costs_markdown

    name = run.record.get("study", run.folder.name)
    lines = [f"# Results of the `{name}` study", ""]
    made = f"Written by `{command}` from " if command else "Written from "
    lines += [made + f"`{run.folder / 'metrics.json'}`; regenerate it rather than editing it.", ""]
    lines += [*_run_lines(run), ""]
    rows = headline_rows(run.results)
    if rows:
        lines += ["## Headlines", "", "Each stage's headline beside the paper's figure.", ""]
        lines += [*_headline_table(rows, ""), ""]
    lines += costs_markdown(run.results)
    for stage, res in run.results.items():
        lines += [f"## {stage}", ""]
        lines += result_markdown(StageResult(notes=res.notes, tables=res.tables))
        if res.figures:
            lines += ["Figures, in the run folder:", ""]
            lines += [f"- {title}: `{run.folder / rel}`" for title, rel in res.figures] + [""]
        if res.metrics:
            lines += [f"<details><summary>every metric of {stage} ({len(res.metrics)})</summary>", ""]
            lines += [*result_markdown(StageResult(metrics=res.metrics)), "</details>", ""]
    return "\n".join(lines)


def readme_table(run: Run, link: str = "docs/results.md") -> list[str]:
    """The README's short table: each headline beside the paper's, and one line of where and when it was measured."""
    rec = run.record
    date = str(rec.get("written", NOT_RECORDED))[:10]
    return [
        *_headline_table(headline_rows(run.results), link),
        "",
        f"Measured by the `{rec.get('study', run.folder.name)}` study on {date} (commit "
        f"{rec.get('commit') or NOT_RECORDED}; {machine_text(rec.get('machine') or {})}); "
        f"every number is in [{link}]({link}).",
    ]


def write_results(run: Run, out: str | Path, *, overwrite: bool = False, command: str = "") -> Path:
    """Write the results page to ``out`` (a ``.md`` file; an existing one only with ``overwrite``)."""
    from airsim.infra.outputs import claim_file

    path = claim_file(out, overwrite=overwrite, option="--out", suffixes=(".md",))
    path.write_text(results_markdown(run, command) + "\n")
    return path


def _marked(path: Path, option: str) -> tuple[str, int, int]:
    """The text of ``path`` and the ends of its begin marker and the start of its end marker."""
    if not path.is_file():
        raise MissingInput(
            f"`{option}` must be an existing file with the results markers; got {str(path)!r}."
        )
    try:
        text = path.read_bytes().decode()
    except UnicodeDecodeError:
        raise InputError(f"`{option}` {path} must be UTF-8 text.") from None
    nb, ne = text.count(BEGIN), text.count(END)
    if nb != 1 or ne != 1 or text.index(BEGIN) > text.index(END):
        raise InputError(
            f"`{option}` {path} must hold `{BEGIN}` and then `{END}`, once each; got {nb} and {ne}"
            f"{' in the wrong order' if nb == ne == 1 else ''} (nothing was written)."
        )
    return text, text.index(BEGIN) + len(BEGIN), text.index(END)


def check_markers(path: str | Path, option: str = "--into") -> Path:
    """Check that ``path`` holds the results markers, once each and in order (before any work). Writes nothing."""
    _marked(Path(path), option)
    return Path(path)


def replace_between_markers(path: str | Path, lines: list[str], option: str = "--into") -> Path:
    """Put ``lines`` between the results markers of ``path``, in place; every other byte stays as it was."""
    p = Path(path)
    text, start, end = _marked(p, option)
    nl = "\r\n" if "\r\n" in text else "\n"
    new = text[:start] + nl + nl.join(lines) + nl + text[end:]
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    tmp.write_bytes(new.encode())
    shutil.copymode(p, tmp)
    os.replace(tmp, p)
    return p
