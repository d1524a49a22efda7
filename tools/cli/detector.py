"""Commands of the failure detector: fd dataset, train, calibrate, eval."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from tools.cli.app import MARKUP, REPORT_FILES, Chosen, Default, UserError, app, console, show_result

fd_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="Failure detector: data from tubes, training, conformal calibration.",
)
app.add_typer(fd_app, name="fd")
app.add_typer(fd_app, name="detector", help="The same commands as `fd` (the detector stage's noun).")


def _split(text: str | None, default: object) -> object:
    """A split given as ``RUNWAYS:CONDITIONS:N`` (comma lists), or the default."""
    from airsim.environment import parse_list
    from safety.fd_data import SplitSpec

    if text is None:
        return default
    parts = text.split(":")
    if len(parts) != 3:
        raise UserError(
            f"a split must be RUNWAYS:CONDITIONS:N, e.g. KMWH,KATL:morning-clear,night-clear:700; got {text!r}."
        )
    try:
        n = int(parts[2])
    except ValueError:
        raise UserError(f"the N of a split must be an integer; got {parts[2]!r} in {text!r}.") from None
    return SplitSpec(runways=tuple(parts[0].split(",")), conditions=tuple(parse_list(parts[1])), n=n)


def _sizes(split: str) -> Chosen:
    """The default of a split option of `fd dataset`: the split of FDDataConfig, or of PAPER_SIZES with --paper."""

    def values() -> dict[str, object]:
        from safety.fd_data import PAPER_SIZES, FDDataConfig

        shown: dict[str, object] = {}
        for name, cfg in (("no", FDDataConfig()), ("yes", PAPER_SIZES)):
            s = cfg.split(split)
            shown[name] = f"{','.join(s.runways)}:{','.join(s.conditions)}:{s.n}"
        return shown

    return Chosen("--paper", values)


def _states(text: str) -> str:
    if text not in ("runway", "domain"):
        raise UserError(f"`--states` must be runway or domain; got {text!r}.")
    return text


def _label_map_place(data: Path, runway: str, cond: str) -> str:
    """``cond`` after checking, before any work, that it is a condition and that the data has a tube of ``runway``."""
    from airsim.environment import condition
    from safety.fd_data import FDData

    tubes = FDData(data).manifest["tubes"]
    if runway not in tubes:
        raise UserError(
            f"--label-map runway must have a tube in the data ({', '.join(tubes)}); got {runway!r} "
            f"(nothing was trained)."
        )
    condition(cond)  # an unknown name lists the valid ones
    return cond


@fd_app.command("dataset")
def fd_dataset(
    tubes: list[Path] = typer.Option(..., "--tubes", help="tube folders, one per runway (repeat the option)"),
    out: Path = typer.Option(..., "--out", help="folder: OUT/train, OUT/calib, OUT/test, labels.npz"),
    train: str = typer.Option(_sizes("train"), "--train", help="RUNWAYS:CONDITIONS:N"),
    calib: str = typer.Option(
        _sizes("calib"), "--calib", help="RUNWAYS:CONDITIONS:N (its failures calibrate)"
    ),
    test: str = typer.Option(_sizes("test"), "--test", help="RUNWAYS:CONDITIONS:N"),
    paper: bool = typer.Option(False, "--paper", help="the paper's sizes (240K / 40K / 120K images)"),
    resolution: str = typer.Option("360x200", "--resolution"),
    states: str = typer.Option(
        "runway",
        "--states",
        help="runway: |px| < B (default, the frames a rollout shows) | domain: |px| <= X",
    ),
    store_size: str = typer.Option(
        None, "--store-size", help="WxH the frames are stored at (default: as rendered; 180x100 with --paper)"
    ),
    seed: int = typer.Option(0, "--seed"),
    workers: int = typer.Option(2, "--workers"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace splits rendered with another config"),
) -> None:
    """Render images at uniform states and label them 1 where the state lies in its condition's tube."""
    from airsim.camera import parse_resolution
    from airsim.outputs import claim_output
    from safety.fd_data import PAPER_SIZES, FDDataConfig, build_fd_data

    claim_output(out, "fd-data", allowed=("train", "calib", "test", "*.npz", "*.json"))
    base = PAPER_SIZES if paper else FDDataConfig()
    cfg = FDDataConfig(
        train=_split(train, base.train),  # type: ignore[arg-type]
        calib=_split(calib, base.calib),  # type: ignore[arg-type]
        test=_split(test, base.test),  # type: ignore[arg-type]
        resolution=parse_resolution(resolution),
        states=_states(states),
        store_size=parse_resolution(store_size) if store_size else base.store_size,
        seed=seed,
    )
    d = build_fd_data(
        tubes, out, cfg, workers=workers, executor=executor, address=address, overwrite=overwrite
    )
    t = Table("split", "images", "failures", "share", "on-runway images", "on-runway failures")
    for name, c in d.manifest["counts"].items():
        t.add_row(
            name,
            str(c["rows"]),
            str(c["failures"]),
            f"{c['failures'] / max(c['rows'], 1):.2f}",
            str(c["on_runway_rows"]),
            str(c["on_runway_failures"]),
        )
    console.print(t)
    console.print(f"failure-detector data: {out}")


