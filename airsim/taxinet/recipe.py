"""Controllers from rendered datasets: the default training recipe, training and evaluation.

The default recipe is TaxiNet as the paper trained it (docs/controller.md): its small CNN on the
averaged 8 x 16 image, trained with MSE and Adam on KMWH under the public TaxiNet dataset's
conditions as far as our names reach (``TAXINET_CONDITIONS``: morning, overcast morning and
night; the dataset's afternoon has no counterpart, and evening stays unseen, the paper's held-out
time of day), 6,000 uniform states each at 360x200. The earlier default, the 64x128 CNN
(``arch="cnn"``), and TinyTaxiNet's MLP (``arch="tiny"``, ~3 m of error on these renders) are
kept as named alternatives.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.datasets import Dataset, DatasetConfig, StatesSpec
from airsim.infra import defaults, model_files
from airsim.infra.errors import InputError
from airsim.infra.outputs import claim_file
from airsim.taxinet.networks import architecture
from airsim.taxinet.storage import SCHEMA, load, save
from airsim.taxinet.training import TrainConfig, split_indices, train
from airsim.taxinet.training_set import dataset_features, group_errors

# the public TaxiNet dataset's conditions (morning, afternoon, overcast, night; KMWH) in our names
TAXINET_CONDITIONS = ("morning-clear", "morning-overcast", "night-clear")
DEFAULT_DATA = DatasetConfig(
    runways=(defaults.RUNWAY,),
    conditions=TAXINET_CONDITIONS,
    states=StatesSpec(mode="uniform", n=6000),
    resolution=defaults.RESOLUTION,
    seed=0,
    unit_size=64,
)
DEFAULT_ARCH = "taxinet"
DEFAULT_TRAIN = TrainConfig(arch=DEFAULT_ARCH, seed=0, **architecture(DEFAULT_ARCH).training)  # type: ignore[arg-type]


def recipe(
    arch: str = DEFAULT_ARCH,
    seed: int = 0,
    epochs: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
) -> TrainConfig:
    """A training config: the architecture's defaults (``Architecture.training``), any given field on top."""
    d = dict(architecture(arch).training)
    for k, v in (("epochs", epochs), ("batch_size", batch_size), ("lr", lr)):
        if v is not None:
            d[k] = v
    return TrainConfig(arch=arch, seed=seed, **d)  # type: ignore[arg-type]


def train_from_dataset(
    data: str | Path,
    out: str | Path,
    config: TrainConfig = DEFAULT_TRAIN,
    *,
    conditions: list[str] | None = None,
    threads: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
    features: np.ndarray | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Train a controller on a rendered dataset (optionally only its rows of ``conditions``).

    The card holds the recipe, the data's digest, and validation error per runway and condition.
    A controller already at ``out`` is replaced only with ``overwrite`` (checked before training).
    ``features``: the network inputs of every dataset row (``dataset_features(ds, config.arch)``),
    when the caller computed them already, e.g. to evaluate on the same rows after training.
    """
    model_files.claim_pair(out, overwrite=overwrite, option="out", schema=SCHEMA)
    ds = Dataset(data)
    if not ds.complete:
        raise InputError(
            f"dataset {data} is incomplete; finish it with the same `workbench render` command first."
        )
    rows = np.arange(len(ds))
    if conditions:
        unknown = [c for c in conditions if c not in ds.conditions]
        if unknown:
            raise InputError(
                f"`conditions` must be among the dataset's {', '.join(ds.conditions)}; got {unknown[0]!r}."
            )
        keep = [ds.conditions.index(c) for c in conditions]
        rows = rows[np.isin(ds.condition_index, keep)]
    feats = dataset_features(ds, config.arch, rows=rows) if features is None else _rows_of(features, ds, rows)
    targets = ds.state[rows][:, [0, 2]].astype(np.float64)  # (N, 2): CTE = px [m], HE = theta [deg]
    if threads is None and config.arch == "tiny":
        threads = 1  # a 128-16-8-8-2 MLP is fastest on one thread
    model, metrics = train(feats, targets, **asdict(config), threads=threads, progress=progress)
    val, _ = split_indices(len(rows), config.val_fraction, config.seed)
    with torch.inference_mode():
        pred = model(torch.from_numpy(feats[val])).double().numpy()  # (Nval, 2)
    card = {
        "recipe": {
            "train": asdict(config),
            "data": ds.manifest["config"],
            "conditions": conditions or ds.conditions,
        },
        "training_data": {"path": str(Path(data).resolve()), "digest": ds.manifest["digest"]},
        "metrics": {k: v for k, v in metrics.items() if k != "config"},
        "val_per_condition": group_errors(ds, rows[np.sort(val)], pred[np.argsort(val)]),
    }
    path = save(model, out, card=card, overwrite=overwrite)
    return path, card


def _rows_of(features: np.ndarray, ds: Dataset, rows: np.ndarray) -> np.ndarray:
    if len(features) != len(ds):
        raise InputError(f"`features` must hold one row per dataset row ({len(ds)}); got {len(features)}.")
    return np.ascontiguousarray(features[rows])


def evaluate_on_dataset(
    model_path: str | Path,
    data: str | Path,
    figure: str | Path | None = None,
    features: np.ndarray | None = None,
) -> dict[str, Any]:
    """Prediction error of a controller on every row of a dataset, per runway and condition (+ a PNG).

    ``features``: the network inputs of every row (as ``train_from_dataset`` takes them), else computed here.
    """
    ctrl = load(model_path)
    ds = Dataset(data)
    rows = np.arange(len(ds))
    if features is not None:
        with torch.inference_mode():
            pred = ctrl.model(torch.from_numpy(_rows_of(features, ds, rows))).double().numpy()  # (N, 2)
    else:
        pred = (
            np.concatenate([ctrl.estimate(b.images) for b in ds.batches(512)])
            if len(ds)
            else np.zeros((0, 2))
        )
    table = group_errors(ds, rows, pred)
    result: dict[str, Any] = {"model": str(model_path), "data": str(data), "per_condition": table}
    if figure is not None:
        result["figure"] = str(error_map_png(ds, pred, figure))
    return result


def error_map_png(ds: Dataset, pred: np.ndarray, out: str | Path) -> Path:
    """|CTE error| over (px, theta) for each (runway, condition): where in the state space the network errs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [
        (r, c)
        for r in range(len(ds.runways))
        for c in range(len(ds.conditions))
        if ((ds.runway_index == r) & (ds.condition_index == c)).any()
    ]
    cols = min(4, len(groups))
    rows = (len(groups) + cols - 1) // cols
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(3.6 * cols, 3.0 * rows),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    err = np.abs(pred[:, 0] - ds.state[:, 0])
    for ax, (r, c) in zip(axes.flat, groups, strict=False):
        sel = (ds.runway_index == r) & (ds.condition_index == c)
        sc = ax.scatter(ds.state[sel, 0], ds.state[sel, 2], c=err[sel], s=6, cmap="magma", vmin=0, vmax=8)
        ax.set_title(f"{ds.runways[r]} {ds.conditions[c]}", fontsize=9)
        ax.set_xlabel("px [m]")
        ax.set_ylabel("theta [deg]")
    for ax in list(axes.flat)[len(groups) :]:
        ax.axis("off")
    fig.colorbar(sc, ax=axes, label="|CTE error| [m]", shrink=0.8)
    out = Path(out)
    claim_file(out, overwrite=True, option="figure", suffixes=(".png",))  # a folder or a bad suffix: one line
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
