"""Commands over runs: study (batch studies) and view (rerun recordings)."""

from __future__ import annotations

from pathlib import Path

import typer

from tools.cli.app import UserError, app, console


@app.command()
def study(
    file: Path = typer.Argument(..., help="study file (TOML), e.g. studies/quickstart.toml"),
    only: str = typer.Option(
        None, "--only", help="run only these stages (comma list); the others must be done"
    ),
    force: str = typer.Option(
        None, "--force", help="rerun these stages (comma list) and what depends on them"
    ),
    runs: Path = typer.Option(Path("runs"), "--runs", help="where run folders go"),
) -> None:
    """Run a study file's stages in order into runs/<study>/, skipping unchanged stages."""
    from tools.study import run_study

    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    res = run_study(file, runs=runs, only=split(only), force=split(force))
    console.print(
        f"ran: {', '.join(res.ran) or 'nothing'}; skipped (unchanged): {', '.join(res.skipped) or 'nothing'}"
    )
    console.print(f"report: {res.report}")
    console.print(f"metrics: {res.metrics}")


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
    from airsim.outputs import claim_file
    from tools.rerun_log import view as rr_view

    target = Path(target)
    if out is not None and Path(out).resolve() != target.resolve():  # the .rrd itself is only shown
        out = claim_file(out, overwrite=overwrite, option="--out", suffixes=(".rrd",))
    if target.is_dir() and (target / "card.json").exists():  # a tube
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