@fd_app.command("train")
def fd_train(
    data: Path = typer.Option(..., "--data", help="folder written by `workbench fd dataset`"),
    out: Path = typer.Option(..., "--out", help="detector path NAME (writes NAME.pt and NAME.json)"),
    epochs: int = typer.Option(8, "--epochs"),
    batch_size: int = typer.Option(64, "--batch-size"),
    lr: float = typer.Option(1e-3, "--lr"),
    seed: int = typer.Option(0, "--seed"),
    device: str = typer.Option("cpu", "--device", help="cpu | cuda (where one is present)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace a detector already at --out"),
) -> None:
    """Train the compact CNN detector on the train split (cross-entropy, Adam)."""
    from safety.detector import FDTrainConfig
    from safety.fd_fit import train_fd

    cfg = FDTrainConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, device=device)
    path, det = train_fd(data, out, cfg, overwrite=overwrite, option="--out")  # refuses before training
    m = det.card["training"]
    console.print(
        f"trained on {m['n_train']} images ({100 * m['failure_share']:.0f}% failures) in {m['seconds']:.0f} s; "
        f"validation accuracy {m.get('val_accuracy', float('nan')):.3f}: {path}"
    )


@fd_app.command("calibrate")
def fd_calibrate(
    detector: Path = typer.Argument(..., help="detector path (NAME, NAME.pt or NAME.json)"),
    data: Path = typer.Option(
        ..., "--data", help="folder written by `workbench fd dataset` (its calib split)"
    ),
    alpha: float = typer.Option(
        Default("safety.conformal", "DEFAULT_ALPHA"),
        "--alpha",
        help="target miss rate: recall >= 1 - alpha (the paper's)",
    ),
) -> None:
    """Set the conformal threshold from the calibration failures; refuse when they are too few for alpha."""
    from safety.fd_fit import calibrate_fd

    path, th = calibrate_fd(detector, data, alpha)
    console.print(
        f"alpha {th.alpha:g}: n = {th.n} failures, k = {th.k}, qhat = {th.qhat:.4f}, "
        f"flag when sigma >= {th.threshold:.4f}: {path.with_suffix('.json')}"
    )


@fd_app.command("eval")
def fd_eval(
    detector: Path = typer.Argument(..., help="a calibrated detector"),
    data: Path = typer.Option(..., "--data"),
    out: Path = typer.Option(..., "--out", help="folder for report.md, metrics.json and the figures"),
    alpha: float = typer.Option(None, "--alpha", help="default: the detector's calibrated alpha"),
    controller: Path = typer.Option(None, "--controller", help="also score the baselines of this controller"),
    ensemble: bool = typer.Option(
        False, "--ensemble", help="train the 5-controller ensemble baseline (slow)"
    ),
    scod: bool = typer.Option(False, "--scod", help="fit the SCOD baseline"),
    label_map: str = typer.Option(
        None, "--label-map", help="RUNWAY:CONDITION of the label maps (needs --controller)"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace baselines in OUT/baselines fitted for another controller"
    ),
) -> None:
    """Table I (recall and accuracy without CP, offline CP, online CP), qhat-alpha, ROC, galleries, baselines."""

    from airsim.outputs import claim_output
    from safety.baselines import fit_baselines
    from safety.conformal import DEFAULT_ALPHA as ALPHA
    from safety.detector import FailureDetector
    from tools.stages.detector import evaluate_fd

    claim_output(out, "report", allowed=REPORT_FILES)
    det = FailureDetector.load(detector)
    a = alpha if alpha is not None else (det.calibration.alpha if det.calibration else ALPHA)
    if (ensemble or scod or label_map) and controller is None:
        raise UserError(
            "--ensemble, --scod and --label-map need --controller (the controller the baselines judge)."
        )
    where = None
    if label_map:
        parts = label_map.split(":")
        if len(parts) != 2:
            raise UserError(
                f"--label-map must be RUNWAY:CONDITION, e.g. KMWH:evening-clear; got {label_map!r}."
            )
        where = (parts[0], _label_map_place(data, parts[0], parts[1]))
    base = (
        fit_baselines(
            controller, out / "baselines", ensemble=ensemble, scod=scod, overwrite=overwrite, option="--out"
        )
        if controller
        else None
    )
    res = evaluate_fd(detector, data, out, a, controller=controller, baselines=base, label_map=where)
    show_result(res, out, "failure detector", "detector")
