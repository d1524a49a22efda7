"""Batch studies: a TOML file names stages and their configs; `run_study` runs them in order into
``runs/<study>/``, skipping every stage whose config and inputs are unchanged, and writes
``report.md`` (tables and figures of every stage) and ``metrics.json`` (every number in it).

A stage's key is the hash of its config and of its upstream stages' keys, so changing a
stage reruns it and everything downstream. Stages are resumable themselves (a render
resumes unit by unit), so an interrupted study continues where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError
from rich.markup import escape

from airsim.infra.provenance import write_json_atomic
from tools.report import StageResult, costs_markdown, duration_text, result_markdown
from tools.stages import stages
from tools.stages.base import StudyError
from tools.study_steps import Turn, reuse_for_only, reuse_if_unchanged, run_and_record

__all__ = ["Study", "StudyError", "StudyRun", "load_study", "run_study"]
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    configs: dict[str, BaseModel]  # in run order; a swept stage's first variant
    path: Path
    sweeps: dict[str, list[tuple[str, BaseModel]]] = field(default_factory=dict)  # stage -> (label, config)
    expected: dict[str, float] = field(default_factory=dict)  # stage -> the study file's `expected_s`
    parent: str | None = None  # the name of the study it extends (its finished stages are taken, not rerun)


def load_study(path: str | Path, changes: dict[str, Any] | None = None) -> Study:
    """Parse and validate a study file, with ``changes`` (``tools.study_overrides``: ``--config``, ``--set``) laid over it."""
    path = Path(path)
    raw, parent = _read(path, changes or {})
    registry = stages()
    name = raw.pop("name", path.stem)
    description = raw.pop("description", "")
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        raise StudyError(f"`name` must be letters, digits, '-' or '_'; got {name!r}.")
    if not isinstance(description, str):
        raise StudyError(f"{path.name} `description` must be a string; got {description!r}.")
    unknown = [k for k in raw if k not in registry]
    if unknown:
        raise StudyError(f"unknown stage {unknown[0]!r} in {path.name}; valid stages: {', '.join(registry)}.")
    configs: dict[str, BaseModel] = {}
    sweeps: dict[str, list[tuple[str, BaseModel]]] = {}
    expected: dict[str, float] = {}
    for sname, st in registry.items():
        if sname not in raw:
            continue
        if not isinstance(raw[sname], dict):
            raise StudyError(
                f"{path.name} `{sname}` must be a table ([{sname}] with its settings below); got {raw[sname]!r}."
            )
        table = dict(raw[sname])
        sweep = table.pop("sweep", None)
        guess = table.pop("expected_s", None)  # a stated estimate of the stage's seconds (progress only)
        if guess is not None:
            if isinstance(guess, bool) or not isinstance(guess, int | float) or guess <= 0:
                raise StudyError(f"{path.name} [{sname}] `expected_s` must be seconds > 0; got {guess!r}.")
            expected[sname] = float(guess)
        variants: list[tuple[str, dict[str, Any]]] = [("", table)]
        if sweep is not None:
            if (
                not isinstance(sweep, dict)
                or len(sweep) != 1
                or not isinstance(next(iter(sweep.values())), list)
            ):
                raise StudyError(
                    f"{path.name} [{sname}.sweep] must name one parameter with a list of values; got {sweep!r}."
                )
            ((param, values),) = sweep.items()
            if not values:
                raise StudyError(
                    f"{path.name} [{sname}.sweep] `{param}` must list at least one value; got []."
                )
            variants = [(f"{param}={v}", {**table, param: v}) for v in values]
        validated = []
        for label, body in variants:
            _warn_coerced(st.config, body, f"{path.name} [{sname}]")
            try:
                validated.append((label, st.config.model_validate(body)))
            except ValidationError as err:
                from airsim.infra.errors import one_line

                where = f"[{sname}]" + (f" ({label})" if label else "")
                raise StudyError(f"{path.name} {where} {one_line(err)}") from None
        configs[sname] = validated[0][1]
        if sweep is not None:
            sweeps[sname] = validated
    for sname in configs:
        missing = [n for n in registry[sname].needs if n not in configs]
        if missing:
            raise StudyError(f"stage `{sname}` needs the `{missing[0]}` stage in {path.name}.")
    if not configs:
        raise StudyError(f"{path.name} names no stage; valid stages: {', '.join(registry)}.")
    return Study(name, description, configs, path, sweeps, expected, parent)


def _read(path: Path, changes: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """The study file's tables over those of the study it extends (and its name), ``changes`` laid over them."""
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(f"study file {path} does not exist.") from None
    except IsADirectoryError:
        raise StudyError(f"the study file must be a TOML file; got the folder {path}.") from None
    except UnicodeDecodeError:
        raise StudyError(f"the study file must be TOML text; {path} is not text (UTF-8).") from None
    except OSError as err:
        raise StudyError(f"study file {path} cannot be read: {err.strerror or err}.") from None
    except tomllib.TOMLDecodeError as err:
        raise StudyError(f"study file {path}: {err}.") from None
    from tools.study_extends import extended

    raw, parent = extended(raw, path)
    return _changed(raw, changes, path), parent


