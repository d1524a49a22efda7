"""A controller's training set: which rows of which datasets, rebuilt from its card.

A controller from ``workbench controller train`` was trained on the rows of its conditions in
one dataset; each retraining iteration adds mined failure images, repeated to make up a share
of the new set (``retraining_rows``). ``training_parts(card)`` rebuilds the whole set from the
card (paths and digests of every dataset, each iteration's share and seed), so a retraining,
the baselines and the evaluation all see the same rows; ``part_features`` and the error
tables work on it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.datasets import Dataset
from airsim.infra.errors import InputError
from airsim.taxinet.networks import architecture


def retraining_rows(n_original: int, n_mined: int, share: float, seed: int = 0) -> np.ndarray:
    """Sorted rows (m,) of the mined set to add, ``m = round(share / (1 - share) * n_original)``.

    With ``m >= n_mined`` every mined row appears at least once and the rest are drawn with
    replacement (upsampling); otherwise they are a random subset of ``m`` rows.
    """
    if not 0 < share < 1:
        raise InputError(f"`share` must be in (0, 1); got {share}.")
    for name, v in (("n_original", n_original), ("n_mined", n_mined)):
        if v < 1:
            raise InputError(f"`{name}` must be >= 1; got {v}.")
    m = round(share / (1 - share) * n_original)
    if m < 1:
        raise InputError(
            f"`share` must add at least one mined row to {n_original} original rows (share > "
            f"{0.5 / (n_original + 0.5):.3g}); got {share}."
        )
    rng = np.random.default_rng(seed)
    if m >= n_mined:
        rows = np.concatenate([np.arange(n_mined), rng.integers(0, n_mined, size=m - n_mined)])
    else:
        rows = rng.choice(n_mined, size=m, replace=False)
    return np.sort(rows).astype(np.int64)


def dataset_features(ds: Dataset, arch: str, rows: np.ndarray | None = None) -> np.ndarray:
    """Network inputs of a dataset's rows, computed batch by batch (the images never all sit in memory)."""
    a = architecture(arch)
    parts = [b.images for b in ds.batches(512, rows=rows, transform=a.features)]
    return np.concatenate(parts) if parts else np.zeros((0, *a.feature_shape), np.float32)


def group_errors(ds: Dataset, rows: np.ndarray, pred: np.ndarray) -> list[dict[str, Any]]:
    """RMSE of (CTE, HE) per (runway, condition) of ``rows``."""
    out = []
    truth = ds.state[rows][:, [0, 2]]
    for r, rname in enumerate(ds.runways):
        for c, cname in enumerate(ds.conditions):
            sel = (ds.runway_index[rows] == r) & (ds.condition_index[rows] == c)
            if not sel.any():
                continue
            err = pred[sel] - truth[sel]
            rmse = np.sqrt((err**2).mean(axis=0))
            out.append(
                {
                    "runway": rname,
                    "condition": cname,
                    "n": int(sel.sum()),
                    "cte_rmse_m": float(rmse[0]),
                    "he_rmse_deg": float(rmse[1]),
                }
            )
    return out


@dataclass
class Part:
    """Rows of one dataset in a training set (repeats allowed) and where they came from."""

    dataset: Dataset
    rows: np.ndarray  # (M,) row numbers of `dataset`
    source: str  # "original" or "mined, iteration k"


def open_recorded(path: str, digest: str, what: str) -> Dataset:
    ds = Dataset(path)
    if ds.manifest["digest"] != digest:
        raise InputError(
            f"{what} {path} must be the dataset its card records (digest {digest}); "
            f"got digest {ds.manifest['digest']} (re-rendered or replaced)."
        )
    if not ds.complete:
        raise InputError(f"{what} {path} is incomplete; finish its render first.")
    return ds


