"""Commands of the simulator and its datasets: scenes, render, dataset info/check."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from airsim.infra import defaults
from tools.cli.app import MARKUP, UserError, app, console

if TYPE_CHECKING:
    from airsim.camera.config import CameraConfig
    from airsim.datasets import DatasetConfig, RenderSummary

log = logging.getLogger("workbench")


@app.command()
def scenes() -> None:
    """List the registered runways and conditions."""
    import airsim
    from airsim.world.conditions import PRESETS

    t = Table(title="runways (assets/runways/*.toml)")
    for col in ("name", "B [m]", "X [m]", "length [m]", "pavement", "description"):
        t.add_column(col)
    for name in airsim.runways():
        r = airsim.runway(name)
        t.add_row(
            name,
            f"{r.half_width_m:g}",
            f"{r.domain_half_width_m:g}",
            f"{r.length_m:g}",
            r.pavement.kind,
            r.description,
        )
    console.print(t)
    c = Table(title="conditions (<time>-<cloud>, or hour=H,cloud=C; add ,taxi=on|off|auto or ,landing=...)")
    for col in ("name", "sun hour", "cloud cover"):
        c.add_column(col)
    for name, p in PRESETS.items():
        c.add_row(name, f"{p.sun_hour:g}", f"{p.cloud_cover:g}")
    console.print(c)


@app.command()
def render(
    runway: list[str] = typer.Option(None, "--runway", help="runway name or spec file (repeat for several)"),
    conditions: str = typer.Option(
        "all",
        "--conditions",
        help="'all' or a comma list, e.g. morning-clear,night-overcast,hour=17.2,cloud=0.4",
    ),
    states: str = typer.Option(
        "uniform", "--states", help="uniform | grid | a .npy/.csv file of px,py,theta rows"
    ),
    n: int = typer.Option(1000, "--n", help="states per runway (uniform)"),
    grid: str = typer.Option("11,7,9", "--grid", help="grid counts along px,py,theta (--states grid)"),
    resolution: str = typer.Option(defaults.RESOLUTION_TEXT, "--resolution", help="image size WxH"),
    seed: int = typer.Option(0, "--seed", help="seed of the state sampling"),
    out: Path = typer.Option(None, "--out", help="dataset folder (zarr); resumed if it holds this dataset"),
    workers: int = typer.Option(defaults.WORKERS, "--workers", help="worker processes (0 = this process)"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address", help="Ray cluster address (--executor ray)"),
    unit_size: int = typer.Option(64, "--unit-size", help="images per work unit (= per zarr chunk)"),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace a different dataset in --out (with --preview: an existing sheet)"
    ),
    preview: str = typer.Option(None, "--preview", help="instead: one labelled PNG sheet of this runway"),
    exposure: str = typer.Option(
        "auto", "--exposure", help="auto (metered, tone curve) | fixed (gain 1, linear)"
    ),
    noise: float = typer.Option(1.0, "--noise", help="sensor noise in units of the default level (0 = none)"),
    taxi_light: str = typer.Option(
        "auto", "--taxi-light", help="auto (fades in as the sun sinks from 8 to -2 deg) | on | off"
    ),
    landing_light: str = typer.Option("off", "--landing-light", help="auto | on | off"),
) -> None:
    """Render an image dataset (resumable), or with `--preview RUNWAY` a sheet of the six conditions."""
    from airsim.camera.aircraft_lights import AircraftLights
    from airsim.camera.config import CameraConfig, parse_resolution
    from airsim.camera.imaging import Imaging

    size = parse_resolution(resolution)
    imaging = Imaging(exposure=exposure, noise=noise)  # type: ignore[arg-type]
    lights = AircraftLights(taxi=taxi_light, landing=landing_light)  # type: ignore[arg-type]
    if preview is not None:
        _render_preview(
            preview, out, CameraConfig(resolution=size, imaging=imaging, lights=lights), overwrite
        )
        return
    config = _dataset_config(runway, conditions, states, n, grid, size, seed, out, workers, unit_size)
    config = config.model_copy(update={"imaging": imaging, "lights": lights})
    from airsim.datasets import render_dataset

    summary = render_dataset(
        config, out, workers=workers, executor=executor, address=address, overwrite=overwrite
    )
    _print_summary(out, summary)


def _render_preview(preview: str, out: Path | None, camera: CameraConfig, overwrite: bool = False) -> None:
    """Write the labelled PNG sheet of runway ``preview`` into the folder ``out`` (default runs/preview)."""
    from airsim.world.runways import runway as get_runway
    from tools.preview import preview_sheet

    spec = get_runway(preview)
    folder = Path(out or "runs/preview")
    if folder.exists() and not folder.is_dir():
        raise UserError(f"`--out` of --preview must be a folder for {spec.name}.png; {folder} is a file.")
    sheet = folder / f"{spec.name}.png"
    path = preview_sheet(
        preview, sheet, camera.resolution, camera=camera, overwrite=overwrite, option="--out"
    )
    console.print(f"preview sheet: {path}")


def _dataset_config(
    runway: list[str] | None,
    conditions: str,
    states: str,
    n: int,
    grid: str,
    size: tuple[int, int],
    seed: int,
    out: Path | None,
    workers: int,
    unit_size: int,
) -> DatasetConfig:
    """Parse and validate the options of `render` into a dataset config, failing with one line on a bad one."""
    if not runway:
        raise UserError("render needs --runway R (repeat for several) or --preview RUNWAY.")
    if len(set(runway)) != len(runway):
        dup = next(r for r in runway if runway.count(r) > 1)
        log.warning("--runway %s is given twice; it is rendered once", dup)
        runway = list(dict.fromkeys(runway))
    if out is None:
        raise UserError("render needs --out DIR for the dataset.")
    from airsim.datasets import DatasetConfig, StatesSpec
    from airsim.world.conditions import parse_list

    if states in ("uniform", "grid"):
        spec_states = StatesSpec(mode=states, n=n, grid=parse_counts(grid))  # type: ignore[arg-type]
    else:
        from airsim.datasets.config import load_states_file

        load_states_file(states)  # validate now: one line for a bad file
        spec_states = StatesSpec(mode="file", file=str(Path(states).resolve()))
    if n < 1:
        raise UserError(f"`--n` must be >= 1; got {n}.")
    if workers < 0:
        raise UserError(f"`--workers` must be >= 0; got {workers}.")
    return DatasetConfig(
        runways=tuple(runway),
        conditions=tuple(parse_list(conditions)),
        states=spec_states,
        resolution=size,
        seed=seed,
        unit_size=unit_size,
    )


def _print_summary(out: Path, summary: RenderSummary) -> None:
    """Say what the render did: nothing (the dataset was complete), or how much, how fast and how big."""
    if summary.restored:
        console.print(
            f"{out}: was damaged; wrote {', '.join(summary.restored)} again from the config "
            "(every unit it touched was verified against its marker)."
        )
    if summary.rendered == 0 and summary.restored:
        console.print(f"{out}: repaired, complete, {summary.rows} images.")
        return
    if summary.rendered == 0:
        console.print(
            f"{out}: complete, {summary.rows} images; nothing to do "
            "(`workbench dataset check` verifies every chunk, `--repair` marks damaged ones for a rerun)."
        )
        return
    console.print(
        f"{out}: rendered {summary.rendered} of {summary.rows} images in {summary.seconds:.1f} s "
        f"({summary.rate:.0f} img/s), {summary.size_bytes / 1e6:.1f} MB on disk"
        + (f"; resumed after {summary.units_done_before} finished units" if summary.units_done_before else "")
    )


def parse_counts(text: str) -> tuple[int, int, int]:
    try:
        a, b, c = (int(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"`--grid` must be three counts NX,NY,NTHETA; got {text!r}.") from None
    return a, b, c


dataset_app = typer.Typer(no_args_is_help=True, rich_markup_mode=MARKUP, help="Inspect rendered datasets.")
app.add_typer(dataset_app, name="dataset")


@dataset_app.command("info")
def dataset_info(path: Path) -> None:
    """What a dataset holds and how it was made."""
    from airsim.datasets.writer import info

    t = Table(title=str(path), show_header=False)
    for k, v in info(path).items():
        t.add_row(k, ", ".join(v) if isinstance(v, list) else str(v))
    console.print(t)


@dataset_app.command("check")
def dataset_check(
    path: Path,
    repair: bool = typer.Option(
        False, "--repair", help="un-mark the damaged units, so the same render command renders them again"
    ),
) -> None:
    """Every unit present, counts right, hashes matching; exit 1 with a report if not."""
    from airsim.datasets.integrity import check
    from airsim.datasets.integrity import repair as repair_store

    problems = check(path)
    if problems:
        for p in problems:
            console.print(f"[red]problem[/red]: {p}")
        console.print(f"{path}: {len(problems)} problem(s)")
        if repair:
            done = repair_store(path)
            if done.restored:
                console.print(f"{path}: wrote {', '.join(done.restored)} again from the config.")
            units = done.unmarked
            console.print(
                f"{path}: un-marked {len(units)} unit(s) ({', '.join(map(str, units)) or 'none'}); "
                "run the same `workbench render` command again to render exactly those."
            )
        raise typer.Exit(1)
    console.print(f"{path}: ok")
