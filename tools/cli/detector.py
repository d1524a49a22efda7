"""Commands of the failure detector: `workbench detector dataset`, `train`, `calibrate`, `eval`.

Each default is read from the library's config (``DetectorDataConfig``, ``DetectorTrainConfig``,
``DetectorConfig``), so the command, the study's ``[detector]`` section and the API agree. `workbench fd`
is the old name of the group: it still works for one release and says so on stderr.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from tools.cli.app import (
    MARKUP,
    REPORT_FILES,
    Chosen,
    Default,
    UserError,
    add_deprecated_name,
    app,
    console,
    show_result,
)

detector_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="Failure detector: data from tubes, training, conformal calibration, evaluation with baselines.",
)
app.add_typer(detector_app, name="detector")


add_deprecated_name(detector_app, "fd", "detector")


class Field(Default):
    """An option's default read from a field of a library config (pydantic), formatted for the command line."""

    def __init__(self, module: str, model: str, field: str) -> None:
        super().__init__(module, model)
        self.field = field

    def __call__(self) -> Any:
        model = getattr(importlib.import_module(self.module), self.name)
        value = model.model_fields[self.field].default
        return "x".join(str(v) for v in value) if isinstance(value, tuple) else value

    def __repr__(self) -> str:
        return f"Field({self.module}.{self.name}.{self.field})"


def _data(field: str) -> Field:
    return Field("safety.detector.data", "DetectorDataConfig", field)


def _train(field: str) -> Field:
    return Field("safety.detector.training", "DetectorTrainConfig", field)


def _workflow(field: str) -> Field:
    return Field("safety.detector.config", "DetectorConfig", field)


def _split(text: str | None, default: object) -> object:
    """A split given as ``RUNWAYS:CONDITIONS:N`` (comma lists), or the default."""
    from airsim.world.conditions import parse_list
    from safety.detector.data import SplitSpec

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
    """The default of a split option of `dataset`: the split of DetectorDataConfig, or of PAPER_SIZES with --paper."""

    def values() -> dict[str, object]:
        from safety.detector.data import PAPER_SIZES, DetectorDataConfig

        shown: dict[str, object] = {}
        for name, cfg in (("no", DetectorDataConfig()), ("yes", PAPER_SIZES)):
            s = cfg.split(split)
            shown[name] = f"{','.join(s.runways)}:{','.join(s.conditions)}:{s.n}"
        return shown

    return Chosen("--paper", values)


def _states(text: str) -> str:
    if text not in ("runway", "domain"):
        raise UserError(f"`--states` must be runway or domain; got {text!r}.")
    return text


def _data_config(
    base: Any,
    splits: tuple[str | None, str | None, str | None],
    resolution: str,
    states: str,
    confirm_band: float,
    seed: int,
    store_size: str | None = None,
) -> Any:
    """The detector data's config from the commands' options: (train, calib, test) over ``base``'s splits."""
    from airsim.camera.config import parse_resolution
    from safety.detector.data import DetectorDataConfig

    train, calib, test = splits
    return DetectorDataConfig(
        train=_split(train, base.train),  # type: ignore[arg-type]
        calib=_split(calib, base.calib),  # type: ignore[arg-type]
        test=_split(test, base.test),  # type: ignore[arg-type]
        resolution=parse_resolution(resolution),
        states=_states(states),
        store_size=parse_resolution(store_size) if store_size else base.store_size,
        confirm_band_m=confirm_band,
        seed=seed,
    )


def _label_map_place(data: Path, text: str) -> tuple[str, str]:
    """(runway, condition) of ``--label-map``, checked before any work: the data has a tube of the runway,
    and the condition exists."""
    from airsim.world.conditions import condition
    from safety.detector.data import DetectorData

    parts = text.split(":")
    if len(parts) != 2:
        raise UserError(f"--label-map must be RUNWAY:CONDITION, e.g. KMWH:evening-clear; got {text!r}.")
    runway, cond = parts
    tubes = DetectorData(data).manifest["tubes"]
    if runway not in tubes:
        raise UserError(
            f"--label-map runway must have a tube in the data ({', '.join(tubes)}); got {runway!r} "
            f"(nothing was trained)."
        )
    condition(cond)  # an unknown name lists the valid ones
    return runway, cond