def round_parts(rnd: Mapping[str, Any], n_before: int) -> list[Part]:
    """The mined rows one iteration added to a training set of ``n_before`` rows."""
    k = rnd["iteration"]
    if rnd["rows"]["original"] != n_before:
        raise InputError(
            f"iteration {k} was trained on {rnd['rows']['original']} earlier rows; its card's datasets give {n_before}."
        )
    sets = [
        open_recorded(m["path"], m["digest"], f"mined dataset of iteration {k}")
        for m in rnd["mined"].values()
    ]
    bounds = np.cumsum([0, *(len(d) for d in sets)])
    idx = retraining_rows(n_before, int(bounds[-1]), rnd["share"], rnd["seed"])
    return [
        Part(d, idx[(idx >= a) & (idx < b)] - a, f"mined, iteration {k}")
        for d, a, b in zip(sets, bounds[:-1], bounds[1:], strict=True)
    ]


def training_parts(card: Mapping[str, Any]) -> list[Part]:
    """A controller's training set from its card: its original rows, then each iteration's mined rows."""
    missing = [k for k in ("recipe", "training_data") if k not in card]
    if missing:
        raise InputError(
            f"the controller's card must record `{missing[0]}` (a controller from `workbench controller train` "
            "or `retrain`); it has none."
        )
    td, conds = card["training_data"], card["recipe"]["conditions"]
    ds = open_recorded(td["path"], td["digest"], "training data")
    keep = [ds.conditions.index(c) for c in conds]
    parts = [Part(ds, np.flatnonzero(np.isin(ds.condition_index, keep)), "original")]
    if "retraining" in card:
        rounds = [*card["retraining"]["earlier"], card["retraining"]]
        for rnd in rounds:
            parts += round_parts(rnd, sum(len(p.rows) for p in parts))
    return parts


def part_features(parts: Sequence[Part], arch: str) -> tuple[np.ndarray, np.ndarray]:
    """Network inputs (N, *feature_shape) and targets (N, 2) = (px [m], theta [deg]) of the parts' rows."""
    n = sum(len(p.rows) for p in parts)
    x = np.empty((n, *architecture(arch).feature_shape), np.float32)
    y = np.empty((n, 2), np.float64)
    i = 0
    for p in parts:
        uniq, inv = np.unique(p.rows, return_inverse=True)
        x[i : i + len(p.rows)] = dataset_features(p.dataset, arch, rows=uniq)[inv]  # each image read once
        y[i : i + len(p.rows)] = p.dataset.state[p.rows][:, [0, 2]]
        i += len(p.rows)
    return x, y


def part_groups(parts: Sequence[Part]) -> np.ndarray:
    """Source-frame ids (N,) of the parts' rows: one id per (dataset, row), so upsampled copies share one.

    ``split_indices(..., groups=part_groups(parts))`` keeps every copy of a frame on one side of the split.
    """
    offsets: dict[Path, int] = {}
    out, start = [], 0
    for p in parts:
        key = p.dataset.path.resolve()
        if key not in offsets:
            offsets[key] = start
            start += len(p.dataset)
        out.append(offsets[key] + np.asarray(p.rows, np.int64))
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def part_errors(parts: Sequence[Part], val: np.ndarray, pred: np.ndarray) -> list[dict[str, Any]]:
    """RMSE of (CTE, HE) per part and (runway, condition) on the validation rows with no copy in training.

    Upsampled mined images repeat; a validation row whose image also sits in the training split
    is left out, so every error is on images the network never saw.
    """
    is_val = np.zeros(sum(len(p.rows) for p in parts), bool)
    is_val[val] = True
    err = np.full((len(is_val), 2), np.nan)
    err[val] = pred
    out, i = [], 0
    for p in parts:
        sl = slice(i, i + len(p.rows))
        i += len(p.rows)
        pv, rows = is_val[sl], p.rows
        clean = pv & ~np.isin(rows, rows[~pv])  # (M,)
        for row in group_errors(p.dataset, rows[clean], err[sl][clean]):
            out.append({"runway": row["runway"], "condition": row["condition"], "source": p.source, **row})
    return out
