"""Incremental retraining (paper §VI): failures mined from a tube, rendered, added to the training set.

One iteration draws initially safe states ``|px| < B`` uniformly and keeps those in the
controller's tube (``V <= 0``: they leave the runway within ``T``), renders each condition's
states as an image dataset, labels them with the true state (targets ``(px, theta)``), repeats
them so they make up ``share`` of the new training set, and retrains from scratch with the
parent's recipe (architecture, epochs, batch size, learning rate, seed)::

    m = round(share / (1 - share) * n_original)      # mined rows, so m / (n_original + m) ~ share

``n_original`` is the parent's whole training set: its original rows and the mined rows of
earlier iterations, so iterations accumulate failures. The card records each iteration's
mined datasets (paths, digests, share, seed), and from these the set is rebuilt. Iteration
``k`` mines the stream ``(seed, k)``, so it finds fresh failures even in the same tube. By default
the mined images go to ``OUT.mined/<condition>/``, with the states in ``OUT.mined/<condition>.npy``,
beside the new model ``OUT``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.datasets import Dataset
from airsim.errors import InputError
from airsim.runway_specs import runway as runway_spec
from airsim.taxinet import load, save
from airsim.taxinet.networks import architecture
from airsim.taxinet.recipe import dataset_features
from airsim.taxinet.training import TrainConfig, split_indices, train
from reachability.domain import Domain
from reachability.tube import Tube
from safety.fd_data import tube_digest
from safety.mining import check_condition, mine_failure_states, render_mined

PAPER_CONDITIONS = ("morning-clear", "night-clear")  # the paper mines KMWH at morning and night, clear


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


# --- the training set of a controller -----------------------------------------------------------
@dataclass
class Part:
    """Rows of one dataset in a training set (repeats allowed) and where they came from."""

    dataset: Dataset
    rows: np.ndarray  # (M,) row numbers of `dataset`
    source: str  # "original" or "mined, iteration k"


def _open(path: str, digest: str, what: str) -> Dataset:
    ds = Dataset(path)
    if ds.manifest["digest"] != digest:
        raise InputError(
            f"{what} {path} must be the dataset its card records (digest {digest}); "
            f"got digest {ds.manifest['digest']} (re-rendered or replaced)."
        )
    if not ds.complete:
        raise InputError(f"{what} {path} is incomplete; finish its render first.")
    return ds


def _round_parts(rnd: Mapping[str, Any], n_before: int) -> list[Part]:
    """The mined rows one iteration added to a training set of ``n_before`` rows."""
    k = rnd["iteration"]
    if rnd["rows"]["original"] != n_before:
        raise InputError(
            f"iteration {k} was trained on {rnd['rows']['original']} earlier rows; its card's datasets give {n_before}."
        )
    sets = [_open(m["path"], m["digest"], f"mined dataset of iteration {k}") for m in rnd["mined"].values()]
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
    ds = _open(td["path"], td["digest"], "training data")
    keep = [ds.conditions.index(c) for c in conds]
    parts = [Part(ds, np.flatnonzero(np.isin(ds.condition_index, keep)), "original")]
    if "retraining" in card:
        rounds = [*card["retraining"]["earlier"], card["retraining"]]
        for rnd in rounds:
            parts += _round_parts(rnd, sum(len(p.rows) for p in parts))
    return parts


def _features(parts: Sequence[Part], arch: str) -> tuple[np.ndarray, np.ndarray]:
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


def _val_errors(parts: Sequence[Part], val: np.ndarray, pred: np.ndarray) -> list[dict[str, Any]]:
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
        ds, e = p.dataset, err[sl][clean]
        truth = ds.state[rows[clean]][:, [0, 2]]
        for r, rname in enumerate(ds.runways):
            for c, cname in enumerate(ds.conditions):
                sel = (ds.runway_index[rows[clean]] == r) & (ds.condition_index[rows[clean]] == c)
                if sel.any():
                    rmse = np.sqrt(((e[sel] - truth[sel]) ** 2).mean(axis=0))
                    out.append(
                        {
                            "runway": rname,
                            "condition": cname,
                            "source": p.source,
                            "n": int(sel.sum()),
                            "cte_rmse_m": float(rmse[0]),
                            "he_rmse_deg": float(rmse[1]),
                        }
                    )
    return out


def _stem(out: str | Path) -> Path:
    p = Path(out)
    return p.with_suffix("") if p.suffix in (".pt", ".json") else p


def _mining_ranges(states: Mapping[str, Any], dom: Domain) -> tuple[list[float], list[float]]:
    """(py, theta) ranges to mine: the training data's within the tube's domain, where the controller learnt.

    A tube's py range reaches past the data's, to hold the trajectories; the controller never saw states there.
    """
    py = [max(states["py_range_m"][0], dom.py_range_m[0]), min(states["py_range_m"][1], dom.py_range_m[1])]
    th = [
        max(states["theta_range_deg"][0], dom.theta_range_deg[0]),
        min(states["theta_range_deg"][1], dom.theta_range_deg[1]),
    ]
    return py, th


def retrain(
    controller: str | Path,
    tube: str | Path,
    out: str | Path,
    *,
    conditions: Sequence[str] = PAPER_CONDITIONS,
    n: int = 1000,
    share: float = 0.3,
    seed: int = 0,
    resolution: tuple[int, int] | None = None,
    workers: int = 2,
    epochs: int | None = None,
    mined_dir: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> tuple[Path, dict[str, Any]]:
    """One iteration of incremental training: mine ``n`` failures per condition, retrain; ``(path, card)``.

    ``controller`` was trained by ``train_from_dataset`` or ``retrain``; ``tube`` is its tube on one of
    its training runways. Mined images go to ``mined_dir`` (default ``OUT.mined/``), rendered at
    ``resolution`` (default the training data's); ``epochs`` overrides the recipe's.
    """
    if _stem(out).resolve() == _stem(controller).resolve():
        raise InputError(f"`out` must differ from the controller retrained; got {out} for both.")
    parent = load(controller).card  # checks the weights against the card
    parts = training_parts(parent)
    retraining_rows(sum(len(p.rows) for p in parts), 1, share)  # a bad share fails before anything runs
    t = Tube.load(tube)
    data_cfg = parent["recipe"]["data"]
    trained_on = [runway_spec(r).name for r in data_cfg["runways"]]
    if t.domain.runway not in trained_on:
        raise InputError(
            f"`tube` must be on a runway the controller was trained on ({', '.join(trained_on)}); "
            f"got a tube of {t.domain.runway}."
        )
    if not conditions or len(set(conditions)) != len(conditions):
        raise InputError(f"`conditions` must name distinct conditions; got {list(conditions)}.")
    for c in conditions:
        check_condition(t, c)
    cfg = TrainConfig(**{**parent["recipe"]["train"], **({"epochs": epochs} if epochs is not None else {})})

    py, th = _mining_ranges(data_cfg["states"], t.domain)
    iteration = int(parent.get("iteration", 0)) + 1
    # each iteration mines a fresh stream, even from the same tube
    mined_states = mine_failure_states(t, conditions, n, (seed, iteration), py_range_m=py, theta_range_deg=th)
    w, h = resolution or data_cfg["resolution"]
    mined_root = (
        Path(mined_dir) if mined_dir is not None else _stem(out).with_name(_stem(out).name + ".mined")
    )
    paths = render_mined(
        mined_states,
        t.domain.runway,
        mined_root,
        (int(w), int(h)),
        workers,
        overwrite=overwrite,
        progress=progress,
    )

    n_before = sum(len(p.rows) for p in parts)
    earlier = []
    if "retraining" in parent:
        earlier = [
            *parent["retraining"]["earlier"],
            {k: v for k, v in parent["retraining"].items() if k != "earlier"},
        ]
    sets = {c: Dataset(p) for c, p in paths.items()}
    mined = {
        c: {"path": str(p), "digest": sets[c].manifest["digest"], "n": len(sets[c])} for c, p in paths.items()
    }
    m = len(retraining_rows(n_before, sum(len(d) for d in sets.values()), share, seed))
    rnd: dict[str, Any] = {
        "iteration": iteration,
        "parent": {
            "path": str(Path(controller).resolve()),
            "weights_sha256": parent["weights_sha256"],
            "iteration": iteration - 1,
        },
        "tube": {
            "path": str(Path(tube).resolve()),
            "digest": tube_digest(tube),
            "runway": t.domain.runway,
            "policy": t.card.get("training", {}).get("policy"),
        },
        "conditions": list(conditions),
        "n_per_condition": n,
        "share": share,
        "seed": seed,
        "mining_box": {"px_abs_below_m": t.domain.half_width_m, "py_range_m": py, "theta_range_deg": th},
        "mined": mined,
        "rows": {"original": n_before, "mined": m, "total": n_before + m, "mined_share": m / (n_before + m)},
    }
    parts += _round_parts(rnd, n_before)

    x, y = _features(parts, cfg.arch)
    model, metrics = train(x, y, **asdict(cfg), threads=1 if cfg.arch == "tiny" else None, progress=progress)
    val, _ = split_indices(len(x), cfg.val_fraction, cfg.seed)
    with torch.inference_mode():
        pred = model(torch.from_numpy(x[val])).double().numpy()  # (Nval, 2)
    card = {
        "recipe": {**parent["recipe"], "train": asdict(cfg)},
        "training_data": parent["training_data"],
        "iteration": iteration,
        "retraining": {**rnd, "earlier": earlier},
        "metrics": {k: v for k, v in metrics.items() if k != "config"},
        "val_per_condition": _val_errors(parts, val, pred),
    }
    path = save(model, out, card=card)
    return path, json.loads(path.with_suffix(".json").read_text())  # as written, with the weights' hash
