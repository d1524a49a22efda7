"""Commands of the controller: controller train/eval/retrain and closed-loop rollouts."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from airsim.infra import defaults
from tools.cli.app import MARKUP, Chosen, UserError, app, at_least, cannot_resume, console

controller_app = typer.Typer(
    no_args_is_help=True, rich_markup_mode=MARKUP, help="Train and evaluate TaxiNet controllers."
)
app.add_typer(controller_app, name="controller")


def _arch(field: str) -> Chosen:
    """The default of a `controller train` option: the training value ``field`` of the chosen `--arch`."""

    def values() -> dict[str, object]:
        from airsim.taxinet.networks import ARCHITECTURES

        return {name: a.training[field] for name, a in ARCHITECTURES.items()}

    return Chosen("--arch", values)


@controller_app.command("archs")
def controller_archs() -> None:
    """The registered controller architectures, their inputs and training defaults."""
    from airsim.taxinet.networks import ARCHITECTURES

    t = Table(title="architectures (airsim/taxinet/networks.py)")
    for c in ("name", "input", "epochs", "batch", "lr", "schedule", "description"):
        t.add_column(c)
    for a in ARCHITECTURES.values():
        tr = a.training
        t.add_row(
            a.name, "x".join(map(str, a.feature_shape)), str(tr["epochs"]), str(tr["batch_size"]), f"{tr['lr']:g}",
            str(tr.get("schedule", "constant")), a.description,
        )  # fmt: skip
    console.print(t)


@controller_app.command("train")
def controller_train(
    data: Path = typer.Option(..., "--data", help="rendered dataset folder (workbench render)"),
    out: Path = typer.Option(..., "--out", help="model path (writes OUT.pt and OUT.json)"),
    arch: str = typer.Option(
        "taxinet", "--arch", help="taxinet (default) | cnn | tiny (TinyTaxiNet); see docs/controller.md"
    ),
    seed: int = typer.Option(0, "--seed", help="weights, split and batch order"),
    epochs: int = typer.Option(_arch("epochs"), "--epochs", help="(workbench controller archs)"),
    batch_size: int = typer.Option(_arch("batch_size"), "--batch-size"),
    lr: float = typer.Option(_arch("lr"), "--lr"),
    conditions: str = typer.Option(
        None, "--conditions", help="train only on these conditions of the dataset"
    ),
    device: str = typer.Option("cpu", "--device", help="cpu | cuda (where one is present)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace a controller already at --out"),
) -> None:
    """MSE + Adam training of a controller on a rendered dataset; validation error per condition in the card.

    Training does not resume: an interrupted run saves nothing, and the same command starts it over.
    """
    from dataclasses import replace

    from airsim.infra.model_files import claim_pair
    from airsim.taxinet.recipe import recipe, train_from_dataset
    from airsim.taxinet.storage import SCHEMA

    claim_pair(out, overwrite=overwrite, option="--out", schema=SCHEMA)  # before any work
    cfg = replace(recipe(arch, seed=seed, epochs=epochs, batch_size=batch_size, lr=lr), device=device)
    conds = [c.strip() for c in conditions.split(",")] if conditions else None
    cannot_resume(
        f"interrupted; nothing was saved to {out}: training cannot resume, so the same command starts it over."
    )
    path, card = train_from_dataset(data, out, cfg, conditions=conds, overwrite=overwrite)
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
    png: Path = typer.Option(
        None, "--png", help="figure of |CTE error| over the state space (default MODEL-errors.png)"
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --png file"),
) -> None:
    """Prediction error (CTE, HE) per runway and condition, as a table and a PNG."""
    from airsim.infra.outputs import claim_file
    from airsim.taxinet.recipe import evaluate_on_dataset

    figure = claim_file(
        png or Path(str(model) + "-errors.png"), overwrite=overwrite, option="--png", suffixes=(".png",)
    )
    res = evaluate_on_dataset(model, data, figure=figure)
    _error_table(f"prediction error of {model}", res["per_condition"])
    console.print(f"figure: {res['figure']}")


@app.command("rollout")
def rollout_cmd(
    controller: str = typer.Option(..., "--controller", help="true | gps | a saved controller path"),
    runway: str = typer.Option(defaults.RUNWAY, "--runway"),
    condition: str = typer.Option("morning-clear", "--condition"),
    start: str = typer.Option(None, "--from", help="one start px,py,theta"),
    states: Path = typer.Option(None, "--states", help=".npy/.csv of starts"),
    n: int = typer.Option(None, "--n", help="N starts uniform over the runway's domain"),
    horizon: float = typer.Option(10.0, "--horizon", help="seconds"),
    out: Path = typer.Option(..., "--out", help="trajectories folder"),
    seed: int = typer.Option(0, "--seed"),
    workers: int = typer.Option(0, "--workers", help="worker processes (0 = this process)"),
    resolution: str = typer.Option(defaults.RESOLUTION_TEXT, "--resolution"),
    frames: bool = typer.Option(False, "--frames", help="keep the camera frames"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace trajectories already in --out"),
) -> None:
    """Closed-loop rollouts with vision in the loop; saves trajectories and a top view PNG."""
    import numpy as np

    from airsim.camera.config import parse_resolution
    from airsim.datasets.config import outside_domain
    from airsim.infra.outputs import claim_output
    from airsim.loop.jobs import parse_start, run_many
    from airsim.world.runways import runway as get_runway

    claim_output(out, "trajectories", overwrite=overwrite)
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
    far = outside_domain(x0, get_runway(runway))
    if len(far):
        console.print(
            f"[yellow]warning[/yellow]: {len(far)} of {len(x0)} starts lie far outside {runway}'s domain "
            f"(first: {x0[far[0]].tolist()}); the camera sees little or no runway there"
        )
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
    traj.save(out, overwrite=overwrite)  # claimed above: new, empty, or earlier trajectories (--overwrite)
    from tools.figures import top_view_png

    png = top_view_png(traj, Path(out) / "top_view.png")
    console.print(
        f"{int(traj.failed.sum())}/{len(traj)} aircraft left the runway; trajectories: {out}; top view: {png}"
    )


@controller_app.command("retrain")
def controller_retrain(
    controller: Path = typer.Option(
        ..., "--controller", help="saved controller (controller train or retrain)"
    ),
    tube: Path = typer.Option(..., "--tube", help="the controller's tube (tube train)"),
    out: Path = typer.Option(..., "--out", help="new model path (writes OUT.pt and OUT.json)"),
    conditions: str = typer.Option(
        defaults.CONDITIONS_TEXT, "--conditions", help="conditions to mine failures in"
    ),
    n: int = typer.Option(1000, "--n", help="failure states mined per condition"),
    share: float = typer.Option(0.3, "--share", help="share of mined images in the new training set"),
    seed: int = typer.Option(0, "--seed", help="mining and upsampling"),
    epochs: int = typer.Option(None, "--epochs", help="default: the controller's recipe"),
    workers: int = typer.Option(defaults.WORKERS, "--workers", help="render processes (0 = this process)"),
    mined_dir: Path = typer.Option(None, "--mined-dir", help="where mined images go (default OUT.mined/)"),
    from_scratch: bool = typer.Option(
        False, "--from-scratch", help="fresh weights (default: fine-tune the controller's, as the paper)"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace mined renders of other states and a controller already at --out"
    ),
) -> None:
    """Incremental training: mine failure states from the tube, render and label them, fine-tune on the augmented set."""
    from airsim.infra.model_files import claim_pair
    from airsim.taxinet.storage import SCHEMA
    from airsim.world.conditions import parse_list
    from safety.retrain import retrain

    claim_pair(out, overwrite=overwrite, option="--out", schema=SCHEMA)  # before any work
    at_least(n=(n, 1), workers=(workers, 0), **({"epochs": (epochs, 1)} if epochs is not None else {}))
    if not 0 < share < 1:  # the training set is built after the mined images are rendered
        raise UserError(f"`--share` must be in (0, 1); got {share:g}.")

    path, card = retrain(
        controller,
        tube,
        out,
        conditions=parse_list(conditions),
        n=n,
        share=share,
        seed=seed,
        epochs=epochs,
        workers=workers,
        mined_dir=mined_dir,
        fine_tune=not from_scratch,
        overwrite=overwrite,
    )
    rt, rows = card["retraining"], card["retraining"]["rows"]
    mined = ", ".join(f"{c} {m['n']}" for c, m in rt["mined"].items())
    console.print(f"iteration {card['iteration']}: mined failure states per condition: {mined}")
    console.print(
        f"training set: {rows['total']} images = {rows['original']} earlier + {rows['mined']} mined "
        f"(mined share {rows['mined_share']:.3f})"
    )
    val = card["metrics"]["val_rmse"]
    console.print(
        f"validation RMSE (held-out frames, no copy in training): CTE {val['cte_m']:.2f} m, "
        f"HE {val['he_deg']:.2f} deg"
    )
    _error_table(
        "validation error on images never trained on",
        [{**r, "condition": f"{r['condition']} ({r['source']})"} for r in card["val_per_condition"]],
    )
    console.print(f"controller: {path}")
