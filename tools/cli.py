"""The `workbench` command: thin typer wrappers that parse arguments and call plain functions.

User mistakes (unknown names, bad values, bad files) end in one line on stderr and exit code 2;
a traceback means a bug.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    add_completion=False, no_args_is_help=True, help="Runway workbench: safety of vision-based controllers."
)
console = Console(soft_wrap=True)  # long paths stay on one line


class UserError(Exception):
    """A mistake in the command line or an input file: reported in one line."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from pydantic import ValidationError

    from airsim.environment import ConditionError
    from airsim.gl import GLBackendError
    from airsim.runway_specs import RunwayError

    return (
        UserError,
        RunwayError,
        ConditionError,
        GLBackendError,
        ValidationError,
        ValueError,
        FileNotFoundError,
    )


@app.command()
def scenes() -> None:
    """List the registered runways and conditions."""
    import airsim
    from airsim.environment import PRESETS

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
    c = Table(title="conditions (<time>-<cloud>, or hour=H,cloud=C)")
    for col in ("name", "sun hour", "cloud cover"):
        c.add_column(col)
    for name, p in PRESETS.items():
        c.add_row(name, f"{p.sun_hour:g}", f"{p.cloud_cover:g}")
    console.print(c)


@app.command()
def render(
    runway: list[str] = typer.Option(None, "--runway", help="runway name or spec file (repeat for several)"),
    conditions: str = typer.Option(
        "all", "--conditions", help="'all' or a comma list, e.g. morning-clear,night-overcast"
    ),
    states: str = typer.Option(
        "uniform", "--states", help="uniform | grid | a .npy/.csv file of px,py,theta rows"
    ),
    n: int = typer.Option(1000, "--n", help="states per runway (uniform)"),
    grid: str = typer.Option("11,7,9", "--grid", help="grid counts along px,py,theta (--states grid)"),
    resolution: str = typer.Option("360x200", "--resolution", help="image size WxH"),
    seed: int = typer.Option(0, "--seed", help="seed of the state sampling"),
    out: Path = typer.Option(None, "--out", help="dataset folder (zarr); resumed if it holds this dataset"),
    workers: int = typer.Option(2, "--workers", help="worker processes (0 = this process)"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address", help="Ray cluster address (--executor ray)"),
    unit_size: int = typer.Option(64, "--unit-size", help="images per work unit (= per zarr chunk)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace a different dataset in --out"),
    preview: str = typer.Option(None, "--preview", help="instead: one labelled PNG sheet of this runway"),
) -> None:
    """Render an image dataset (resumable), or with `--preview RUNWAY` a sheet of the six conditions."""
    from airsim.camera import parse_resolution

    size = parse_resolution(resolution)
    if preview is not None:
        from airsim.runway_specs import runway as get_runway
        from tools.preview import preview_sheet

        spec = get_runway(preview)
        path = preview_sheet(preview, Path(out or "runs/preview") / f"{spec.name}.png", size)
        console.print(f"preview sheet: {path}")
        return
    if not runway:
        raise UserError("render needs --runway R (repeat for several) or --preview RUNWAY.")
    if out is None:
        raise UserError("render needs --out DIR for the dataset.")
    from airsim.datasets import DatasetConfig, StatesSpec, render_dataset
    from airsim.environment import parse_list

    if states in ("uniform", "grid"):
        spec_states = StatesSpec(mode=states, n=n, grid=_counts(grid))  # type: ignore[arg-type]
    else:
        from airsim.datasets.config import load_states_file

        load_states_file(states)  # validate now: one line for a bad file
        spec_states = StatesSpec(mode="file", file=str(Path(states).resolve()))
    if n < 1:
        raise UserError(f"`--n` must be >= 1; got {n}.")
    if workers < 0:
        raise UserError(f"`--workers` must be >= 0; got {workers}.")
    config = DatasetConfig(
        runways=tuple(runway),
        conditions=tuple(parse_list(conditions)),
        states=spec_states,
        resolution=size,
        seed=seed,
        unit_size=unit_size,
    )
    summary = render_dataset(
        config, out, workers=workers, executor=executor, address=address, overwrite=overwrite
    )
    if summary.rendered == 0:
        console.print(f"{out}: complete, {summary.rows} images; nothing to do.")
        return
    console.print(
        f"{out}: rendered {summary.rendered} of {summary.rows} images in {summary.seconds:.1f} s "
        f"({summary.rate:.0f} img/s), {summary.size_bytes / 1e6:.1f} MB on disk"
        + (f"; resumed after {summary.units_done_before} finished units" if summary.units_done_before else "")
    )


def _counts(text: str) -> tuple[int, int, int]:
    try:
        a, b, c = (int(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"`--grid` must be three counts NX,NY,NTHETA; got {text!r}.") from None
    return a, b, c


dataset_app = typer.Typer(no_args_is_help=True, help="Inspect rendered datasets.")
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
def dataset_check(path: Path) -> None:
    """Every unit present, counts right, hashes matching; exit 1 with a report if not."""
    from airsim.datasets.writer import check

    problems = check(path)
    if problems:
        for p in problems:
            console.print(f"[red]problem[/red]: {p}")
        console.print(f"{path}: {len(problems)} problem(s)")
        raise typer.Exit(1)
    console.print(f"{path}: ok")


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


controller_app = typer.Typer(no_args_is_help=True, help="Train and evaluate TaxiNet controllers.")
app.add_typer(controller_app, name="controller")


@controller_app.command("train")
def controller_train(
    data: Path = typer.Option(..., "--data", help="rendered dataset folder (workbench render)"),
    out: Path = typer.Option(..., "--out", help="model path (writes OUT.pt and OUT.json)"),
    arch: str = typer.Option("cnn", "--arch", help="cnn (default) | tiny (TinyTaxiNet)"),
    seed: int = typer.Option(0, "--seed", help="weights, split and batch order"),
    epochs: int = typer.Option(None, "--epochs", help="default per arch: cnn 20, tiny 400"),
    batch_size: int = typer.Option(None, "--batch-size", help="default per arch: cnn 64, tiny 256"),
    lr: float = typer.Option(None, "--lr", help="default per arch: cnn 1e-3, tiny 3e-3"),
    conditions: str = typer.Option(
        None, "--conditions", help="train only on these conditions of the dataset"
    ),
) -> None:
    """MSE + Adam training of a controller on a rendered dataset; validation error per condition in the card."""
    from airsim.taxinet.recipe import recipe, train_from_dataset

    cfg = recipe(arch, seed=seed, epochs=epochs, batch_size=batch_size, lr=lr)
    conds = [c.strip() for c in conditions.split(",")] if conditions else None
    path, card = train_from_dataset(data, out, cfg, conditions=conds)
    _error_table("validation error", card["val_per_condition"])
    console.print(f"controller: {path}")


def _error_table(title: str, rows: list[dict]) -> None:  # type: ignore[type-arg]
    t = Table(title=title)
    for c in ("runway", "condition", "n", "CTE RMSE [m]", "HE RMSE [deg]"):
        t.add_column(c)
    for r in rows:
        t.add_row(
            r["runway"], r["condition"], str(r["n"]), f"{r['cte_rmse_m']:.2f}", f"{r['he_rmse_deg']:.2f}"
        )
    console.print(t)


@controller_app.command("eval")
def controller_eval(
    model: Path = typer.Argument(..., help="saved controller (OUT of controller train)"),
    data: Path = typer.Option(..., "--data", help="rendered dataset to evaluate on"),
    png: Path = typer.Option(None, "--png", help="figure of |CTE error| over the state space"),
) -> None:
    """Prediction error (CTE, HE) per runway and condition, as a table and a PNG."""
    from airsim.taxinet.recipe import evaluate_on_dataset

    res = evaluate_on_dataset(model, data, figure=png or Path(str(model) + "-errors.png"))
    _error_table(f"prediction error of {model}", res["per_condition"])
    console.print(f"figure: {res['figure']}")


@app.command("rollout")
def rollout_cmd(
    controller: str = typer.Option(..., "--controller", help="true | gps | a saved controller path"),
    runway: str = typer.Option("KMWH", "--runway"),
    condition: str = typer.Option("morning-clear", "--condition"),
    start: str = typer.Option(None, "--from", help="one start px,py,theta"),
    states: Path = typer.Option(None, "--states", help=".npy/.csv of starts"),
    n: int = typer.Option(None, "--n", help="N starts uniform over the runway's domain"),
    horizon: float = typer.Option(10.0, "--horizon", help="seconds"),
    out: Path = typer.Option(..., "--out", help="trajectories folder"),
    seed: int = typer.Option(0, "--seed"),
    workers: int = typer.Option(0, "--workers", help="worker processes (0 = this process)"),
    resolution: str = typer.Option("360x200", "--resolution"),
    frames: bool = typer.Option(False, "--frames", help="keep the camera frames"),
) -> None:
    """Closed-loop rollouts with vision in the loop; saves trajectories and a top view PNG."""
    import numpy as np

    from airsim.camera import parse_resolution
    from airsim.rollout_jobs import parse_start, run_many
    from airsim.runway_specs import runway as get_runway

    given = [x is not None for x in (start, states, n)]
    if sum(given) != 1:
        raise UserError("rollout needs exactly one of --from px,py,theta, --states FILE or --n N.")
    if start is not None:
        x0 = parse_start(start)
    elif states is not None:
        from airsim.datasets.config import load_states_file

        x0 = load_states_file(states)
    else:
        if n < 1:
            raise UserError(f"`--n` must be >= 1; got {n}.")
        X = get_runway(runway).domain_half_width_m
        x0 = np.random.default_rng(seed).uniform([-X, 100, -30], [X, 250, 30], size=(n, 3))
    traj = run_many(
        controller,
        runway,
        condition,
        x0,
        horizon=horizon,
        workers=workers,
        resolution=parse_resolution(resolution),
        keep_frames=frames,
        seed=seed,
    )
    traj.save(out)
    png = traj.top_view_png(Path(out) / "top_view.png")
    console.print(
        f"{int(traj.failed.sum())}/{len(traj)} aircraft left the runway; trajectories: {out}; top view: {png}"
    )


policy_app = typer.Typer(no_args_is_help=True, help="Sample a policy for the reachability solvers.")
app.add_typer(policy_app, name="policy")


@policy_app.command("sample")
def policy_sample(
    controller: str = typer.Option(..., "--controller", help="true | gps | a saved controller path"),
    runway: str = typer.Option("KMWH", "--runway"),
    conditions: str = typer.Option("all", "--conditions", help="'all' or a comma list"),
    grid: str = typer.Option("31,11,31", "--grid", help="grid counts along px,py,theta"),
    out: Path = typer.Option(..., "--out", help="folder: OUT/images (the renders) and OUT/samples"),
    resolution: str = typer.Option("360x200", "--resolution"),
    workers: int = typer.Option(2, "--workers"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address"),
) -> None:
    """Render a grid per condition, run the controller, store (x, d, estimates, u) as policy samples."""
    from airsim.camera import parse_resolution
    from airsim.environment import parse_list
    from reachability.vision_samples import sample_policy

    s = sample_policy(
        controller,
        runway,
        parse_list(conditions),
        out,
        grid=_counts(grid),
        resolution=parse_resolution(resolution),
        workers=workers,
        executor=executor,
        address=address,
    )
    console.print(
        f"{len(s)} policy samples over {len(s.condition_names)} condition(s): {Path(out) / 'samples'}"
    )


reach_app = typer.Typer(no_args_is_help=True, help="Neural reachable tubes: train, slice, volume, verify.")
app.add_typer(reach_app, name="reach")


@reach_app.command("train")
def reach_train(
    samples: Path = typer.Option(
        ..., "--samples", help="policy samples folder (workbench policy sample .../samples)"
    ),
    out: Path = typer.Option(..., "--out", help="tube folder (model.pt, card.json, checkpoints/)"),
    hidden: int = typer.Option(128, "--hidden", help="units per layer (paper: 512; GPU)"),
    layers: int = typer.Option(3, "--layers"),
    iterations: int = typer.Option(1000, "--iterations"),
    points: int = typer.Option(8192, "--points", help="collocation points per step"),
    lr: float = typer.Option(1e-3, "--lr"),
    seed: int = typer.Option(0, "--seed"),
    device: str = typer.Option("cpu", "--device", help="cpu | cuda"),
    resume: bool = typer.Option(True, "--resume/--fresh", help="continue from the last checkpoint in --out"),
) -> None:
    """Train the DeepReach NRT of sampled policy (exact-boundary form, time curriculum, checkpoints)."""
    from reachability import PolicySamples, TrainConfig, train

    cfg = TrainConfig(
        hidden=hidden, layers=layers, iterations=iterations, points=points, lr=lr, seed=seed, device=device
    )
    tube = train(PolicySamples.load(samples), cfg, out=out, resume=resume)
    for c in tube.table.names:
        console.print(
            f"{c}: {100 * tube.volume_safe_start(c):.2f}% of the initially safe states leave the runway"
        )
    console.print(f"tube: {out}")


@reach_app.command("slice")
def reach_slice(
    tube: Path = typer.Argument(..., help="tube folder"),
    py: float = typer.Option(110.0, "--py", help="down-track position of the slice [m]"),
    condition: str = typer.Option(None, "--condition", help="a condition of the tube (default: all)"),
    png: Path = typer.Option(..., "--png"),
) -> None:
    """A PNG of V over (px, theta) at one py, per condition (red inside the tube)."""
    from reachability import Tube
    from tools.figures import slices_png

    t = Tube.load(tube)
    conds = [condition] if condition else list(t.table.names)
    console.print(f"slice: {slices_png({'NRT': t}, conds, png, py=py)}")


@reach_app.command("volume")
def reach_volume(tube: Path = typer.Argument(..., help="tube folder")) -> None:
    """Tube volume per condition: share of the domain, and of the initially safe states."""
    from reachability import Tube

    t = Tube.load(tube)
    table = Table(title=f"volume of {tube}")
    for col in ("condition", "domain [%]", "safe starts |px| < B [%]"):
        table.add_column(col)
    for c in t.table.names:
        table.add_row(c, f"{100 * t.volume(c):.2f}", f"{100 * t.volume_safe_start(c):.2f}")
    console.print(table)


@reach_app.command("verify")
def reach_verify(
    tube: Path = typer.Argument(..., help="tube folder"),
    controller: str = typer.Option(
        ..., "--controller", help="the policy the tube is of: true | gps | a saved controller"
    ),
    n: int = typer.Option(1000, "--n", help="rollouts per condition"),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Closed-loop rollouts (rendering every step) against the tube: false-safe / false-unsafe with 95% bounds."""
    from airsim.rollout_jobs import make_policy
    from reachability import Tube, verify

    t = Tube.load(tube)
    ver = verify(t, make_policy(controller, seed), n=n, seed=seed, progress=True)
    table = Table(title="verification (one-sided 95% Clopper-Pearson upper bounds)")
    for col in (
        "condition",
        "rollouts",
        "false-safe",
        "rate",
        "upper",
        "false-unsafe",
        "rate",
        "upper",
        "delta [m]",
    ):
        table.add_column(col)
    for c, k in ver.checks.items():
        table.add_row(
            c,
            str(k.n),
            str(k.false_safe),
            f"{k.false_safe_rate:.4f}",
            f"{k.false_safe_upper:.4f}",
            str(k.false_unsafe),
            f"{k.false_unsafe_rate:.4f}",
            f"{k.false_unsafe_upper:.4f}",
            "-" if k.delta is None else f"{k.delta:.3f}",
        )
    console.print(table)


@app.command()
def view(
    target: Path = typer.Argument(..., help="a trajectories folder, a run folder or an .rrd"),
    out: Path = typer.Option(None, "--out", help="where to write the .rrd"),
    spawn: bool = typer.Option(False, "--spawn", help="open the rerun viewer (needs a display)"),
) -> None:
    """Write a rerun recording of trajectories (and open the viewer where a display exists).

    TARGET is a trajectories folder, an .rrd, or a run folder: then every trajectories folder in
    it gets its recording.
    """
    import json

    from tools.rerun_log import view as rr_view

    target = Path(target)
    if target.is_dir() and not (target / "manifest.json").exists():
        found = sorted(
            p.parent
            for p in target.rglob("manifest.json")
            if json.loads(p.read_text()).get("schema", "").startswith("trajectories")
        )
        if not found:
            raise UserError(f"{target} holds no trajectories (no trajectories manifest.json below it).")
        for d in found:
            console.print(f"recording: {rr_view(d, spawn=False)}")
        return
    path = rr_view(target, out=out, spawn=spawn)
    console.print(f"recording: {path}")


def validation_line(err: BaseException) -> str:
    """One line from a pydantic ValidationError: the field, the rule and the value."""
    from airsim.errors import one_line

    return one_line(err)  # type: ignore[arg-type]


def main() -> None:
    """Entry point: run the app, turning user mistakes into one line and exit code 2."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        user_errors = _user_errors()  # imports airsim, which picks the GL backend
    except Exception as err:
        if type(err).__name__ != "GLBackendError":
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    try:
        rc = app(standalone_mode=False)  # click returns an Exit's code instead of raising it here
        if isinstance(rc, int) and rc:
            sys.exit(rc)
    except user_errors as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if type(err).__name__ == "ValidationError":
            msg = validation_line(err)
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):
        print("interrupted; run the same command again to resume.", file=sys.stderr)
        sys.exit(130)
    except typer.Exit as err:
        sys.exit(err.exit_code)
    except SystemExit:
        raise
    except Exception as err:  # click usage errors come through as ClickException
        import click

        if isinstance(err, click.ClickException):
            err.show()
            sys.exit(err.exit_code)
        raise


if __name__ == "__main__":
    main()