@detector_app.command("dataset")
def detector_dataset(
    tubes: list[Path] = typer.Option(..., "--tubes", help="tube folders, one per runway (repeat the option)"),
    out: Path = typer.Option(..., "--out", help="folder: OUT/train, OUT/calib, OUT/test, labels.npz"),
    train: str = typer.Option(_sizes("train"), "--train", help="RUNWAYS:CONDITIONS:N"),
    calib: str = typer.Option(
        _sizes("calib"), "--calib", help="RUNWAYS:CONDITIONS:N (its failures calibrate)"
    ),
    test: str = typer.Option(_sizes("test"), "--test", help="RUNWAYS:CONDITIONS:N"),
    paper: bool = typer.Option(False, "--paper", help="the paper's sizes (240K / 40K / 120K images)"),
    resolution: str = typer.Option(_data("resolution"), "--resolution"),
    states: str = typer.Option(
        _data("states"),
        "--states",
        help="runway: |px| < B (the frames a rollout shows) | domain: |px| <= X",
    ),
    store_size: str = typer.Option(
        None, "--store-size", help="WxH the frames are stored at (default: as rendered; 180x100 with --paper)"
    ),
    seed: int = typer.Option(_data("seed"), "--seed"),
    controller: Path = typer.Option(
        None, "--controller", help="the controller the tubes are of: rolls out the rows near the boundary"
    ),
    confirm_band: float = typer.Option(
        _data("confirm_band_m"),
        "--confirm-band",
        help="rows with |V| below this [m] are labelled by their closed loop (needs --controller; 0: the NRT's sign)",
    ),
    workers: int = typer.Option(_workflow("workers"), "--workers"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace splits rendered with another config"),
) -> None:
    """Render images at uniform states and label them 1 where the state lies in its condition's tube."""
    from airsim.infra.outputs import claim_output
    from safety.detector.data import PAPER_SIZES, DetectorDataConfig, build_detector_data

    claim_output(out, "fd-data", allowed=("train", "calib", "test", "*.npz", "*.json"))
    base = PAPER_SIZES if paper else DetectorDataConfig()
    cfg = _data_config(base, (train, calib, test), resolution, states, confirm_band, seed, store_size)
    d = build_detector_data(
        tubes,
        out,
        cfg,
        workers=workers,
        executor=executor,
        address=address,
        overwrite=overwrite,
        controller=controller,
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


@detector_app.command("train")
def detector_train(
    data: Path = typer.Option(..., "--data", help="folder written by `workbench detector dataset`"),
    out: Path = typer.Option(..., "--out", help="detector path NAME (writes NAME.pt and NAME.json)"),
    arch: str = typer.Option(
        _train("arch"), "--arch", help="compact | effnet-lite0 (ImageNet-pretrained: the [pretrained] extra)"
    ),
    epochs: int = typer.Option(_train("epochs"), "--epochs"),
    batch_size: int = typer.Option(_train("batch_size"), "--batch-size"),
    lr: float = typer.Option(_train("lr"), "--lr"),
    seed: int = typer.Option(_train("seed"), "--seed"),
    device: str = typer.Option(_train("device"), "--device", help="cpu | cuda (where one is present)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace a detector already at --out"),
) -> None:
    """Train the detector (the compact CNN, or --arch effnet-lite0) on the train split (cross-entropy, Adam)."""
    from safety.detector.fit import train_from_data
    from safety.detector.training import DetectorTrainConfig

    cfg = DetectorTrainConfig.preset(
        arch, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, device=device
    )
    path, det = train_from_data(
        data, out, cfg, overwrite=overwrite, option="--out"
    )  # refuses before training
    m = det.card["training"]
    console.print(
        f"trained on {m['n_train']} images ({100 * m['failure_share']:.0f}% failures) in {m['seconds']:.0f} s; "
        f"validation accuracy {m.get('val_accuracy', float('nan')):.3f}: {path}"
    )


@detector_app.command("calibrate")
def detector_calibrate(
    detector: Path = typer.Argument(..., help="detector path (NAME, NAME.pt or NAME.json)"),
    data: Path = typer.Option(
        ..., "--data", help="folder written by `workbench detector dataset` (its calib split)"
    ),
    alpha: float = typer.Option(
        _workflow("alpha"), "--alpha", help="target miss rate: recall >= 1 - alpha (the paper's)"
    ),
) -> None:
    """Set the conformal threshold from the calibration failures; refuse when they are too few for alpha."""
    from safety.detector.fit import calibrate_from_data

    path, th = calibrate_from_data(detector, data, alpha)
    console.print(
        f"alpha {th.alpha:g}: n = {th.n} failures, k = {th.k}, qhat = {th.qhat:.4f}, "
        f"flag when sigma >= {th.threshold:.4f}: {path.with_suffix('.json')}"
    )


@detector_app.command("eval")
def detector_eval(
    detector: Path = typer.Argument(..., help="a calibrated detector"),
    data: Path = typer.Option(..., "--data"),
    out: Path = typer.Option(..., "--out", help="folder for report.md, metrics.json and the figures"),
    alpha: float = typer.Option(None, "--alpha", help="default: the detector's calibrated alpha"),
    controller: Path = typer.Option(None, "--controller", help="also score the baselines of this controller"),
    ensemble: bool = typer.Option(
        _workflow("ensemble"),
        "--ensemble/--no-ensemble",
        help="with --controller: the 5-controller ensemble (slow)",
    ),
    scod: bool = typer.Option(
        _workflow("scod"), "--scod/--no-scod", help="with --controller: the SCOD baseline"
    ),
    label_map: str = typer.Option(
        None, "--label-map", help="RUNWAY:CONDITION of the label maps (needs --controller)"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace baselines in OUT/baselines fitted for another controller"
    ),
) -> None:
    """Table I (recall and accuracy without CP, offline CP, online CP), qhat-alpha, ROC, galleries, baselines."""
    from airsim.infra.outputs import claim_output
    from safety.detector.baselines import fit_baselines
    from safety.detector.config import DetectorConfig
    from safety.detector.evaluation import evaluate_detector
    from safety.detector.model import FailureDetector
    from tools.detector_report import detector_report

    claim_output(out, "report", allowed=REPORT_FILES)
    det = FailureDetector.load(detector)
    if label_map and controller is None:
        raise UserError("--label-map needs --controller (the controller the baselines judge).")
    where = _label_map_place(data, label_map) if label_map else None
    a = alpha if alpha is not None else (det.calibration.alpha if det.calibration else None)
    cfg = DetectorConfig(
        label_map=where, ensemble=ensemble, scod=scod, **({"alpha": a} if a is not None else {})
    )
    base = None
    if controller:
        base = fit_baselines(
            controller,
            out / "baselines",
            ensemble=ensemble,
            scod=scod,
            workers=cfg.workers,
            overwrite=overwrite,
            option="--out",
        )
    ev = evaluate_detector(detector, data, cfg, controller=controller, baselines=base)
    show_result(detector_report(ev, out), out, "failure detector", "detector")


@detector_app.command("history")
def detector_history(
    tubes: list[Path] = typer.Option(..., "--tubes", help="tube folders, one per runway (repeat the option)"),
    controller: Path = typer.Option(
        ..., "--controller", help="the controller the tubes are of: it flies the pre-roll"
    ),
    out: Path = typer.Option(..., "--out", help="folder: OUT/data (the history data) and OUT/history.json"),
    steps: int = typer.Option(3, "--steps", help="control periods of history before each row (0.1 s each)"),
    train: str = typer.Option(_sizes("train"), "--train", help="RUNWAYS:CONDITIONS:N"),
    calib: str = typer.Option(
        _sizes("calib"), "--calib", help="RUNWAYS:CONDITIONS:N (its failures calibrate)"
    ),
    test: str = typer.Option(_sizes("test"), "--test", help="RUNWAYS:CONDITIONS:N"),
    resolution: str = typer.Option(_data("resolution"), "--resolution"),
    states: str = typer.Option(_data("states"), "--states", help="runway: |px| < B | domain: |px| <= X"),
    confirm_band: float = typer.Option(
        _data("confirm_band_m"),
        "--confirm-band",
        help="rows with |V| below this [m] are labelled by their closed loop",
    ),
    alpha: float = typer.Option(_workflow("alpha"), "--alpha", help="target miss rate of every detector"),
    epochs: int = typer.Option(_train("epochs"), "--epochs"),
    seed: int = typer.Option(_train("seed"), "--seed", help="seed of the states and of the training"),
    workers: int = typer.Option(_workflow("workers"), "--workers"),
) -> None:
    """The single-frame detector beside one that also sees the controller's last estimates, on the same rows."""
    import json

    from airsim.infra.outputs import claim_output
    from safety.detector.data import DetectorDataConfig
    from safety.detector.history_data import build_history_data
    from safety.detector.history_fit import compare_history
    from safety.detector.training import DetectorTrainConfig

    claim_output(out, "detector history", allowed=("data", "history.json"))
    cfg = _data_config(DetectorDataConfig(), (train, calib, test), resolution, states, confirm_band, seed)
    data = build_history_data(tubes, out / "data", controller, cfg, steps=steps, workers=workers)
    rows = compare_history(data, DetectorTrainConfig.preset("compact", epochs=epochs, seed=seed), alpha)
    t = Table("detector", "AUROC", "recall", "accuracy", "held-out recall", "threshold")
    for r in rows:
        t.add_row(r.detector, f"{r.auroc:.3f}", f"{r.recall:.3f}", f"{r.accuracy:.3f}",
                  f"{r.held_out_recall:.3f}", f"{r.threshold:.4f}")  # fmt: skip
    console.print(t)
    (out / "history.json").write_text(json.dumps([r.to_json() for r in rows], indent=2))
    console.print(f"history detectors on the test split: {out / 'history.json'}")