def _changed(raw: dict[str, Any], changes: dict[str, Any], path: Path) -> dict[str, Any]:
    """The study's tables with ``changes`` laid over them; a change to a stage the study does not run is refused."""
    from tools.study_overrides import apply

    for k, v in changes.items():
        if isinstance(v, dict) and k not in raw:
            ran = ", ".join(n for n in raw if isinstance(raw[n], dict))
            raise StudyError(
                f"a change names the stage `{k}`, which {path.name} does not run; its stages: {ran}."
            )
    return apply(raw, changes)


def _warn_coerced(config: type[BaseModel], body: dict[str, Any], where: str) -> None:
    """Warn where a study value of the wrong type would be converted silently (e.g. ``n = "40"``)."""
    try:
        config.model_validate_json(json.dumps(body), strict=True)
    except ValidationError as err:
        try:
            config.model_validate(body)
        except ValidationError:
            return  # a real mistake: the lax validation reports it
        e = err.errors()[0]
        field = ".".join(str(p) for p in e["loc"])
        log.warning(
            "%s `%s` = %r is of the wrong type (%s); it is converted", where, field, e.get("input"), e["msg"]
        )
    except (TypeError, ValueError):
        return  # not JSON-able: the lax validation decides


def study_keys(study: Study) -> dict[str, str]:
    """Each stage's key, in run order: the hash of its config (every swept value) and its upstream stages' keys."""
    registry = stages()
    keys: dict[str, str] = {}
    for sname, cfg in study.configs.items():
        variants = study.sweeps.get(sname, [("", cfg)])
        keys[sname] = _key(sname, variants, [keys[n] for n in registry[sname].needs])
    return keys


