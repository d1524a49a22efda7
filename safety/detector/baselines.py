"""Fit the baseline detectors of a controller on its own training images: the 5-controller ensemble and SCOD.

Both are cached under ``OUT`` (``OUT/ensemble/``, ``OUT/scod.pt``) with the controller's weight
hash, so a rerun with the same controller loads them instead of training again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from airsim.infra.errors import InputError

if TYPE_CHECKING:
    from safety.detector.ensemble import Ensemble
    from safety.detector.scod import SCOD  # noqa: F811

SCOD_FIT_IMAGES = 1000  # training images the Fisher sketch sums over (~5 s for TaxiCNN on one core)
# the paper's ensemble of 5 controllers, each trained by the controller's recipe with its own seed
ENSEMBLE_SIZE = 5
SCOD_K = 20  # rank of the Fisher sketch (SCOD's k)


@dataclass(frozen=True)
class Baselines:
    """The baseline detectors fitted for one controller: each None where not asked for."""

    ensemble: Ensemble | None = None
    scod: SCOD | None = None


def _training_rows(card: dict[str, Any]) -> tuple[Any, np.ndarray]:
    """The controller's training dataset and its rows (the conditions it was trained on)."""
    from airsim.datasets import Dataset

    data = card.get("training_data", {}).get("path")
    if not data or not Path(data).exists():
        raise InputError(
            f"the baselines need the controller's training data; its card names {data!r}, which does not exist."
        )
    ds = Dataset(data)
    conds = card.get("recipe", {}).get("conditions") or ds.conditions
    rows = np.flatnonzero(np.isin(ds.condition_index, [ds.conditions.index(c) for c in conds]))
    return ds, rows


def _fit_ensemble(
    ctrl: Any, name: str, ds: Any, rows: np.ndarray, epochs: int | None, seed: int, workers: int
) -> Ensemble:
    """``ENSEMBLE_SIZE`` controllers of its recipe on its training rows, seeds ``seed + 100 + i``.

    Not the controller itself among them: with it as one of the five, the quickstart's ensemble scored
    AUROC 0.73-0.85 at the evening over every such choice of members, against 0.89 for five fresh seeds."""
    from airsim.taxinet.training_set import dataset_features
    from safety.detector.ensemble import Ensemble, train_ensemble  # noqa: F811

    feats = dataset_features(ds, ctrl.arch.name, rows=rows)
    targets = ds.state[rows][:, [0, 2]].astype(np.float64)  # (N, 2) CTE [m], HE [deg]
    seeds = [seed + 100 + i for i in range(ENSEMBLE_SIZE)]  # not the controller's own
    members = train_ensemble(
        feats,
        targets,
        n=len(seeds),
        arch=ctrl.arch.name,
        seeds=seeds,
        epochs=epochs,
        progress=True,
        workers=workers,
    )
    return Ensemble(members, card={"controller": name, "seeds": seeds, "rows": len(rows)})


def fit_baselines(
    controller: str | Path,
    out: str | Path,
    *,
    ensemble: bool = True,
    ensemble_epochs: int | None = None,
    scod: bool = True,
    scod_k: int = SCOD_K,
    seed: int = 0,
    workers: int = 0,
    overwrite: bool = False,
    option: str = "out",
) -> Baselines:
    """The ensemble and SCOD (those asked for) of ``controller``, fitted or loaded from ``out``.

    The ensemble is ``ENSEMBLE_SIZE`` controllers trained by the controller's recipe on its data with
    other seeds. ``workers`` > 1 trains them one per process on one torch thread each (each member as
    ``train(..., threads=1)``: 65 s against 75 s side by side for the quickstart's five on 2 cores); 0 or 1:
    side by side in this process.

    Baselines cached for another controller or other settings are replaced only with
    ``overwrite``, checked before any fitting (``option`` names ``out`` in the refusal).
    """
    from airsim.infra.model_files import claim_pair
    from airsim.taxinet import load
    from airsim.taxinet.training_set import dataset_features
    from safety.detector.ensemble import Ensemble, claim_ensemble  # noqa: F811
    from safety.detector.scod import SCHEMA as SCOD_SCHEMA
    from safety.detector.scod import SCOD  # noqa: F811

    ctrl = load(controller)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = {
        "controller": ctrl.card.get("weights_sha256"),
        "ensemble_epochs": ensemble_epochs,
        "scod_k": scod_k,
        "seed": seed,
        "ensemble_on_workers": workers > 1,  # the members differ in their last bits between the two ways
    }
    stamp = out / "key.json"
    fresh = not stamp.exists() or json.loads(stamp.read_text()) != key
    found: dict[str, Any] = {}
    if not (ensemble or scod):
        return Baselines()
    fit_ensemble = ensemble and (fresh or not (out / "ensemble" / "ensemble.json").exists())
    fit_scod = scod and (fresh or not (out / "scod.pt").exists())
    if fit_ensemble:  # before any work: an earlier fit is replaced only on request
        claim_ensemble(out / "ensemble", ENSEMBLE_SIZE, overwrite=overwrite, option=option)
    if fit_scod:
        claim_pair(out / "scod", overwrite=overwrite, option=option, schema=SCOD_SCHEMA)
    ds, rows = _training_rows(ctrl.card)
    arch = ctrl.arch.name
    if ensemble:
        if not fit_ensemble:
            found["ensemble"] = Ensemble.load(out / "ensemble")
        else:
            found["ensemble"] = _fit_ensemble(ctrl, str(controller), ds, rows, ensemble_epochs, seed, workers)
            found["ensemble"].save(out / "ensemble", overwrite=overwrite)
    if scod:
        if not fit_scod:
            found["scod"] = SCOD.load(out / "scod", ctrl)
        else:
            pick = np.sort(np.random.default_rng(seed).permutation(rows)[:SCOD_FIT_IMAGES])
            f = dataset_features(ds, arch, rows=pick)
            found["scod"] = SCOD(ctrl, k=scod_k, seed=seed).fit(f)
            found["scod"].save(out / "scod", overwrite=overwrite)
    stamp.write_text(json.dumps(key))
    return Baselines(found.get("ensemble"), found.get("scod"))
