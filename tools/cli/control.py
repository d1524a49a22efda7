"""Commands of the controller: controller train/eval and closed-loop rollouts."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from tools.cli.app import UserError, app, console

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
