"""Commands over runs: study (batch studies), results (the results page of a run) and view (rerun recordings)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from tools.cli.app import UserError, app, console
from tools.study_files import names as study_names
from tools.study_files import study_file


@app.command()
def study(
    file: str = typer.Argument(
        ..., help=f"a shipped study ({', '.join(study_names())}) or a study file (TOML) of your own"
    ),
    only: str = typer.Option(
        None, "--only", help="run only these stages (comma list); the others must be done"
    ),
    force: str = typer.Option(
        None, "--force", help="rerun these stages (comma list) and what depends on them"
    ),
    runs: Path = typer.Option(Path("runs"), "--runs", help="where run folders go"),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="check the study and list its stages in run order; run nothing"
    ),
    config: list[Path] = typer.Option(
        None, "--config", help="a TOML file of stage tables laid over the study file's (repeatable)"
    ),
    set_: list[str] = typer.Option(
        None,
        "--set",
        help="one setting, STAGE.KEY=VALUE, e.g. tube.iterations=500 (repeatable; after --config)",
    ),
) -> None:
    """Run a study's stages in order into runs/<study>/, skipping unchanged stages.

    --config and --set change the study's settings as its file would (the same configs check them).
    """
    from tools.study import run_study
    from tools.study_overrides import overrides

    path = study_file(file)
    changes = overrides(config or (), set_ or ())
    if dry_run:
        _list_stages(path, changes)
        return
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    res = run_study(path, runs=runs, only=split(only), force=split(force), changes=changes)
    console.print(
        f"ran: {', '.join(res.ran) or 'nothing'}; skipped (unchanged): {', '.join(res.skipped) or 'nothing'}"
    )
    console.print(f"report: {res.report}")
    console.print(f"metrics: {res.metrics}")


def _list_stages(path: Path, changes: dict[str, Any]) -> None:
    """Print a study's stages in run order (a swept stage with its variants), after validating the file."""
    from tools.stages import stages
    from tools.study import load_study

    st = load_study(path, changes)
    registry = stages()
    console.print(f"study {st.name} ({path}): {len(st.configs)} stages")
    if st.parent:
        console.print(
            f"extends {st.parent}: the stages its finished run did with the same config are taken from it"
        )
    for i, name in enumerate(st.configs, 1):
        sweep = st.sweeps.get(name)
        variants = f" (sweep: {', '.join(label for label, _ in sweep)})" if sweep else ""
        console.print(f"{i:2d}. {name}: {registry[name].doc}{variants}")


@app.command()
def results(
    run: Path = typer.Argument(..., help="a finished study run folder, e.g. runs/quickstart"),
    out: Path = typer.Option(None, "--out", help="write the results page here, e.g. docs/results.md"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out file"),
    readme_table: bool = typer.Option(
        False, "--readme-table", help="print the README's short headline table instead of the page"
    ),
    into: Path = typer.Option(
        None, "--into", help="put the headline table between the results markers of this file, e.g. README.md"
    ),
    link: str = typer.Option(
        "docs/results.md",
        "--link",
        help="the results page as the table's links name it (from the --into file)",
    ),
    diff: Path = typer.Option(
        None, "--diff", help="another run of the study: print which figures differ (wall times set apart)"
    ),
) -> None:
    """Write a finished study run's results page (date, commit, machine, headlines, costs, every stage) from its metrics.json.

    With --into, the README's short headline table replaces what lies between
    `<!-- results:begin -->` and `<!-- results:end -->` in that file; nothing else in it changes.
    Without --out or --into, the page (or with --readme-table, the table) is printed.
    With --diff OTHER, only the comparison of the two runs' metrics.json is printed (exit 0 either way).
    """
    if diff is not None:
        _print_diff(run, diff)
        return
    from airsim.infra.outputs import claim_file
    from tools.results import (
        check_markers,
        load_run,
        replace_between_markers,
        results_markdown,
        write_results,
    )
    from tools.results import readme_table as headline_table

    loaded = load_run(run)  # every input checked before anything is written
    if out is not None:
        claim_file(out, overwrite=overwrite, option="--out", suffixes=(".md",))
    if into is not None:
        check_markers(into)
    if out is not None:
        again = f"workbench results {run} --out {out} --overwrite"  # the page says how to regenerate it
        console.print(f"results: {write_results(loaded, out, overwrite=overwrite, command=again)}")
    if into is not None:
        console.print(f"headline table: {replace_between_markers(into, headline_table(loaded, link))}")
    if out is None and into is None:
        print("\n".join(headline_table(loaded, link)) if readme_table else results_markdown(loaded))


def _print_diff(run: Path, other: Path) -> None:
    """Print how many of the two runs' values agree, the figures that differ, and how many timings moved."""
    from tools.metrics_diff import diff_runs

    d = diff_runs(run, other)
    console.print(
        f"{run} -> {other}: {d.same} values the same, {len(d.figures)} figures differ, "
        f"{len(d.timing)} wall times, memory, rates or provenance moved"
    )
    for key, a, b in d.figures:
        console.print(f"  {key}: {a!r} -> {b!r}", markup=False, highlight=False)


@app.command()
def view(
    target: Path = typer.Argument(..., help="a trajectories folder, a run folder or an .rrd"),
    out: Path = typer.Option(None, "--out", help="where to write the .rrd"),
    spawn: bool = typer.Option(False, "--spawn", help="open the rerun viewer (needs a display)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out file"),
) -> None:
    """Write a rerun recording (and open the viewer where a display exists).

    TARGET is a run folder of `workbench study` (one recording of the whole study: tubes and
    paths in state space, every trajectory set with its frames, flags and speeds), a trajectories
    folder, a tube folder (slices and the tube surface), or an .rrd.
    """
    from airsim.infra.outputs import CARD, claim_file
    from tools.rerun_log import view as rr_view

    target = Path(target)
    if out is not None and Path(out).resolve() != target.resolve():  # the .rrd itself is only shown
        out = claim_file(out, overwrite=overwrite, option="--out", suffixes=(".rrd",))
    if target.is_dir() and (target / CARD).exists():  # a tube
        from tools.rerun_log.tube_folder import tube_recording

        console.print(f"recording: {tube_recording(target, out=out)}")
        return
    if target.is_dir() and not (target / "manifest.json").exists():  # a run folder
        from tools.rerun_log.study import study_recording

        if not any(target.glob("*/stage.json")):
            raise UserError(
                f"{target} is not a study run (no */stage.json), a trajectories folder or a tube folder."
            )
        path = study_recording(target, out)
        rr_view(path, spawn=spawn)
        console.print(f"recording: {path}")
        return
    path = rr_view(target, out=out, spawn=spawn)
    console.print(f"recording: {path}")