def _key(sname: str, configs: list[tuple[str, BaseModel]], upstream_keys: list[str]) -> str:
    dumped = [[label, c.model_dump(mode="json")] for label, c in configs]
    blob = json.dumps({"stage": sname, "config": dumped, "upstream": upstream_keys}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


@dataclass
class StudyRun:
    """The outcome of `run_study`: where it wrote, what ran and what was skipped."""

    run_dir: Path
    report: Path
    metrics: Path
    ran: list[str]
    skipped: list[str]


def run_study(
    path: str | Path,
    *,
    runs: str | Path = "runs",
    only: list[str] | None = None,
    force: list[str] | None = None,
    changes: dict[str, Any] | None = None,
) -> StudyRun:
    """Run a study file's stages (``changes`` laid over them) in order into ``runs/<name>/``; returns where the report is."""
    from rich.console import Console

    console = Console()
    study = load_study(path, changes)
    registry = stages()
    for flag, names in (("--only", only or []), ("--force", force or [])):
        for n in names:
            if n not in study.configs:
                raise StudyError(
                    f"`{flag}` must name a stage of {study.path.name} ({', '.join(study.configs)}); got {n!r}."
                )
    run_dir = _claim_run_dir(Path(runs), study)
    keys, forced = study_keys(study), _forced(study, force or [])
    taken = (
        _take_from_parent(study, run_dir, Path(runs) / study.parent, keys, forced, console)
        if study.parent
        else set()
    )
    if only:  # before any work: every stage --only leaves out must be done (the report reads them all)
        for sname in study.configs:
            turn = Turn(registry[sname], run_dir, "", {})
            if sname not in only and (turn.unreadable or not turn.done):
                raise StudyError(
                    f"`--only {','.join(only)}` needs stage `{sname}` done and whole "
                    f"({turn.unreadable or 'it is not done'}); run the study without --only."
                )
    results: dict[str, StageResult] = {}
    outputs: dict[str, str] = {}  # stage -> digest of its artifacts' records (what its dependents read)
    ran: list[str] = []
    skipped: list[str] = []
    started = time.perf_counter()
    for place, (sname, cfg) in enumerate(study.configs.items(), start=1):
        step = f"[{place}/{len(study.configs)}] {sname}"
        st = registry[sname]
        key = keys[sname]
        turn = Turn(st, run_dir, key, outputs)
        if only and sname not in only:
            results[sname], outputs[sname] = reuse_for_only(turn, only)
            continue
        why = turn.unreadable
        if why is None and turn.done_as(key) and sname not in forced:
            why = reuse_if_unchanged(turn, ran)
            if why is None:
                if sname not in taken:  # a taken one said so when it was linked in
                    console.print(f"[dim]{escape(step)}: unchanged, skipped[/dim]")
                results[sname], outputs[sname] = turn.reused()
                skipped.append(sname)
                continue
        if why:
            console.print(f"[yellow]{sname}[/yellow]: {why}; running it again")
        expected = _expected(turn.prev, study.expected.get(sname), st.expected_s)
        console.print(f"[bold]{escape(step)}[/bold]: {st.doc} ({expected})")
        t0 = time.perf_counter()
        sweep = study.sweeps.get(sname)
        results[sname], outputs[sname] = run_and_record(turn, cfg, sweep, dict(results), console)
        ran.append(sname)
        console.print(
            f"{escape(step)} done in {duration_text(time.perf_counter() - t0)} "
            f"(the study so far: {duration_text(time.perf_counter() - started)})"
        )
    report, metrics = _write_report(study, run_dir, results)
    return StudyRun(run_dir, report, metrics, ran, skipped)


def _forced(study: Study, force: list[str]) -> set[str]:
    """The stages ``--force`` names and every stage after them that reads one (a forced stage's dependents rerun too)."""
    registry, forced = stages(), set(force)
    for sname in study.configs:
        if any(n in forced for n in registry[sname].needs):
            forced.add(sname)
    return forced


def _take_from_parent(
    study: Study, run_dir: Path, parent_dir: Path, keys: dict[str, str], forced: set[str], console: Any
) -> set[str]:
    """Link in every stage the parent's finished run did with the same config and inputs (none forced); their names."""
    from tools.study_links import take_from_parent

    registry, taken = stages(), set()
    for sname in study.configs:
        if (
            sname not in forced
            and take_from_parent(registry[sname], run_dir, parent_dir, keys[sname]) is not None
        ):
            taken.add(sname)
            console.print(
                f"[dim]{escape(sname)}: taken from {escape(str(parent_dir / sname))} (the same config and inputs)[/dim]"
            )
    return taken


def _expected(prev: dict[str, Any] | None, stated: float | None, quickstart_s: float | None = None) -> str:
    """How long a stage should take: its last run's seconds, else the study file's estimate, else the stage's own.

    The stage's own (``Stage.expected_s``) is its time at the quickstart's size on 2 cores."""
    seconds = ((prev or {}).get("result") or {}).get("metrics", {}).get("seconds")
    if isinstance(seconds, int | float) and not isinstance(seconds, bool):
        return f"expected ~{duration_text(float(seconds))}, the last run's"
    if stated is not None:
        return f"expected ~{duration_text(stated)}, the study file's estimate"
    if quickstart_s is not None:
        return f"~{duration_text(quickstart_s)} at the quickstart's size on 2 cores"
    return "no estimate: neither an earlier run nor the study file times it"


def _claim_run_dir(runs: Path, study: Study) -> Path:
    """``runs/<study>``, created; a file where it or a stage's folder goes is refused before anything runs."""
    run_dir = runs / study.name
    for p in (run_dir, *run_dir.parents):
        if p.exists() and not p.is_dir():
            what = "`--runs`" if p == runs else f"{p}"
            raise StudyError(f"{what} must be a folder (where run folders go); {p} is a file.")
    for sname in study.configs:
        if (run_dir / sname).exists() and not (run_dir / sname).is_dir():
            raise StudyError(
                f"{run_dir / sname} must be the `{sname}` stage's folder; it is a file (move it away)."
            )
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise StudyError(f"`--runs` {runs} must be a writable folder: {err.strerror or err}.") from None
    return run_dir.resolve()  # as the writers return their files (claim_file), so relative_to holds


def _write_report(study: Study, run_dir: Path, results: dict[str, StageResult]) -> tuple[Path, Path]:
    from airsim.infra.provenance import packages_text
    from tools.results import RUN_KEY, machine_text, run_record
    from tools.summary import summary_markdown

    rec = run_record(study.name, study.description, list(results))  # metrics.json's record of the run
    lines = [f"# Study `{study.name}`", ""]
    if study.description:
        lines += [study.description, ""]
    lines += [
        f"- written {rec['written']} by runway-workbench {rec['workbench']}",
        f"- commit: {rec['commit'] or 'not a checkout'}; machine: {machine_text(rec['machine'])}",
        f"- packages: {packages_text(rec['packages'])}",
        f"- study file: `{study.path}`",
        f"- recording of the whole study: `workbench view {run_dir}` writes `{run_dir / 'study.rrd'}`",
        "",
    ]
    lines += summary_markdown(results)
    lines += costs_markdown(results)
    all_metrics: dict[str, Any] = {RUN_KEY: rec}
    for sname, res in results.items():
        cfg = study.configs[sname]
        lines += [
            f"## {sname}",
            "",
            "<details><summary>config</summary>",
            "",
            "```json",
            json.dumps(cfg.model_dump(mode="json"), indent=2),
            "```",
            "</details>",
            "",
        ]
        lines += result_markdown(res)
        all_metrics[sname] = {
            "metrics": res.metrics,
            "tables": {t: {"columns": c, "rows": r} for t, c, r in res.tables},
        }
    report = run_dir / "report.md"
    report.write_text("\n".join(lines))
    metrics = run_dir / "metrics.json"
    write_json_atomic(metrics, all_metrics)
    return report, metrics
